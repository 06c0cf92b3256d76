"""Morph targets in the frame (:mod:`oslecs.morph`): the weights stage, and the skin stage's morph pass.

:func:`morph_weights` runs after the layers are blended: each character's ``morph_weights (M,)``
from its layers' clips (sampled at the layers' sample times, blended like the joint tracks, a
layer's mask applied through the joint that carries the channel's mesh), then its overrides.
:func:`morph_vertices` runs at the end of the skin stage: the vertices some channel moves are
skinned again from their morphed bind position and normal (``bind + sum_m w_m delta_m``) by the
row's own method, so a character's mesh is exactly "morph, then skin" while the vertices no
channel moves (and the rows whose weights are all 0) cost nothing more.
"""

from __future__ import annotations

import math

import numpy as np
from numba import get_thread_id, njit, prange

from ._quat import JIT
from .blending import ADDITIVE, BLEND, OVERRIDE, REST_THRESHOLD
from .columns import live
from .dq_skinning import ENTRY, dq_palette, dq_vertex
from .update_rate import due_rows, row_count, row_of

#: The linear blend palette entry in the morph pass's scratch: a 3 x 4 matrix.
LBS_ENTRY = 12
#: The weights kernel tests for nan (no override): fast maths without "no nans".
_NAN_SAFE = dict(JIT, fastmath={"nsz", "arcp", "contract", "afn", "reassoc"})


def morph_weights(table, dt: float = 0.0) -> None:
    """Write ``morph_weights (n, M) float32`` for the rows due this frame (models with morph targets).

    Per channel ``m`` (its mesh on joint ``j``), with ``a_l = layer_weight * mask_l[j]``: the
    "blend" layers' ``sum a_l x_l / sum a_l`` (the default weight where that total is under
    :data:`systems.blending.REST_THRESHOLD`), then in layer order "override" layers
    ``x += min(a_l, 1) (x_l - x)`` and "additive" ones ``x += a_l (x_l - x_ref)`` (``x_ref``: the
    clip at its reference, by default its first key). ``x_l`` is the layer clip's track at the
    layer's sample time (LINEAR, STEP or CUBICSPLINE), the default where the clip does not
    animate ``m``. Last, a finite ``morph_override[i, m]`` replaces the result.
    """
    rt = table.runtime
    if rt.morph_count == 0:
        return
    cols = live(table, "morph_weights", "layer_clip", "layer_sample_time", "layer_weight", "layer_blend",
                "layer_mask", "layer_reference", "morph_override", "morph_weights")
    _weights(due_rows(table), *cols[:6], rt.masks, rt.morph_joints, rt.morph_defaults, rt.morph_key_start,
             rt.morph_key_count, rt.morph_value_start, rt.morph_interp, rt.morph_times, rt.morph_values,
             rt.morph_reference, REST_THRESHOLD, *cols[6:])


@njit(inline="always", **_NAN_SAFE)
def _track(c, m, t, default, key_start, key_count, value_start, interp, times, values):
    """Channel ``m`` of clip ``c`` at time ``t`` (``default`` where the clip does not animate it)."""
    k0 = key_start[c, m]
    if k0 < 0:
        return default
    count = key_count[c, m]
    v0 = value_start[c, m]
    cubic = interp[c, m] == 2
    if count == 1 or t <= times[k0]:
        return values[v0 + 1] if cubic else values[v0]
    last = k0 + count - 1
    if t >= times[last]:
        return values[v0 + 3 * (count - 1) + 1] if cubic else values[v0 + count - 1]
    lo, hi = k0, last  # times[lo] <= t < times[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if times[mid] <= t:
            lo = mid
        else:
            hi = mid
    k = lo - k0
    if interp[c, m] == 0:  # STEP
        return values[v0 + k]
    dt = times[lo + 1] - times[lo]
    s = (t - times[lo]) / dt
    if not cubic:
        return values[v0 + k] + s * (values[v0 + k + 1] - values[v0 + k])
    s2 = s * s
    s3 = s2 * s
    p0, b0 = values[v0 + 3 * k + 1], values[v0 + 3 * k + 2]
    a1, p1 = values[v0 + 3 * (k + 1)], values[v0 + 3 * (k + 1) + 1]
    return ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * dt * b0 + (-2 * s3 + 3 * s2) * p1
            + (s3 - s2) * dt * a1)


@njit(parallel=True, **_NAN_SAFE)
def _weights(rows, clip, sample_time, weight, mode, mask, reference, masks, joints, defaults, key_start, key_count,
             value_start, interp, times, values, ref_values, threshold, override, out):
    n, layers = clip.shape
    channels = defaults.shape[0]
    for r in prange(row_count(rows, n)):
        i = row_of(rows, r)
        for m in range(channels):
            j = joints[m]
            total = 0.0
            acc = 0.0
            for layer in range(layers):
                c = clip[i, layer]
                if c < 0 or mode[i, layer] != BLEND:
                    continue
                k = mask[i, layer]
                a = weight[i, layer] * (masks[k, j] if k >= 0 else 1.0)
                if a <= 0.0:
                    continue
                total += a
                acc += a * _track(c, m, sample_time[i, layer], defaults[m], key_start, key_count, value_start,
                                  interp, times, values)
            x = acc / total if total >= threshold else defaults[m]
            for layer in range(layers):
                c = clip[i, layer]
                md = mode[i, layer]
                if c < 0 or md == BLEND:
                    continue
                k = mask[i, layer]
                a = weight[i, layer] * (masks[k, j] if k >= 0 else 1.0)
                if a <= 0.0:
                    continue
                y = _track(c, m, sample_time[i, layer], defaults[m], key_start, key_count, value_start, interp,
                           times, values)
                if md == OVERRIDE:
                    x += min(a, 1.0) * (y - x)
                elif md == ADDITIVE:
                    ref = reference[i, layer]
                    x += a * (y - ref_values[c if ref < 0 else ref, m])
            if not math.isnan(override[i, m]):
                x = override[i, m]
            out[i, m] = x


def morph_vertices(rt, data, model, rows, weights, out_v, out_n, stride, offset) -> None:
    """The morph pass of the skin stage for one mesh (``data``: the runtime's or a level's
    :class:`oslecs.runtime.LevelSkin`), ``model`` the rows' joint matrices and ``rows (k,) int64``:
    the vertices some channel moves, morphed and skinned again into ``out_v``/``out_n`` (row i's
    floats from ``i * stride + offset``)."""
    morph = data.morph
    if morph is None or not len(rows):
        return
    _morph(model, rows, weights, rt.palette_joints, rt.palette_inverse_bind, data.bind_positions, data.bind_normals,
           data.skin_count, data.skin_joints, data.skin_weights, morph.offsets, morph.slots, morph.positions,
           morph.normals, morph.touched, rt.morph_scratch(len(morph.touched)), rt.dual_quaternion, out_v.reshape(-1),
           out_n.reshape(-1), stride, offset)


@njit(parallel=True, **JIT)
def _morph(model, rows, weights, palette_joints, inverse_bind, positions, normals, count, joints, skin_weights,
           offsets, slots, delta_p, delta_n, touched, scratch, dual, out_pos, out_nrm, stride, offset):
    channels = offsets.shape[0] - 1
    nt = touched.shape[0]
    npal = palette_joints.shape[0]
    for k in prange(rows.shape[0]):
        i = rows[k]
        moved = False
        for m in range(channels):
            if weights[i, m] != 0.0:
                moved = True
        if not moved:
            continue
        work = scratch[get_thread_id()]
        for e in range(6 * nt):
            work[e] = 0.0
        for m in range(channels):
            w = weights[i, m]
            if w == 0.0:
                continue
            for e in range(offsets[m], offsets[m + 1]):
                s = 6 * slots[e]
                for d in range(3):
                    work[s + d] += w * delta_p[e, d]
                    work[s + 3 + d] += w * delta_n[e, d]
        pal = work[6 * nt:]
        base = i * stride + offset
        if dual:
            rigid = dq_palette(model, i, palette_joints, inverse_bind, pal)
        else:
            rigid = False
            for p in range(npal):
                j = palette_joints[p]
                for r in range(3):
                    for c in range(4):
                        v = model[i, j, r, 0] * inverse_bind[p, 0, c] + model[i, j, r, 1] * inverse_bind[p, 1, c] \
                            + model[i, j, r, 2] * inverse_bind[p, 2, c]
                        pal[p * LBS_ENTRY + 4 * r + c] = v + model[i, j, r, 3] if c == 3 else v
        for t in range(nt):
            v = touched[t]
            x0 = positions[v, 0] + work[6 * t]
            x1 = positions[v, 1] + work[6 * t + 1]
            x2 = positions[v, 2] + work[6 * t + 2]
            n0 = normals[v, 0] + work[6 * t + 3]
            n1 = normals[v, 1] + work[6 * t + 4]
            n2 = normals[v, 2] + work[6 * t + 5]
            o = base + 3 * v
            if dual:
                dq_vertex(pal, rigid, count, joints, skin_weights, v, x0, x1, x2, n0, n1, n2, out_pos, out_nrm, o)
                continue
            m00 = m01 = m02 = m03 = m10 = m11 = m12 = m13 = m20 = m21 = m22 = m23 = 0.0
            for c in range(count[v]):
                at = joints[v, c] * LBS_ENTRY
                w = skin_weights[v, c]
                m00 += w * pal[at]
                m01 += w * pal[at + 1]
                m02 += w * pal[at + 2]
                m03 += w * pal[at + 3]
                m10 += w * pal[at + 4]
                m11 += w * pal[at + 5]
                m12 += w * pal[at + 6]
                m13 += w * pal[at + 7]
                m20 += w * pal[at + 8]
                m21 += w * pal[at + 9]
                m22 += w * pal[at + 10]
                m23 += w * pal[at + 11]
            out_pos[o] = m00 * x0 + m01 * x1 + m02 * x2 + m03
            out_pos[o + 1] = m10 * x0 + m11 * x1 + m12 * x2 + m13
            out_pos[o + 2] = m20 * x0 + m21 * x1 + m22 * x2 + m23
            y0 = m00 * n0 + m01 * n1 + m02 * n2
            y1 = m10 * n0 + m11 * n1 + m12 * n2
            y2 = m20 * n0 + m21 * n1 + m22 * n2
            ln = y0 * y0 + y1 * y1 + y2 * y2
            if ln > 0.0:
                ln = 1.0 / math.sqrt(ln)
            out_nrm[o] = y0 * ln
            out_nrm[o + 1] = y1 * ln
            out_nrm[o + 2] = y2 * ln


def scratch_size(touched: int, palette: int) -> int:
    """Floats of the morph pass's scratch per thread."""
    return 6 * touched + max(1, palette) * max(ENTRY, LBS_ENTRY)


class MorphSkin:
    """The morph pass's arrays for one mesh: its :class:`oslecs.morph.MorphTargets` with each
    entry's slot in the list of moved vertices."""

    def __init__(self, morphs):
        self.offsets = np.ascontiguousarray(morphs.offsets, np.int64)
        self.touched = np.ascontiguousarray(morphs.touched(), np.int32)
        self.slots = np.ascontiguousarray(np.searchsorted(self.touched, morphs.vertices), np.int32)
        self.positions = np.ascontiguousarray(morphs.positions, np.float32)
        self.normals = np.ascontiguousarray(morphs.normals, np.float32)
