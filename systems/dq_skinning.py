"""Dual-quaternion skinning (Kavan et al. 2008), the skin stage's other method (``Model.skinning``).

Each palette entry's skinning matrix ``S = world[joint] @ inverse_bind`` is split into a rotation
``R`` (the rotation nearest it: its polar factor, by Newton's iteration) and what is left,
``K = R^T S`` (the joint's scale and shear, identity for rigid joints; a mirroring joint's
mirror), and ``R`` with ``S``'s translation becomes a unit dual quaternion. A vertex blends its
influences' dual quaternions, each on the same side: the palette is first put in one hemisphere
(entry 0's; antipodal quaternions are one rotation, and a consistent choice keeps a joint twisted
by 180 degrees from tearing), and an influence still clearly opposite the vertex's first is
flipped. The blend is normalised, the ``K`` blended linearly (Kavan's "scale and shear"
extension), and the vertex is ``DQ(K v)``, its normal ``DQ(K n)`` without the translation,
renormalised (exact for rigid and uniformly scaled joints). Where linear blend skinning shrinks a
joint twisted by 180 degrees towards a line (the candy wrapper), this keeps the volume
(tests/test_dq_skinning.py).
"""

from __future__ import annotations

import math

from numba import get_thread_id, njit, prange

from ._quat import JIT

#: Floats per palette entry in the scratch: the dual quaternion (8) and K (9).
ENTRY = 17
#: A vertex's influence is flipped to its first influence's hemisphere only when clearly in the
#: other (the palette is already in one hemisphere; near 90 degrees the sign is noise).
ANTIPODAL = 1e-4
#: Newton steps at most for a palette entry's rotation, and the change that ends them (a rigid
#: joint's needs one; scales of 0.1 to 10 about six).
POLAR_STEPS = 30
POLAR_TOLERANCE = 1e-9
#: A row whose every K is the identity within this (summed over its entries) skips the K blend.
RIGID = 1e-6


@njit(inline="always", **JIT)
def _entry(m, i, j, inv, p, out, at):
    """Palette entry ``p`` of row ``i`` (joint ``j``) into ``out[at: at + ENTRY]``."""
    # S = M @ IB (3x4, IB's last row 0 0 0 1)
    s00 = m[i, j, 0, 0] * inv[p, 0, 0] + m[i, j, 0, 1] * inv[p, 1, 0] + m[i, j, 0, 2] * inv[p, 2, 0]
    s01 = m[i, j, 0, 0] * inv[p, 0, 1] + m[i, j, 0, 1] * inv[p, 1, 1] + m[i, j, 0, 2] * inv[p, 2, 1]
    s02 = m[i, j, 0, 0] * inv[p, 0, 2] + m[i, j, 0, 1] * inv[p, 1, 2] + m[i, j, 0, 2] * inv[p, 2, 2]
    s03 = m[i, j, 0, 0] * inv[p, 0, 3] + m[i, j, 0, 1] * inv[p, 1, 3] + m[i, j, 0, 2] * inv[p, 2, 3] + m[i, j, 0, 3]
    s10 = m[i, j, 1, 0] * inv[p, 0, 0] + m[i, j, 1, 1] * inv[p, 1, 0] + m[i, j, 1, 2] * inv[p, 2, 0]
    s11 = m[i, j, 1, 0] * inv[p, 0, 1] + m[i, j, 1, 1] * inv[p, 1, 1] + m[i, j, 1, 2] * inv[p, 2, 1]
    s12 = m[i, j, 1, 0] * inv[p, 0, 2] + m[i, j, 1, 1] * inv[p, 1, 2] + m[i, j, 1, 2] * inv[p, 2, 2]
    s13 = m[i, j, 1, 0] * inv[p, 0, 3] + m[i, j, 1, 1] * inv[p, 1, 3] + m[i, j, 1, 2] * inv[p, 2, 3] + m[i, j, 1, 3]
    s20 = m[i, j, 2, 0] * inv[p, 0, 0] + m[i, j, 2, 1] * inv[p, 1, 0] + m[i, j, 2, 2] * inv[p, 2, 0]
    s21 = m[i, j, 2, 0] * inv[p, 0, 1] + m[i, j, 2, 1] * inv[p, 1, 1] + m[i, j, 2, 2] * inv[p, 2, 1]
    s22 = m[i, j, 2, 0] * inv[p, 0, 2] + m[i, j, 2, 1] * inv[p, 1, 2] + m[i, j, 2, 2] * inv[p, 2, 2]
    s23 = m[i, j, 2, 0] * inv[p, 0, 3] + m[i, j, 2, 1] * inv[p, 1, 3] + m[i, j, 2, 2] * inv[p, 2, 3] + m[i, j, 2, 3]
    # R: the rotation nearest S's linear part (its polar factor; of -S where S mirrors, so that R is a
    # rotation and K = R^T S takes the mirror), by Newton's iteration A <- (A + A^-T) / 2
    det = s00 * (s11 * s22 - s12 * s21) - s01 * (s10 * s22 - s12 * s20) + s02 * (s10 * s21 - s11 * s20)
    sign = -1.0 if det < 0.0 else 1.0
    a0, b0, c0 = sign * s00, sign * s01, sign * s02  # A's rows: (a0 b0 c0) (a1 b1 c1) (a2 b2 c2)
    a1, b1, c1 = sign * s10, sign * s11, sign * s12
    a2, b2, c2 = sign * s20, sign * s21, sign * s22
    for _ in range(POLAR_STEPS):
        # cofactors (A^-T = cofactors / det)
        f00, f01, f02 = b1 * c2 - c1 * b2, c1 * a2 - a1 * c2, a1 * b2 - b1 * a2
        f10, f11, f12 = c0 * b2 - b0 * c2, a0 * c2 - c0 * a2, b0 * a2 - a0 * b2
        f20, f21, f22 = b0 * c1 - c0 * b1, c0 * a1 - a0 * c1, a0 * b1 - b0 * a1
        d = a0 * f00 + b0 * f01 + c0 * f02
        if d <= 1e-30:
            a0, b0, c0, a1, b1, c1, a2, b2, c2 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0  # degenerate: no rotation
            break
        n00, n01, n02 = 0.5 * (a0 + f00 / d), 0.5 * (b0 + f01 / d), 0.5 * (c0 + f02 / d)
        n10, n11, n12 = 0.5 * (a1 + f10 / d), 0.5 * (b1 + f11 / d), 0.5 * (c1 + f12 / d)
        n20, n21, n22 = 0.5 * (a2 + f20 / d), 0.5 * (b2 + f21 / d), 0.5 * (c2 + f22 / d)
        e = max(abs(n00 - a0), abs(n01 - b0), abs(n02 - c0), abs(n10 - a1), abs(n11 - b1), abs(n12 - c1),
                abs(n20 - a2), abs(n21 - b2), abs(n22 - c2))
        a0, b0, c0, a1, b1, c1, a2, b2, c2 = n00, n01, n02, n10, n11, n12, n20, n21, n22
        if e < POLAR_TOLERANCE:
            break
    # R = [a b c] (columns) -> quaternion (x, y, z, w)
    tr = a0 + b1 + c2
    if tr > 0.0:
        r = math.sqrt(tr + 1.0) * 2.0
        qw, qx, qy, qz = 0.25 * r, (b2 - c1) / r, (c0 - a2) / r, (a1 - b0) / r
    elif a0 > b1 and a0 > c2:
        r = math.sqrt(1.0 + a0 - b1 - c2) * 2.0
        qw, qx, qy, qz = (b2 - c1) / r, 0.25 * r, (b0 + a1) / r, (c0 + a2) / r
    elif b1 > c2:
        r = math.sqrt(1.0 + b1 - a0 - c2) * 2.0
        qw, qx, qy, qz = (c0 - a2) / r, (b0 + a1) / r, 0.25 * r, (c1 + b2) / r
    else:
        r = math.sqrt(1.0 + c2 - a0 - b1) * 2.0
        qw, qx, qy, qz = (a1 - b0) / r, (c0 + a2) / r, (c1 + b2) / r, 0.25 * r
    # dual part: 0.5 * (t, 0) * q
    tx, ty, tz = s03, s13, s23
    out[at + 0], out[at + 1], out[at + 2], out[at + 3] = qx, qy, qz, qw
    out[at + 4] = 0.5 * (tx * qw + ty * qz - tz * qy)
    out[at + 5] = 0.5 * (-tx * qz + ty * qw + tz * qx)
    out[at + 6] = 0.5 * (tx * qy - ty * qx + tz * qw)
    out[at + 7] = -0.5 * (tx * qx + ty * qy + tz * qz)
    # K = R^T S_lin (row-major)
    out[at + 8] = a0 * s00 + a1 * s10 + a2 * s20
    out[at + 9] = a0 * s01 + a1 * s11 + a2 * s21
    out[at + 10] = a0 * s02 + a1 * s12 + a2 * s22
    out[at + 11] = b0 * s00 + b1 * s10 + b2 * s20
    out[at + 12] = b0 * s01 + b1 * s11 + b2 * s21
    out[at + 13] = b0 * s02 + b1 * s12 + b2 * s22
    out[at + 14] = c0 * s00 + c1 * s10 + c2 * s20
    out[at + 15] = c0 * s01 + c1 * s11 + c2 * s21
    out[at + 16] = c0 * s02 + c1 * s12 + c2 * s22


@njit(inline="always", **JIT)
def dq_palette(model, i, palette_joints, inverse_bind, pal):
    """Row ``i``'s palette into ``pal`` (``ENTRY`` floats an entry), in one hemisphere; whether every
    entry is rigid (its K the identity)."""
    rigid = True
    for p in range(palette_joints.shape[0]):
        at = p * ENTRY
        _entry(model, i, palette_joints[p], inverse_bind, p, pal, at)
        # one hemisphere for the whole palette (entry 0's): near 180 degrees apart, noise alone
        # would send neighbouring vertices opposite ways round
        if pal[at] * pal[0] + pal[at + 1] * pal[1] + pal[at + 2] * pal[2] + pal[at + 3] * pal[3] < 0.0:
            for e in range(8):
                pal[at + e] = -pal[at + e]
        if rigid and abs(pal[at + 8] - 1.0) + abs(pal[at + 12] - 1.0) + abs(pal[at + 16] - 1.0) \
                + abs(pal[at + 9]) + abs(pal[at + 10]) + abs(pal[at + 11]) + abs(pal[at + 13]) \
                + abs(pal[at + 14]) + abs(pal[at + 15]) > RIGID:
            rigid = False  # a K that is not the identity: the vertices blend the K
    return rigid


@njit(inline="always", **JIT)
def dq_vertex(pal, rigid, count, joints, weights, v, x0, x1, x2, m0, m1, m2, out_pos, out_nrm, o):
    """Vertex ``v`` at bind position ``x`` and normal ``m``, skinned by the palette ``pal`` into
    ``out_pos[o:o + 3]`` and ``out_nrm[o:o + 3]``."""
    r0 = r1 = r2 = r3 = d0 = d1 = d2 = d3 = 0.0
    k00 = k01 = k02 = k10 = k11 = k12 = k20 = k21 = k22 = 0.0
    first = joints[v, 0] * ENTRY
    for c in range(count[v]):
        at = joints[v, c] * ENTRY
        w = weights[v, c]
        kw = w
        if (pal[at] * pal[first] + pal[at + 1] * pal[first + 1] + pal[at + 2] * pal[first + 2]
                + pal[at + 3] * pal[first + 3]) < -ANTIPODAL:
            w = -w  # the antipode: the same rotation, on the first influence's side
        r0 += w * pal[at]
        r1 += w * pal[at + 1]
        r2 += w * pal[at + 2]
        r3 += w * pal[at + 3]
        d0 += w * pal[at + 4]
        d1 += w * pal[at + 5]
        d2 += w * pal[at + 6]
        d3 += w * pal[at + 7]
        if not rigid:
            k00 += kw * pal[at + 8]
            k01 += kw * pal[at + 9]
            k02 += kw * pal[at + 10]
            k10 += kw * pal[at + 11]
            k11 += kw * pal[at + 12]
            k12 += kw * pal[at + 13]
            k20 += kw * pal[at + 14]
            k21 += kw * pal[at + 15]
            k22 += kw * pal[at + 16]
    inv = 1.0 / math.sqrt(max(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3, 1e-30))
    r0, r1, r2, r3, d0, d1, d2, d3 = r0 * inv, r1 * inv, r2 * inv, r3 * inv, d0 * inv, d1 * inv, d2 * inv, d3 * inv
    # translation: 2 * d * conj(r)
    tx = 2.0 * (-d3 * r0 + d0 * r3 - d1 * r2 + d2 * r1)
    ty = 2.0 * (-d3 * r1 + d1 * r3 - d2 * r0 + d0 * r2)
    tz = 2.0 * (-d3 * r2 + d2 * r3 - d0 * r1 + d1 * r0)
    # the rotation's matrix, times K
    xx, yy, zz = r0 * r0, r1 * r1, r2 * r2
    xy, xz, yz, wx, wy, wz = r0 * r1, r0 * r2, r1 * r2, r3 * r0, r3 * r1, r3 * r2
    q00, q01, q02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
    q10, q11, q12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
    q20, q21, q22 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
    if not rigid:
        q00, q01, q02 = (q00 * k00 + q01 * k10 + q02 * k20, q00 * k01 + q01 * k11 + q02 * k21,
                         q00 * k02 + q01 * k12 + q02 * k22)
        q10, q11, q12 = (q10 * k00 + q11 * k10 + q12 * k20, q10 * k01 + q11 * k11 + q12 * k21,
                         q10 * k02 + q11 * k12 + q12 * k22)
        q20, q21, q22 = (q20 * k00 + q21 * k10 + q22 * k20, q20 * k01 + q21 * k11 + q22 * k21,
                         q20 * k02 + q21 * k12 + q22 * k22)
    out_pos[o] = q00 * x0 + q01 * x1 + q02 * x2 + tx
    out_pos[o + 1] = q10 * x0 + q11 * x1 + q12 * x2 + ty
    out_pos[o + 2] = q20 * x0 + q21 * x1 + q22 * x2 + tz
    y0 = q00 * m0 + q01 * m1 + q02 * m2
    y1 = q10 * m0 + q11 * m1 + q12 * m2
    y2 = q20 * m0 + q21 * m1 + q22 * m2
    ln = 1.0 / math.sqrt(max(y0 * y0 + y1 * y1 + y2 * y2, 1e-30))
    out_nrm[o] = y0 * ln
    out_nrm[o + 1] = y1 * ln
    out_nrm[o + 2] = y2 * ln


@njit(parallel=True, **JIT)
def skin_dq(model, rows, palette_joints, inverse_bind, positions, normals, count, joints, weights, scratch,
            vertices, skinned_normals, stride, offset):
    """Rows ``rows`` of ``model (N, J, 4, 4)`` skinned by dual quaternions into ``vertices`` and
    ``skinned_normals`` (row i's floats from ``i * stride + offset``); ``scratch (threads, P * ENTRY)``
    float64, a row's palette. Scalar code, a row at a time (benchmarks/RESULTS.md: its cost)."""
    out_pos = vertices.reshape(-1)
    out_nrm = skinned_normals.reshape(-1)
    for k in prange(rows.shape[0]):
        i = rows[k]
        pal = scratch[get_thread_id()]
        rigid = dq_palette(model, i, palette_joints, inverse_bind, pal)
        base = i * stride + offset
        for v in range(positions.shape[0]):
            dq_vertex(pal, rigid, count, joints, weights, v, positions[v, 0], positions[v, 1], positions[v, 2],
                      normals[v, 0], normals[v, 1], normals[v, 2], out_pos, out_nrm, base + 3 * v)


def scratch_size(palette: int) -> int:
    """Floats of :func:`skin_dq`'s scratch per thread for a palette of ``palette`` entries."""
    return max(1, palette) * ENTRY
