"""Stage 3: blend the sampled layers of each character into one local pose (masks, override, additive)."""

from __future__ import annotations

import math

from numba import njit, prange

from ._quat import JIT, slerp_into
from .columns import live
from .pose_sharing import pose_rows
from .update_rate import row_count, row_of

#: Blend modes of a layer (values of the ``layer_blend`` column).
BLEND, OVERRIDE, ADDITIVE = 0, 1, 2
BLEND_MODES = {"blend": BLEND, "override": OVERRIDE, "additive": ADDITIVE}
#: Total weight of the "blend" layers on a joint under which it takes the rest pose (ozz's rule).
REST_THRESHOLD = 1e-6


def blend_layers(table, dt: float = 0.0) -> None:
    """Combine the layers into ``local_translation/rotation/scale (n, J, 3|4|3)``.

    Per joint ``j``, a layer's effective weight is ``a_l = layer_weight * mask_l[j]`` (no mask:
    ``mask_l[j] = 1``). Two passes, in the spirit of ozz-animation's BlendingJob (normal pass,
    rest-pose fallback, additive pass) and Unreal's layered blend per bone (override):

    1. **"blend" layers** are averaged: translation and scale ``sum a_l x_l / sum a_l``, rotation
       the normalised ``sum a_l q_l`` with every quaternion moved into the first one's hemisphere.
       Weights are normalised, so 2 and 2 blend like 0.5 and 0.5, and 0.3 alone counts fully.
       A joint whose total is below :data:`REST_THRESHOLD` (every layer at 0, or masked out)
       takes the rest pose.
    2. Then, in layer order, **"override"** layers replace what lies below by ``min(a_l, 1)``
       (lerp, slerp): at 1 the joint is exactly the layer's, at 0 exactly what it was, so a wave
       masked to the right arm leaves the legs bit-identical to the walk below it; and
       **"additive"** layers add their clip's offset from its reference pose (by default the
       clip's first frame): ``q = q * slerp(1, inverse(q_ref) q_l, a_l)``,
       ``t += a_l (t_l - t_ref)``, ``s *= 1 + a_l (s_l / s_ref - 1)``. An additive layer playing
       its own reference pose changes nothing.

    Example: walk (blend, 1.0) + run (blend, 1.0) is a 50/50 mix; adding a wave (override, 1.0,
    mask = right arm) makes the arm wave exactly while everything else keeps walking and running.

    Only the rows due this frame are blended, less those that take a shared pose
    (:func:`systems.pose_sharing.pose_rows`).
    """
    cols = live(table, "blend_layers", "layer_clip", "layer_weight", "layer_blend", "layer_mask",
                "layer_reference", "layer_translation", "layer_rotation", "layer_scale", "local_translation",
                "local_rotation", "local_scale")
    rt = table.runtime
    _blend(pose_rows(table), *cols[:8], rt.masks, rt.reference_translation, rt.reference_rotation, rt.reference_scale,
           rt.rest_translation, rt.rest_rotation, rt.rest_scale, REST_THRESHOLD, *cols[8:])


@njit(parallel=True, **JIT)
def _blend(rows, clip, weight, mode, mask, reference, lt, lr, ls, masks, ref_t, ref_r, ref_s,
           rest_t, rest_r, rest_s, threshold, out_t, out_r, out_s):
    n, layers = clip.shape
    joints = rest_t.shape[0]
    for row in prange(row_count(rows, n)):
        i = row_of(rows, row)
        for j in range(joints):
            # pass 1: normalised weighted blend of the "blend" layers
            total = 0.0
            tx = ty = tz = 0.0
            sx = sy = sz = 0.0
            qx = qy = qz = qw = 0.0
            first = -1
            contributing = 0
            for layer in range(layers):
                if clip[i, layer] < 0 or mode[i, layer] != BLEND:
                    continue
                m = mask[i, layer]
                w = weight[i, layer] * (masks[m, j] if m >= 0 else 1.0)
                if w <= 0.0:
                    continue
                total += w
                contributing += 1
                tx += w * lt[i, layer, j, 0]
                ty += w * lt[i, layer, j, 1]
                tz += w * lt[i, layer, j, 2]
                sx += w * ls[i, layer, j, 0]
                sy += w * ls[i, layer, j, 1]
                sz += w * ls[i, layer, j, 2]
                sign = 1.0
                if first < 0:
                    first = layer
                elif (lr[i, layer, j, 0] * lr[i, first, j, 0] + lr[i, layer, j, 1] * lr[i, first, j, 1]
                      + lr[i, layer, j, 2] * lr[i, first, j, 2] + lr[i, layer, j, 3] * lr[i, first, j, 3]) < 0.0:
                    sign = -1.0
                qx += sign * w * lr[i, layer, j, 0]
                qy += sign * w * lr[i, layer, j, 1]
                qz += sign * w * lr[i, layer, j, 2]
                qw += sign * w * lr[i, layer, j, 3]
            if total < threshold:
                for d in range(3):
                    out_t[i, j, d] = rest_t[j, d]
                    out_s[i, j, d] = rest_s[j, d]
                for d in range(4):
                    out_r[i, j, d] = rest_r[j, d]
            elif contributing == 1:  # one layer: its pose, bit for bit
                for d in range(3):
                    out_t[i, j, d] = lt[i, first, j, d]
                    out_s[i, j, d] = ls[i, first, j, d]
                for d in range(4):
                    out_r[i, j, d] = lr[i, first, j, d]
            else:
                inv = 1.0 / total
                norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
                qinv = 1.0 / norm if norm > 0.0 else 0.0
                out_t[i, j, 0] = tx * inv
                out_t[i, j, 1] = ty * inv
                out_t[i, j, 2] = tz * inv
                out_s[i, j, 0] = sx * inv
                out_s[i, j, 1] = sy * inv
                out_s[i, j, 2] = sz * inv
                if norm > 0.0:
                    out_r[i, j, 0] = qx * qinv
                    out_r[i, j, 1] = qy * qinv
                    out_r[i, j, 2] = qz * qinv
                    out_r[i, j, 3] = qw * qinv
                else:
                    for d in range(4):
                        out_r[i, j, d] = rest_r[j, d]
            # pass 2: override and additive layers, in layer order
            for layer in range(layers):
                c = clip[i, layer]
                md = mode[i, layer]
                if c < 0 or md == BLEND:
                    continue
                m = mask[i, layer]
                a = weight[i, layer] * (masks[m, j] if m >= 0 else 1.0)
                if a <= 0.0:
                    continue
                if md == OVERRIDE:
                    if a >= 1.0:
                        for d in range(3):
                            out_t[i, j, d] = lt[i, layer, j, d]
                            out_s[i, j, d] = ls[i, layer, j, d]
                        for d in range(4):
                            out_r[i, j, d] = lr[i, layer, j, d]
                    else:
                        for d in range(3):
                            out_t[i, j, d] += a * (lt[i, layer, j, d] - out_t[i, j, d])
                            out_s[i, j, d] += a * (ls[i, layer, j, d] - out_s[i, j, d])
                        slerp_into(out_r[i, j], out_r[i, j], lr[i, layer, j], a)
                else:
                    r = reference[i, layer]
                    if r < 0:
                        r = c
                    for d in range(3):
                        out_t[i, j, d] += a * (lt[i, layer, j, d] - ref_t[r, j, d])
                        rs = ref_s[r, j, d]
                        ratio = ls[i, layer, j, d] / rs if rs != 0.0 else 1.0
                        out_s[i, j, d] *= 1.0 + a * (ratio - 1.0)
                    # delta = conj(q_ref) * q_layer
                    ax, ay, az, aw = -ref_r[r, j, 0], -ref_r[r, j, 1], -ref_r[r, j, 2], ref_r[r, j, 3]
                    bx, by, bz, bw = lr[i, layer, j, 0], lr[i, layer, j, 1], lr[i, layer, j, 2], lr[i, layer, j, 3]
                    dx = aw * bx + ax * bw + ay * bz - az * by
                    dy = aw * by - ax * bz + ay * bw + az * bx
                    dz = aw * bz + ax * by - ay * bx + az * bw
                    dw = aw * bw - ax * bx - ay * by - az * bz
                    if dw < 0.0:
                        dx, dy, dz, dw = -dx, -dy, -dz, -dw
                    if a != 1.0:  # scale the rotation angle by a (nlerp from identity)
                        dx, dy, dz, dw = a * dx, a * dy, a * dz, 1.0 - a + a * dw
                    # q = q * delta
                    px, py, pz, pw = out_r[i, j, 0], out_r[i, j, 1], out_r[i, j, 2], out_r[i, j, 3]
                    x = pw * dx + px * dw + py * dz - pz * dy
                    y = pw * dy - px * dz + py * dw + pz * dx
                    z = pw * dz + px * dy - py * dx + pz * dw
                    w = pw * dw - px * dx - py * dy - pz * dz
                    norm = math.sqrt(x * x + y * y + z * z + w * w)
                    if norm > 0.0:
                        out_r[i, j, 0] = x / norm
                        out_r[i, j, 1] = y / norm
                        out_r[i, j, 2] = z / norm
                        out_r[i, j, 3] = w / norm
