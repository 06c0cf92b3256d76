"""Workloads of the benchmark harness: which models, clips and effects a crowd of N characters runs.

A workload is a list of :class:`Group` (a model, its one or two clips, a share of the crowd, and
whether it carries the pre- and post-effect). ``build_world`` spawns one crowd deterministically
from a seed. The ozz-like workload is synthetic (no files): a 67-joint humanoid skeleton, a
3,934-vertex mesh with 4 nonzero influences per vertex and two looping clips, the shape of
ozz-animation's crowd sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oslecs.errors import ApiError
from oslecs.formats import load
from oslecs.model import ROTATION, TRANSLATION, Clip, Model, Primitive, Skeleton, SkinnedMesh
from oslecs.random import Uniform
from oslecs.scene import default_asset_roots
from oslecs.transforms import quat_from_axis_angle
from oslecs.world import World

OZZ_JOINTS = 67
OZZ_VERTICES = 3934
OZZ_INFLUENCES = 4


@dataclass
class Group:
    """``share`` of the crowd plays ``model`` with ``clips`` (one, or two blended 0.6 / 0.4)."""

    model: object
    clips: tuple
    share: float = 1.0
    effects: bool = False  # one "lean" pre-effect and one "look_at" post-effect per character


@dataclass
class Workload:
    name: str
    description: str
    groups: list

    @property
    def models(self):
        return [g.model for g in self.groups]


def load_asset(rel: str):
    """The model at ``rel`` under the first asset root that holds it (as a scene resolves a model
    path), or None."""
    path = next((r / rel for r in default_asset_roots() if (r / rel).is_file()), None)
    return None if path is None else load(path)


def ozz_like_model(seed: int = 0, joints: int = OZZ_JOINTS, vertices: int = OZZ_VERTICES,
                   influences: int = OZZ_INFLUENCES):
    """A humanoid of ``joints`` joints, ``vertices`` vertices around its bones, ``influences``
    nonzero weights per vertex (its own joint, its parent, and random others), two clips."""

    rng = np.random.default_rng(seed)
    sk = humanoid_skeleton(joints)
    parents = np.asarray(sk.parents)
    rest = np.asarray(sk.rest_world)
    own = rng.integers(0, joints, vertices)
    pos = rest[own, :3, 3] + rng.normal(scale=0.04, size=(vertices, 3))
    nrm = rng.normal(size=(vertices, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    ij = np.empty((vertices, influences), np.int64)
    ij[:, 0] = own
    if influences > 1:
        ij[:, 1] = np.where(parents[own] >= 0, parents[own], (own + 1) % joints)
    for k in range(2, influences):
        ij[:, k] = rng.integers(0, joints, vertices)
    iw = rng.uniform(0.2, 1.0, size=(vertices, influences))
    iw[:, 0] += 1.0
    iw /= iw.sum(axis=1, keepdims=True)
    tri = rng.integers(0, vertices, size=(vertices * 2, 3))
    mesh = SkinnedMesh(positions=pos, normals=nrm, influence_joints=ij, influence_weights=iw,
                       palette_joints=np.arange(joints), palette_inverse_bind=np.linalg.inv(rest),
                       primitives=(Primitive("body", 0, vertices, tri),))
    clips = {}
    for name, keys, duration in (("walk", 31, 1.0), ("run", 25, 0.8)):
        times = np.linspace(0.0, duration, keys)
        tracks = {}
        for j in range(joints):
            axis = rng.normal(size=3)
            angle = rng.uniform(0.1, 0.5) * np.sin(2 * np.pi * times / duration + rng.uniform(0, 2 * np.pi))
            tracks[(j, ROTATION)] = (times, quat_from_axis_angle(axis / np.linalg.norm(axis), angle), "LINEAR")
        bob = np.zeros((keys, 3))
        bob[:, 1] = 1.0 + 0.03 * np.sin(4 * np.pi * times / duration)
        tracks[(0, TRANSLATION)] = (times, bob, "LINEAR")
        clips[name] = Clip.from_tracks(name, joints, tracks)
    return Model(f"ozz_like{joints}", sk, mesh, clips)


def _first_clips(model, count):
    names = list(model.clips)
    return tuple((names * count)[:count]) if names else ()


def workloads(names=None, *, model=None, clips=None, seed=0) -> list:
    """The named workloads that can run here (``cesium``, ``ozz``, ``fox``, ``mixed``; ``model``:
    the given model file with ``clips``). Asset workloads are left out when the asset is missing;
    a name asked for explicitly that cannot run raises ApiError."""
    explicit = names is not None
    names = list(names) if explicit else (["model"] if model is not None else ["cesium", "ozz", "fox", "mixed"])
    cache = {}

    def get(key):
        if key not in cache:
            cache[key] = {"cesium": lambda: load_asset("gltf/khronos/CesiumMan.glb"),
                          "fox": lambda: load_asset("gltf/khronos/Fox.glb"),
                          "ozz": lambda: ozz_like_model(seed)}[key]()
        return cache[key]

    out = []
    for name in names:
        if name == "model":
            if model is None:
                raise ApiError("bench: workload 'model' needs --model FILE")
            cl = tuple(clips) if clips else _first_clips(model, 2)
            if not all(c in model.clips for c in cl) or len(cl) not in (1, 2):
                raise ApiError(f"bench: need one or two clip names of {model.name!r}, got {list(cl)}; "
                               f"its clips: {list(model.clips)}")
            out.append(Workload("model", f"{model.name}, clips {' + '.join(cl)}", [Group(model, cl)]))
        elif name == "cesium":
            m = get("cesium")
            if m is not None:
                out.append(Workload("cesium", "CesiumMan (19-joint palette, 3,273 vertices), one clip",
                                    [Group(m, _first_clips(m, 1))]))
        elif name == "ozz":
            m = get("ozz")
            out.append(Workload("ozz", f"synthetic {OZZ_JOINTS} joints, {OZZ_VERTICES} vertices x "
                                       f"{OZZ_INFLUENCES} influences, two clips blended, lean + look_at",
                                [Group(m, ("walk", "run"), effects=True)]))
        elif name == "fox":
            m = get("fox")
            if m is not None:
                out.append(Workload("fox", "Fox (26 joints, 1,728 vertices), Walk + Run blended",
                                    [Group(m, ("Walk", "Run"))]))
        elif name == "mixed":
            ces, fox, ozz = get("cesium"), get("fox"), get("ozz")
            if ces is not None and fox is not None:
                groups = [Group(ces, _first_clips(ces, 1), 1 / 3), Group(fox, ("Walk", "Run"), 1 / 3),
                          Group(ozz, ("walk", "run"), 1 / 3, effects=True)]
                desc = "CesiumMan + Fox + ozz-like, a third each, one world"
            else:
                small = ozz_like_model(seed + 1, joints=31, vertices=1500, influences=2)
                groups = [Group(ozz, ("walk", "run"), 0.5, effects=True), Group(small, ("walk", "run"), 0.5)]
                desc = "ozz-like 67 joints + 31 joints, half each, one world"
            out.append(Workload("mixed", desc, groups))
        else:
            raise ApiError(f"bench: unknown workload {name!r}; known: cesium, ozz, fox, mixed, model")
        if explicit and (not out or out[-1].name != name):
            raise ApiError(f"bench: workload {name!r} needs ../shared/assets (or OSLECS_ASSETS); not found")
    return out


def split(n: int, groups) -> list:
    """Characters of each group for a crowd of ``n`` (the shares, rounded, summing to ``n``)."""
    shares = np.array([g.share for g in groups], float)
    counts = np.floor(n * shares / shares.sum()).astype(int)
    counts[: n - counts.sum()] += 1
    return [int(c) for c in counts]


def build_world(workload: Workload, n: int, seed: int = 0):
    """``(world, tables)``: ``n`` characters of the workload, random but deterministic in ``seed``."""

    rng = np.random.default_rng(seed)
    world = World(layers=2)
    tables = []
    for g, count in zip(workload.groups, split(n, workload.groups)):
        table = world.table(g.model)
        tables.append(table)
        if count == 0:
            continue
        two = len(g.clips) == 2
        ids = world.spawn(g.model, count, clip=g.clips[0], time=rng.uniform(0, 10, count),
                          speed=rng.uniform(0.8, 1.2, count), weight=0.6 if two else 1.0)
        if two:
            world.set_layer(ids, 1, clip=g.clips[1], time=rng.uniform(0, 10, count),
                            speed=rng.uniform(0.8, 1.2, count), weight=0.4)
        if g.effects:
            world.add_effect(ids, "lean", seed=seed + 1, angle=Uniform(4, 12))
            world.add_effect(ids, "look_at", seed=seed + 2, limit=45.0,
                             target=(Uniform(-3, 3), 1.6, Uniform(2, 6)))
    return world, tables


_CORE = (  # name, parent, offset (metres, +Y up, +Z forward): 19 joints
    ("Hips", None, (0, 1.0, 0)), ("Spine", "Hips", (0, 0.12, 0)), ("Chest", "Spine", (0, 0.25, 0)),
    ("Neck", "Chest", (0, 0.22, 0)), ("Head", "Neck", (0, 0.1, 0)),
    ("LeftShoulder", "Chest", (0.05, 0.18, 0)), ("LeftArm", "LeftShoulder", (0.12, 0, 0)),
    ("LeftForeArm", "LeftArm", (0.28, 0, 0)), ("LeftHand", "LeftForeArm", (0.25, 0, 0)),
    ("RightShoulder", "Chest", (-0.05, 0.18, 0)), ("RightArm", "RightShoulder", (-0.12, 0, 0)),
    ("RightForeArm", "RightArm", (-0.28, 0, 0)), ("RightHand", "RightForeArm", (-0.25, 0, 0)),
    ("LeftUpLeg", "Hips", (0.1, -0.05, 0)), ("LeftLeg", "LeftUpLeg", (0, -0.45, 0)),
    ("LeftFoot", "LeftLeg", (0, -0.42, 0)), ("RightUpLeg", "Hips", (-0.1, -0.05, 0)),
    ("RightLeg", "RightUpLeg", (0, -0.45, 0)), ("RightFoot", "RightLeg", (0, -0.42, 0)),
)


def humanoid_skeleton(joints: int):
    """A humanoid-shaped skeleton of ``joints >= 19`` joints: the 19-joint body, then three-segment
    fingers on alternate hands (up to ten), then single face joints on the head."""
    if joints < len(_CORE):
        raise ApiError(f"bench: a humanoid skeleton needs at least {len(_CORE)} joints, got {joints}")
    names = [c[0] for c in _CORE]
    parents = [-1 if c[1] is None else names.index(c[1]) for c in _CORE]
    offsets = [c[2] for c in _CORE]
    finger = 0
    while len(names) < joints and finger < 10:
        side = "Left" if finger % 2 == 0 else "Right"
        sign = 1 if side == "Left" else -1
        parent = names.index(f"{side}Hand")
        for seg in range(3):
            if len(names) == joints:
                break
            names.append(f"{side}Finger{finger // 2}_{seg}")
            parents.append(parent)
            offsets.append((sign * (0.08 if seg == 0 else 0.03), 0, 0.02 * (finger // 2 - 2) if seg == 0 else 0))
            parent = len(names) - 1
        finger += 1
    head = names.index("Head")
    while len(names) < joints:
        k = len(names)
        names.append(f"Face{k}")
        parents.append(head)
        offsets.append((0.01 * (k % 7 - 3), 0.05 + 0.01 * (k % 5), 0.08))
    j = len(names)
    return Skeleton(names, parents, offsets, np.tile([0.0, 0, 0, 1], (j, 1)), np.ones((j, 3)))


def swaying_clip(num_joints: int, rng):
    """A one-second clip "sway" turning every joint back and forth about a random axis."""
    tracks = {}
    times = np.linspace(0.0, 1.0, 5)
    for j in range(num_joints):
        axis = rng.normal(size=3)
        q = quat_from_axis_angle(axis / np.linalg.norm(axis), 0.3 * np.sin(2 * np.pi * times + rng.uniform(0, 6)))
        tracks[(j, ROTATION)] = (times, q, "LINEAR")
    return Clip.from_tracks("sway", num_joints, tracks)
