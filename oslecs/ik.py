"""Inverse kinematics on world matrices: a two-bone solve with a pole, and an aim spread over a chain.

Both are the functions of chain-scope post-effects (:mod:`oslecs.effects`, ``scope="chain"``):
they take one character's world matrices ``pose (J, 4, 4) float32`` and the group's joints,
change the world matrices of those joints in place, and the effect stage then recomputes every
other joint below them from its local pose. They allocate nothing and work in float64.

**Two-bone** (``joints = [upper, middle, end]``: hip, knee, ankle or shoulder, elbow, wrist).
The end moves towards ``target`` by ``weight``; the chain stays in its bend plane (from the
middle joint's current offset from the upper-to-end line; a straight chain bends towards the
``bend`` direction kept in the upper joint's frame; a pole point, weighted by ``pole_weight``,
turns the plane towards it). Bone lengths are kept; a target out of reach is approached softly
over the last ``soft`` fraction of the chain's length (no snap to full extension), one closer
than the difference of the bone lengths is clamped. The softening only covers the way from the
chain's current extension to full reach, so a chain already straight stays straight. Each bone
turns by the smallest rotation that takes it where it must go; the end joint keeps its world
rotation (or turns with the middle bone), and its origin is put at the middle bone's new end,
so an end that is not the middle joint's child (an IK-target foot) follows too.

**Aim chain** (``joints``: bottom to top, e.g. spine, chest, neck, head). The last joint's
``forward`` turns towards ``target`` by ``weight`` times the angle to it (that angle capped at
``limit`` degrees), the turn shared between the joints in the proportions of ``share`` (each
joint turns about its own origin, carrying the ones above); a full aim (``weight`` 1) takes a
second pass for the head's own displacement.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

EPS = 1e-9
_IK_JIT = dict(nogil=True, fastmath=False)


@njit(inline="always", **_IK_JIT)
def _axis_angle(ax, ay, az, angle):
    """Row-major 3x3 rotation (9-tuple) of ``angle`` radians about the unit axis."""
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (t * ax * ax + c, t * ax * ay - s * az, t * ax * az + s * ay,
            t * ax * ay + s * az, t * ay * ay + c, t * ay * az - s * ax,
            t * ax * az - s * ay, t * ay * az + s * ax, t * az * az + c)


@njit(inline="always", **_IK_JIT)
def _between(ax, ay, az, bx, by, bz):
    """Smallest rotation (9-tuple) turning direction a onto direction b."""
    na = math.sqrt(ax * ax + ay * ay + az * az)
    nb = math.sqrt(bx * bx + by * by + bz * bz)
    if na < EPS or nb < EPS:
        return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    ax, ay, az, bx, by, bz = ax / na, ay / na, az / na, bx / nb, by / nb, bz / nb
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    s = math.sqrt(cx * cx + cy * cy + cz * cz)
    c = ax * bx + ay * by + az * bz
    if s < 1e-12:
        if c > 0.0:
            return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        # opposite: half a turn about any axis perpendicular to a
        px, py, pz = (0.0, -az, ay) if abs(ax) < 0.9 else (-az, 0.0, ax)
        n = math.sqrt(px * px + py * py + pz * pz)
        return _axis_angle(px / n, py / n, pz / n, math.pi)
    return _axis_angle(cx / s, cy / s, cz / s, math.atan2(s, c))


@njit(inline="always", **_IK_JIT)
def _mul(a, b):
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
            a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


@njit(inline="always", **_IK_JIT)
def _turn_linear(pose, j, r):
    """``pose[j][:3, :3] <- R @ pose[j][:3, :3]`` (the origin is left alone)."""
    for col in range(3):
        x, y, z = float(pose[j, 0, col]), float(pose[j, 1, col]), float(pose[j, 2, col])
        pose[j, 0, col] = r[0] * x + r[1] * y + r[2] * z
        pose[j, 1, col] = r[3] * x + r[4] * y + r[5] * z
        pose[j, 2, col] = r[6] * x + r[7] * y + r[8] * z


@njit(inline="always", **_IK_JIT)
def _soft_reach(dist, lo, hi, soft):
    """``dist`` clamped to ``[lo, hi]``, approaching ``hi`` smoothly over the last ``soft``."""
    if soft > 0.0 and dist > hi - soft:
        dist = hi - soft + soft * (1.0 - math.exp(-(dist - (hi - soft)) / soft))
    return min(max(dist, lo), hi)


@njit(inline="always", **_IK_JIT)
def solve_two_bone(pose, u, m, e, tx, ty, tz, weight, soft, bx, by, bz, px, py, pz, pole_weight, keep_end):
    """Two-bone IK on ``pose (J, 4, 4)`` for joints ``u, m, e`` (see the module doc).

    ``(bx, by, bz)``: bend direction in ``u``'s own frame (for a straight chain); ``(px, py,
    pz)`` a pole point in world space, used with ``pole_weight`` in [0, 1]; ``keep_end``: 1
    keeps the end joint's world rotation, 0 turns it with the middle bone.
    """
    w = min(max(weight, 0.0), 1.0)
    if w <= 0.0:
        return
    ax, ay, az = float(pose[u, 0, 3]), float(pose[u, 1, 3]), float(pose[u, 2, 3])
    mx, my, mz = float(pose[m, 0, 3]), float(pose[m, 1, 3]), float(pose[m, 2, 3])
    cx, cy, cz = float(pose[e, 0, 3]), float(pose[e, 1, 3]), float(pose[e, 2, 3])
    tx, ty, tz = cx + w * (tx - cx), cy + w * (ty - cy), cz + w * (tz - cz)
    la = math.sqrt((mx - ax) ** 2 + (my - ay) ** 2 + (mz - az) ** 2)
    lb = math.sqrt((cx - mx) ** 2 + (cy - my) ** 2 + (cz - mz) ** 2)
    dx, dy, dz = tx - ax, ty - ay, tz - az
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if la < EPS or lb < EPS or dist < EPS:
        return
    dx, dy, dz = dx / dist, dy / dist, dz / dist
    # Soften only beyond the current extension: a leg already straight stays straight.
    now = math.sqrt((cx - ax) ** 2 + (cy - ay) ** 2 + (cz - az) ** 2)
    hi = max((la + lb) * 0.99999, min(now, la + lb))
    reach = _soft_reach(dist, abs(la - lb) * 1.0001 + EPS, hi, min(soft * (la + lb), max(hi - now, 0.0)))
    # Bend direction: the middle joint's offset from the line towards the target.
    ox, oy, oz = mx - ax, my - ay, mz - az
    k = ox * dx + oy * dy + oz * dz
    nx, ny, nz = ox - k * dx, oy - k * dy, oz - k * dz
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn < 1e-4 * la:  # straight: the rest bend direction, in the upper joint's current frame
        wx = pose[u, 0, 0] * bx + pose[u, 0, 1] * by + pose[u, 0, 2] * bz
        wy = pose[u, 1, 0] * bx + pose[u, 1, 1] * by + pose[u, 1, 2] * bz
        wz = pose[u, 2, 0] * bx + pose[u, 2, 1] * by + pose[u, 2, 2] * bz
        k = wx * dx + wy * dy + wz * dz
        nx, ny, nz = wx - k * dx, wy - k * dy, wz - k * dz
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        if nn < EPS:
            return
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    if pole_weight > 0.0:
        qx, qy, qz = px - ax, py - ay, pz - az
        k = qx * dx + qy * dy + qz * dz
        qx, qy, qz = qx - k * dx, qy - k * dy, qz - k * dz
        qn = math.sqrt(qx * qx + qy * qy + qz * qz)
        if qn > EPS:
            f = min(pole_weight, 1.0)
            nx, ny, nz = (1.0 - f) * nx + f * qx / qn, (1.0 - f) * ny + f * qy / qn, (1.0 - f) * nz + f * qz / qn
            nn = math.sqrt(nx * nx + ny * ny + nz * nz)
            if nn < EPS:
                return
            nx, ny, nz = nx / nn, ny / nn, nz / nn
    cos_a = min(max((la * la + reach * reach - lb * lb) / (2.0 * la * reach), -1.0), 1.0)
    sin_a = math.sqrt(max(0.0, 1.0 - cos_a * cos_a))
    kx = ax + dx * la * cos_a + nx * la * sin_a
    ky = ay + dy * la * cos_a + ny * la * sin_a
    kz = az + dz * la * cos_a + nz * la * sin_a
    ex, ey, ez = ax + dx * reach, ay + dy * reach, az + dz * reach
    r1 = _between(mx - ax, my - ay, mz - az, kx - ax, ky - ay, kz - az)
    c1x = ax + r1[0] * (cx - ax) + r1[1] * (cy - ay) + r1[2] * (cz - az)
    c1y = ay + r1[3] * (cx - ax) + r1[4] * (cy - ay) + r1[5] * (cz - az)
    c1z = az + r1[6] * (cx - ax) + r1[7] * (cy - ay) + r1[8] * (cz - az)
    r2 = _between(c1x - kx, c1y - ky, c1z - kz, ex - kx, ey - ky, ez - kz)
    r21 = _mul(r2, r1)
    _turn_linear(pose, u, r1)
    _turn_linear(pose, m, r21)
    pose[m, 0, 3], pose[m, 1, 3], pose[m, 2, 3] = kx, ky, kz
    if keep_end < 0.5:
        _turn_linear(pose, e, r21)
    pose[e, 0, 3], pose[e, 1, 3], pose[e, 2, 3] = ex, ey, ez


@njit(inline="always", **_IK_JIT)
def _turn_chain(pose, joints, start, r):
    """Turn joints ``start..`` of the chain about joint ``start``'s origin by ``r``."""
    j0 = joints[start]
    ox, oy, oz = float(pose[j0, 0, 3]), float(pose[j0, 1, 3]), float(pose[j0, 2, 3])
    for k in range(start, joints.shape[0]):
        j = joints[k]
        _turn_linear(pose, j, r)
        x, y, z = float(pose[j, 0, 3]) - ox, float(pose[j, 1, 3]) - oy, float(pose[j, 2, 3]) - oz
        pose[j, 0, 3] = ox + r[0] * x + r[1] * y + r[2] * z
        pose[j, 1, 3] = oy + r[3] * x + r[4] * y + r[5] * z
        pose[j, 2, 3] = oz + r[6] * x + r[7] * y + r[8] * z


@njit(inline="always", **_IK_JIT)
def solve_aim_chain(pose, joints, shares, fx, fy, fz, tx, ty, tz, limit, weight):
    """Turn the chain ``joints`` so that the last one's ``forward`` (in its own frame) faces the
    target (see the module doc); ``shares (K,)`` sum to 1, ``limit`` in radians."""
    w = min(max(weight, 0.0), 1.0)
    n = joints.shape[0]
    if w <= 0.0 or n == 0:
        return
    last = joints[n - 1]
    turned = 0.0
    for p in range(2 if w >= 1.0 else 1):  # a full aim corrects for the head's own move once
        gx = pose[last, 0, 0] * fx + pose[last, 0, 1] * fy + pose[last, 0, 2] * fz
        gy = pose[last, 1, 0] * fx + pose[last, 1, 1] * fy + pose[last, 1, 2] * fz
        gz = pose[last, 2, 0] * fx + pose[last, 2, 1] * fy + pose[last, 2, 2] * fz
        dx, dy, dz = tx - pose[last, 0, 3], ty - pose[last, 1, 3], tz - pose[last, 2, 3]
        ng = math.sqrt(gx * gx + gy * gy + gz * gz)
        nd = math.sqrt(dx * dx + dy * dy + dz * dz)
        if ng < EPS or nd < EPS:
            return
        gx, gy, gz, dx, dy, dz = gx / ng, gy / ng, gz / ng, dx / nd, dy / nd, dz / nd
        cx, cy, cz = gy * dz - gz * dy, gz * dx - gx * dz, gx * dy - gy * dx
        s = math.sqrt(cx * cx + cy * cy + cz * cz)
        if s < 1e-9:
            return
        theta = math.atan2(s, gx * dx + gy * dy + gz * dz)
        angle = min(theta, limit) * w if p == 0 else min(theta, max(limit - turned, 0.0))
        if angle <= 0.0:
            return
        turned += angle
        for k in range(n):
            if shares[k] != 0.0:
                _turn_chain(pose, joints, k, _axis_angle(cx / s, cy / s, cz / s, angle * shares[k]))


def rest_bend(skeleton, u: int, m: int, e: int):
    """``(3,)`` model-space direction the middle joint ``m`` sits off the line from ``u`` to ``e``
    in the rest pose (the way the chain bends at rest), or None for a chain straight at rest
    (within 0.1% of its length)."""
    pos = skeleton.rest_world[:, :3, 3]
    line = pos[e] - pos[u]
    off = (pos[m] - pos[u]) - line * ((pos[m] - pos[u]) @ line) / max(line @ line, 1e-12)
    chain = np.linalg.norm(pos[m] - pos[u]) + np.linalg.norm(pos[e] - pos[m])
    return off if np.linalg.norm(off) > 1e-3 * chain else None

