"""Layers: masked override, additive, zero weights, rest fallback, cross-fades, actions, phase sync."""

import numpy as np
import pytest

import oslecs
from oslecs import ApiError, JointMask, World, blend1d
from oslecs.transforms import quat_multiply
from systems.sampling import sample_pose
from tests.npref import slerp
from tests.shared import asset
from tests.synth import random_model


def local_pose(world, model):
    c = world.table(model).columns
    n = world.count(model)
    return c["local_translation"][:n].copy(), c["local_rotation"][:n].copy(), c["local_scale"][:n].copy()


def clip_pose(model, clip, t):
    from oslecs.runtime import ModelRuntime

    rt = ModelRuntime(model)
    return sample_pose(rt, rt.clip_id(clip), t)


def robot():
    return oslecs.load(asset("gltf/quaternius/robot.glb"))


def test_masked_wave_takes_the_arm_exactly_and_leaves_the_walk_exactly():
    model = robot()
    sk = model.skeleton
    arm = JointMask.subtree(sk, "Shoulder.R")
    assert {"UpperArm.R", "LowerArm.R", "Palm2.R"} <= {sk.names[j] for j in np.flatnonzero(arm.weights)}
    world = World()
    times = np.array([0.1, 0.35, 0.8])
    ids = world.spawn(model, 3, clip="Robot_Walking", time=times, speed=0.0)
    world.set_layer(ids, 1, clip="Robot_Wave", time=times + 0.5, speed=0.0, blend="override", mask=arm)
    world.step(0.0)
    t, q, s = local_pose(world, model)
    inside = arm.weights > 0
    for k in range(3):
        wt, wq, ws = clip_pose(model, "Robot_Wave", times[k] + 0.5)
        bt, bq, bs = clip_pose(model, "Robot_Walking", times[k])
        np.testing.assert_array_equal(q[k][inside], wq[inside])
        np.testing.assert_array_equal(t[k][inside], wt[inside])
        np.testing.assert_array_equal(q[k][~inside], bq[~inside])
        np.testing.assert_array_equal(t[k][~inside], bt[~inside])
        np.testing.assert_array_equal(s[k][~inside], bs[~inside])
    legs = [sk.index(n) for n in ("UpperLeg.L", "LowerLeg.R", "Foot.L")]
    assert not inside[legs].any()


def test_override_partial_weight_and_mask_weight_half():
    model = random_model(0, joints=6)
    half = JointMask(model.skeleton, [0, 0.5, 1, 1, 0.5, 0])
    world = World()
    ids = world.spawn(model, 1, clip="c0", time=0.3, speed=0.0)
    world.set_layer(ids, 1, clip="c1", time=0.9, speed=0.0, blend="override", mask=half, weight=0.8)
    world.step(0.0)
    t, q, _ = local_pose(world, model)
    bt, bq, _ = clip_pose(model, "c0", 0.3)
    ot, oq, _ = clip_pose(model, "c1", 0.9)
    for j, m in enumerate(half.weights):
        a = 0.8 * m
        np.testing.assert_allclose(t[0, j], bt[j] + a * (ot[j] - bt[j]), atol=1e-5)
        want = slerp(bq[j], oq[j], a)
        assert min(np.abs(q[0, j] - want).max(), np.abs(q[0, j] + want).max()) < 1e-5


def test_additive_layer_of_its_own_reference_pose_changes_nothing_and_adds_deltas():
    model = random_model(1, joints=8)
    world = World()
    ids = world.spawn(model, 2, clip="c0", time=[0.2, 1.1], speed=0.0)
    world.step(0.0)
    base = local_pose(world, model)
    world.set_layer(ids, 1, clip="c1", time=0.0, speed=0.0, blend="additive")
    world.step(0.0)
    same = local_pose(world, model)
    for a, b in zip(base, same):
        np.testing.assert_allclose(a, b, atol=2e-6)
    # at another time the delta is added: q = q_base * inverse(q_ref) * q_clip, t = t_base + t - t_ref
    world.set_layer(ids, 1, time=0.7, weight=1.0)
    world.step(0.0)
    t, q, s = local_pose(world, model)
    rt_, rq, rs = clip_pose(model, "c1", 0.0)
    ct, cq, cs = clip_pose(model, "c1", 0.7)
    conj = rq * np.array([-1, -1, -1, 1])
    delta = quat_multiply(conj, cq)
    want_q = quat_multiply(base[1][0], delta)
    want_q /= np.linalg.norm(want_q, axis=-1, keepdims=True)
    err = np.minimum(np.abs(q[0] - want_q).max(axis=1), np.abs(q[0] + want_q).max(axis=1))
    assert err.max() < 1e-5
    np.testing.assert_allclose(t[0], base[0][0] + ct - rt_, atol=1e-5)
    np.testing.assert_allclose(s[0], base[2][0] * cs / rs, rtol=1e-5)


def test_zero_weight_layer_changes_nothing_and_zero_total_gives_rest():
    model = random_model(2, joints=5)
    world = World()
    ids = world.spawn(model, 2, clip="c0", time=[0.4, 1.3], speed=0.0)
    world.step(0.0)
    base = local_pose(world, model)
    for blend in ("blend", "override", "additive"):
        world.set_layer(ids, 1, clip="c1", time=0.5, weight=0.0, blend=blend)
        world.step(0.0)
        for a, b in zip(base, local_pose(world, model)):
            np.testing.assert_array_equal(a, b)
    world.set_layer(ids, 0, weight=0.0)
    world.set_layer(ids, 1, clip=None)
    world.step(0.0)
    t, q, s = local_pose(world, model)
    sk = model.skeleton
    np.testing.assert_array_equal(q, np.broadcast_to(sk.rest_rotation, q.shape))
    np.testing.assert_array_equal(t, np.broadcast_to(sk.rest_translation, t.shape))


def test_crossfade_ramps_weights_and_releases_the_outgoing_layer():
    model = random_model(3)
    world = World(layers=1)
    ids = world.spawn(model, 2, clip="c0", weight=0.8)
    world.step(0.1)
    world.crossfade(ids, "c1", 0.3)
    weights = []
    for _ in range(12):
        world.step(0.05)
        new = world.layer_state(ids, 0)
        old = world.layer_state(ids, 1)
        assert new["clip"] == ["c1", "c1"]
        weights.append((new["weight"][0], old["weight"][0], old["clip"][0]))
    np.testing.assert_allclose([w[0] for w in weights[:6]], np.minimum(0.8, 0.8 * np.arange(1, 7) * 0.05 / 0.3),
                               atol=1e-6)
    np.testing.assert_allclose([w[0] + w[1] for w in weights], 0.8, atol=1e-6)
    assert weights[-1][2] is None  # released once faded out


def test_play_fades_in_holds_and_fades_out_then_frees_the_layer():
    model = robot()
    arm = JointMask.subtree(model.skeleton, "Shoulder.R")
    world = World()
    ids = world.spawn(model, 4, clip="Robot_Walking")
    layer = world.play(ids[:2], "Robot_Wave", mask=arm, fade_in=0.1, fade_out=0.2)
    assert layer == 1
    dur = model.clips["Robot_Wave"].duration
    seen = []
    for _ in range(int(dur / 0.05) + 10):
        world.step(0.05)
        st = world.layer_state(ids[:2], layer)
        seen.append((st["weight"][0], st["clip"][0]))
    w = np.array([s[0] for s in seen])
    assert w.max() == pytest.approx(1.0) and w[0] == pytest.approx(0.5)
    assert seen[-1][1] is None and w[-1] == 0.0
    assert world.layer_state(ids[2:], layer)["clip"] == [None, None]


def fox():
    return oslecs.load(asset("gltf/khronos/Fox.glb"))


@pytest.mark.parametrize("w_walk", [0.0, 0.3, 0.5, 1.0])
def test_phase_synced_walk_and_run_stay_in_step(w_walk):
    model = fox()
    d_walk, d_run = model.clips["Walk"].duration, model.clips["Run"].duration
    world = World()
    ids = world.spawn(model, 3, clip="Walk", time=[0.0, 0.2, 0.5], weight=w_walk)
    world.set_layer(ids, 0, sync=0)
    world.set_layer(ids, 1, clip="Run", weight=1.0 - w_walk, sync=0)
    cycle = (w_walk * d_walk + (1 - w_walk) * d_run) if w_walk != 0.0 else d_run
    start = None
    frames = 90
    dt = cycle / frames
    for f in range(frames + 1):
        world.step(dt if f else 0.0)
        walk = world.layer_state(ids, 0)["sample_time"] / d_walk
        run = world.layer_state(ids, 1)["sample_time"] / d_run
        np.testing.assert_allclose(walk, run, atol=1e-9)
        if start is None:
            start = walk.copy()
    # one full blended cycle later the phase is back where it started
    err = np.abs(walk - start)
    assert np.minimum(err, 1 - err).max() < 1e-6


def test_masks_from_clips_subtrees_and_operators():
    bob = oslecs.load(asset("md5/bob/Bob.md5mesh"))
    assert JointMask.from_clip(bob.skeleton, bob.clips["Bob"]).weights.sum() == 33  # animation bits: all 63
    model = robot()
    wave = JointMask.from_clip(model.skeleton, model.clips["Robot_Wave"])
    assert wave.weights[model.skeleton.index("UpperArm.R")] == 1
    assert wave.weights[model.skeleton.index("UpperArm.L")] == 0
    sk = model.skeleton
    a = JointMask.subtree(sk, "Shoulder.R")
    b = JointMask.joints(sk, ["Head", "Shoulder.R"], weight=0.5)
    np.testing.assert_array_equal((a | b).weights, np.maximum(a.weights, b.weights))
    np.testing.assert_array_equal((a & b).weights, np.minimum(a.weights, b.weights))
    np.testing.assert_array_equal((~a).weights, 1 - a.weights)
    assert JointMask.subtree(sk, "Shoulder.R", include_root=False).weights[sk.index("Shoulder.R")] == 0
    with pytest.raises(ApiError, match="did you mean"):
        JointMask.subtree(sk, "Shoulder.r")
    with pytest.raises(ApiError, match=r"\[0, 1\]"):
        JointMask(sk, np.full(sk.num_joints, 2.0))


def test_blend1d_and_layer_argument_errors():
    np.testing.assert_allclose(blend1d([0.5, 2.0, 5.0], [1.0, 3.0]), [[1, 0], [0.5, 0.5], [0, 1]])
    np.testing.assert_allclose(blend1d(2.5, [1, 2, 4]), [[0, 0.75, 0.25]])
    with pytest.raises(ApiError):
        blend1d(1.0, [2.0, 1.0])
    model = random_model(4)
    world = World()
    ids = world.spawn(model, 2, clip="c0")
    with pytest.raises(ApiError, match="blend"):
        world.set_layer(ids, 1, blend="mix")
    with pytest.raises(ApiError, match="sync"):
        world.set_layer(ids, 1, sync=99)
    with pytest.raises(ApiError, match="mask"):
        world.set_layer(ids, 1, mask="arm")
    with pytest.raises(ApiError, match="duration"):
        world.crossfade(ids, "c1", -1.0)
    other = random_model(5, joints=3)
    with pytest.raises(ApiError, match="joints"):
        world.set_layer(ids, 1, mask=JointMask(other.skeleton, [1, 1, 1]))


def test_blend_by_speed_sets_synced_weights():
    model = fox()
    world = World()
    ids = world.spawn(model, 3, clip="Walk")
    world.set_layer(ids, 0, sync=0)
    world.set_layer(ids, 1, clip="Run", sync=0)
    w = world.blend_by(ids, [0.5, 2.0, 9.0], layers=[0, 1], points=[1.0, 3.0])
    np.testing.assert_allclose(w, [[1, 0], [0.5, 0.5], [0, 1]])
    np.testing.assert_allclose(world.layer_state(ids, 1)["weight"], [0, 0.5, 1])
