"""Procedural geometry: the diamond bone mesh that makes skeleton-only models renderable."""

from __future__ import annotations

import numpy as np

from .model import Material, Primitive, Skeleton, SkinnedMesh

#: Where along a bone its diamond is widest (fraction of the length from the parent joint).
RING_AT = 0.2
#: Girth (radius of the widest ring) as a fraction of the bone length.
GIRTH = 0.1


def vertex_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``(V, 3)`` float32; unused vertices get +Y."""
    pos = np.asarray(positions, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = np.zeros_like(pos)
    if len(tri):
        face = np.cross(pos[tri[:, 1]] - pos[tri[:, 0]], pos[tri[:, 2]] - pos[tri[:, 0]])
        for k in range(3):
            np.add.at(n, tri[:, k], face)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(length > 0, n / np.where(length > 0, length, 1), [0.0, 1.0, 0.0])
    return n.astype(np.float32)


def _perpendicular_frame(d: np.ndarray):
    helper = np.eye(3)[np.argmin(np.abs(d))]
    u = np.cross(d, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


def _diamond(a: np.ndarray, b: np.ndarray, radius: float):
    """Flat-shaded diamond from ``a`` to ``b``: 24 vertices (3 per face), 8 faces."""
    d = b - a
    length = np.linalg.norm(d)
    u, w = _perpendicular_frame(d / length)
    centre = a + RING_AT * d
    ring = [centre + radius * (np.cos(k * np.pi / 2) * u + np.sin(k * np.pi / 2) * w) for k in range(4)]
    faces = []
    for k in range(4):
        r0, r1 = ring[k], ring[(k + 1) % 4]
        faces.append((a, r1, r0))
        faces.append((b, r0, r1))
    verts = np.array([p for f in faces for p in f])
    normals = []
    for f in faces:
        n = np.cross(f[1] - f[0], f[2] - f[0])
        normals.extend([n / np.linalg.norm(n)] * 3)
    return verts, np.array(normals)


def bone_mesh(skeleton: Skeleton, *, girth: float = GIRTH, name: str = "bones") -> SkinnedMesh:
    """A diamond around each bone of the rest pose, rigidly skinned to the bone's parent joint.

    Every joint with a parent gets a bone from the parent to it, with girth proportional to its
    length (``girth`` x length). A skeleton with no bone of non-zero length gets a unit
    octahedron at each root so it can still be drawn. The palette has one entry per joint.
    """
    world = skeleton.rest_world
    pos = world[:, :3, 3]
    verts, normals, owners = [], [], []
    for j in range(skeleton.num_joints):
        p = skeleton.parents[j]
        if p < 0:
            continue
        length = np.linalg.norm(pos[j] - pos[p])
        if length <= 1e-9:
            continue
        v, n = _diamond(pos[p], pos[j], girth * length)
        verts.append(v)
        normals.append(n)
        owners.append(np.full(len(v), p))
    if not verts:
        for j in np.flatnonzero(skeleton.parents < 0):
            for axis in range(3):
                e = np.eye(3)[axis]
                v, n = _diamond(pos[j] - e, pos[j] + e, 1.0)
                verts.append(v)
                normals.append(n)
                owners.append(np.full(len(v), j))
    verts = np.concatenate(verts) if verts else np.zeros((0, 3))
    normals = np.concatenate(normals) if normals else np.zeros((0, 3))
    owners = np.concatenate(owners) if owners else np.zeros(0, np.int64)
    nv = len(verts)
    prim = Primitive(name=name, vertex_start=0, vertex_count=nv, triangles=np.arange(nv).reshape(-1, 3),
                     material=Material(name="bone", base_color=(0.8, 0.8, 0.85, 1.0)))
    return SkinnedMesh(
        positions=verts,
        normals=normals,
        influence_joints=owners.reshape(nv, 1),
        influence_weights=np.ones((nv, 1)),
        palette_joints=np.arange(skeleton.num_joints),
        palette_inverse_bind=np.linalg.inv(world) if skeleton.num_joints else np.zeros((0, 4, 4)),
        primitives=(prim,),
    )
