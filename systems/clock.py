"""Stage 1: advance every layer's clock and weight fade by dt, keeping phase-synced layers in step."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._quat import JIT
from .columns import live

#: Loop modes of a layer clock (values of the ``layer_mode`` column).
LOOP, ONCE, PINGPONG = 0, 1, 2
MODES = {"loop": LOOP, "once": ONCE, "pingpong": PINGPONG}
#: Phase-sync groups per character are numbered 0 .. MAX_SYNC_GROUPS - 1.
MAX_SYNC_GROUPS = 8
#: Tables of at most this many rows advance their clocks on one thread: a row's clocks cost tens
#: of nanoseconds, a parallel region microseconds (where they cross: RESULTS.md, "Why the
#: constants"). The same code runs for every row either way (bit for bit the same results).
SERIAL_MAX = 64


def advance_clocks(table, dt: float) -> None:
    """Advance clocks and fades; write ``layer_sample_time`` (seconds on each clip's timeline).

    Clocks (``layer_time`` += ``dt * layer_speed``, a negative speed plays backwards):

    - ``LOOP``: wraps into ``[0, duration)``; ``ONCE``: clamped to ``[0, duration]``;
      ``PINGPONG``: wraps into ``[0, 2 duration)``, the second half played backwards.
    - Layers of one sync group (``layer_sync >= 0``) share one normalised phase: the group's
      cycle length is the weight-averaged duration ``D = sum w_l d_l / sum w_l`` and its speed the
      weight-averaged speed, so the phase advances by ``speed * dt / D`` and each layer's time is
      ``phase * d_l``: Walk (0.71 s) and Run (1.16 s) at weights 0.5/0.5 cycle in 0.94 s with feet
      in step. The first layer of a group sets the loop mode and the starting phase.
    - A layer without a clip, or with a clip of zero duration, samples time 0.

    Fades: ``layer_weight`` moves by ``layer_fade_rate`` per second, stopping at
    ``layer_weight_target`` when rising; a layer fading out reaches weight 0 and is released
    (its clip set to -1). A ``ONCE`` layer with ``layer_fade_out > 0`` starts fading out by itself
    when less than that many seconds of the clip are left to play.
    """
    dt = float(dt)
    if not math.isfinite(dt):
        raise ValueError(f"advance_clocks: dt must be a finite number of seconds, got {dt}")
    cols = live(table, "advance_clocks", "layer_clip", "layer_time", "layer_speed", "layer_mode", "layer_sync",
                "layer_weight", "layer_fade_rate", "layer_weight_target", "layer_fade_out", "layer_sample_time")
    kernel = _advance_serial if cols[0].shape[0] <= SERIAL_MAX else _advance
    kernel(*cols[:-1], table.runtime.durations, dt, cols[-1])


@njit(inline="always", **JIT)
def _wrap(t, dur, mode):
    """(clock time, sample time) of an unwrapped time ``t`` on a clip of duration ``dur``."""
    if dur <= 0.0:
        return 0.0, 0.0
    if mode == ONCE:
        t = min(max(t, 0.0), dur)
        return t, t
    if mode == PINGPONG:
        t = t - 2.0 * dur * np.floor(t / (2.0 * dur))
        return t, (t if t <= dur else 2.0 * dur - t)
    t = t - dur * np.floor(t / dur)
    if t >= dur:  # rounding of a tiny negative t
        t = 0.0
    return t, t


@njit(inline="always", **JIT)
def _advance_row(i, clip, time, speed, mode, sync, weight, fade_rate, target, fade_out, durations, dt, sample_time):
    """Row ``i`` of :func:`advance_clocks`: its layers' fades, then their clocks."""
    layers = clip.shape[1]
    # weights and fades
    for layer in range(layers):
        c = clip[i, layer]
        if c < 0:
            continue
        rate = fade_rate[i, layer]
        if fade_out[i, layer] > 0.0 and mode[i, layer] == ONCE and rate >= 0.0 and speed[i, layer] != 0.0:
            dur = durations[c]
            s = speed[i, layer]
            left = (dur - time[i, layer]) / s if s > 0.0 else time[i, layer] / -s
            if left <= fade_out[i, layer]:
                rate = -target[i, layer] / fade_out[i, layer]
        if rate != 0.0:
            w = weight[i, layer] + rate * dt
            if rate > 0.0 and w >= target[i, layer]:
                w = target[i, layer]
                rate = 0.0
            elif rate < 0.0 and w <= 0.0:
                w = 0.0
                rate = 0.0
                clip[i, layer] = -1
            weight[i, layer] = w
        fade_rate[i, layer] = rate
    # free-running clocks
    for layer in range(layers):
        c = clip[i, layer]
        if c < 0:
            sample_time[i, layer] = 0.0
        elif sync[i, layer] < 0:
            t, s = _wrap(time[i, layer] + speed[i, layer] * dt, durations[c], mode[i, layer])
            time[i, layer] = t
            sample_time[i, layer] = s
    # phase-synced groups
    for g in range(MAX_SYNC_GROUPS):
        leader = -1
        total_w = 0.0
        sum_d = 0.0
        sum_s = 0.0
        members = 0
        for layer in range(layers):
            c = clip[i, layer]
            if c < 0 or sync[i, layer] != g:
                continue
            if leader < 0:
                leader = layer
            w = max(weight[i, layer], 0.0)
            total_w += w
            sum_d += w * durations[c]
            sum_s += w * speed[i, layer]
            members += 1
        if leader < 0:
            continue
        lead_dur = durations[clip[i, leader]]
        if total_w <= 0.0:  # all silent: plain averages keep the phase well defined
            sum_d = 0.0
            sum_s = 0.0
            for layer in range(layers):
                if clip[i, layer] >= 0 and sync[i, layer] == g:
                    sum_d += durations[clip[i, layer]]
                    sum_s += speed[i, layer]
            total_w = members
        cycle = sum_d / total_w
        phase = time[i, leader] / lead_dur if lead_dur > 0.0 else 0.0
        if cycle > 0.0:
            phase += (sum_s / total_w) * dt / cycle
        p, sp = _wrap(phase, 1.0, mode[i, leader])
        for layer in range(layers):
            c = clip[i, layer]
            if c < 0 or sync[i, layer] != g:
                continue
            d = durations[c]
            time[i, layer] = p * d
            sample_time[i, layer] = sp * d


@njit(parallel=True, **JIT)
def _advance(clip, time, speed, mode, sync, weight, fade_rate, target, fade_out, durations, dt, sample_time):
    for i in prange(clip.shape[0]):
        _advance_row(i, clip, time, speed, mode, sync, weight, fade_rate, target, fade_out, durations, dt, sample_time)


@njit(**JIT)  # the same rows one after another (a crowd of at most SERIAL_MAX rows)
def _advance_serial(clip, time, speed, mode, sync, weight, fade_rate, target, fade_out, durations, dt, sample_time):
    for i in range(clip.shape[0]):
        _advance_row(i, clip, time, speed, mode, sync, weight, fade_rate, target, fade_out, durations, dt, sample_time)
