"""Stage 5: linear blend skinning of positions and normals through each character's palette."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._quat import JIT
from .columns import live


def skin_meshes(table, dt: float = 0.0) -> None:
    """Write ``skin_matrices (n, P, 3, 4)``, then ``vertices`` and ``normals (n, V, 3) float32``.

    ``skin[p] = model[palette_joints[p]] @ palette_inverse_bind[p]``; a vertex is
    ``sum_k w_k skin[j_k] @ v`` with the blended matrix applied once per vertex; normals use the
    blended matrix's 3x3 part and are renormalised (exact for rotations and uniform scale).
    """
    model, skin, verts, normals = live(table, "skin_meshes", "model_matrices", "skin_matrices", "vertices",
                                       "normals")
    rt = table.runtime
    _palette(model, rt.palette_joints, rt.palette_inverse_bind, skin)
    _skin(skin, rt.bind_positions, rt.bind_normals, rt.influence_joints, rt.influence_weights, verts, normals)


@njit(parallel=True, **JIT)
def _palette(model, palette_joints, inverse_bind, out):
    n = model.shape[0]
    for i in prange(n):
        for p in range(palette_joints.shape[0]):
            a = model[i, palette_joints[p]]
            b = inverse_bind[p]
            for r in range(3):
                a0, a1, a2, a3 = a[r, 0], a[r, 1], a[r, 2], a[r, 3]
                out[i, p, r, 0] = a0 * b[0, 0] + a1 * b[1, 0] + a2 * b[2, 0]
                out[i, p, r, 1] = a0 * b[0, 1] + a1 * b[1, 1] + a2 * b[2, 1]
                out[i, p, r, 2] = a0 * b[0, 2] + a1 * b[1, 2] + a2 * b[2, 2]
                out[i, p, r, 3] = a0 * b[0, 3] + a1 * b[1, 3] + a2 * b[2, 3] + a3


@njit(parallel=True, **JIT)
def _skin(skin, positions, normals, joints, weights, out_pos, out_nrm):
    # float32 throughout and no branch on zero weights: padded influences cost a multiply-add.
    n = skin.shape[0]
    nv, nk = joints.shape
    zero = np.float32(0.0)
    for i in prange(n):
        pal = skin[i]
        op = out_pos[i]
        on = out_nrm[i]
        for v in range(nv):
            w = weights[v, 0]
            b = pal[joints[v, 0]]
            m00, m01, m02, m03 = w * b[0, 0], w * b[0, 1], w * b[0, 2], w * b[0, 3]
            m10, m11, m12, m13 = w * b[1, 0], w * b[1, 1], w * b[1, 2], w * b[1, 3]
            m20, m21, m22, m23 = w * b[2, 0], w * b[2, 1], w * b[2, 2], w * b[2, 3]
            for k in range(1, nk):
                w = weights[v, k]
                b = pal[joints[v, k]]
                m00 += w * b[0, 0]
                m01 += w * b[0, 1]
                m02 += w * b[0, 2]
                m03 += w * b[0, 3]
                m10 += w * b[1, 0]
                m11 += w * b[1, 1]
                m12 += w * b[1, 2]
                m13 += w * b[1, 3]
                m20 += w * b[2, 0]
                m21 += w * b[2, 1]
                m22 += w * b[2, 2]
                m23 += w * b[2, 3]
            x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
            op[v, 0] = m00 * x + m01 * y + m02 * z + m03
            op[v, 1] = m10 * x + m11 * y + m12 * z + m13
            op[v, 2] = m20 * x + m21 * y + m22 * z + m23
            x, y, z = normals[v, 0], normals[v, 1], normals[v, 2]
            nx = m00 * x + m01 * y + m02 * z
            ny = m10 * x + m11 * y + m12 * z
            nz = m20 * x + m21 * y + m22 * z
            length2 = nx * nx + ny * ny + nz * nz
            inv = np.float32(1.0) / np.sqrt(length2) if length2 > zero else zero
            on[v, 0] = nx * inv
            on[v, 1] = ny * inv
            on[v, 2] = nz * inv
