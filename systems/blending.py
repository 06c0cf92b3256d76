"""Stage 3: blend the sampled layers of each character into one local pose."""

from __future__ import annotations

import math

from numba import njit, prange

from ._quat import JIT
from .columns import live

#: Total layer weight under which a joint falls back to the rest pose (ozz-animation's rule).
REST_THRESHOLD = 1e-6


def blend_layers(table, dt: float = 0.0) -> None:
    """Weighted blend of the layers into ``local_translation/rotation/scale (n, J, 3|4|3)``.

    With layer weights ``w_l`` (layers without a clip count as 0) and ``W = sum w_l``:
    translation and scale are ``sum w_l x_l / W``; rotation is the normalised
    ``sum w_l s_l q_l`` where ``s_l = +-1`` puts every quaternion in the hemisphere of the
    first contributing one (shortest path). Weights are normalised, so two layers of weight
    2 and 2 blend like 0.5 and 0.5; if ``W < REST_THRESHOLD`` the joint takes the rest pose.
    """
    cols = live(table, "blend_layers", "layer_clip", "layer_weight", "layer_translation", "layer_rotation",
                "layer_scale", "local_translation", "local_rotation", "local_scale")
    rt = table.runtime
    _blend(*cols[:5], rt.rest_translation, rt.rest_rotation, rt.rest_scale, REST_THRESHOLD, *cols[5:])


@njit(parallel=True, **JIT)
def _blend(clip, weight, lt, lr, ls, rest_t, rest_r, rest_s, threshold, out_t, out_r, out_s):
    n, layers = clip.shape
    joints = rest_t.shape[0]
    for i in prange(n):
        total = 0.0
        for layer in range(layers):
            if clip[i, layer] >= 0 and weight[i, layer] > 0.0:
                total += weight[i, layer]
        if total < threshold:
            for j in range(joints):
                for d in range(3):
                    out_t[i, j, d] = rest_t[j, d]
                    out_s[i, j, d] = rest_s[j, d]
                for d in range(4):
                    out_r[i, j, d] = rest_r[j, d]
            continue
        inv = 1.0 / total
        for j in range(joints):
            tx = ty = tz = 0.0
            sx = sy = sz = 0.0
            qx = qy = qz = qw = 0.0
            first = -1
            for layer in range(layers):
                w = weight[i, layer]
                if clip[i, layer] < 0 or w <= 0.0:
                    continue
                w = w * inv
                tx += w * lt[i, layer, j, 0]
                ty += w * lt[i, layer, j, 1]
                tz += w * lt[i, layer, j, 2]
                sx += w * ls[i, layer, j, 0]
                sy += w * ls[i, layer, j, 1]
                sz += w * ls[i, layer, j, 2]
                if first < 0:
                    first = layer
                    sign = 1.0
                else:
                    dot = (lr[i, layer, j, 0] * lr[i, first, j, 0] + lr[i, layer, j, 1] * lr[i, first, j, 1]
                           + lr[i, layer, j, 2] * lr[i, first, j, 2] + lr[i, layer, j, 3] * lr[i, first, j, 3])
                    sign = -1.0 if dot < 0.0 else 1.0
                qx += sign * w * lr[i, layer, j, 0]
                qy += sign * w * lr[i, layer, j, 1]
                qz += sign * w * lr[i, layer, j, 2]
                qw += sign * w * lr[i, layer, j, 3]
            norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
            if norm > 0.0:
                qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
            else:
                qx, qy, qz, qw = rest_r[j, 0], rest_r[j, 1], rest_r[j, 2], rest_r[j, 3]
            out_t[i, j, 0] = tx
            out_t[i, j, 1] = ty
            out_t[i, j, 2] = tz
            out_r[i, j, 0] = qx
            out_r[i, j, 1] = qy
            out_r[i, j, 2] = qz
            out_r[i, j, 3] = qw
            out_s[i, j, 0] = sx
            out_s[i, j, 1] = sy
            out_s[i, j, 2] = sz
