"""Random synthetic models for kernel tests (no files needed), and twin worlds of the benchmark's crowd."""

from __future__ import annotations

import numpy as np

from oslecs.model import ROTATION, SCALE, TRANSLATION, Clip, Model, Primitive, Skeleton, SkinnedMesh
from oslecs.transforms import quat_normalize


def random_quats(rng, n):
    return quat_normalize(rng.normal(size=(n, 4)))


def random_skeleton(rng, joints: int) -> Skeleton:
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, joints)]
    return Skeleton(
        names=[f"j{j}" for j in range(joints)],
        parents=parents[:joints],
        rest_translation=rng.normal(size=(joints, 3)),
        rest_rotation=random_quats(rng, joints),
        rest_scale=rng.uniform(0.8, 1.25, size=(joints, 3)),
    )


def random_clip(rng, name, joints, *, keys=(0, 1, 2, 5, 9), interps=("STEP", "LINEAR", "CUBICSPLINE"),
                duration=None, scale=True) -> Clip:
    tracks = {}
    for j in range(joints):
        for channel in (TRANSLATION, ROTATION, SCALE):
            if channel == SCALE and not scale:
                continue
            k = int(rng.choice(keys))
            if k == 0:
                continue
            how = str(rng.choice(interps))
            times = np.sort(rng.uniform(0.0, 2.0, k))
            times = times + np.arange(k) * 1e-3  # strictly increasing
            width = 4 if channel == ROTATION else 3
            rows = 3 * k if how == "CUBICSPLINE" else k
            if channel == ROTATION:
                values = random_quats(rng, rows)
            elif channel == SCALE:
                values = rng.uniform(0.7, 1.3, size=(rows, width))
            else:
                values = rng.normal(size=(rows, width))
            tracks[(j, channel)] = (times, values, how)
    return Clip.from_tracks(name, joints, tracks, duration=duration)


def random_mesh(rng, skeleton: Skeleton, vertices: int, influences: int) -> SkinnedMesh:
    j = skeleton.num_joints
    ij = rng.integers(0, j, size=(vertices, influences))
    iw = rng.uniform(0.0, 1.0, size=(vertices, influences))
    if influences > 1:
        iw[rng.uniform(size=(vertices, influences)) < 0.2] = 0.0
    iw[:, 0] += 1e-3
    normals = rng.normal(size=(vertices, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    tri = rng.integers(0, vertices, size=(max(vertices // 3, 1), 3)) if vertices else np.zeros((0, 3))
    half = vertices // 2
    prims = (Primitive("a", 0, half, tri[tri.max(axis=1) < half] if vertices else tri),
             Primitive("b", half, vertices - half, np.zeros((0, 3))))
    return SkinnedMesh(positions=rng.normal(size=(vertices, 3)), normals=normals, influence_joints=ij,
                       influence_weights=iw, palette_joints=np.arange(j),
                       palette_inverse_bind=np.linalg.inv(skeleton.rest_world), primitives=prims)


def random_model(seed=0, joints=7, vertices=40, influences=4, clips=2, **clip_options) -> Model:
    rng = np.random.default_rng(seed)
    sk = random_skeleton(rng, joints)
    return Model(
        name=f"synthetic{seed}",
        skeleton=sk,
        mesh=random_mesh(rng, sk, vertices, influences),
        clips={f"c{c}": random_clip(rng, f"c{c}", joints, **clip_options) for c in range(clips)},
    )


#: What a world's frame produces, per character (the reads compared between twin worlds).
OUTPUTS = ("joint_world_matrices", "vertices", "normals")


def outputs(world, model) -> list:
    """Copies of ``world``'s :data:`OUTPUTS` for ``model``."""
    return [getattr(world, name)(model).copy() for name in OUTPUTS]


def same_outputs(world_a, world_b, model, rows=slice(None)) -> bool:
    """Whether the two worlds' :data:`OUTPUTS` for ``model`` are bit for bit equal (on ``rows``)."""
    return all(np.array_equal(a[rows], b[rows]) for a, b in zip(outputs(world_a, model), outputs(world_b, model)))


def ozz_pair(n, seed=0):
    """``(world_a, world_b, model)``: two identical worlds of the benchmark's ozz-like crowd, smaller
    (19 joints, 90 vertices): two clips blended, a pre- and a post-effect."""
    from benchmarks.workloads import Group, Workload, build_world, ozz_like_model

    small = Workload("ozz", "", [Group(ozz_like_model(seed, joints=19, vertices=90), ("walk", "run"), effects=True)])
    (wa, (ta,)), (wb, _) = build_world(small, n, seed), build_world(small, n, seed)
    return wa, wb, ta.model


def travelling_humanoid(speed: float = 1.2):
    """The procedural humanoid whose walk carries its hips forward (+z) at ``speed`` m/s: root motion."""
    import dataclasses

    from oslecs.humanoid import humanoid
    from oslecs.model import TRANSLATION

    m = humanoid()
    c = m.clips["walk"]
    hips = m.skeleton.names.index("Hips")
    k0, n = int(c.track_key_start[hips, TRANSLATION]), int(c.track_key_count[hips, TRANSLATION])
    r0 = int(c.track_value_start[hips, TRANSLATION])
    values = c.values.copy()
    values[r0: r0 + n, 2] += (c.times[k0: k0 + n] * speed).astype(np.float32)
    return dataclasses.replace(m, clips={**m.clips, "walk": dataclasses.replace(c, values=values)})
