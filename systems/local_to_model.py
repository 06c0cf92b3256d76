"""Stage 4: forward kinematics, local joint poses to world matrices, one forward pass per character."""

from __future__ import annotations

from numba import njit, prange

from ._quat import JIT
from .columns import live
from .update_rate import due_rows, row_count, row_of


def local_to_model(table, dt: float = 0.0) -> None:
    """Write ``world_matrices (n, J, 4, 4) float32`` from the local pose and ``placement (n, 4, 4)``.

    ``M[j] = M[parent[j]] @ T(t_j) @ R(q_j) @ S(s_j)``; roots use the character's placement as
    parent. Joints are in depth-first order (``parent[j] < j``), so one forward loop suffices.
    The rows due this frame only; each one's placement is kept in ``placement_posed`` (the one
    its matrices were made with, see :mod:`systems.update_rate`).
    """
    t, q, s, placement, posed, out = live(table, "local_to_model", "local_translation", "local_rotation",
                                          "local_scale", "placement", "placement_posed", "world_matrices")
    _fk(due_rows(table), table.runtime.parents, t, q, s, placement, posed, out)


@njit(inline="always", **JIT)
def local_matrix(lt, lr, ls, i, j):
    """The 3x4 part of ``T @ R @ S`` of joint ``j`` of row ``i`` as a 12-tuple, row-major.

    The pose arrays are indexed in place (a view per joint cost a reference count increment and
    decrement, out-of-line calls, in the kernels' innermost loops)."""
    x, y, z, w = float(lr[i, j, 0]), float(lr[i, j, 1]), float(lr[i, j, 2]), float(lr[i, j, 3])
    s0, s1, s2 = float(ls[i, j, 0]), float(ls[i, j, 1]), float(ls[i, j, 2])
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return ((1.0 - 2.0 * (yy + zz)) * s0, 2.0 * (xy - wz) * s1, 2.0 * (xz + wy) * s2, float(lt[i, j, 0]),
            2.0 * (xy + wz) * s0, (1.0 - 2.0 * (xx + zz)) * s1, 2.0 * (yz - wx) * s2, float(lt[i, j, 1]),
            2.0 * (xz - wy) * s0, 2.0 * (yz + wx) * s1, (1.0 - 2.0 * (xx + yy)) * s2, float(lt[i, j, 2]))


@njit(inline="always", **JIT)
def joint_rows(model, i, j):
    """The 3x4 part of ``model[i, j]`` (a 4x4 affine matrix) as a 12-tuple, row-major."""
    return (model[i, j, 0, 0], model[i, j, 0, 1], model[i, j, 0, 2], model[i, j, 0, 3],
            model[i, j, 1, 0], model[i, j, 1, 1], model[i, j, 1, 2], model[i, j, 1, 3],
            model[i, j, 2, 0], model[i, j, 2, 1], model[i, j, 2, 2], model[i, j, 2, 3])


@njit(inline="always", **JIT)
def placement_rows(placement, i):
    """The 3x4 part of ``placement[i]`` as a 12-tuple, row-major."""
    return (placement[i, 0, 0], placement[i, 0, 1], placement[i, 0, 2], placement[i, 0, 3],
            placement[i, 1, 0], placement[i, 1, 1], placement[i, 1, 2], placement[i, 1, 3],
            placement[i, 2, 0], placement[i, 2, 1], placement[i, 2, 2], placement[i, 2, 3])


@njit(inline="always", **JIT)
def store_product(a, m, out, i, j):
    """``out[i, j] = [a; 0 0 0 1] @ [m; 0 0 0 1]`` for 12-tuples ``a`` and ``m`` (3x4, row-major)."""
    for r in range(3):
        p0, p1, p2, p3 = a[4 * r], a[4 * r + 1], a[4 * r + 2], a[4 * r + 3]
        out[i, j, r, 0] = p0 * m[0] + p1 * m[4] + p2 * m[8]
        out[i, j, r, 1] = p0 * m[1] + p1 * m[5] + p2 * m[9]
        out[i, j, r, 2] = p0 * m[2] + p1 * m[6] + p2 * m[10]
        out[i, j, r, 3] = p0 * m[3] + p1 * m[7] + p2 * m[11] + p3
    out[i, j, 3, 0] = 0.0
    out[i, j, 3, 1] = 0.0
    out[i, j, 3, 2] = 0.0
    out[i, j, 3, 3] = 1.0


@njit(parallel=True, **JIT)
def _fk(rows, parents, lt, lr, ls, placement, posed, out):
    n = lt.shape[0]
    joints = parents.shape[0]
    for row in prange(row_count(rows, n)):
        i = row_of(rows, row)
        for r in range(4):
            for c in range(4):
                posed[i, r, c] = placement[i, r, c]
        for j in range(joints):
            m = local_matrix(lt, lr, ls, i, j)
            p = parents[j]
            store_product(placement_rows(placement, i) if p < 0 else joint_rows(out, i, p), m, out, i, j)
