"""Agents drive their characters: placement from position and heading, and the locomotion layers'
weights and playback rate from speed, so the feet's ground speed is the agent's.

A model's gait (:class:`oslecs.locomotion.Gait`) is an optional idle layer (free-running) and K
moving cycles in one phase-sync group, ordered by ground speed ``v_0 < v_1 < ...`` (each cycle's
ground speed at playback rate 1, with durations ``d_k``). For a speed ``s``:

- ``s <= min_rate * v_0``: the slowest cycle at ``min_rate``, weighted ``s / (min_rate v_0)``
  against idle (no idle: that cycle alone at rate ``s / v_0``);
- up to ``v_0``: that cycle alone at ``s / v_0``;
- between ``v_k`` and ``v_k+1``: the two weighted linearly by speed, at the rate that makes the
  blend's ground speed ``s``: synced cycles share one phase, so a cycle of the blend covers the
  weighted stride ``sum w v d`` in the weighted time ``sum w d`` at rate 1;
- above the fastest: that cycle at ``s / v_K-1``, at most ``max_rate``.
"""

from __future__ import annotations

import math

from numba import njit, prange

from oslecs.ground import height_at

from ._quat import JIT

#: The gait speed follows the agent's speed with this time constant (s): a step of speed does not
#: snap the blend, and a steady walk plays at exactly the agent's speed.
SPEED_SMOOTHING_S = 0.1


@njit(inline="always", **JIT)
def _gait_row(r, s, layers, speeds, durations, idle, min_rate, max_rate, weight, speed):
    k_count = layers.shape[0]
    for k in range(k_count):
        weight[r, layers[k]] = 0.0
    v0 = speeds[0]
    rate = 1.0
    w_idle = 0.0
    if s <= min_rate * v0:
        if idle >= 0:
            w = s / (min_rate * v0) if v0 > 0.0 else 0.0
            weight[r, layers[0]] = w
            w_idle = 1.0 - w
            rate = min_rate
        else:
            weight[r, layers[0]] = 1.0
            rate = s / v0 if v0 > 0.0 else 0.0
    elif s <= v0:
        weight[r, layers[0]] = 1.0
        rate = s / v0
    elif s >= speeds[k_count - 1]:
        weight[r, layers[k_count - 1]] = 1.0
        rate = min(s / speeds[k_count - 1], max_rate)
    else:
        k = 0
        while k + 2 < k_count and s > speeds[k + 1]:
            k += 1
        a = (s - speeds[k]) / (speeds[k + 1] - speeds[k])
        w0, w1 = 1.0 - a, a
        weight[r, layers[k]] = w0
        weight[r, layers[k + 1]] = w1
        vb = (w0 * speeds[k] * durations[k] + w1 * speeds[k + 1] * durations[k + 1]) / \
            (w0 * durations[k] + w1 * durations[k + 1])
        rate = min(s / vb, max_rate)
    for k in range(k_count):
        speed[r, layers[k]] = rate
    if idle >= 0:
        weight[r, idle] = w_idle


@njit(parallel=True, **JIT)
def drive(agent_rows, table_rows, velocity, position, heading, gait_speed, base, height, placement,
          layer_weight, layer_speed, layers, speeds, durations, idle, min_rate, max_rate, dt, gh, x0, z0, inv):
    """Write the placements (and, with ``layers``, the gait layers) of the characters at
    ``table_rows`` from their agents at ``agent_rows``; each stands ``height`` over the ground
    ``(gh, x0, z0, inv)`` (:mod:`oslecs.ground`)."""
    smooth = min(1.0, dt / SPEED_SMOOTHING_S) if dt > 0.0 else 1.0
    for q in prange(agent_rows.shape[0]):
        a = agent_rows[q]
        r = table_rows[q]
        h = heading[a]
        c, s = math.cos(h), math.sin(h)
        for col in range(3):
            b0, b1, b2 = base[a, 0, col], base[a, 1, col], base[a, 2, col]
            placement[r, 0, col] = c * b0 + s * b2
            placement[r, 1, col] = b1
            placement[r, 2, col] = -s * b0 + c * b2
        placement[r, 0, 3] = position[a, 0]
        placement[r, 1, 3] = height[a] + height_at(gh, x0, z0, inv, position[a, 0], position[a, 1])
        placement[r, 2, 3] = position[a, 1]
        v = math.sqrt(velocity[a, 0] ** 2 + velocity[a, 1] ** 2)
        g = gait_speed[a] + (v - gait_speed[a]) * smooth
        gait_speed[a] = g
        if layers.shape[0] > 0:  # gait speeds are in model units: the placement's scale divides
            scale = math.sqrt(base[a, 0, 0] ** 2 + base[a, 1, 0] ** 2 + base[a, 2, 0] ** 2)
            _gait_row(r, g / scale if scale > 0.0 else g, layers, speeds, durations, idle, min_rate, max_rate,
                      layer_weight, layer_speed)
