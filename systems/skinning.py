"""Stage 5: linear blend skinning of positions and normals, the matrix palette fused into the vertex loop."""

from __future__ import annotations

import numpy as np
from numba import get_num_threads, njit, prange

from ._quat import JIT
from ._simd import (WIDTH, address, affine_product16, align_stack, blend_rows, deinterleave3, emit_lanes,
                    interleave3, prefer_wide_vectors, skin_lanes, store_fence, transpose16, transpose_stream)
from .columns import live
from .update_rate import ALL_ROWS, row_of, skin_rows

#: Characters skinned together: one SIMD lane each (one AVX-512 / two AVX2 registers of float32).
LANES = WIDTH
#: Vertices computed before they are copied out: 3 x RUN floats per character, a whole number of
#: 16 x 16 transposes (RUN = 16: three for positions, three for normals).
RUN = 16
NRM = 3 * RUN * LANES  # the staged normals follow the staged positions
#: Output bytes (positions + normals of one model's crowd) above which the skinned vertices bypass
#: the caches with non-temporal stores (x86 with AVX2 or AVX-512; no effect elsewhere): faster
#: once a crowd's mesh outgrows the caches, slower for one that stays cached. -1: never.
#: Chosen with ``oslecs bench`` (figures: benchmarks/RESULTS.md, "Why the constants").
STREAM_ABOVE = 1 << 20
#: A crowd's last, partial block of at most this many characters is skinned character by character
#: (lane = vertex, :func:`_skin_single`) rather than as a block whose empty lanes repeat its last
#: character; up to SINGLE_MAX_ALONE for a crowd smaller than one block. 0: never. Where the two
#: cost the same, measured on the stage alone (RESULTS.md, "Why the constants").
SINGLE_MAX = 4
SINGLE_MAX_ALONE = 6
#: A block costs about this many single characters (to share the work out between the chunks).
SINGLE_COST = 6


def skin_meshes(table, dt: float = 0.0) -> None:
    """Write ``vertices`` and ``normals (n, V, 3) float32`` from ``world_matrices (n, J, 4, 4)``.

    A vertex is ``sum_k w_k S[j_k] @ v`` with the skinning matrix
    ``S[p] = model[palette_joints[p]] @ palette_inverse_bind[p]`` and the blended matrix applied
    once per vertex; normals use the blended matrix's 3x3 part and are renormalised (exact for
    rotations and uniform scale; a zero normal stays zero). Influences of weight 0 are skipped.

    Rows whose ``skin_enabled (n,) int8`` is 0 (characters that will not be drawn) are skipped and
    keep their last skinned mesh; with every row enabled (the default) nothing is skipped. Only
    the rows due this frame, and the held rows whose placement moved, are skinned
    (:func:`systems.update_rate.skin_rows`).

    A model with mesh levels (:mod:`oslecs.lod`) skins each row at the level its ``mesh_level``
    names: level 0 into ``vertices`` and ``normals``, level k into its part of ``level_vertices``
    and ``level_normals`` (``runtime.level_offsets``), by the same kernel over that level's
    vertices; the other levels' meshes of the row are left as they were. Rows at level -1 (drawn
    as impostors, :mod:`oslecs.impostors`) are not skinned. With ``table.instance_shared``, rows
    that took a shared pose are not skinned either: ``table.instanced`` lists them with the row
    whose mesh they are drawn from (:func:`instanced_followers`).

    A model with morph targets then skins again, per row and level, the vertices its channels
    move, from their morphed bind positions (:func:`systems.morph.morph_vertices`).

    Characters are skinned LANES at a time; the last few of a crowd (see SINGLE_MAX) one at a
    time, with the same arithmetic: a character's mesh does not depend on its row or its crowd.
    """
    model, enabled, level, verts, normals, level_verts, level_normals = live(
        table, "skin_meshes", "world_matrices", "skin_enabled", "mesh_level", "vertices", "normals", "level_vertices",
        "level_normals")
    rt = table.runtime
    n = verts.shape[0]
    due = skin_rows(table)
    if due is ALL_ROWS:
        rows = ALL_ROWS if _all_set(enabled) else np.flatnonzero(enabled).astype(np.int64)
    else:
        rows = due[enabled[due] != 0]
    table.instanced = None
    if getattr(table, "instance_shared", False):
        table.instanced = inst = instanced_followers(table, enabled, level)
        if inst is not None and len(inst[1]):
            keep = np.ones(n, np.bool_)
            keep[inst[1]] = False
            rows = np.flatnonzero(keep & (enabled != 0)).astype(np.int64) if rows is ALL_ROWS else rows[keep[rows]]
    count = n if rows is ALL_ROWS else rows.shape[0]
    if count == 0:
        return
    stream = STREAM_ABOVE >= 0 and verts.nbytes + normals.nbytes > STREAM_ABOVE
    if rt.dual_quaternion:
        _skin_dq_levels(rt, model, np.arange(n, dtype=np.int64) if rows is ALL_ROWS else rows, level, verts,
                        normals, level_verts, level_normals)
    elif _all_zero(level):
        _skin(model, rows, single_count(count), get_num_threads(), rt.palette_joints, rt.palette_inverse_bind,
              rt.bind_positions, rt.bind_normals, rt.skin_count, rt.skin_visit, rt.skin_joints, rt.skin_weights,
              rt.skin_scratch(), verts, normals, stream, 3 * rt.num_vertices, 0)
    else:
        every = np.arange(n, dtype=np.int64) if rows is ALL_ROWS else rows
        for at, data, out_v, out_n, offset in _by_level(rt, every, level, verts, normals, level_verts, level_normals):
            _skin(model, at, single_count(len(at)), get_num_threads(), rt.palette_joints, rt.palette_inverse_bind,
                  data.bind_positions, data.bind_normals, data.skin_count, data.skin_visit, data.skin_joints,
                  data.skin_weights, rt.skin_scratch(), out_v, out_n, stream, 3 * out_v.shape[1], offset)
    if rt.morph_count:
        from .morph import morph_vertices

        (weights,) = live(table, "skin_meshes.morph", "morph_weights")
        every = np.arange(n, dtype=np.int64) if rows is ALL_ROWS else rows
        for at, data, out_v, out_n, offset in _by_level(rt, every, level, verts, normals, level_verts, level_normals):
            morph_vertices(rt, data, model, at, weights, out_v, out_n, 3 * out_v.shape[1], offset)


def _by_level(rt, rows, level, verts, normals, level_verts, level_normals):
    """``(rows at level k, its skinning arrays, its output vertices and normals, the offset of its
    floats in a row)`` for each mesh level k that some of ``rows`` are at (0: the full mesh)."""
    chosen = level[rows]
    for k in range(len(rt.levels) + 1):
        at = rows[chosen == k]
        if not len(at):
            continue
        if k == 0:
            yield at, rt, verts, normals, 0
        else:
            yield at, rt.levels[k - 1], level_verts, level_normals, 3 * rt.level_offsets[k - 1]


def _skin_dq_levels(rt, model, rows, level, verts, normals, level_verts, level_normals) -> None:
    """Dual-quaternion skinning (:mod:`systems.dq_skinning`) of ``rows``, each at its mesh level."""
    from .dq_skinning import skin_dq

    for at, data, out_v, out_n, offset in _by_level(rt, rows, level, verts, normals, level_verts, level_normals):
        skin_dq(model, at, rt.palette_joints, rt.palette_inverse_bind, data.bind_positions, data.bind_normals,
                data.skin_count, data.skin_joints, data.skin_weights, rt.dq_scratch(), out_v, out_n,
                3 * out_v.shape[1], offset)


def instanced_followers(table, enabled, level):
    """``(count, followers (k,), leaders (k,))``: the rows that took a shared pose
    (:mod:`systems.pose_sharing`) whose mesh is their leader's moved by ``placement[f] @
    inv(placement[l])``, so they need no skinning of their own: both skinned and at one mesh level,
    neither in an effect group nor planting feet (which change a row's pose after the copy), with
    the same morph weights; None without shared poses this frame."""
    from .pose_sharing import _current

    shared = _current(table)
    if shared is None or not len(shared[2]):
        return None
    f, lead = shared[2], shared[3]
    ok = (enabled[f] != 0) & (enabled[lead] != 0) & (level[f] == level[lead]) & (level[f] >= 0)
    if table.runtime.morph_count:  # a follower with a face of its own (morph weights) is skinned
        w = table.columns["morph_weights"]
        ok &= np.all(w[f] == w[lead], axis=1)
    own = [g.rows for g in table.effects] + ([table.feet.rows] if table.feet is not None else [])
    if own:
        mine = np.zeros(table.count, np.bool_)
        for r in own:
            mine[r] = True
        ok &= ~mine[f] & ~mine[lead]
    return (table.count, f[ok], lead[ok])


def single_count(count: int) -> int:
    """How many of a crowd's last ``count % LANES`` characters are skinned one by one (SINGLE_MAX,
    SINGLE_MAX_ALONE): all of them or none (a partial block)."""
    tail = count % LANES
    return tail if tail <= (SINGLE_MAX_ALONE if count < LANES else SINGLE_MAX) else 0


@njit(**JIT)
def _all_zero(flags):
    """Whether every element of ``flags`` is zero."""
    for k in range(flags.shape[0]):
        if flags[k] != 0:
            return False
    return True


@njit(**JIT)
def _all_set(flags):
    """Whether every element of ``flags`` is non-zero (numpy's ``all`` costs microseconds a call)."""
    for k in range(flags.shape[0]):
        if flags[k] == 0:
            return False
    return True


def compact_influences(joints, weights):
    """``(count (V,) int32, joints (V, K') int32, weights (V, K') float32)``, ``K' = max(K, 4)``.

    Each vertex's nonzero influences moved to the front, in their order; the padding is joint 0,
    weight 0 (never read: the kernel reads ``count[v]`` influences).
    """
    joints = np.asarray(joints)
    weights = np.asarray(weights, np.float32)
    v, k = joints.shape
    nonzero = weights != 0
    count = nonzero.sum(axis=1).astype(np.int32)
    order = np.argsort(~nonzero, axis=1, kind="stable")
    width = max(k, 4)
    cj = np.zeros((v, width), np.int32)
    cw = np.zeros((v, width), np.float32)
    cj[:, :k] = np.take_along_axis(joints, order, axis=1)
    cw[:, :k] = np.take_along_axis(weights, order, axis=1)
    cj[:, :k][~np.take_along_axis(nonzero, order, axis=1)] = 0
    return count, cj, cw


def visit_order(count) -> np.ndarray:
    """``(V,) int32``: the order in which a block visits its vertices: each run of RUN vertices
    (``RUN * r`` to ``RUN * r + RUN - 1``) in order of influence count (stably).

    A block's vertex code branches on the count (straight-line code for one to four influences):
    sorted, the branch is predicted. A run's vertices are computed into its staging area in any
    order, so this changes no result (figures: benchmarks/RESULTS.md, "Why the constants").
    """
    count = np.asarray(count)
    run = np.arange(count.shape[0]) // RUN
    return np.lexsort((count, run)).astype(np.int32)


SINGLE = 2 * RUN * WIDTH + 6 * RUN  # scratch of a single character's run


def scratch_shape(palette: int, chunks: int) -> tuple:
    """Per-chunk scratch of :func:`skin_meshes`: a transposed palette block (and four rows of slack
    for its transposes), a run of outputs, the last transposed column of each lane's two output
    streams, where each lane's output row starts (LANES int64), and a single character's run:
    blended matrices, their transpose and its bind positions and normals (or a block's matrices
    before they are transposed). The kernel allocates nothing of its own. Each part and each chunk's
    row is a whole number of 64-byte lines (of a scratch allocated aligned: systems.columns.ALIGN)."""
    row = palette * 12 * LANES + 4 * LANES + 2 * NRM + 2 * WIDTH * LANES + 2 * LANES + SINGLE
    return (chunks, -(-row // 16) * 16)


# The kernel runs over blocks of LANES characters. A block's palette is stored transposed,
# pal[p, e * LANES + b] (element e of character b's 3x4 matrix p), so that a vertex's blended
# matrices for the block's characters are sums of contiguous rows: systems._simd.skin_lanes, as
# straight-line vector code. (As numba loops over b, each vertex also ran overlap checks between
# the output and the palette rows it read: with AVX2 about 130 scalar instructions per vertex
# for two 8-lane iterations of arithmetic.)
# Lanes past the last character repeat it, so every character goes through the same code.
# Outputs are staged out[(3 * r + c) * LANES + b] for vertex r of the run and coordinate c (the
# normals NRM further on): for character b the run's 48 floats are a column of that 48 x LANES
# matrix, streamed to its row by three transposes (lanes past the last character are not stored:
# storing one line many times made a partial block cost more than a full one). A work unit's
# streams leave their last few floats in `carry` (see systems._simd.transpose_stream); the unit
# writes them, and the mesh's last, shorter run, element by element. The last `singles`
# characters are not in blocks: each is skinned alone, lane = vertex (_skin_single), by the same
# fused multiply-adds in the same order.


@njit(inline="always", **JIT)
def _build_palette(model, rows, i0, nb, palette_joints, inverse_bind, work, tile):
    """The block's skinning matrices into ``work[: P * 12 * LANES]`` as ``pal[p, e * LANES + b]``
    (the palette of :func:`_skin`), and four rows of LANES floats of slack after it: for each
    matrix p, the LANES characters' matrices as rows of 16 in ``tile``, transposed."""
    for p in range(palette_joints.shape[0]):
        j = palette_joints[p]
        for b in range(LANES):
            affine_product16(model, row_of(rows, i0 + min(b, nb - 1)), j, inverse_bind, p, tile, 16 * b)
        transpose16(tile, 0, work, p * 12 * LANES)  # rows 12-15 (zeros) land on the next matrix's, or the slack


@njit(inline="always", **JIT)
def _build_single_palette(model, i, palette_joints, inverse_bind, pal):
    """Character ``i``'s skinning matrices, ``pal[16 * p + e]`` (element e of its 3x4 matrix p, then
    four zeros): one vector per matrix, as :func:`_build_palette` computes them."""
    for p in range(palette_joints.shape[0]):
        affine_product16(model, i, palette_joints[p], inverse_bind, p, pal, 16 * p)


@njit(**JIT)  # a call per work unit: inlined, it made the block loop around it a few percent slower
def _skin_single(pal, count, joints, weights, positions, normals, r0, r1, nv, work, out, out_pos, out_nrm, at):
    """Runs ``r0`` to ``r1 - 1`` (RUN vertices each) of one character whose row starts at
    ``out_pos[at]``, lane = vertex: each vertex's blended matrix is one vector
    (:func:`_build_single_palette`), RUN of them are transposed so that the positions and normals
    are computed RUN vertices at a time by the same vector code as a block's
    (:func:`systems._simd.emit_lanes`), then interleaved into the row. Bit for bit a block's result.

    The loop over runs is in here, not in the caller: each call would increment and decrement the
    reference counts of its array arguments."""
    prefer_wide_vectors()  # as the blocks' loops: the same reciprocal square root as theirs
    align_stack()
    acc, blended, bind = 0, RUN * WIDTH, 2 * RUN * WIDTH  # offsets in work
    for run in range(r0, r1):
        v0 = run * RUN
        nr = min(RUN, nv - v0)
        for h in range(nr):  # vertex h's blended matrix: work[16 h:][:16]
            blend_rows(pal, joints, weights, v0 + h, count[v0 + h], work, h * WIDTH)
        transpose16(work, acc, work, blended)  # blended[16 e + h]: element e of vertex h's matrix
        if nr == RUN:
            deinterleave3(positions, 3 * v0, work, bind)
            deinterleave3(normals, 3 * v0, work, bind + 3 * RUN)
        else:
            for h in range(nr):
                for c in range(3):
                    work[bind + c * RUN + h] = positions[v0 + h, c]
                    work[bind + (3 + c) * RUN + h] = normals[v0 + h, c]
        emit_lanes(work, blended, bind, out, 0, NRM)  # vertices past nr: whatever is in the scratch, never stored
        if nr == RUN:
            interleave3(out, 0, out_pos, at + 3 * v0)
            interleave3(out, NRM, out_nrm, at + 3 * v0)
        else:
            for h in range(nr):
                for c in range(3):
                    out_pos[at + 3 * (v0 + h) + c] = out[c * LANES + h]
                    out_nrm[at + 3 * (v0 + h) + c] = out[NRM + c * LANES + h]


@njit(inline="always", **JIT)
def _first_run(at, block_runs):
    """The first run, counting the blocks' runs and then the single characters', whose cost starts
    at or after ``at`` (a block's run costs SINGLE_COST, a single character's 1)."""
    if at <= SINGLE_COST * block_runs:
        return (at + SINGLE_COST - 1) // SINGLE_COST
    return block_runs + at - SINGLE_COST * block_runs


@njit(parallel=True, **JIT)
def _skin(model, rows, singles, chunks, palette_joints, inverse_bind, positions, normals, count, visit, joints, weights,
          scratch, vertices, skinned_normals, stream, stride, offset):
    # the last `singles` characters are skinned one by one (_skin_single), the others in blocks;
    # row i's vertices start at float i * stride + offset of the outputs
    n = (model.shape[0] if rows[0] < 0 else rows.shape[0]) - singles
    nv = positions.shape[0]
    out_pos = vertices.reshape(-1)  # (model.shape[0] * 3 * nv,) float32, row after row
    out_nrm = skinned_normals.reshape(-1)
    npal = palette_joints.shape[0]
    blocks = (n + LANES - 1) // LANES
    chunks = min(chunks, scratch.shape[0])
    runs = (nv + RUN - 1) // RUN
    full = nv // RUN  # runs of RUN vertices; a last, shorter one is written element by element
    # The work is the blocks' runs, then the single characters' runs, each block's or character's
    # in order. Chunk c takes the runs whose cost starts in [c, c + 1) * cost / chunks, a single
    # character's run costing 1 / SINGLE_COST of a block's: equal shares to a run, whatever the
    # crowd's size (a chunk builds the palette of each block it starts or ends in, so a block split
    # between chunks is built twice).
    block_runs = blocks * runs
    cost = SINGLE_COST * block_runs + singles * runs  # in single-character runs
    pos_at, nrm_at = address(out_pos) >> 2, address(out_nrm) >> 2  # in floats (4-byte aligned arrays)
    for c in prange(chunks):
        prefer_wide_vectors()  # the 16-lane loops in one AVX-512 register, not two halves
        align_stack()  # its vector spills at the same alignment whoever called the kernel
        work = scratch[c]
        pal_end = npal * 12 * LANES + 4 * LANES  # four rows of slack for the palette's transposes
        pal = work[: npal * 12 * LANES].reshape((npal, 12 * LANES))
        out = work[pal_end: pal_end + 2 * NRM]
        carry_at = pal_end + 2 * NRM
        carry = work[carry_at: carry_at + 2 * WIDTH * LANES]  # positions, then normals: WIDTH per lane
        rows_at = carry_at + 2 * WIDTH * LANES
        row_at = work[rows_at: rows_at + 2 * LANES].view(np.int64)  # where each lane's row starts in out_pos
        single = work[rows_at + 2 * LANES:]
        built = -1
        g = _first_run(c * cost // chunks, block_runs)
        g_end = _first_run((c + 1) * cost // chunks, block_runs)
        while g < g_end:  # a work unit: runs r0 .. r1 - 1 of one block or single character
            blk, r0 = g // runs, g % runs
            r1 = min(runs, r0 + g_end - g)
            g += r1 - r0
            if blk >= blocks:  # a single character
                i = row_of(rows, n + blk - blocks)
                if blk != built:
                    _build_single_palette(model, i, palette_joints, inverse_bind, work)
                    built = blk
                _skin_single(work, count, joints, weights, positions, normals, r0, r1, nv, single, out, out_pos,
                             out_nrm, i * stride + offset)
                continue
            i0 = blk * LANES
            nb = min(LANES, n - i0)
            if blk != built:
                _build_palette(model, rows, i0, nb, palette_joints, inverse_bind, work, single)
                for b in range(LANES):
                    row_at[b] = row_of(rows, i0 + min(b, nb - 1)) * stride + offset
                built = blk
            for run in range(r0, r1):
                v0 = run * RUN
                nr = min(RUN, nv - v0)
                for h in range(nr):  # in visit_order: r is where vertex v's outputs are staged
                    v = visit[v0 + h]
                    r = v - v0
                    skin_lanes(pal, count[v], joints, weights, v, positions[v, 0], positions[v, 1], positions[v, 2],
                               normals[v, 0], normals[v, 1], normals[v, 2], out, r * 3 * LANES, NRM + r * 3 * LANES)
                if nr == RUN:
                    for t in range(3):
                        at = 3 * v0 + t * WIDTH
                        head = run == r0 and t == 0
                        transpose_stream(out, t * WIDTH * LANES, out_pos, row_at, nb, at, head, carry, 0, stream)
                        transpose_stream(out, NRM + t * WIDTH * LANES, out_nrm, row_at, nb, at, head, carry,
                                         WIDTH * LANES, stream)
            end = 3 * RUN * min(r1, full)  # where this unit's streams end
            for b in range(nb):
                at = row_at[b]
                if min(r1, full) > r0:  # the streams' last floats
                    sp = (pos_at + at) & (WIDTH - 1)
                    sn = (nrm_at + at) & (WIDTH - 1)
                    for e in range(sp):
                        out_pos[at + end - sp + e] = carry[b * WIDTH + WIDTH - sp + e]
                    for e in range(sn):
                        out_nrm[at + end - sn + e] = carry[(LANES + b) * WIDTH + WIDTH - sn + e]
                if r1 == runs:  # the shorter last run, still staged
                    for e in range(3 * nv - 3 * RUN * full):
                        out_pos[at + 3 * RUN * full + e] = out[e * LANES + b]
                        out_nrm[at + 3 * RUN * full + e] = out[NRM + e * LANES + b]
        store_fence()  # the streams' non-temporal stores are visible to every thread from here
