"""Plain numpy rotation and transform helpers used at load time (not in the frame loop).

Conventions used everywhere in oslecs:

- quaternions are ``(..., 4)`` arrays ordered ``x, y, z, w`` (glTF order), Hamilton product;
- matrices act on column vectors, translation in ``[:3, 3]``;
- a local transform is ``T @ R @ S`` (glTF node order).
"""

from __future__ import annotations

import numpy as np


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions; a zero quaternion becomes the identity."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > 0, q / np.where(n > 0, n, 1.0), np.array([0.0, 0.0, 0.0, 1.0]))
    return out


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of ``(..., 4)`` xyzw quaternions (apply b, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_from_axis_angle(axis, angle) -> np.ndarray:
    """Quaternion ``(..., 4)`` of a rotation by ``angle`` radians about unit ``axis`` ``(..., 3)``."""
    axis = np.asarray(axis, dtype=np.float64)
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    s = np.sin(half)[..., None]
    return np.concatenate([axis * s, np.cos(half)[..., None]], axis=-1)


_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def quat_from_euler(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Quaternions for intrinsic rotations written in ``order`` (e.g. ``"ZYX"``).

    ``angles_deg`` is ``(..., len(order))`` in degrees, column ``i`` about axis ``order[i]``.
    The rotation is ``R = R_order[0] @ R_order[1] @ ...`` acting on column vectors, the BVH rule.
    """
    angles = np.radians(np.asarray(angles_deg, dtype=np.float64))
    q = np.zeros(angles.shape[:-1] + (4,))
    q[..., 3] = 1.0
    for i, axis in enumerate(order):
        qi = quat_from_axis_angle(np.array(_AXES[axis]), angles[..., i])
        q = quat_multiply(q, qi)
    return q


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """The conjugate (for a unit quaternion, the inverse) of ``q (..., 4)`` xyzw."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v (..., 3)`` turned by the unit quaternions ``q (..., 4)``."""
    return np.einsum("...ij,...j->...i", quat_to_matrix(q), v)


def quat_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The shortest-arc unit quaternion taking unit vectors ``u`` to ``v`` (..., 3); undefined
    for opposite vectors."""
    q = np.concatenate([np.cross(u, v), 1.0 + np.sum(u * v, axis=-1, keepdims=True)], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_slerp(a: np.ndarray, b: np.ndarray, s) -> np.ndarray:
    """Spherical interpolation from ``a`` to ``b`` (..., 4) at ``s`` (0: a, 1: b), the short way."""
    s = np.asarray(s, float)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    small = theta < 1e-6
    sin = np.where(small, 1.0, np.sin(theta))
    wa = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / sin)
    wb = np.where(small, s, np.sin(s * theta) / sin)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of xyzw quaternions (normalised first)."""
    x, y, z, w = np.moveaxis(quat_normalize(q), -1, 0)
    m = np.empty(np.shape(x) + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - z * w)
    m[..., 0, 2] = 2 * (x * z + y * w)
    m[..., 1, 0] = 2 * (x * y + z * w)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - x * w)
    m[..., 2, 0] = 2 * (x * z - y * w)
    m[..., 2, 1] = 2 * (y * z + x * w)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """xyzw quaternions of rotation matrices ``(..., 3, 3)`` (Shepperd's method, w >= 0)."""
    m = np.asarray(m, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, r in enumerate(flat):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr > 0:
            s = np.sqrt(tr + 1.0) * 2
            out[i] = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
            out[i] = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
        elif r[1, 1] > r[2, 2]:
            s = np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
            out[i] = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
        else:
            s = np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
            out[i] = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    out *= np.where(out[:, 3:4] < 0, -1.0, 1.0)
    return quat_normalize(out.reshape(m.shape[:-2] + (4,)))


def compose_trs(t: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """4x4 matrices ``T @ R @ S`` from ``(..., 3)`` translation, ``(..., 4)`` xyzw, ``(..., 3)`` scale."""
    t = np.asarray(t, dtype=np.float64)
    r = quat_to_matrix(q)
    s = np.asarray(s, dtype=np.float64)
    m = np.zeros(r.shape[:-2] + (4, 4))
    m[..., :3, :3] = r * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def decompose_trs(m: np.ndarray):
    """Split affine matrices ``(..., 4, 4)`` into translation, xyzw rotation and scale.

    Shear is not representable and is lost; a negative determinant flips the x scale.
    """
    m = np.asarray(m, dtype=np.float64)
    t = m[..., :3, 3].copy()
    a = m[..., :3, :3]
    s = np.linalg.norm(a, axis=-2)
    det = np.linalg.det(a)
    s[..., 0] *= np.where(det < 0, -1.0, 1.0)
    safe = np.where(s == 0, 1.0, s)
    r = a / safe[..., None, :]
    return t, matrix_to_quat(r), s


def world_matrices(parents: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Forward kinematics over depth-first ``parents`` for ``(J, 4, 4)`` local matrices."""
    out = np.empty_like(local, dtype=np.float64)
    for j, p in enumerate(parents):
        out[j] = local[j] if p < 0 else out[p] @ local[j]
    return out
