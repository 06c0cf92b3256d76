"""oslecs.effects and systems.effects: each built-in effect against a numpy reference of its formula,
post-effect partial propagation, seeded crowds, despawn, user kinds and bad input."""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

import oslecs
import pytest
from numba import njit

from oslecs import ApiError, World
from oslecs.effects import EffectKind, Option, Param, rotate_local, subtree
from oslecs.effects_library import BUILTIN_EFFECTS
from oslecs.model import Model, Skeleton
from oslecs.random import Choice, Normal, Uniform, uniform01
from oslecs.transforms import compose_trs, quat_from_axis_angle, quat_multiply, quat_to_matrix
from tests.npref import forward_kinematics
from tests.synth import random_clip, random_mesh, random_quats, random_skeleton

ROOT = Path(__file__).resolve().parents[1]

# A humanoid-named skeleton whose subtrees are not contiguous (RightArm hangs off Chest at the end).
NAMES = ["Hips", "Spine", "Spine1", "Chest", "Neck", "Head", "HeadTop_End", "LeftUpLeg", "LeftLeg", "LeftFoot",
         "RightUpLeg", "RightLeg", "LeftArm", "LeftForeArm", "RightArm"]
PARENTS = [-1, 0, 1, 2, 3, 4, 5, 0, 7, 8, 0, 10, 3, 12, 3]


def humanoid(seed=0, unit_scale=False, clip_scale=True) -> Model:
    rng = np.random.default_rng(seed)
    j = len(NAMES)
    scale = np.ones((j, 3)) if unit_scale else rng.uniform(0.8, 1.25, (j, 3))
    sk = Skeleton(NAMES, PARENTS, rng.normal(size=(j, 3)), random_quats(rng, j), scale)
    clip = random_clip(rng, "walk", j, keys=(2, 5), interps=("LINEAR",), duration=2.0, scale=clip_scale)
    return Model(f"humanoid{seed}", sk, random_mesh(rng, sk, 30, 2), {"walk": clip})


def random_unit_scale_model(seed, joints=24) -> Model:
    rng = np.random.default_rng(seed)
    base = random_skeleton(rng, joints)
    sk = Skeleton(base.names, base.parents, base.rest_translation, base.rest_rotation, np.ones((joints, 3)))
    clip = random_clip(rng, "c0", joints, keys=(2, 5), interps=("LINEAR",), duration=1.5, scale=False)
    return Model(f"unit{seed}", sk, random_mesh(rng, sk, 20, 2), {"c0": clip})


def crowd(model, n, effects=(), steps=3, dt=0.37, seed=5):
    """A world of n characters playing the model's first clip; ``effects``: (kind, joints, kwargs)."""
    rng = np.random.default_rng(seed)
    place = compose_trs(rng.normal(size=(n, 3)), random_quats(rng, n), np.ones((n, 3)))
    world = World()
    ids = world.spawn(model, n, clip=next(iter(model.clips)), time=rng.uniform(0, 3, n),
                      speed=rng.uniform(0.5, 1.5, n), placement=place)
    groups = [world.add_effect(ids, kind, joints, **kw) for kind, joints, kw in effects]
    for _ in range(steps):
        world.step(dt)
    return world, ids, groups


def pose(world, model):
    c = world.table(model).columns
    n = world.count(model)
    return (c["local_translation"][:n].astype(float), c["local_rotation"][:n].astype(float),
            c["local_scale"][:n].astype(float), c["world_matrices"][:n].astype(float),
            c["placement"][:n].astype(float))


def reference_world(parents, t, q, s, placement):
    return np.stack([placement[i] @ forward_kinematics(parents, t[i], q[i], s[i]) for i in range(len(t))])


def rest_frame_axes(sk, joints, axis):
    """Independent reference of the axis conversion: the model axis in each joint's rest frame (no own scale)."""
    rest = forward_kinematics(sk.parents, sk.rest_translation, sk.rest_rotation, sk.rest_scale)
    out = []
    for j in joints:
        frame = rest[j, :3, :3] / sk.rest_scale[j].astype(float)[None, :]
        a = np.linalg.inv(frame) @ np.asarray(axis, float)
        out.append(a / np.linalg.norm(a))
    return np.array(out)


def check_pre(model, kind, joints, kw, expected_rotation=None, expected_translation=None):
    """Run with and without the effect; compare to the numpy formula applied to the plain pose."""
    n = 12
    plain, _, _ = crowd(model, n)
    world, _, (group,) = crowd(model, n, [(kind, joints, kw)])
    t0, q0, s0, _, place = pose(plain, model)
    t1, q1, s1, m1, _ = pose(world, model)
    tq = q0.copy() if expected_rotation is None else expected_rotation(group, plain, q0)
    tt = t0.copy() if expected_translation is None else expected_translation(group, t0)
    np.testing.assert_allclose(q1, tq, atol=2e-6)
    np.testing.assert_allclose(t1, tt, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(s1, s0)
    np.testing.assert_allclose(m1, reference_world(model.skeleton.parents, tt, tq, s0, place), rtol=1e-4, atol=1e-4)
    return group, plain, world


def post_multiply(q, joints, axes, angles):
    """q[:, j] <- q[:, j] * axis_angle(axes[k], angles[:, k])."""
    out = q.copy()
    for k, j in enumerate(joints):
        out[:, j] = quat_multiply(q[:, j], quat_from_axis_angle(axes[k], angles[:, k]))
    return out


def gait_phase(world, model):
    c = world.table(model).columns
    n = world.count(model)
    dur = world.table(model).runtime.durations[c["layer_clip"][:n, 0]]
    return c["layer_sample_time"][:n, 0] / dur


# -- the library, one by one --------------------------------------------------------------------

def test_lean_spreads_the_angle_over_the_spine_about_the_model_axis():
    model = humanoid(1)
    spine = [1, 2, 3]  # Spine, Spine1, Chest by name
    axis = (0.3, 0.0, 0.9)

    def want(group, plain, q0):
        assert group.joints.tolist() == spine
        angle = np.radians(group.param("angle").astype(float))
        axes = rest_frame_axes(model.skeleton, spine, axis)
        return post_multiply(q0, spine, axes, np.repeat(angle[:, None] / 3, 3, axis=1))

    group, _, _ = check_pre(model, "lean", None, {"angle": Uniform(5, 20), "axis": axis, "seed": 4}, want)
    assert np.array_equal(group.param("angle"), Uniform(5, 20).draw(4, "lean.angle", np.arange(12)).astype(np.float32))


def test_lean_in_the_rest_pose_turns_about_the_model_space_axis():
    rng = np.random.default_rng(2)
    sk = Skeleton(["Root", "Spine", "Tip"], [-1, 0, 1], rng.normal(size=(3, 3)), random_quats(rng, 3), np.ones((3, 3)))
    model = Model("three", sk, random_mesh(rng, sk, 6, 1), {})
    world = World()
    ids = world.spawn(model, 1)
    world.add_effect(ids, "lean", angle=30.0)
    world.step(0.1)
    rot = quat_to_matrix(quat_from_axis_angle(np.array([1.0, 0, 0]), math.radians(30)))
    got = world.joint_world_matrices(model)[0, 1, :3, :3]
    np.testing.assert_allclose(got, rot @ sk.rest_world[1, :3, :3], atol=1e-5)


def test_sway_oscillates_with_world_time():
    model = humanoid(2)
    joints = [1, 2, 3, 4]  # spine and neck

    def want(group, plain, q0):
        assert group.joints.tolist() == joints
        amp, freq, ph = (np.asarray(group.param(p), float) for p in ("amplitude", "frequency", "phase"))
        angle = np.radians(amp) / 4 * np.sin(2 * np.pi * freq * plain.time + ph)
        return post_multiply(q0, joints, rest_frame_axes(model.skeleton, joints, (0, 0, 1)),
                             np.repeat(angle[:, None], 4, axis=1))

    check_pre(model, "sway", None, {"amplitude": Normal(8, 2, clip=(2, 14)), "frequency": Uniform(0.2, 0.6),
                                    "phase": Uniform(0, 6.28)}, want)


def test_limp_follows_the_gait_phase_when_locked():
    model = humanoid(3)

    def want(group, plain, q0):
        assert group.joints.tolist() == [7]  # LeftUpLeg
        angle, lock, off = (np.asarray(group.param(p), float) for p in ("angle", "gait_lock", "phase_offset"))
        assert set(np.unique(lock)) == {0.0, 1.0}
        factor = np.where(lock == 1, 0.5 * (1 + np.sin(2 * np.pi * (gait_phase(plain, model) + off))), 1.0)
        return post_multiply(q0, [7], rest_frame_axes(model.skeleton, [7], (1, 0, 0)),
                             (np.radians(angle) * factor)[:, None])

    check_pre(model, "limp", None, {"angle": 15.0, "gait_lock": Choice([0, 1]), "phase_offset": Uniform(0, 1)}, want)


def test_jitter_is_a_fixed_random_rotation_per_character_and_joint():
    model = humanoid(4)

    def want(group, plain, q0):
        assert group.joints.tolist() == list(range(len(NAMES)))
        amp = np.radians(np.asarray(group.param("amplitude"), float))
        out = q0.copy()
        keys = np.arange(12)
        for j in range(len(NAMES)):
            u = [uniform01(9, "jitter/random", keys, 3 * j + c).astype(np.float32).astype(float) for c in range(3)]
            z = 1 - 2 * u[0]
            r = np.sqrt(1 - z * z)
            axis = np.stack([r * np.cos(2 * np.pi * u[1]), r * np.sin(2 * np.pi * u[1]), z], axis=1)
            out[:, j] = quat_multiply(q0[:, j], quat_from_axis_angle(axis, amp * u[2]))
        return out

    group, plain, world = check_pre(model, "jitter", None, {"amplitude": Uniform(1, 6), "seed": 9}, want)
    q_before = pose(plain, model)[1]
    # the jitter is static: q_jittered = q_animated * r with the same r after more frames
    def offset():
        return quat_multiply(pose(plain, model)[1] * [-1, -1, -1, 1], pose(world, model)[1])

    r1 = offset()
    for w in (plain, world):
        w.step(0.5)
    r2 = offset()
    assert not np.allclose(pose(plain, model)[1], q_before, atol=1e-3)  # the animation moved
    np.testing.assert_allclose(r2 * np.sign(r2[..., 3:]), r1 * np.sign(r1[..., 3:]), atol=2e-6)
    angle = 2 * np.degrees(np.arccos(np.clip(np.abs(r1[..., 3]), 0, 1)))
    assert np.all(angle <= group.param("amplitude")[:, None] + 1e-2)


def test_proportions_scale_the_bone_offsets_of_a_body_part():
    model = humanoid(5)
    leg = subtree(model.skeleton, "LeftUpLeg", include_root=False)
    assert leg == ["LeftLeg", "LeftFoot"] and subtree(model.skeleton, "Chest")[:2] == ["Chest", "Neck"]
    assert subtree(model.skeleton, "Chest") == ["Chest", "Neck", "Head", "HeadTop_End", "LeftArm", "LeftForeArm",
                                                "RightArm"]

    def want(group, t0):
        out = t0.copy()
        out[:, [8, 9]] *= np.asarray(group.param("scale"), float)[:, None, None]
        return out

    group, plain, world = check_pre(model, "proportions", leg, {"scale": Uniform(0.8, 1.2)},
                                    expected_translation=want)
    m0, m1 = pose(plain, model)[3], pose(world, model)[3]
    for j in (8, 9):  # world bone lengths scale by the factor
        ratio = np.linalg.norm(m1[:, j, :3, 3] - m1[:, j - 1, :3, 3], axis=1) / np.linalg.norm(
            m0[:, j, :3, 3] - m0[:, j - 1, :3, 3], axis=1)
        np.testing.assert_allclose(ratio, group.param("scale"), rtol=1e-4)


def rodrigues(axis, angle):
    return quat_to_matrix(quat_from_axis_angle(axis, angle))


def test_look_at_turns_the_head_towards_the_target_within_the_limit():
    model = humanoid(6)
    n = 12
    sk = model.skeleton
    kw = {"target": [Uniform(-5, 5), 1.0, Uniform(3, 8)], "limit": Uniform(10, 90), "weight": Uniform(0.3, 1.0),
          "forward": (0, 0.2, 1)}
    plain, _, _ = crowd(model, n)
    world, _, (group,) = crowd(model, n, [("look_at", None, kw)])
    assert group.joints.tolist() == [5]  # Head, not HeadTop_End
    t, q, s, m0, _ = pose(plain, model)
    m1 = pose(world, model)[3]
    target = np.asarray(group.param("target"), float)
    limit = np.radians(np.asarray(group.param("limit"), float))
    weight = np.asarray(group.param("weight"), float)
    f_local = np.linalg.solve(sk.rest_world[5, :3, :3], np.array([0, 0.2, 1.0]))
    want = m0.copy()
    for i in range(n):
        f = m0[i, 5, :3, :3] @ f_local
        f /= np.linalg.norm(f)
        d = target[i] - m0[i, 5, :3, 3]
        d /= np.linalg.norm(d)
        angle = np.arccos(np.clip(f @ d, -1, 1))
        axis = np.cross(f, d) / np.linalg.norm(np.cross(f, d))
        turn = min(angle, limit[i]) * weight[i]
        want[i, 5, :3, :3] = rodrigues(axis, turn) @ m0[i, 5, :3, :3]
        for dsc in sk.descendants(5):
            want[i, dsc] = want[i, PARENTS[dsc]] @ compose_trs(t[i, dsc], q[i, dsc], s[i, dsc])
        # the new forward is turned by exactly that angle, towards the target
        g = m1[i, 5, :3, :3] @ f_local
        g /= np.linalg.norm(g)
        assert abs(np.arccos(np.clip(f @ g, -1, 1)) - turn) < 1e-3
        assert np.arccos(np.clip(g @ d, -1, 1)) <= angle + 1e-4
    np.testing.assert_allclose(m1, want, rtol=1e-4, atol=1e-4)
    untouched = [j for j in range(len(NAMES)) if j not in (5, 6)]
    assert np.array_equal(m1[:, untouched], m0[:, untouched])


def test_look_at_without_limit_points_exactly_at_the_target():
    model = humanoid(7)
    world, _, (group,) = crowd(model, 4, [("look_at", ["Head"], {"target": (3.0, 2.0, 9.0), "limit": 180.0})])
    m = pose(world, model)[3]
    f_local = np.linalg.solve(model.skeleton.rest_world[5, :3, :3], [0, 0, 1.0])
    for i in range(4):
        f = m[i, 5, :3, :3] @ f_local
        d = np.array([3.0, 2.0, 9.0]) - m[i, 5, :3, 3]
        assert np.dot(f, d) / np.linalg.norm(f) / np.linalg.norm(d) > 1 - 1e-6


# -- post-effects: partial propagation ---------------------------------------------------------

ROT = np.array([0.2, -0.3, 0.4, 0.85]) / np.linalg.norm([0.2, -0.3, 0.4, 0.85])


@njit
def fixed_post(time, phase, params, k, joint_data, world):
    """world <- world @ [R 0; 0 1] with R the unit quaternion in joint_data (test kind)."""
    x, y, z, w = joint_data[0], joint_data[1], joint_data[2], joint_data[3]
    r = ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
         (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
         (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))
    for row in range(3):
        a, b, c = world[row, 0], world[row, 1], world[row, 2]
        for col in range(3):
            world[row, col] = a * r[0][col] + b * r[1][col] + c * r[2][col]


@njit
def fixed_pre(time, phase, params, k, joint_data, translation, rotation, scale):
    """rotation <- rotation * q (test kind, the local equivalent of fixed_post)."""
    x, y, z, w = joint_data[0], joint_data[1], joint_data[2], joint_data[3]
    angle = 2.0 * math.acos(min(max(w, -1.0), 1.0))
    sn = math.sqrt(max(1.0 - w * w, 0.0))
    rotate_local(rotation, x / sn, y / sn, z / sn, angle)


def fixed_rotation(skeleton, joints, options):
    return np.tile(ROT, (len(joints), 1))


POST = EffectKind("fixed_post", "post", fixed_post, joint_data=fixed_rotation)
PRE = EffectKind("fixed_pre", "pre", fixed_pre, joint_data=fixed_rotation)


@pytest.mark.parametrize("which", ["humanoid", "random"])
def test_post_effect_changes_exactly_the_joint_and_its_descendants(which):
    if which == "humanoid":
        model, joints = humanoid(8, unit_scale=True, clip_scale=False), ["Chest"]  # non-contiguous subtree
    else:
        model = random_unit_scale_model(9)
        counts = [len(model.skeleton.descendants(j)) for j in range(24)]
        joints = [int(np.argmax([c if 0 < c < 20 else -1 for c in counts]))]
    j = model.skeleton.index(joints[0]) if isinstance(joints[0], str) else joints[0]
    inside = [j] + list(model.skeleton.descendants(j))
    outside = [d for d in range(model.skeleton.num_joints) if d not in inside]
    assert len(inside) > 2 and outside
    n = 20
    plain, _, _ = crowd(model, n)
    post, _, _ = crowd(model, n, [(POST, joints, {})])
    pre, _, _ = crowd(model, n, [(PRE, joints, {})])
    m0, m_post, m_pre = pose(plain, model)[3], pose(post, model)[3], pose(pre, model)[3]
    assert np.array_equal(m_post[:, outside], m0[:, outside])  # bit-identical
    assert np.all(np.abs(m_post[:, inside] - m0[:, inside]).max(axis=(2, 3)) > 1e-4)  # all of them changed
    scale = np.abs(m_pre).max()
    np.testing.assert_allclose(m_post, m_pre, rtol=1e-5, atol=1e-5 * scale)


def test_a_post_effect_on_several_joints_applies_them_in_order():
    model = humanoid(10, unit_scale=True, clip_scale=False)
    joints = ["Spine", "Neck", "LeftArm"]  # Neck and LeftArm are below Spine
    post, _, _ = crowd(model, 6, [(POST, joints, {})])
    pre, _, _ = crowd(model, 6, [(PRE, joints, {})])
    m_post, m_pre = pose(post, model)[3], pose(pre, model)[3]
    np.testing.assert_allclose(m_post, m_pre, rtol=1e-5, atol=1e-5 * np.abs(m_pre).max())


# -- seeded crowds -----------------------------------------------------------------------------

CROWD_EFFECTS = [("lean", None, {"angle": Normal(10, 4, clip=(0, 20)), "seed": 1}),
                 ("sway", None, {"amplitude": Uniform(2, 8), "frequency": Uniform(0.1, 0.5), "seed": 2}),
                 ("jitter", None, {"amplitude": 4.0, "seed": 3}),
                 ("proportions", None, {"scale": Normal(1, 0.05, clip=(0.9, 1.1)), "seed": 4}),
                 ("look_at", None, {"target": (0, 1, 5), "limit": Uniform(20, 60), "seed": 5})]


def test_same_seed_gives_bit_identical_poses_and_other_seeds_differ():
    model = humanoid(11)
    a, _, ga = crowd(model, 50, CROWD_EFFECTS)
    b, _, gb = crowd(model, 50, CROWD_EFFECTS)
    assert np.array_equal(pose(a, model)[3], pose(b, model)[3])
    assert all(np.array_equal(x.params, y.params) for x, y in zip(ga, gb))
    other = [(k, j, dict(kw, seed=kw["seed"] + 100)) for k, j, kw in CROWD_EFFECTS]
    c, _, gc = crowd(model, 50, other)
    assert not np.allclose(pose(a, model)[3], pose(c, model)[3], atol=1e-3)
    assert all(not np.array_equal(x.params, y.params) for x, y in zip(ga, gc))


def test_a_crowd_of_different_walks_from_one_clip():
    model = humanoid(12)
    world, _, _ = crowd(model, 200, CROWD_EFFECTS, steps=1)
    m = pose(world, model)[3]
    flat = m.reshape(200, -1)
    assert len(np.unique(flat.round(4), axis=0)) == 200


def test_adding_characters_leaves_the_first_ones_unchanged():
    model = humanoid(13)
    small, _, gs = crowd(model, 10, CROWD_EFFECTS)
    big, _, gb = crowd(model, 10, CROWD_EFFECTS)  # same first 10, then 15 more with extended keys
    rng = np.random.default_rng(99)
    more = big.spawn(model, 15, clip="walk", time=rng.uniform(0, 2, 15))
    for kind, joints, kw in CROWD_EFFECTS:
        big.add_effect(more, kind, joints, keys=np.arange(10, 25), **kw)
    for w in (small, big):
        w.step(0.2)
    assert np.array_equal(pose(small, model)[3], pose(big, model)[3][:10])
    groups = big.table(model).effects
    for g_small, g_more, (kind, _, kw) in zip(gs, groups[len(gs):], CROWD_EFFECTS):
        fresh = World()
        ids = fresh.spawn(model, 25)
        g_all = fresh.add_effect(ids, kind, **kw)
        assert np.array_equal(g_all.params[:10], g_small.params)
        assert np.array_equal(g_all.params[10:], g_more.params)


def test_two_parameters_of_one_effect_are_not_correlated():
    model = humanoid(14)
    world = World()
    ids = world.spawn(model, 2000)
    g = world.add_effect(ids, "sway", amplitude=Uniform(0, 1), frequency=Uniform(0, 1), phase=Uniform(0, 1))
    for a, b in (("amplitude", "frequency"), ("amplitude", "phase"), ("frequency", "phase")):
        assert abs(np.corrcoef(g.param(a), g.param(b))[0, 1]) < 0.08


# -- structural changes ------------------------------------------------------------------------

def test_effects_survive_despawn_and_stay_with_their_entities():
    model = humanoid(15)
    world = World()
    ids = world.spawn(model, 8, clip="walk", time=np.linspace(0, 1, 8))
    scales = np.array([1.1, 1.2, 1.3, 1.4, 1.5])
    g = world.add_effect(ids[2:7], "proportions", ["LeftLeg"], scale=scales)
    world.despawn(ids[[0, 3, 7]])
    assert g.entities.tolist() == [2, 4, 5, 6]
    np.testing.assert_allclose(g.param("scale"), [1.1, 1.3, 1.4, 1.5])
    world.step(0.25)
    ref = World()
    ref.spawn(model, 8, clip="walk", time=np.linspace(0, 1, 8))
    ref.step(0.25)
    t_ref = ref.table(model).columns["local_translation"]
    t = world.table(model).columns["local_translation"]
    alive = world.ids(model)
    for row, e in enumerate(alive):
        factor = dict(zip([2, 4, 5, 6], [1.1, 1.3, 1.4, 1.5])).get(int(e), 1.0)
        np.testing.assert_allclose(t[row, 8], t_ref[e, 8] * factor, rtol=1e-6)
        np.testing.assert_array_equal(t[row, 7], t_ref[e, 7])
    world.despawn(ids[[2, 4, 5, 6]])
    assert len(g) == 0
    world.step(0.1)  # an empty group is skipped
    world.remove_effect(g)
    assert world.table(model).effects == []


def test_spawning_runs_without_effects_and_a_table_without_effects_is_untouched():
    model = humanoid(16)
    world = World()
    ids = world.spawn(model, 3)
    world.add_effect(ids, "lean")
    world.spawn(model, 2)  # the new rows are posed through a view without effect groups
    world.step(0.1)
    assert world.count(model) == 5


# -- user-defined kinds ------------------------------------------------------------------------

def load_example():
    spec = importlib.util.spec_from_file_location("custom_effect", ROOT / "examples" / "custom_effect.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_example_effect_registered_by_name():
    ex = load_example()
    model = oslecs.humanoid()
    world = World()
    ids = world.spawn(model, 5, clip="idle", time=np.linspace(0, 1, 5))
    world.register_effect(ex.BREATHE)
    assert "breathe" in world.effect_kinds() and "lean" in world.effect_kinds()
    g = world.add_effect(ids, "breathe", depth=Uniform(0.01, 0.05), rate=12.0, offset=Uniform(0, 3))
    chest = model.skeleton.index("Spine2")
    assert g.joints[0] == chest
    world.step(0.8)
    s = world.table(model).columns["local_scale"][:5, chest]
    f = 1 + g.param("depth").astype(float) * np.sin(2 * np.pi * 12 / 60 * 0.8 + g.param("offset").astype(float))
    np.testing.assert_allclose(s, np.repeat(f[:, None], 3, axis=1), rtol=1e-6)


@njit
def offset_root(time, phase, params, k, joint_data, translation, rotation, scale):
    translation[0] = translation[0] + params[0] + joint_data[0]
    translation[1] = translation[1] + params[1] * phase
    translation[2] = translation[2] + params[2]


def test_a_user_kind_with_a_vector_parameter_and_options():
    kind = EffectKind("shift", "pre", offset_root,
                      params=(Param("offset", (0.0, 0.0, 0.0), "model units", "added translation", size=3),),
                      options=(Option("extra", 0.0, "added to x"),),
                      joint_data=lambda sk, joints, opts: np.full((len(joints), 1), float(opts["extra"])))
    model = humanoid(17)
    world = World()
    ids = world.spawn(model, 4, clip="walk", time=[0.0, 0.5, 1.0, 1.5])
    plain = World()
    plain.spawn(model, 4, clip="walk", time=[0.0, 0.5, 1.0, 1.5])
    world.register_effect(kind)
    world.add_effect(ids, "shift", ["Hips"], offset=np.array([[1, 2, 3]] * 4) * np.arange(1, 5)[:, None], extra=0.5)
    world.step(0.25)
    plain.step(0.25)
    phase = gait_phase(plain, model)
    got = world.table(model).columns["local_translation"][:4, 0]
    base = plain.table(model).columns["local_translation"][:4, 0]
    k = np.arange(1, 5)
    np.testing.assert_allclose(got - base, np.stack([k + 0.5, 2 * k * phase, 3 * k], axis=1), rtol=1e-5, atol=1e-5)


# -- the propagation benchmark ------------------------------------------------------------------

def test_propagation_benchmark_runs_and_partial_equals_full(tmp_path, capsys):
    import json

    from benchmarks.propagation import bench_propagation, format_propagation
    from benchmarks.workloads import humanoid_skeleton
    from oslecs.cli import main

    assert [humanoid_skeleton(j).num_joints for j in (19, 31, 100)] == [19, 31, 100]
    report = bench_propagation([19, 31], characters=3, frames=1, warmup=0)
    rows = report["propagation"]
    assert [(r["joints"], r["position"], r["descendants"]) for r in rows] == [
        (19, "high", 11), (19, "low", 1), (31, "high", 23), (31, "low", 1)]
    assert all(r["max_abs_difference"] == 0.0 for r in rows)  # partial propagation gives the same matrices
    assert "LeftLeg (low)" in format_propagation(report)
    out = tmp_path / "p.json"
    assert main(["bench", "--propagation", "--joints", "19", "--characters", "2", "--frames", "1", "--warmup", "0",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["propagation"][0]["joints"] == 19
    assert main(["bench", "--propagation", "--joints", "5", "--out", str(out)]) == 2
    assert "at least 19" in capsys.readouterr().err


# -- bad input ---------------------------------------------------------------------------------

@pytest.fixture
def spawned():
    model = humanoid(18)
    world = World()
    return world, model, world.spawn(model, 4)


def test_unknown_kind(spawned):
    world, _, ids = spawned
    with pytest.raises(ApiError, match="unknown effect 'leen'.*lean"):
        world.add_effect(ids, "leen")


def test_unknown_parameter_suggests_the_nearest(spawned):
    world, _, ids = spawned
    with pytest.raises(ApiError, match=r"unknown parameter 'amplitud'; did you mean \"amplitude\"\?.*frequency"):
        world.add_effect(ids, "sway", amplitud=3)


@pytest.mark.parametrize("joints, match", [(["Spin"], "no joint named 'Spin'; did you mean \"Spine\""), ([99], "outside"),
                                           (["Head", "Head"], "twice"), ([], "no joints"), ([1.5], "names or indices")])
def test_bad_joints(spawned, joints, match):
    world, _, ids = spawned
    with pytest.raises(ApiError, match=match):
        world.add_effect(ids, "lean", joints)


@pytest.mark.parametrize("kw, match", [({"angle": float("nan")}, "finite"), ({"angle": [1, 2, 3]}, "shape"),
                                       ({"angle": np.ones(5)}, "shape"), ({"axis": (1, 0)}, "axis"),
                                       ({"axis": (0, 0, 0)}, "zero"), ({"angle": "big"}, "number"),
                                       ({"seed": 1.5}, "seed"), ({"keys": np.arange(3)}, "keys"),
                                       ({"keys": np.linspace(0, 1, 4)}, "keys")])
def test_bad_values(spawned, kw, match):
    world, _, ids = spawned
    with pytest.raises(ApiError, match=match):
        world.add_effect(ids, "lean", **kw)


def test_a_kind_without_default_joints_on_a_skeleton_without_such_names():
    rng = np.random.default_rng(0)
    sk = random_skeleton(rng, 5)  # joints j0..j4
    model = Model("plain", sk, random_mesh(rng, sk, 6, 1), {})
    world = World()
    ids = world.spawn(model, 2)
    for kind, words in (("lean", "spine or chest"), ("sway", "spine or chest or neck"), ("limp", "left_upper_leg"),
                        ("look_at", "head")):
        with pytest.raises(ApiError, match=f"{kind}.*{words}.*joints="):
            world.add_effect(ids, kind)
    world.add_effect(ids, "jitter")  # default: every joint
    world.add_effect(ids, "lean", ["j1", "j2"])  # explicit joints work anywhere


def test_bad_kinds():
    with pytest.raises(ApiError, match="stage"):
        EffectKind("x", "middle", fixed_pre)
    with pytest.raises(ApiError, match="numba"):
        EffectKind("x", "pre", lambda *a: None)
    with pytest.raises(ApiError, match="takes 8 arguments"):
        EffectKind("x", "pre", fixed_post)
    with pytest.raises(ApiError, match="repeat"):
        EffectKind("x", "pre", fixed_pre, params=(Param("a", 1, "", ""),), options=(Option("a", 1, ""),))
    with pytest.raises(ApiError, match="EffectKind"):
        World().register_effect("lean")


def test_the_library_is_documented():
    assert set(BUILTIN_EFFECTS) == {"lean", "sway", "limp", "look_at", "jitter", "proportions", "two_bone_ik",
                                    "aim_chain"}
    for kind in BUILTIN_EFFECTS.values():
        assert kind.doc and all(p.unit and p.doc for p in kind.params)
        assert kind.name in kind.describe()


@pytest.mark.parametrize("module", ["oslecs.effects_library", "oslecs.effects"])
def test_either_effect_module_imports_first(module):
    """In a fresh interpreter (importing the library first once failed: the two imported each other)."""
    code = f"import {module}\nfrom oslecs.effects_library import BUILTIN_EFFECTS\nassert 'lean' in BUILTIN_EFFECTS"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=False,
                         cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr
