"""Stage 2: sample every layer's clip at its sample time into per-layer local poses."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from oslecs.model import CUBICSPLINE, STEP

from ._quat import JIT, slerp
from .columns import live
from .pose_sharing import pose_rows
from .update_rate import ALL_ROWS, row_count, row_of


def sample_clips(table, dt: float = 0.0) -> None:
    """Write ``layer_translation (n, L, J, 3)``, ``layer_rotation (n, L, J, 4)``, ``layer_scale``.

    For each layer with a clip, each joint channel the clip animates is interpolated at
    ``layer_sample_time`` (before the first key: the first value; after the last: the last
    value); channels the clip does not animate get the skeleton's rest value. LINEAR rotations
    use slerp along the shorter arc, CUBICSPLINE uses glTF's Hermite form (rotations
    renormalised), STEP holds the earlier key. Layers without a clip are left untouched.
    Only the rows due this frame (:func:`systems.update_rate.due_rows`) are sampled, less those
    that take a shared pose (:func:`systems.pose_sharing.pose_rows`).
    """
    clip, time, out_t, out_r, out_s = live(table, "sample_clips", "layer_clip", "layer_sample_time",
                                           "layer_translation", "layer_rotation", "layer_scale")
    rt = table.runtime
    _sample(pose_rows(table), clip, time, rt.track_key_start, rt.track_key_count, rt.track_value_start,
            rt.track_interp, rt.times, rt.values, rt.rest_translation, rt.rest_rotation, rt.rest_scale,
            out_t, out_r, out_s)


def sample_pose(runtime, clip: int, time: float):
    """One local pose ``(t (J, 3), q (J, 4), s (J, 3))`` float32 of clip index ``clip`` at ``time``."""
    j = runtime.num_joints
    out = (np.zeros((1, 1, j, 3), np.float32), np.zeros((1, 1, j, 4), np.float32), np.zeros((1, 1, j, 3), np.float32))
    rt = runtime
    _sample(ALL_ROWS, np.array([[clip]], np.int32), np.array([[time]], np.float64), rt.track_key_start,
            rt.track_key_count, rt.track_value_start, rt.track_interp, rt.times, rt.values, rt.rest_translation,
            rt.rest_rotation, rt.rest_scale, *out)
    return out[0][0, 0], out[1][0, 0], out[2][0, 0]


@njit(inline="always", **JIT)
def _segment(times, k0, count, t):
    """``(k, s)``: the key before ``t`` and the fraction towards the next one (0 at the ends)."""
    if count == 1 or t <= times[k0]:
        return 0, 0.0
    last = count - 1
    if t >= times[k0 + last]:
        return last, 0.0
    lo, hi = 0, last
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if times[k0 + mid] <= t:
            lo = mid
        else:
            hi = mid
    t0 = times[k0 + lo]
    return lo, (t - t0) / (times[k0 + lo + 1] - t0)


@njit(inline="always", **JIT)
def _sample_vector(out, i, layer, j, width, times, values, k0, k, s, v0, interp, is_rotation):
    """``out[i, layer, j]``: the track whose keys start at ``times[k0]`` and ``values[v0]``, between
    keys ``k`` and ``k + 1`` at fraction ``s`` (:func:`_segment`). Indexed in place (a view per
    channel cost a reference count increment and decrement, out-of-line calls)."""
    if interp == CUBICSPLINE:
        a = v0 + 3 * k + 1
        if s == 0.0:
            for d in range(width):
                out[i, layer, j, d] = values[a, d]
        else:
            dt = times[k0 + k + 1] - times[k0 + k]
            b = v0 + 3 * (k + 1) + 1
            s2 = s * s
            s3 = s2 * s
            h00 = 2 * s3 - 3 * s2 + 1
            h10 = (s3 - 2 * s2 + s) * dt
            h01 = -2 * s3 + 3 * s2
            h11 = (s3 - s2) * dt
            for d in range(width):
                out[i, layer, j, d] = (h00 * values[a, d] + h10 * values[a + 1, d] + h01 * values[b, d]
                                       + h11 * values[b - 1, d])
        if is_rotation:
            x, y, z, w = out[i, layer, j, 0], out[i, layer, j, 1], out[i, layer, j, 2], out[i, layer, j, 3]
            norm = math.sqrt(x * x + y * y + z * z + w * w)
            if norm > 0.0:
                for d in range(4):
                    out[i, layer, j, d] = out[i, layer, j, d] / norm
            else:
                out[i, layer, j, 0] = 0.0
                out[i, layer, j, 1] = 0.0
                out[i, layer, j, 2] = 0.0
                out[i, layer, j, 3] = 1.0
        return
    a = v0 + k
    if s == 0.0 or interp == STEP:
        for d in range(width):
            out[i, layer, j, d] = values[a, d]
    elif is_rotation:
        x, y, z, w = slerp(values[a, 0], values[a, 1], values[a, 2], values[a, 3], values[a + 1, 0], values[a + 1, 1],
                           values[a + 1, 2], values[a + 1, 3], s)
        out[i, layer, j, 0] = x
        out[i, layer, j, 1] = y
        out[i, layer, j, 2] = z
        out[i, layer, j, 3] = w
    else:
        for d in range(width):
            out[i, layer, j, d] = values[a, d] + s * (values[a + 1, d] - values[a, d])


@njit(parallel=True, **JIT)
def _sample(rows, clip, sample_time, key_start, key_count, value_start, interp, times, values,
            rest_t, rest_r, rest_s, out_t, out_r, out_s):
    n, layers = clip.shape
    joints = rest_t.shape[0]
    for row in prange(row_count(rows, n)):
        i = row_of(rows, row)
        for layer in range(layers):
            c = clip[i, layer]
            if c < 0:
                continue
            t = sample_time[i, layer]
            searched, k, s = -1, 0, 0.0  # tracks sharing key times (one start) share the search
            for j in range(joints):
                k0 = key_start[c, j, 0]
                if k0 < 0:
                    for d in range(3):
                        out_t[i, layer, j, d] = rest_t[j, d]
                else:
                    if k0 != searched:
                        k, s = _segment(times, k0, key_count[c, j, 0], t)
                        searched = k0
                    _sample_vector(out_t, i, layer, j, 3, times, values, k0, k, s, value_start[c, j, 0],
                                   interp[c, j, 0], False)
                k0 = key_start[c, j, 1]
                if k0 < 0:
                    for d in range(4):
                        out_r[i, layer, j, d] = rest_r[j, d]
                else:
                    if k0 != searched:
                        k, s = _segment(times, k0, key_count[c, j, 1], t)
                        searched = k0
                    _sample_vector(out_r, i, layer, j, 4, times, values, k0, k, s, value_start[c, j, 1],
                                   interp[c, j, 1], True)
                k0 = key_start[c, j, 2]
                if k0 < 0:
                    for d in range(3):
                        out_s[i, layer, j, d] = rest_s[j, d]
                else:
                    if k0 != searched:
                        k, s = _segment(times, k0, key_count[c, j, 2], t)
                        searched = k0
                    _sample_vector(out_s, i, layer, j, 3, times, values, k0, k, s, value_start[c, j, 2],
                                   interp[c, j, 2], False)
