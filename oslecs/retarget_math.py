"""Rotations, bone geometry and forward kinematics shared by the retarget's stages (float64)."""

from __future__ import annotations

import numpy as np

from .body import SIDES
from .transforms import matrix_to_quat, quat_to_matrix


def _rotations(m: np.ndarray) -> np.ndarray:
    """Nearest rotation matrices ``(..., 3, 3)`` of the linear parts of ``m`` ``(..., 4, 4)``."""
    u, _, vt = np.linalg.svd(m[..., :3, :3])
    r = u @ vt
    bad = np.linalg.det(r) < 0
    if np.any(bad):
        u[bad, :, 2] *= -1
        r = u @ vt
    return r


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix turning direction ``a`` onto ``b`` about ``a x b`` (3, 3)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k * ((1 - c) / (s * s))


def _axis_rotation(axis, angle) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about the unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _fit(vt: list, vs: list, how: str) -> np.ndarray:
    """Rotation turning the target directions ``vt`` onto the source directions ``vs``."""
    ut = [v / np.linalg.norm(v) for v in vt]
    us = [v / np.linalg.norm(v) for v in vs]
    if len(ut) == 1 or how == "average":
        a, b = np.sum(ut, axis=0), np.sum(us, axis=0)
        if np.linalg.norm(a) < 1e-6 or np.linalg.norm(b) < 1e-6:
            return np.eye(3)
        return _between(a, b)
    h = sum(np.outer(b, a) for a, b in zip(ut, us, strict=True))  # sum of us ut^T
    u, sv, vh = np.linalg.svd(h)
    if sv[1] < 1e-6:  # collinear directions: the single-direction rule
        return _between(np.sum(ut, axis=0), np.sum(us, axis=0))
    d = np.sign(np.linalg.det(u @ vh))
    return u @ np.diag([1.0, 1.0, d]) @ vh


def _continuous(q: np.ndarray) -> np.ndarray:
    dots = np.einsum("fi,fi->f", q[1:], q[:-1])
    sign = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * sign[:, None]


def leg_length(positions, roles) -> float | None:
    """Mean over sides of thigh + shin length (upper leg to lower leg to foot), or None."""
    lengths = []
    for side in SIDES:
        names = [f"{side}_{r}" for r in ("upper_leg", "lower_leg", "foot")]
        if all(n in roles for n in names):
            p = [positions[roles[n]] for n in names]
            lengths.append(np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[1]))
    return float(np.mean(lengths)) if lengths else None


def bone_end(skeleton, positions, joint, skip=None):
    """Where ``joint``'s bone ends: its farthest-reaching child's position, or None for a leaf.
    ``skip (J,) bool`` marks joints that are not bones (mesh nodes: their origin is anywhere)."""
    best, far = None, 0.0
    for c in skeleton.children(joint):
        if skip is not None and skip[c]:
            continue
        sub = np.concatenate([[c], skeleton.descendants(int(c))]).astype(int)
        if skip is not None:
            sub = sub[~skip[sub]]
        d = float(np.linalg.norm(positions[sub] - positions[joint], axis=1).max())
        if d > far:
            best, far = positions[c], d
    return best


def _turn_to_height(v, height, axis, up, way=None):
    """Per row, the angle (radians; 0 where impossible) turning the offset ``v (N, 3)`` about
    ``axis`` (one, or one per row) until its component along ``up`` is ``height (N,)``: the first
    such angle turning the way ``way (N,)`` says (+1 or -1: a foot turns the way its toe rises,
    whatever its pose, so the turn never swaps sides from one frame to the next), by default the
    way the height first moves towards its goal."""
    axis = np.broadcast_to(axis, v.shape)
    w = v - np.einsum("ij,ij->i", v, axis)[:, None] * axis
    c, sn = w @ up, np.cross(axis, w) @ up  # its height turned by t: c cos t + sn sin t
    want = height / np.maximum(np.hypot(c, sn), 1e-12)
    ok = np.abs(want) <= 1.0
    phi = np.arctan2(sn, c)
    d = np.arccos(np.clip(want, -1.0, 1.0))
    if way is None:
        way = np.where((height > c) == (sn >= 0), 1.0, -1.0)
    two_pi = 2 * np.pi
    first = np.minimum((way * (phi + d)) % two_pi, (way * (phi - d)) % two_pi)
    return np.where(ok, way * first, 0.0)


def _lift_about(points, pivots, axis, up, floor):
    """``(turned (N, 3), ok (N,))``: ``points`` turned about ``axis`` through ``pivots`` up to the
    height ``floor``, where that is possible."""
    v = points - pivots
    axes = np.broadcast_to(axis, v.shape)
    turn = _turn_to_height(v, floor - pivots @ up, axes, up)
    out = np.array([pivots[i] + _axis_rotation(axes[i], t) @ v[i] for i, t in enumerate(turn)]).reshape(v.shape)
    return out, turn != 0.0


class _Feet:
    """A stand-in profile with one foot, for :func:`sole_joints`."""

    def __init__(self, foot):
        self._foot = foot

    def feet(self):
        return [self._foot]


def sole_joints(skeleton, profile, skip=None) -> list:
    """Foot and toe joints of ``profile`` and every joint below them, but ``skip`` (mesh nodes)."""
    out = set()
    for j in profile.feet():
        out.add(j)
        out.update(int(d) for d in skeleton.descendants(j))
    return sorted(j for j in out if skip is None or not skip[j])


def _directions(tsk, src, j, pt0, ps, a, eps_t, eps_s, virtual=()):
    """Target and source bone directions from joint ``j`` to its nearest mapped descendants (and
    to the ``virtual`` children: joints that end its bone without hanging from it)."""
    vt, vs = [], []
    k = src[j]
    frontier = [int(c) for c in tsk.children(j)] + [int(c) for c in virtual]
    while frontier:
        d = frontier.pop()
        if src[d] < 0:
            frontier.extend(int(c) for c in tsk.children(d))
            continue
        t_vec = pt0[d] - pt0[j]
        s_vec = a @ (ps[src[d]] - ps[k])
        if np.linalg.norm(t_vec) < eps_t or np.linalg.norm(s_vec) < eps_s:
            frontier.extend(int(c) for c in tsk.children(d))  # zero-length bone: look further down
            continue
        vt.append(t_vec)
        vs.append(s_vec)
    return vt, vs


def _spread(tsk, src, local):
    """Share the rotation of a mapped joint with the unmapped joints of the chain above it.

    For a mapped joint ``B`` whose ancestors up to the nearest mapped joint ``P`` are unmapped
    single-child joints ``u_1..u_n``, the chain's rotation relative to ``P``,
    ``T = L_1 ... L_n local_B``, is kept; its change from rest ``D = T T0^-1`` is cut into
    ``n + 1`` equal parts ``d`` (same axis, angle / (n + 1)) and joint ``u_i`` turns by ``d^i``
    (so ``B`` ends where the unspread chain put its rotation, and the bend is even).
    """
    for b in range(tsk.num_joints):
        if src[b] < 0:
            continue
        chain = []
        p = tsk.parents[b]
        while p >= 0 and src[p] < 0 and len(tsk.children(p)) == 1:
            chain.append(p)
            p = tsk.parents[p]
        if not chain or p < 0 or src[p] < 0:
            continue
        joints = chain[::-1] + [b]
        rest = [quat_to_matrix(tsk.rest_rotation[j].astype(np.float64)) for j in joints]
        total = local[:, joints[0]].copy()
        for j in joints[1:]:
            total = total @ local[:, j]
        rest_total = np.eye(3)
        for r in rest:
            rest_total = rest_total @ r
        q = matrix_to_quat(total @ rest_total.T)
        angle = 2 * np.arccos(np.clip(q[:, 3], -1, 1))
        axis = q[:, :3] / np.maximum(np.linalg.norm(q[:, :3], axis=1, keepdims=True), 1e-12)
        n = len(joints)
        prev = np.broadcast_to(np.eye(3), total.shape)
        prefix = np.eye(3)
        for i, j in enumerate(joints[:-1]):
            prefix = prefix @ rest[i]
            f = (i + 1) / n
            part = np.concatenate([axis * np.sin(angle * f / 2)[:, None], np.cos(angle * f / 2)[:, None]], axis=1)
            g = quat_to_matrix(part) @ prefix
            local[:, j] = np.swapaxes(prev, -1, -2) @ g
            prev = g
        local[:, b] = np.swapaxes(prev, -1, -2) @ total


def _fk(tsk, local, trans):
    """``(lin (F, J, 3, 3), pos (F, J, 3))``: world linear parts and origins of a posed target
    (rest translations, except the tracks in ``trans`` (joint -> (F, 3)), rest scales)."""
    nf = local.shape[0]
    t = np.broadcast_to(tsk.rest_translation.astype(np.float64), (nf,) + tsk.rest_translation.shape).copy()
    for j, v in trans.items():
        t[:, j] = v
    s = tsk.rest_scale.astype(np.float64)
    lin = np.empty((nf, tsk.num_joints, 3, 3))
    pos = np.empty((nf, tsk.num_joints, 3))
    for j, p in enumerate(tsk.parents):
        m = local[:, j] * s[j][None, None, :]
        if p < 0:
            lin[:, j], pos[:, j] = m, t[:, j]
        else:
            lin[:, j] = lin[:, p] @ m
            pos[:, j] = pos[:, p] + np.einsum("fab,fb->fa", lin[:, p], t[:, j])
    return lin, pos


def _hips_local(tsk, local, trans, hips, world_pos):
    """The hips' local translation that puts them at ``world_pos (F, 3)``."""
    p = tsk.parents[hips]
    if p < 0:
        return np.asarray(world_pos, np.float64)
    lin, pos = _fk(tsk, local, {j: v for j, v in trans.items() if j != hips})
    return np.einsum("fab,fb->fa", np.linalg.inv(lin[:, p]), world_pos - pos[:, p])
