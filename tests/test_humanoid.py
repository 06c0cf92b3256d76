"""oslecs.humanoid: the procedural character, its mesh and its walk/run/idle/wave clips."""

import numpy as np
import pytest

import oslecs
from oslecs import JointMask
from oslecs.humanoid import BUILDS, HUMANOID_JOINTS, humanoid
from tests.npref import evaluate_numpy

LOOPS = ("walk", "run", "idle")
FEET = ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")


@pytest.fixture(scope="module")
def model():
    return humanoid()


def _positions(model, clip, samples):
    """``(times, (S, J, 3) joint positions, list of (V, 3) vertices)`` at ``samples + 1`` times over the clip."""
    t = np.linspace(0.0, model.clips[clip].duration, samples + 1)
    poses = [oslecs.evaluate(model, clip, float(x)) for x in t]
    return t, np.stack([p.joint_world_positions for p in poses]), [np.concatenate(p.vertices) for p in poses]


def _nearest_bone_points(skeleton, x):
    world = skeleton.rest_world[:, :3, 3]
    best = np.full(len(x), np.inf)
    near = np.zeros_like(x)
    for j in range(1, skeleton.num_joints):
        a, b = world[skeleton.parents[j]], world[j]
        d = b - a
        s = np.clip((x - a) @ d / (d @ d), 0.0, 1.0)
        p = a + s[:, None] * d
        dist = np.linalg.norm(x - p, axis=1)
        closer = dist < best
        best[closer], near[closer] = dist[closer], p[closer]
    return near


def test_build_is_deterministic():
    a, b = humanoid(), humanoid()
    sa, sb = a.skeleton, b.skeleton
    for name in ("parents", "rest_translation", "rest_rotation", "rest_scale", "inverse_bind"):
        assert getattr(sa, name).tobytes() == getattr(sb, name).tobytes(), name
    for name in ("positions", "normals", "uvs", "colors", "influence_joints", "influence_weights",
                 "palette_joints", "palette_inverse_bind"):
        assert getattr(a.mesh, name).tobytes() == getattr(b.mesh, name).tobytes(), name
    assert [(p.name, p.vertex_start, p.vertex_count, p.triangles.tobytes(), p.material.name)
            for p in a.mesh.primitives] == [(p.name, p.vertex_start, p.vertex_count, p.triangles.tobytes(),
                                             p.material.name) for p in b.mesh.primitives]
    assert list(a.clips) == list(b.clips)
    for name in a.clips:
        ca, cb = a.clips[name], b.clips[name]
        assert ca.duration == cb.duration
        for field in ("times", "values", "track_key_start", "track_key_count", "moving_flags"):
            assert getattr(ca, field).tobytes() == getattr(cb, field).tobytes(), (name, field)
    assert dict(a.metadata) == dict(b.metadata)


def test_skeleton_names_order_and_axes(model):
    sk = model.skeleton
    assert sk.names == HUMANOID_JOINTS
    assert 22 <= sk.num_joints <= 24
    assert all(sk.parents[j] < j for j in range(sk.num_joints))
    assert list(np.flatnonzero(sk.parents < 0)) == [sk.index("Hips")] == [0]
    parent = {n: (sk.names[p] if p >= 0 else None) for n, p in zip(sk.names, sk.parents)}
    for side in ("Left", "Right"):
        assert parent[side + "ForeArm"] == side + "Arm" and parent[side + "Hand"] == side + "ForeArm"
        assert parent[side + "Leg"] == side + "UpLeg" and parent[side + "ToeBase"] == side + "Foot"
        assert parent[side + "UpLeg"] == "Hips" and parent[side + "Shoulder"] in ("Spine2", "Chest")
    assert parent["HeadTop_End"] == "Head" and len(sk.children(sk.index("HeadTop_End"))) == 0
    pos = sk.rest_world[:, :3, 3]
    assert pos[sk.index("HeadTop_End"), 1] == pytest.approx(1.75, abs=1e-5)
    assert 0.85 < pos[sk.index("Hips"), 1] < 1.05  # root at hip height
    assert pos[sk.index("LeftHand"), 0] > 0.3 > -0.3 > pos[sk.index("RightHand"), 0]  # left is +X
    assert pos[sk.index("LeftToeBase"), 2] > pos[sk.index("LeftFoot"), 2] + 0.05  # facing +Z
    # A-pose: hands 45 degrees below the shoulders
    arm = pos[sk.index("LeftHand")] - pos[sk.index("LeftArm")]
    assert np.degrees(np.arctan2(-arm[1], arm[0])) == pytest.approx(45.0, abs=0.5)


def test_mesh_sanity(model):
    mesh = model.mesh
    assert 2000 <= mesh.num_vertices <= 4000
    assert mesh.max_influences <= 4
    np.testing.assert_allclose(mesh.influence_weights.sum(axis=1), 1.0, atol=1e-6)
    assert mesh.influence_weights.min() >= 0
    assert mesh.influence_joints.min() >= 0 and mesh.influence_joints.max() < len(mesh.palette_joints)
    assert (mesh.influence_weights[:, 0] < 1).sum() > 500  # smooth blends, not rigid parts
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-5)
    x = mesh.positions.astype(np.float64)
    outward = np.sum(mesh.normals * (x - _nearest_bone_points(model.skeleton, x)), axis=1) > 0
    assert outward.mean() > 0.9
    names = {p.material.name for p in mesh.primitives}
    assert {"skin", "shirt", "trousers", "shoes", "hair"} <= names
    covered = np.zeros(mesh.num_vertices, int)
    for p in mesh.primitives:
        v = x[p.vertex_start:p.vertex_start + p.vertex_count]
        t = p.triangles
        area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
        assert area.min() > 1e-7, p.name
        covered[p.vertex_start:p.vertex_start + p.vertex_count] += 1
        assert len(np.unique(t)) == p.vertex_count, p.name  # every vertex belongs to a triangle
        assert len(np.unique(mesh.colors[p.vertex_start:p.vertex_start + p.vertex_count], axis=0)) == 1
    assert (covered == 1).all()
    assert mesh.uvs.min() >= 0 and mesh.uvs.max() <= 1
    assert 1.6 < _surface_area(mesh) < 2.6  # square metres, about a person's skin area


def _surface_area(mesh):
    total = 0.0
    for p in mesh.primitives:
        v = mesh.positions[p.vertex_start:p.vertex_start + p.vertex_count].astype(np.float64)
        t = p.triangles
        total += 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1).sum()
    return total


def test_rest_pose_stands_on_the_ground(model):
    y = model.mesh.positions[:, 1]
    assert abs(y.min()) < 0.01
    assert y.max() == pytest.approx(1.75, abs=0.01)
    rest = oslecs.evaluate(model)
    np.testing.assert_allclose(np.concatenate(rest.vertices), model.mesh.positions, atol=1e-5)


@pytest.mark.parametrize("height, build", [(1.5, None), (1.9, "heavy"), (1.75, 0.8)])
def test_height_and_build(height, build):
    m = humanoid(height=height, build=build)
    y = m.mesh.positions[:, 1]
    assert abs(y.min()) < 0.01 * height and y.max() == pytest.approx(height, abs=0.01 * height)
    base = humanoid(height=height)
    np.testing.assert_array_equal(m.skeleton.rest_translation, base.skeleton.rest_translation)
    width = np.ptp(m.mesh.positions[:, 2]) / np.ptp(base.mesh.positions[:, 2])
    girth = 1.0 if build is None else BUILDS.get(build, build)
    assert (width > 1.0) == (girth > 1.0) or girth == 1.0
    t, p, _ = _positions(m, "walk", 20)
    assert p[:, [m.skeleton.index(n) for n in FEET], 1].min() > -0.005


@pytest.mark.parametrize("kwargs", [dict(height=0.0), dict(height=float("nan")), dict(build="giant"),
                                    dict(build=3.0)])
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError, match="humanoid"):
        humanoid(**kwargs)


def test_clips_and_durations(model):
    assert set(model.clips) == {"walk", "run", "idle", "wave"}
    d = {n: c.duration for n, c in model.clips.items()}
    assert 1.0 <= d["walk"] <= 1.1 and d["run"] < d["walk"] and 3.0 <= d["idle"] <= 4.0
    assert d["wave"] == pytest.approx(2.0, abs=0.1)
    for clip in model.clips.values():
        assert 25 <= clip.frame_count / clip.duration <= 65
        assert (clip.track_interp[clip.track_key_start >= 0] == oslecs.model.LINEAR).all()
    assert model.metadata["in_place"] is True
    # stride per cycle is plausible for a 1.75 m walker (about 0.6-0.8 x height), the run longer
    walk_stride = model.metadata["walk_speed"] * d["walk"]
    assert 1.0 < walk_stride < 1.45 and model.metadata["run_speed"] > 2 * model.metadata["walk_speed"]


@pytest.mark.parametrize("clip", LOOPS)
def test_loops_are_seamless(model, clip):
    a = oslecs.evaluate(model, clip, 0.0)
    b = oslecs.evaluate(model, clip, model.clips[clip].duration)
    np.testing.assert_allclose(a.joint_world_matrices, b.joint_world_matrices, atol=1e-5)
    np.testing.assert_allclose(np.concatenate(a.vertices), np.concatenate(b.vertices), atol=1e-5)
    # and the clip is not trivially still
    mid = oslecs.evaluate(model, clip, model.clips[clip].duration / 3)
    assert np.abs(mid.joint_world_matrices - a.joint_world_matrices).max() > 1e-3
    # no jump into the last key: every joint moves across the wrap as smoothly as around it
    t = np.unique(model.clips[clip].times)  # the keys: a jump would sit in the last key interval
    mats = np.stack([oslecs.evaluate(model, clip, float(x)).joint_world_matrices for x in t])
    step = np.abs(np.diff(mats, axis=0)).max(axis=(2, 3))  # (keys - 1, J)
    assert (step[-1] <= 2.0 * np.maximum(step[-2], step[0]) + 1e-4).all()


def test_wave_moves_only_the_right_arm(model):
    sk = model.skeleton
    wave = model.clips["wave"]
    arm = JointMask.subtree(sk, "RightShoulder")
    assert {sk.names[j] for j in np.flatnonzero(arm.weights)} == {
        "RightShoulder", "RightArm", "RightForeArm", "RightHand"}
    np.testing.assert_array_equal(JointMask.from_clip(sk, wave).weights, arm.weights)
    assert ((wave.moving_flags != 0) == (arm.weights > 0)).all()
    # it starts and ends at rest-ish, with the hand above the head in the middle
    hand, head = sk.index("RightHand"), sk.index("HeadTop_End")
    p0, p1 = (oslecs.evaluate(model, "wave", t).joint_world_positions for t in (0.0, 1.0))
    p2 = oslecs.evaluate(model, "wave", wave.duration).joint_world_positions
    assert p1[hand, 1] > p1[head, 1] > p0[hand, 1]
    np.testing.assert_allclose(p0, p2, atol=1e-5)


def test_walk_and_run_move_the_whole_body(model):
    sk = model.skeleton
    for name in ("walk", "run"):
        moving = JointMask.from_clip(sk, model.clips[name]).weights > 0
        for joint in ("Hips", "Spine", "Head", "LeftArm", "RightForeArm", "LeftUpLeg", "RightLeg", "LeftFoot"):
            assert moving[sk.index(joint)], (name, joint)


@pytest.mark.parametrize("clip", ["walk", "run"])
def test_feet_stay_above_the_ground(model, clip):
    _, pos, verts = _positions(model, clip, 60)
    feet = [model.skeleton.index(n) for n in FEET]
    assert pos[:, feet, 1].min() >= -0.005
    assert min(v[:, 1].min() for v in verts) >= -0.005  # the shoes' soles too
    # each foot leaves the ground during the cycle
    assert (pos[:, feet, 1].max(axis=0) > pos[0, feet, 1].min() + 0.05).all()


def test_walk_hips_above_ground_and_head_above_hips(model):
    sk = model.skeleton
    _, pos, _ = _positions(model, "walk", 60)
    hips, head = pos[:, sk.index("Hips")], pos[:, sk.index("Head")]
    assert (hips[:, 1] > 0.5).all()
    assert (head[:, 1] > hips[:, 1] + 0.4).all()
    assert 0.01 < np.ptp(hips[:, 1]) < 0.08  # the hips bob
    assert np.abs(hips[:, 2]).max() < 1e-6  # in place


@pytest.mark.parametrize("clip", ["walk", "run"])
def test_gait_alternates_and_plants_the_feet(model, clip):
    sk = model.skeleton
    t, pos, _ = _positions(model, clip, 120)
    z = {n: pos[:, sk.index(n), 2] for n in ("LeftFoot", "RightFoot", "LeftHand", "RightHand")}
    assert np.corrcoef(z["LeftFoot"], z["RightFoot"])[0, 1] < -0.8  # legs alternate
    assert np.corrcoef(z["LeftHand"], z["RightFoot"])[0, 1] > 0.7  # arms swing opposite the legs
    assert np.corrcoef(z["LeftHand"], z["LeftFoot"])[0, 1] < -0.7
    speed = model.metadata[f"{clip}_speed"]
    for side in ("Left", "Right"):
        ball = pos[:, sk.index(side + "ToeBase")]
        planted = ball[:, 1] < sk.rest_world[sk.index(side + "ToeBase"), 1, 3] + 0.003
        assert 0.2 < planted.mean() < 0.7
        # a planted foot, seen from a character moving forward at the clip's speed, stays put:
        # split the samples into stance runs (circularly) and measure each run's drift
        runs = np.split(np.arange(len(t)), np.flatnonzero(np.diff(planted.astype(int))) + 1)
        for run in runs:
            if planted[run[0]] and len(run) > 3 and run[0] > 0 and run[-1] < len(t) - 1:
                world_z = ball[run, 2] + speed * t[run]
                assert np.ptp(world_z) < 0.005, (side, t[run[0]])
                assert np.ptp(ball[run, 0]) < 0.003


@pytest.mark.parametrize("clip, time", [(None, 0.0), ("walk", 0.37), ("run", 0.21), ("idle", 1.9), ("wave", 1.1)])
def test_skinning_matches_numpy_reference(model, clip, time):
    pose = oslecs.evaluate(model, clip, time)
    world, verts, normals = evaluate_numpy(model, clip, time)
    np.testing.assert_allclose(pose.joint_world_matrices, world, atol=1e-5)
    np.testing.assert_allclose(np.concatenate(pose.vertices), verts, atol=1e-5)
    np.testing.assert_allclose(np.concatenate(pose.normals), normals, atol=1e-4)


def test_crowd_of_humanoids_plays_blended_layers(model):
    world = oslecs.World()
    n = 8
    ids = world.spawn(model, n, clip="walk", time=np.linspace(0, 1, n))
    world.set_layer(ids, 1, clip="wave", mask=JointMask.from_clip(model.skeleton, model.clips["wave"]),
                    blend="override", weight=1.0)
    world.step(1 / 30)
    v = world.vertices(model)
    assert v.shape == (n, model.mesh.num_vertices, 3) and np.isfinite(v).all()
