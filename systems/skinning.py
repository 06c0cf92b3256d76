"""Stage 5: linear blend skinning of positions and normals, the matrix palette fused into the vertex loop."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._quat import JIT
from ._simd import WIDTH, address, prefer_wide_vectors, store_fence, transpose_stream
from .columns import live

#: Characters skinned together: one SIMD lane each (one AVX-512 / two AVX2 registers of float32).
LANES = WIDTH
#: Vertices computed before they are copied out: 3 x RUN floats per character, a whole number of
#: 16 x 16 transposes (RUN = 16: three for positions, three for normals).
RUN = 16
NRM = 3 * RUN * LANES  # the staged normals follow the staged positions
#: Output bytes (positions + normals of one model's crowd) above which the skinned vertices bypass
#: the caches: non-temporal stores, on CPUs with AVX-512 (elsewhere this has no effect). About one
#: core's L2 here: in the benchmark, with other crowds' frames in between, an 8 MB output (100
#: CesiumMan) was written at DRAM speed with ordinary stores and skinned in 1.5-2.0 ms, 1.16 ms
#: with these; 1,000 CesiumMan took 0.8x the time. -1: never.
STREAM_ABOVE = 4 << 20


def skin_meshes(table, dt: float = 0.0) -> None:
    """Write ``vertices`` and ``normals (n, V, 3) float32`` from ``model_matrices (n, J, 4, 4)``.

    A vertex is ``sum_k w_k S[j_k] @ v`` with the skinning matrix
    ``S[p] = model[palette_joints[p]] @ palette_inverse_bind[p]`` and the blended matrix applied
    once per vertex; normals use the blended matrix's 3x3 part and are renormalised (exact for
    rotations and uniform scale; a zero normal stays zero). Influences of weight 0 are skipped.

    Rows whose ``skin_enabled (n,) int8`` is 0 (characters that will not be drawn) are skipped and
    keep their last skinned mesh; with every row enabled (the default) nothing is skipped.
    """
    model, enabled, verts, normals = live(table, "skin_meshes", "model_matrices", "skin_enabled", "vertices",
                                          "normals")
    rt = table.runtime
    n = verts.shape[0]
    rows = _ALL_ROWS if n == 0 or enabled.all() else np.flatnonzero(enabled).astype(np.int64)
    _skin(model, rows, rt.palette_joints, rt.palette_inverse_bind, rt.bind_positions, rt.bind_normals,
          rt.skin_count, rt.skin_joints, rt.skin_weights, rt.skin_scratch(), verts.reshape(-1),
          normals.reshape(-1), STREAM_ABOVE >= 0 and verts.nbytes + normals.nbytes > STREAM_ABOVE)


_ALL_ROWS = np.full(1, -1, np.int64)  # rows argument of _skin meaning "every row, in order"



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


def scratch_shape(palette: int, chunks: int) -> tuple:
    """Per-chunk scratch of :func:`skin_meshes`: a transposed palette block, one blended matrix per
    lane (vertices of more than four influences), a run of outputs and the last transposed column
    of each lane's two output streams."""
    return (chunks, (palette + 1) * 12 * LANES + 2 * NRM + 2 * WIDTH * LANES)


# The kernel runs over blocks of LANES characters. A block's palette is stored transposed,
# pal[p, e * LANES + b] (element e of character b's 3x4 matrix p), so the loops over b read
# contiguous memory and compile to SIMD code; every index is a constant offset from a row view
# (no wraparound select, no runtime alias checks between 48 separately strided accesses).
# Lanes past the last character repeat it, so every character goes through the same code.
# Outputs are staged out[(3 * r + c) * LANES + b] for vertex r of the run and coordinate c (the
# normals NRM further on): for character b the run's 48 floats are a column of that 48 x LANES
# matrix, streamed to its row by three transposes (lanes past the last character are not stored:
# storing one line many times made a partial block cost more than a full one). A work unit's streams leave their last few floats in
# `carry` (see systems._simd.transpose_stream); the unit writes them, and the mesh's last, shorter
# run, element by element.


@njit(inline="always", **JIT)
def _mul(r, w, b):
    return (w * r[b], w * r[LANES + b], w * r[2 * LANES + b], w * r[3 * LANES + b],
            w * r[4 * LANES + b], w * r[5 * LANES + b], w * r[6 * LANES + b], w * r[7 * LANES + b],
            w * r[8 * LANES + b], w * r[9 * LANES + b], w * r[10 * LANES + b], w * r[11 * LANES + b])


@njit(inline="always", **JIT)
def _mad(m, r, w, b):
    return (m[0] + w * r[b], m[1] + w * r[LANES + b], m[2] + w * r[2 * LANES + b], m[3] + w * r[3 * LANES + b],
            m[4] + w * r[4 * LANES + b], m[5] + w * r[5 * LANES + b], m[6] + w * r[6 * LANES + b],
            m[7] + w * r[7 * LANES + b], m[8] + w * r[8 * LANES + b], m[9] + w * r[9 * LANES + b],
            m[10] + w * r[10 * LANES + b], m[11] + w * r[11 * LANES + b])


@njit(inline="always", **JIT)
def _emit(m, px, py, pz, qx, qy, qz, out, o):
    """Position and unit normal through the blended matrix ``m`` into ``out[o + c * LANES]`` and
    ``out[NRM + o + c * LANES]``."""
    out[o] = m[0] * px + m[1] * py + m[2] * pz + m[3]
    out[o + LANES] = m[4] * px + m[5] * py + m[6] * pz + m[7]
    out[o + 2 * LANES] = m[8] * px + m[9] * py + m[10] * pz + m[11]
    nx = m[0] * qx + m[1] * qy + m[2] * qz
    ny = m[4] * qx + m[5] * qy + m[6] * qz
    nz = m[8] * qx + m[9] * qy + m[10] * qz
    length2 = nx * nx + ny * ny + nz * nz
    inv = np.float32(1.0) / np.sqrt(length2) if length2 > np.float32(0.0) else np.float32(0.0)
    out[NRM + o] = nx * inv
    out[NRM + o + LANES] = ny * inv
    out[NRM + o + 2 * LANES] = nz * inv


@njit(inline="always", **JIT)
def _row(rows, k):
    return k if rows[0] < 0 else rows[k]


@njit(inline="always", **JIT)
def _build_palette(model, rows, i0, nb, palette_joints, inverse_bind, pal):
    for b in range(LANES):
        i = _row(rows, i0 + min(b, nb - 1))
        for p in range(palette_joints.shape[0]):
            a = model[i, palette_joints[p]]
            q = inverse_bind[p]
            row = pal[p]
            for r in range(3):
                a0, a1, a2, a3 = a[r, 0], a[r, 1], a[r, 2], a[r, 3]
                row[(4 * r) * LANES + b] = a0 * q[0, 0] + a1 * q[1, 0] + a2 * q[2, 0]
                row[(4 * r + 1) * LANES + b] = a0 * q[0, 1] + a1 * q[1, 1] + a2 * q[2, 1]
                row[(4 * r + 2) * LANES + b] = a0 * q[0, 2] + a1 * q[1, 2] + a2 * q[2, 2]
                row[(4 * r + 3) * LANES + b] = a0 * q[0, 3] + a1 * q[1, 3] + a2 * q[2, 3] + a3


@njit(inline="always", **JIT)
def _skin_vertex(pal, count, joints, weights, v, px, py, pz, qx, qy, qz, acc, out, o):
    """One vertex for the LANES characters of a block; one SIMD loop per influence count."""
    k = count[v]
    if k == 1:
        r0, w0 = pal[joints[v, 0]], weights[v, 0]
        for b in range(LANES):
            _emit(_mul(r0, w0, b), px, py, pz, qx, qy, qz, out, o + b)
    elif k == 2:
        r0, w0, r1, w1 = pal[joints[v, 0]], weights[v, 0], pal[joints[v, 1]], weights[v, 1]
        for b in range(LANES):
            _emit(_mad(_mul(r0, w0, b), r1, w1, b), px, py, pz, qx, qy, qz, out, o + b)
    elif k == 3:
        r0, w0, r1, w1 = pal[joints[v, 0]], weights[v, 0], pal[joints[v, 1]], weights[v, 1]
        r2, w2 = pal[joints[v, 2]], weights[v, 2]
        for b in range(LANES):
            _emit(_mad(_mad(_mul(r0, w0, b), r1, w1, b), r2, w2, b), px, py, pz, qx, qy, qz, out, o + b)
    elif k == 4:
        r0, w0, r1, w1 = pal[joints[v, 0]], weights[v, 0], pal[joints[v, 1]], weights[v, 1]
        r2, w2, r3, w3 = pal[joints[v, 2]], weights[v, 2], pal[joints[v, 3]], weights[v, 3]
        for b in range(LANES):
            _emit(_mad(_mad(_mad(_mul(r0, w0, b), r1, w1, b), r2, w2, b), r3, w3, b), px, py, pz, qx, qy, qz,
                  out, o + b)
    elif k == 0:
        zero = np.float32(0.0)
        m = (zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero)
        for b in range(LANES):
            _emit(m, px, py, pz, qx, qy, qz, out, o + b)
    else:  # more than four: accumulate the blended matrices in acc, one SIMD loop per influence
        r0, w0 = pal[joints[v, 0]], weights[v, 0]
        for e in range(12 * LANES):
            acc[e] = w0 * r0[e]
        for kk in range(1, k):
            r, w = pal[joints[v, kk]], weights[v, kk]
            for e in range(12 * LANES):
                acc[e] += w * r[e]
        for b in range(LANES):
            _emit(_mul(acc, np.float32(1.0), b), px, py, pz, qx, qy, qz, out, o + b)


@njit(parallel=True, **JIT)
def _skin(model, rows, palette_joints, inverse_bind, positions, normals, count, joints, weights, scratch,
          out_pos, out_nrm, stream):
    n = model.shape[0] if rows[0] < 0 else rows.shape[0]
    nv = positions.shape[0]  # out_pos, out_nrm: (model.shape[0] * 3 * nv,) float32, row after row
    npal = palette_joints.shape[0]
    blocks = (n + LANES - 1) // LANES
    chunks = scratch.shape[0]
    runs = (nv + RUN - 1) // RUN
    full = nv // RUN  # runs of RUN vertices; a last, shorter one is written element by element
    # A work unit is a block of characters and a range of its runs; a small crowd's blocks are
    # split into parts (of at least 4 runs) so that every chunk gets about four units.
    parts = max(1, min((4 * chunks + blocks - 1) // max(blocks, 1), runs // 4))
    units = blocks * parts
    pos_at, nrm_at = address(out_pos) >> 2, address(out_nrm) >> 2  # in floats (4-byte aligned arrays)
    for c in prange(chunks):
        prefer_wide_vectors()  # the 16-lane loops in one AVX-512 register, not two halves
        work = scratch[c]
        pal = work[: npal * 12 * LANES].reshape((npal, 12 * LANES))
        acc = work[npal * 12 * LANES: (npal + 1) * 12 * LANES]
        out = work[(npal + 1) * 12 * LANES: (npal + 1) * 12 * LANES + 2 * NRM]
        carry = work[(npal + 1) * 12 * LANES + 2 * NRM:]  # positions, then normals: WIDTH per lane
        row_at = np.empty(LANES, np.int64)  # where each lane's row starts in out_pos / out_nrm
        built = -1
        for u in range(c * units // chunks, (c + 1) * units // chunks):
            blk, part = u // parts, u % parts
            i0 = blk * LANES
            nb = min(LANES, n - i0)
            if blk != built:
                _build_palette(model, rows, i0, nb, palette_joints, inverse_bind, pal)
                for b in range(LANES):
                    row_at[b] = _row(rows, i0 + min(b, nb - 1)) * 3 * nv
                built = blk
            r0, r1 = part * runs // parts, (part + 1) * runs // parts
            for run in range(r0, r1):
                v0 = run * RUN
                nr = min(RUN, nv - v0)
                for r in range(nr):
                    v = v0 + r
                    _skin_vertex(pal, count, joints, weights, v, positions[v, 0], positions[v, 1], positions[v, 2],
                                 normals[v, 0], normals[v, 1], normals[v, 2], acc, out, r * 3 * LANES)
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
