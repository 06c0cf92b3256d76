"""Update-rate optimisation: characters animated every k-th frame only, held poses moved with their placement.

A row's ``update_every`` (1 by default) is the number of frames between two updates of its pose;
a row is due in frame ``f`` of its table when ``(f + entity) % update_every == 0``, so the rows of
one rate are spread evenly over the frames (and a rate set again, every frame, keeps the phase).
Stage 0 (:func:`schedule_updates`) marks the due rows of the frame; the sampling, blending,
effect, forward-kinematics and skinning stages then run on the due rows only (:func:`due_rows`).
Clocks and fades advance for every row in every frame, so a due row is posed exactly as if it
had been updated in every frame. A held row keeps its local pose, joint matrices and skinned
mesh; when its placement has changed since they were made, :func:`move_held_poses` carries its
joint matrices along rigidly (``D = placement @ inverse(placement at the last update)``) and the
skinning stage skins it anew from them (:func:`skin_rows`), so a held character that walks
through the world moves every frame and only its pose is held.

With every row at rate 1 (the default) nothing here runs and every stage takes all rows: results
are exactly those of a world that never used this (``update_due`` is then 1 for every row).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._quat import JIT
from .columns import live

#: The rows argument of a kernel meaning "every live row, in order".
ALL_ROWS = np.full(1, -1, np.int64)


@njit(inline="always", **JIT)
def row_of(rows, k):
    """Row ``k`` of a rows argument (``ALL_ROWS``: ``k`` itself)."""
    return np.int64(k) if rows[0] < 0 else rows[k]  # np.int64: a prange index may be unsigned


@njit(inline="always", **JIT)
def row_count(rows, n):
    """How many rows a rows argument names, of ``n`` live rows (a kernel's loop count)."""
    return n if rows.shape[0] == 1 and rows[0] < 0 else rows.shape[0]


def schedule_updates(table, dt: float = 0.0) -> None:
    """Stage 0: write ``update_due (n,) int8`` for this frame and keep the due rows on the table.

    Does nothing (every row due) unless the table's ``reduced_rate`` is set (by
    :meth:`oslecs.World.set_update_rate`). Counts the table's frames in ``table.frame``.
    """
    if not getattr(table, "reduced_rate", False):
        table.due = None
        return
    every, due = live(table, "schedule_updates", "update_every", "update_due")
    frame = getattr(table, "frame", 0)
    table.frame = frame + 1
    rows = np.empty(table.count, np.int64)
    count = _schedule(every, table.entity[: table.count], frame, due, rows)
    table.due = (table.count, ALL_ROWS if count == table.count else rows[:count])
    table.skin_due = None  # until move_held_poses adds the held rows that moved


def due_rows(table):
    """The rows the stages update this frame: ``ALL_ROWS``, or the due rows ``(m,) int64`` in order."""
    due = getattr(table, "due", None)
    if due is None or due[0] != table.count:
        return ALL_ROWS
    return due[1]


def skin_rows(table):
    """The rows the skinning stage skins this frame: the due rows and the held rows that
    :func:`move_held_poses` moved (``ALL_ROWS`` or ``(m,) int64`` in order)."""
    due = due_rows(table)
    moved = getattr(table, "skin_due", None)
    if due is ALL_ROWS or moved is None or moved[0] != table.count:
        return due
    return moved[1]


@njit(**JIT)
def _schedule(every, entity, frame, due, rows):
    # (frame + entity) % every in float64 (exact below 2**52; 64-bit integer division is slow)
    count = 0
    for i in range(every.shape[0]):
        f = float(frame + entity[i])
        k = float(every[i])
        d = f - k * np.floor(f / k) == 0.0
        due[i] = d
        if d:
            rows[count] = i
            count += 1
    return count


def move_held_poses(table, dt: float = 0.0) -> None:
    """Stage 4c: carry each held row's joint matrices along with its placement, to be skinned anew.

    For a row not due this frame whose ``placement`` differs from ``placement_posed`` (the one its
    matrices were made with): ``D = placement @ inverse(placement_posed)``,
    ``world_matrices[j] = D @ world_matrices[j]`` and ``placement_posed = placement``; the row is
    added to the rows the skinning stage skins this frame (:func:`skin_rows`; a row with skinning
    off keeps its mesh). The result is the held pose at the current placement: what forward
    kinematics and skinning of the held local pose would give, up to rounding. Nothing runs when
    every row is due.

    Why skin anew rather than move the mesh (``D @ v``, which this stage did before): skinning
    writes 24 bytes a vertex (non-temporal stores for large crowds), moving a mesh reads and
    writes 48 through the caches; moving made walking crowds at reduced rates slower than at
    full rate (benchmarks/RESULTS.md, "Why the constants").
    """
    if due_rows(table) is ALL_ROWS:
        return
    due, placement, posed, model = live(table, "move_held_poses", "update_due", "placement", "placement_posed",
                                        "world_matrices")
    moved = np.empty(due.shape[0], np.int8)
    rows = np.empty(due.shape[0], np.int64)
    count = _move_held(due, placement, posed, model, moved, rows)
    table.skin_due = (table.count, ALL_ROWS if count == table.count else rows[:count])


@njit(inline="always", **JIT)
def _delta(p, q):
    """The 3x4 part of ``p @ inverse(q)`` for affine 4x4 ``p`` and ``q`` (float32), computed in
    float64, as a 12-tuple of float32, row-major (no array: this runs per moved row and frame)."""
    a00, a01, a02 = float(q[0, 0]), float(q[0, 1]), float(q[0, 2])
    a10, a11, a12 = float(q[1, 0]), float(q[1, 1]), float(q[1, 2])
    a20, a21, a22 = float(q[2, 0]), float(q[2, 1]), float(q[2, 2])
    c00, c01, c02 = a11 * a22 - a12 * a21, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11
    c10, c11, c12 = a12 * a20 - a10 * a22, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12
    c20, c21, c22 = a10 * a21 - a11 * a20, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10
    det = a00 * c00 + a01 * c10 + a02 * c20  # 0 only for a singular placement: the mesh was flat anyway
    if det == 0.0:
        det = 1.0
    i00, i01, i02 = c00 / det, c01 / det, c02 / det
    i10, i11, i12 = c10 / det, c11 / det, c12 / det
    i20, i21, i22 = c20 / det, c21 / det, c22 / det
    inv0 = (i00, i01, i02, -(i00 * q[0, 3] + i01 * q[1, 3] + i02 * q[2, 3]))
    inv1 = (i10, i11, i12, -(i10 * q[0, 3] + i11 * q[1, 3] + i12 * q[2, 3]))
    inv2 = (i20, i21, i22, -(i20 * q[0, 3] + i21 * q[1, 3] + i22 * q[2, 3]))
    return _delta_row(p, 0, inv0, inv1, inv2) + _delta_row(p, 1, inv0, inv1, inv2) + _delta_row(p, 2, inv0, inv1, inv2)


@njit(inline="always", **JIT)
def _delta_row(p, r, inv0, inv1, inv2):
    """Row ``r`` of ``p @ inverse(q)`` (float32) from the rows of ``inverse(q)`` (4-tuples, float64)."""
    p0, p1, p2 = float(p[r, 0]), float(p[r, 1]), float(p[r, 2])
    return (np.float32(p0 * inv0[0] + p1 * inv1[0] + p2 * inv2[0]),
            np.float32(p0 * inv0[1] + p1 * inv1[1] + p2 * inv2[1]),
            np.float32(p0 * inv0[2] + p1 * inv1[2] + p2 * inv2[2]),
            np.float32(p0 * inv0[3] + p1 * inv1[3] + p2 * inv2[3] + float(p[r, 3])))


@njit(parallel=True, **JIT)
def _move_held(due, placement, posed, model, moved, rows):
    """Move the held rows' matrices; ``moved[i]`` 1 for those it moved; ``rows[:count]``: the due
    and the moved rows in order (returns ``count``)."""
    for i in prange(due.shape[0]):
        moved[i] = 0
        if due[i]:
            continue
        same = True
        for r in range(3):
            for c in range(4):
                if placement[i, r, c] != posed[i, r, c]:
                    same = False
        if same:
            continue
        d = _delta(placement[i], posed[i])
        for j in range(model.shape[1]):
            for c in range(4):
                x, y, z = model[i, j, 0, c], model[i, j, 1, c], model[i, j, 2, c]
                for r in range(3):
                    model[i, j, r, c] = (d[4 * r] * x + d[4 * r + 1] * y + d[4 * r + 2] * z
                                         + (d[4 * r + 3] if c == 3 else np.float32(0.0)))
        for r in range(4):
            for c in range(4):
                posed[i, r, c] = placement[i, r, c]
        moved[i] = 1
    count = 0
    for i in range(due.shape[0]):
        if due[i] or moved[i]:
            rows[count] = i
            count += 1
    return count
