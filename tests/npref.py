"""Slow, obvious numpy reference of the animation pipeline (float64), for tests only.

Kept deliberately simple: a Python loop per joint and channel, no shared code with the kernels
beyond the asset model.
"""

from __future__ import annotations

import numpy as np

from oslecs.model import CUBICSPLINE, LINEAR, ROTATION, STEP, Model
from oslecs.transforms import compose_trs, quat_normalize


def slerp(a, b, s):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        return quat_normalize(a + s * (b - a))
    theta = np.arccos(min(d, 1.0))
    return (np.sin((1 - s) * theta) * a + np.sin(s * theta) * b) / np.sin(theta)


def sample_track(times, values, interp, channel, t):
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    n = len(times)
    cubic = interp == CUBICSPLINE

    def key(i):
        return values[3 * i + 1] if cubic else values[i]

    if t <= times[0] or n == 1:
        v = key(0)
    elif t >= times[-1]:
        v = key(n - 1)
    else:
        k = int(np.searchsorted(times, t, side="right") - 1)
        t0, t1 = times[k], times[k + 1]
        s = (t - t0) / (t1 - t0)
        if interp == STEP:
            v = key(k)
        elif interp == LINEAR:
            v = slerp(key(k), key(k + 1), s) if channel == ROTATION else (1 - s) * key(k) + s * key(k + 1)
        else:
            dt = t1 - t0
            b = values[3 * k + 2]
            a = values[3 * (k + 1)]
            s2, s3 = s * s, s * s * s
            v = ((2 * s3 - 3 * s2 + 1) * key(k) + (s3 - 2 * s2 + s) * dt * b
                 + (-2 * s3 + 3 * s2) * key(k + 1) + (s3 - s2) * dt * a)
    if channel == ROTATION:
        v = quat_normalize(v)
    return v


def local_pose(model: Model, clip_name=None, t=0.0):
    sk = model.skeleton
    trs = [sk.rest_translation.astype(float).copy(), sk.rest_rotation.astype(float).copy(),
           sk.rest_scale.astype(float).copy()]
    if clip_name is not None:
        clip = model.clips[clip_name]
        for j in range(sk.num_joints):
            for c in range(3):
                tr = clip.track(j, c)
                if tr is not None:
                    trs[c][j] = sample_track(tr[0], tr[1], tr[2], c, t)
    return trs


def forward_kinematics(parents, t, q, s):
    local = compose_trs(t, q, s)
    world = np.empty_like(local)
    for j, p in enumerate(parents):
        world[j] = local[j] if p < 0 else world[p] @ local[j]
    return world


def skin(mesh, world):
    palette = world[mesh.palette_joints] @ mesh.palette_inverse_bind.astype(float)
    pos = np.concatenate([mesh.positions.astype(float), np.ones((mesh.num_vertices, 1))], axis=1)
    out = np.zeros((mesh.num_vertices, 3))
    nrm = np.zeros((mesh.num_vertices, 3))
    for k in range(mesh.max_influences):
        m = palette[mesh.influence_joints[:, k]]
        w = mesh.influence_weights[:, k].astype(float)[:, None]
        out += w * np.einsum("vij,vj->vi", m, pos)[:, :3]
        nrm += w * np.einsum("vij,vj->vi", m[:, :3, :3], mesh.normals.astype(float))
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = np.where(length > 0, nrm / np.where(length > 0, length, 1), 0)
    return out, nrm


def morph_weights(model: Model, clip_name=None, t=0.0):
    """``(M,)`` morph weights of ``model`` playing ``clip_name`` at ``t``: the defaults, replaced
    where the clip animates a channel (its keys interpolated as any track's)."""
    morphs = model.mesh.morphs
    w = np.asarray(morphs.defaults, float).copy()
    if clip_name is not None:
        for track in model.clips[clip_name].morph:
            w[track.channels] = sample_track(track.times, track.values, track.interpolation, None, t)
    return w


def morphed(mesh, weights):
    """``mesh`` with its morph targets applied densely: ``bind + sum_m w_m delta_m``."""
    import dataclasses

    if mesh.morphs is None:
        return mesh
    dp, dn = mesh.morphs.dense(mesh.num_vertices)
    w = np.asarray(weights, float)[:, None, None]
    return dataclasses.replace(mesh, positions=mesh.positions + (w * dp).sum(0),
                               normals=mesh.normals + (w * dn).sum(0), morphs=None)


def evaluate_numpy(model: Model, clip_name=None, t=0.0):
    """``(world (J, 4, 4), vertices (V, 3), normals (V, 3))`` in float64."""
    t_, q_, s_ = local_pose(model, clip_name, t)
    world = forward_kinematics(model.skeleton.parents, t_, q_, s_)
    mesh = model.mesh if model.mesh.morphs is None else morphed(model.mesh, morph_weights(model, clip_name, t))
    verts, normals = skin(mesh, world)
    return world, verts, normals


def _hamilton(a, b):
    """Quaternion products ``a b`` (xyzw, broadcast over leading axes)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def skin_dq(mesh, world):
    """Dual-quaternion skinning (Kavan et al. 2008) written from the paper with scipy's rotations:
    each palette matrix's rotation (scipy's nearest rotation) and translation as a unit dual
    quaternion ``(q, 1/2 t q)``, its remaining linear part ``K = R^T S`` blended linearly; a
    vertex's influences brought to its first influence's hemisphere, blended, normalised, and
    applied as the sandwich ``q (K v) q* + 2 d q*``."""
    from scipy.spatial.transform import Rotation

    palette = world[mesh.palette_joints] @ mesh.palette_inverse_bind.astype(float)
    rot = Rotation.from_matrix(palette[:, :3, :3])
    q = rot.as_quat()  # xyzw
    t = np.concatenate([palette[:, :3, 3], np.zeros((len(palette), 1))], axis=1)
    d = 0.5 * _hamilton(t, q)
    k = np.einsum("pji,pjk->pik", rot.as_matrix(), palette[:, :3, :3])
    first = q[mesh.influence_joints[:, 0]]
    real = np.zeros((mesh.num_vertices, 4))
    dual = np.zeros((mesh.num_vertices, 4))
    lin = np.zeros((mesh.num_vertices, 3, 3))
    for c in range(mesh.max_influences):
        j = mesh.influence_joints[:, c]
        w = mesh.influence_weights[:, c].astype(float)
        sign = np.where(np.einsum("vi,vi->v", q[j], first) < 0, -1.0, 1.0)
        real += (w * sign)[:, None] * q[j]
        dual += (w * sign)[:, None] * d[j]
        lin += w[:, None, None] * k[j]
    norm = np.linalg.norm(real, axis=1, keepdims=True)
    real, dual = real / norm, dual / norm
    conj = real * np.array([-1.0, -1.0, -1.0, 1.0])

    def rotate(v):
        p = np.concatenate([v, np.zeros((len(v), 1))], axis=1)
        return _hamilton(_hamilton(real, p), conj)[:, :3]

    shift = 2.0 * _hamilton(dual, conj)[:, :3]
    out = rotate(np.einsum("vij,vj->vi", lin, mesh.positions.astype(float))) + shift
    nrm = rotate(np.einsum("vij,vj->vi", lin, mesh.normals.astype(float)))
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    return out, np.where(length > 0, nrm / np.where(length > 0, length, 1), 0)
