"""oslecs.ik through the effects framework on crowds, on the built-in humanoid and on shared rigs:
two_bone_ik against a plain numpy solve of the same geometry (law of cosines in the bend plane),
aim_chain by the angles it must give (pointing, limit, weight, shares); default joints from the
humanoid profile."""

import itertools

import numpy as np
import pytest

import oslecs
from oslecs import ApiError, World
from oslecs.model import Model, Skeleton
from oslecs.profile import model_profile
from oslecs.transforms import compose_trs
from tests.shared import asset
from tests.synth import random_mesh, random_quats

N = 24


def _crowd(model, n=N, seed=3, effects=()):
    """n characters of ``model`` at random places, times and headings, posed once."""
    rng = np.random.default_rng(seed)
    place = compose_trs(rng.normal(size=(n, 3)) * 3, random_quats(rng, n), np.ones((n, 3)))
    world = World()
    clip = next(iter(model.clips), None)
    ids = world.spawn(model, n, clip=clip, time=rng.uniform(0, 2, n), speed=0.0, placement=place)
    for kind, joints, kw in effects:
        world.add_effect(ids, kind, joints, **kw)
    world.step(0.0)
    return world.joint_world_matrices(model).astype(np.float64)


def _chain(model, side="left", limb="leg"):
    roles = model_profile(model).roles
    names = ("upper_leg", "lower_leg", "foot") if limb == "leg" else ("upper_arm", "forearm", "hand")
    return [model.skeleton.names[roles[f"{side}_{r}"]] for r in names]


def _reference_two_bone(a, m, c, target, pole=None):
    """Numpy two-bone solve: ``(knee, end)`` for one character. The end goes to the target (or
    as far as the chain reaches towards it); the knee stays in the plane of the hip, the target
    and the current knee (or the pole), on the same side, ``|knee - a| = la``, ``|end - knee| = lb``."""
    la, lb = np.linalg.norm(m - a), np.linalg.norm(c - m)
    d = target - a
    dist = np.linalg.norm(d)
    u = d / dist
    reach = np.clip(dist, abs(la - lb), la + lb)
    side = (pole if pole is not None else m) - a
    side = side - u * (side @ u)
    side /= np.linalg.norm(side)
    cos_a = (la ** 2 + reach ** 2 - lb ** 2) / (2 * la * reach)
    knee = a + la * (cos_a * u + np.sqrt(max(0.0, 1 - cos_a ** 2)) * side)
    return knee, a + reach * u


@pytest.fixture(scope="module")
def humanoid():
    return oslecs.humanoid()


def _shared(path):
    return oslecs.load(asset(path))


MODELS = ["humanoid", "gltf/khronos/CesiumMan.glb", "gltf/mixamo/Soldier.glb", "md5/bob/Bob.md5mesh"]


def _model(name, humanoid):
    return humanoid if name == "humanoid" else _shared(name)


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("limb", ["leg", "arm"])
def test_two_bone_reaches_a_target_within_reach_like_the_numpy_solve(name, limb, humanoid):
    model = _model(name, humanoid)
    joints = _chain(model, "right", limb)
    u, m, e = (model.skeleton.index(j) for j in joints)
    before = _crowd(model)
    a, k, c = before[:, u, :3, 3], before[:, m, :3, 3], before[:, e, :3, 3]
    la, lb = np.linalg.norm(k - a, axis=1), np.linalg.norm(c - k, axis=1)
    rng = np.random.default_rng(7)
    # targets at 40-90% of the chain's reach in random directions (not in the soft zone)
    dirs = rng.normal(size=(N, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    lo = np.abs(la - lb) + 0.05 * (la + lb)
    dist = lo + rng.uniform(0.3, 0.9, N) * (la + lb - lo) * 0.9
    targets = a + dirs * dist[:, None]
    after = _crowd(model, effects=[("two_bone_ik", joints, {"target": targets, "soft": 0.0})])
    scale = float(np.mean(la + lb))
    for i in range(N):
        knee, end = _reference_two_bone(a[i], k[i], c[i], targets[i])
        assert np.linalg.norm(after[i, e, :3, 3] - end) < 1e-4 * scale
        assert np.linalg.norm(after[i, m, :3, 3] - knee) < 1e-4 * scale
    # the upper joint stays, bone lengths are kept, the end keeps its world rotation
    assert np.allclose(after[:, u, :3, 3], a, atol=1e-5 * scale)
    assert np.allclose(np.linalg.norm(after[:, m, :3, 3] - after[:, u, :3, 3], axis=1), la, atol=1e-4 * scale)
    assert np.allclose(np.linalg.norm(after[:, e, :3, 3] - after[:, m, :3, 3], axis=1), lb, atol=1e-4 * scale)
    assert np.allclose(after[:, e, :3, :3], before[:, e, :3, :3], atol=1e-4)
    # joints outside the chain's subtree did not move
    below = set(model.skeleton.descendants(u).tolist()) | {u}
    others = [j for j in range(model.skeleton.num_joints) if j not in below]
    assert np.allclose(after[:, others], before[:, others], atol=1e-5 * max(scale, 1.0))


@pytest.mark.parametrize("name", MODELS[:2])
def test_a_target_out_of_reach_straightens_the_chain_softly_and_no_further(name, humanoid):
    model = _model(name, humanoid)
    joints = _chain(model)
    u, m, e = (model.skeleton.index(j) for j in joints)
    before = _crowd(model, n=1)
    a, k, c = before[0, u, :3, 3], before[0, m, :3, 3], before[0, e, :3, 3]
    full = np.linalg.norm(k - a) + np.linalg.norm(c - k)
    down = np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2])
    reached = []
    for f in np.linspace(0.9, 2.0, 23):
        after = _crowd(model, n=1, effects=[("two_bone_ik", joints, {"target": a + f * full * down, "soft": 0.05})])
        end = after[0, e, :3, 3]
        reached.append(np.linalg.norm(end - a) / full)
        assert np.linalg.norm(np.cross(end - a, down)) < 1e-4 * full  # on the line towards the target
    reached = np.array(reached)
    assert reached.max() <= 1.0 + 1e-6  # never hyper-extended
    assert np.all(np.diff(reached) >= -2e-6)  # approaches full reach monotonically (float32 poses)
    assert reached[-1] > 0.99 and reached[0] < 0.95  # softly, not snapping to straight at 95%


def test_weight_blends_from_the_animated_end_and_a_pole_turns_the_bend_plane(humanoid):
    joints = _chain(humanoid)
    u, m, e = (humanoid.skeleton.index(j) for j in joints)
    before = _crowd(humanoid)
    a, k, c = before[:, u, :3, 3], before[:, m, :3, 3], before[:, e, :3, 3]
    targets = a + (c - a) * 0.8 + np.array([0.05, 0.0, 0.1])
    zero = _crowd(humanoid, effects=[("two_bone_ik", joints, {"target": targets, "weight": 0.0})])
    assert np.allclose(zero, before, atol=1e-6)
    half = _crowd(humanoid, effects=[("two_bone_ik", joints, {"target": targets, "weight": 0.5, "soft": 0.0})])
    assert np.allclose(half[:, e, :3, 3], c + 0.5 * (targets - c), atol=1e-4)
    pole = a + np.array([0.0, 0.0, 2.0])  # in front of the hips, whatever the placement
    posed = _crowd(humanoid, effects=[("two_bone_ik", joints, {"target": targets, "pole": pole, "pole_weight": 1.0,
                                                               "soft": 0.0})])
    for i in range(N):
        knee, end = _reference_two_bone(a[i], k[i], c[i], targets[i], pole=pole[i])
        assert np.linalg.norm(posed[i, m, :3, 3] - knee) < 1e-4
        assert np.linalg.norm(posed[i, e, :3, 3] - end) < 1e-4


def test_a_straight_chain_bends_along_the_bend_option():
    sk = Skeleton(["hip", "knee", "ankle"], np.array([-1, 0, 1]),
                               np.array([[0, 1.0, 0], [0, -0.5, 0], [0, -0.5, 0]], np.float32),
                               np.tile(np.array([0, 0, 0, 1.0], np.float32), (3, 1)), np.ones((3, 3), np.float32))
    model = Model("straight", sk, random_mesh(np.random.default_rng(0), sk, 8, 1), {})
    for bend in ((0, 0, 1.0), (1.0, 0, 0)):
        world = World()
        ids = world.spawn(model, 1)
        world.add_effect(ids, "two_bone_ik", ["hip", "knee", "ankle"], target=(0, 0.3, 0), bend=bend)
        world.step(0.0)
        p = world.joint_world_matrices(model)[0, :, :3, 3].astype(float)
        assert np.allclose(p[2], [0, 0.3, 0], atol=1e-5)
        off = p[1] - np.array([0, 1.0, 0])
        off[1] = 0
        assert off @ np.asarray(bend) > 0.1  # the knee went the way asked


def _forward(pose, j, f_local):
    return pose[:, j, :3, :3] @ f_local


@pytest.mark.parametrize("name", ["humanoid", "gltf/khronos/CesiumMan.glb", "gltf/mixamo/Michelle.glb"])
def test_aim_chain_points_the_head_at_the_target_sharing_the_turn(name, humanoid):
    model = _model(name, humanoid)
    prof = model_profile(model)
    idx = prof.joints(("spine", "chest", "neck", "head"))
    chain = [model.skeleton.names[j] for j in idx]
    assert len(chain) >= 4  # the spine and neck chains included
    head = idx[-1]
    fwd_model = prof.forward
    f_local = np.linalg.solve(model.skeleton.rest_world[head, :3, :3], fwd_model)
    before = _crowd(model)
    hp = before[:, head, :3, 3]
    rng = np.random.default_rng(11)
    f0 = _forward(before, head, f_local)
    f0 /= np.linalg.norm(f0, axis=1, keepdims=True)
    # targets up to 50 degrees away from where each head looks
    side = np.cross(f0, rng.normal(size=(N, 3)))
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    ang = np.radians(rng.uniform(10, 50, N))
    targets = hp + 3.0 * (np.cos(ang)[:, None] * f0 + np.sin(ang)[:, None] * side)
    after = _crowd(model, effects=[("aim_chain", chain, {"target": targets, "limit": 180.0, "forward": fwd_model})])
    f1 = _forward(after, head, f_local)
    to = targets - after[:, head, :3, 3]
    cos = np.einsum("ij,ij->i", f1, to) / (np.linalg.norm(f1, axis=1) * np.linalg.norm(to, axis=1))
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1.0
    # each joint of the chain turned, the lowest least; bones kept their lengths
    turns = []
    for j in idx:
        d = after[:, j, :3, :3] @ np.swapaxes(before[:, j, :3, :3], -1, -2)
        turns.append(np.degrees(np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1))))
    assert np.all(turns[0] > 0.5) and np.all(turns[0] < turns[-1])
    for p, q in itertools.pairwise(idx):
        assert np.allclose(np.linalg.norm(after[:, q, :3, 3] - after[:, p, :3, 3], axis=1),
                           np.linalg.norm(before[:, q, :3, 3] - before[:, p, :3, 3], axis=1), atol=1e-4)
    # a limit caps the turn; weight 0 changes nothing
    capped = _crowd(model, effects=[("aim_chain", chain, {"target": targets, "limit": 5.0, "forward": fwd_model})])
    f2 = _forward(capped, head, f_local)
    cos = np.einsum("ij,ij->i", f2, f0) / np.linalg.norm(f2, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 5.0 + 0.2
    idle = _crowd(model, effects=[("aim_chain", chain, {"target": targets, "weight": 0.0})])
    assert np.allclose(idle, before, atol=1e-6)
    # weight: that share of the angle to the target (from where the head looked)
    start = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", f0, (targets - hp) / np.linalg.norm(
        targets - hp, axis=1, keepdims=True)), -1, 1)))
    for w in (0.25, 0.5):
        part = _crowd(model, effects=[("aim_chain", chain, {"target": targets, "limit": 180.0, "weight": w,
                                                            "forward": fwd_model})])
        f3 = _forward(part, head, f_local)
        cos = np.einsum("ij,ij->i", f3, f0) / np.linalg.norm(f3, axis=1)
        turned = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        assert np.allclose(turned, w * start, atol=0.05 * start.max()), (w, turned / start)


def test_default_joints_come_from_the_profile():
    cesium = _shared("gltf/khronos/CesiumMan.glb")
    world = World()
    ids = world.spawn(cesium, 2, clip=next(iter(cesium.clips)))
    look = world.add_effect(ids, "look_at", target=(0, 1, 5))
    assert [cesium.skeleton.names[j] for j in look.joints] == ["Skeleton_neck_joint_2"]  # its head
    leg = world.add_effect(ids, "two_bone_ik", target=(0, 0, 0))
    assert [cesium.skeleton.names[j] for j in leg.joints] == _chain(cesium)
    aim = world.add_effect(ids, "aim_chain", target=(0, 1, 5))
    assert cesium.skeleton.names[aim.joints[-1]] == "Skeleton_neck_joint_2"
    world.step(0.1)


def test_bad_chains_say_what_is_wrong(humanoid):
    world = World()
    ids = world.spawn(humanoid, 1)
    with pytest.raises(ApiError, match="takes 3 joints"):
        world.add_effect(ids, "two_bone_ik", ["LeftUpLeg", "LeftLeg"])
    with pytest.raises(ApiError, match="not below the upper joint"):
        world.add_effect(ids, "two_bone_ik", ["LeftUpLeg", "RightLeg", "RightFoot"])
    with pytest.raises(ApiError, match="not below the upper joint"):  # upside down
        world.add_effect(ids, "two_bone_ik", ["LeftLeg", "LeftUpLeg", "LeftFoot"])
    with pytest.raises(ApiError, match="forward must not be the zero vector"):
        world.add_effect(ids, "aim_chain", ["Spine", "Neck", "Head"], forward=(0, 0, 0))
