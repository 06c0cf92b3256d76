"""Stage 1: advance every layer's clock by dt and map it onto its clip's timeline."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._quat import JIT
from .columns import live

#: Loop modes of a layer clock (values of the ``layer_mode`` column).
LOOP, ONCE, PINGPONG = 0, 1, 2
MODES = {"loop": LOOP, "once": ONCE, "pingpong": PINGPONG}


def advance_clocks(table, dt: float) -> None:
    """Advance ``layer_time`` by ``dt * layer_speed`` and write ``layer_sample_time``.

    Reads ``layer_clip (n, L) int32``, ``layer_speed (n, L) float32``, ``layer_mode (n, L) int8``
    and the model's clip durations; writes ``layer_time (n, L) float64`` (the clock) and
    ``layer_sample_time (n, L) float64`` (seconds on the clip's own timeline).

    - ``LOOP``: the clock wraps into ``[0, duration)``; negative speeds play backwards.
    - ``ONCE``: the clock is clamped to ``[0, duration]`` and stays at the end it reached.
    - ``PINGPONG``: the clock wraps into ``[0, 2 duration)``; the second half plays backwards.

    A layer without a clip (``layer_clip < 0``) or a clip of zero duration samples time 0.
    """
    dt = float(dt)
    if not np.isfinite(dt):
        raise ValueError(f"advance_clocks: dt must be a finite number of seconds, got {dt}")
    clip, time, speed, mode, sample_time = live(table, "advance_clocks", "layer_clip", "layer_time", "layer_speed",
                                                "layer_mode", "layer_sample_time")
    _advance(clip, time, speed, mode, table.runtime.durations, dt, sample_time)


@njit(parallel=True, **JIT)
def _advance(clip, time, speed, mode, durations, dt, sample_time):
    n, layers = clip.shape
    for i in prange(n):
        for layer in range(layers):
            c = clip[i, layer]
            if c < 0:
                sample_time[i, layer] = 0.0
                continue
            dur = durations[c]
            t = time[i, layer] + speed[i, layer] * dt
            m = mode[i, layer]
            if dur <= 0.0:
                t = 0.0
                s = 0.0
            elif m == ONCE:
                t = min(max(t, 0.0), dur)
                s = t
            elif m == PINGPONG:
                t = t - 2.0 * dur * np.floor(t / (2.0 * dur))
                s = t if t <= dur else 2.0 * dur - t
            else:
                t = t - dur * np.floor(t / dur)
                if t >= dur:  # rounding of a tiny negative t
                    t = 0.0
                s = t
            time[i, layer] = t
            sample_time[i, layer] = s
