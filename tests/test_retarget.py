"""Retargeting: compensation, axes, identity, root motion, chains, saving, the CLI, measured quality."""

import numpy as np
import pytest

import oslecs
from oslecs import ApiError, JointMask, Model, Skeleton, World
from oslecs.cli import main
from oslecs.export import save_bvh, save_gltf_animation
from oslecs.jointmap import auto_map
from oslecs.model import ROTATION, TRANSLATION, Clip
from oslecs.procedural import bone_mesh
from oslecs.retarget import quality, retarget, sample_world, with_clip
from oslecs.transforms import quat_from_axis_angle, quat_to_matrix
from tests.shared import asset
from tests.test_jointmap import _rotated_skeleton


def _model(skeleton, clips=(), up="+Y", name="synthetic"):
    return Model(name=name, skeleton=skeleton, mesh=bone_mesh(skeleton), clips={c.name: c for c in clips}, up_axis=up)


def _t_pose_skeleton():
    """The humanoid's skeleton with its arms horizontal (a T-pose), identity rest rotations."""
    sk = oslecs.humanoid().skeleton
    pos = sk.rest_world[:, :3, 3].copy()
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        arm = pos[sk.index(f"{side}Arm")]
        pos[sk.index(f"{side}ForeArm")] = arm + [sign * 0.30, 0, 0]
        pos[sk.index(f"{side}Hand")] = arm + [sign * 0.55, 0, 0]
    local = pos - np.where(sk.parents[:, None] >= 0, pos[np.maximum(sk.parents, 0)], 0)
    n = sk.num_joints
    return Skeleton(sk.names, sk.parents, local, np.tile([0.0, 0, 0, 1], (n, 1)), np.ones((n, 3)))


def _arm_lift_clip(sk, n=21):
    """Left arm lifted 0 -> 80 degrees (about +Z), elbow bending 0 -> 60 degrees, hips still."""
    times = np.linspace(0.0, 1.0, n)
    lift = quat_from_axis_angle(np.array([0.0, 0, 1]), np.radians(80) * times)
    bend = quat_from_axis_angle(np.array([0.0, 1, 0]), np.radians(-60) * times)
    hips = np.tile(sk.rest_translation[0], (n, 1))
    tracks = {(sk.index("LeftArm"), ROTATION): (times, lift, "LINEAR"),
              (sk.index("LeftForeArm"), ROTATION): (times, bend, "LINEAR"),
              (0, TRANSLATION): (times, hips, "LINEAR")}
    return Clip.from_tracks("lift", sk.num_joints, tracks)


def _direction(world, a, b):
    v = world[..., b, :3, 3] - world[..., a, :3, 3]
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_t_pose_onto_a_pose_with_other_bone_axes():
    src_sk = _t_pose_skeleton()
    source = _model(src_sk, [_arm_lift_clip(src_sk)], name="tpose")
    rng = np.random.default_rng(3)
    frames = quat_to_matrix(rng.normal(size=(src_sk.num_joints, 4)))  # arbitrary joint axes
    target = _model(_rotated_skeleton(oslecs.humanoid().skeleton, np.eye(3), rest_rotations=frames), name="apose")
    clip = retarget(source, "lift", target, plant_feet=False)
    times = np.linspace(0, 1, 6)
    ws = sample_world(source, "lift", times)
    wt = sample_world(with_clip(target, clip), clip.name, times)
    sk = target.skeleton
    for a, b in [("LeftArm", "LeftForeArm"), ("LeftForeArm", "LeftHand"), ("RightArm", "RightForeArm"),
                 ("Spine2", "Neck"), ("LeftUpLeg", "LeftLeg")]:
        np.testing.assert_allclose(_direction(wt, sk.index(a), sk.index(b)),
                                   _direction(ws, src_sk.index(a), src_sk.index(b)), atol=1e-4, err_msg=a)
    # At t = 0 the A-pose target stands in the source's T-pose; at the end its arm is lifted.
    assert _direction(wt, sk.index("LeftArm"), sk.index("LeftForeArm"))[0, 1] == pytest.approx(0, abs=1e-4)
    assert _direction(wt, sk.index("LeftArm"), sk.index("LeftForeArm"))[-1, 1] > 0.98
    q = quality(source, "lift", target, clip)
    assert q["limb_direction_deg"]["max"] < 0.05


def test_z_up_target_from_y_up_source():
    human = oslecs.humanoid()
    rot = quat_to_matrix(quat_from_axis_angle(np.array([1.0, 0, 0]), np.pi / 2))  # +Y -> +Z
    z_up = _model(_rotated_skeleton(human.skeleton, rot), up="+Z", name="zup")
    clip = retarget(human, "walk", z_up, ground=False)
    times = np.unique(clip.times)
    ws = sample_world(human, "walk", times)[:, :, :3, 3] @ rot.T
    wt = sample_world(with_clip(z_up, clip), clip.name, times)[:, :, :3, 3]
    np.testing.assert_allclose(wt, ws, atol=1e-4)
    # And back: the Z-up walk onto the Y-up humanoid gives the original walk.
    z_model = with_clip(z_up, clip)
    back = retarget(z_model, clip.name, human, ground=False)
    wb = sample_world(with_clip(human, back), back.name, times)[:, :, :3, 3]
    np.testing.assert_allclose(wb, sample_world(human, "walk", times)[:, :, :3, 3], atol=1e-4)


def _local_rotations(model, clip_name, times):
    w = sample_world(model, clip_name, times)
    r = w[..., :3, :3]
    out = np.empty_like(r)
    for j, p in enumerate(model.skeleton.parents):
        out[:, j] = r[:, j] if p < 0 else np.swapaxes(r[:, p], -1, -2) @ r[:, j]
    return out


@pytest.mark.parametrize("clip_name", ["walk", "wave", "idle"])
def test_identity_retarget_reproduces_the_clip(clip_name):
    m = oslecs.humanoid()
    times = np.unique(m.clips[clip_name].times)
    exact = retarget(m, clip_name, m, ground=False)
    np.testing.assert_allclose(sample_world(with_clip(m, exact), exact.name, times),
                               sample_world(m, clip_name, times), atol=1e-4)
    grounded = retarget(m, clip_name, m, plant_feet=False)
    np.testing.assert_allclose(_local_rotations(with_clip(m, grounded), grounded.name, times),
                               _local_rotations(m, clip_name, times), atol=1e-4)
    a = sample_world(with_clip(m, grounded), grounded.name, times)[:, :, :3, 3]
    b = sample_world(m, clip_name, times)[:, :, :3, 3]
    shift = a - b  # grounding may only lift or lower the whole clip, by the soles' dip (~2 mm)
    np.testing.assert_allclose(shift[..., [0, 2]], 0, atol=1e-4)
    assert np.ptp(shift[..., 1]) < 1e-4 and abs(shift[0, 0, 1]) < 0.003
    # Planting changes the clip only as far as its own planted feet slide (the procedural walk's,
    # made in place, slide 4% of a leg against its moving ground); planted, they do not.
    planted = retarget(m, clip_name, m)
    c = sample_world(with_clip(m, planted), planted.name, times)[:, :, :3, 3]
    own, now = quality(m, clip_name, m, grounded), quality(m, clip_name, m, planted)
    assert max(now["feet"]["slide"].values()) < 0.005
    assert np.abs(c - b).max() <= 1.2 * max(own["feet"]["slide"].values()) * own["leg_length"] + 0.005


def test_root_motion_scaled_by_hip_height_and_grounded():
    human = oslecs.humanoid()
    tall = oslecs.humanoid(height=2.1) if "height" in oslecs.humanoid.__code__.co_varnames else None
    if tall is None:
        pytest.skip("humanoid() takes no height")
    travel = Clip.from_tracks("travel", human.skeleton.num_joints, {
        (0, TRANSLATION): (np.array([0.0, 1.0]), np.array([[0, 0.945, 0], [0.3, 0.945, 1.0]]), "LINEAR")})
    src = with_clip(human, travel)
    clip = retarget(src, "travel", tall)
    end = sample_world(with_clip(tall, clip), clip.name, [1.0])[0, 0, :3, 3]
    np.testing.assert_allclose(end, [0.3 * 2.1 / 1.75, 0.945 * 2.1 / 1.75, 2.1 / 1.75], atol=1e-4)


def test_retargeted_clip_is_an_ordinary_clip():
    human = oslecs.humanoid()
    clip = retarget(human, "walk", human, name="mine")
    assert clip.name == "mine" and clip.num_joints == human.skeleton.num_joints
    model = with_clip(human, clip)
    world = World()
    ids = world.spawn(model, 3, clip="mine", time=[0.0, 0.3, 0.6])
    world.set_layer(ids, 1, clip="wave", weight=1.0, blend="override",
                    mask=JointMask.subtree(model.skeleton, "RightShoulder"))
    world.step(1 / 30)
    assert np.isfinite(world.joint_world_matrices(model)).all()
    with pytest.raises(ApiError, match="no clip"):
        retarget(human, "nope", human)
    with pytest.raises(ApiError, match="children"):
        retarget(human, "walk", human, children="median")


def test_spread_along_an_unmapped_chain():
    human = oslecs.humanoid()
    jm = auto_map(human, human, overrides={"Spine1": None})
    plain = retarget(human, "walk", human, jm, ground=False)
    spread = retarget(human, "walk", human, jm, ground=False, spread=True)
    sk = human.skeleton
    assert plain.track(sk.index("Spine1"), ROTATION) is None      # unmapped: rest pose
    assert spread.track(sk.index("Spine1"), ROTATION) is not None  # spread: bends too
    times = np.unique(plain.times)
    a = sample_world(with_clip(human, plain), plain.name, times)
    b = sample_world(with_clip(human, spread), spread.name, times)
    chest = sk.index("Spine2")
    np.testing.assert_allclose(b[:, chest, :3, :3], a[:, chest, :3, :3], atol=1e-5)  # same chest orientation
    la = _local_rotations(with_clip(human, spread), spread.name, times)
    ang = lambda r: np.degrees(np.arccos(np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    np.testing.assert_allclose(ang(la[:, sk.index("Spine1")]), ang(la[:, chest]), atol=1e-3)  # shared evenly


def test_save_bvh_round_trip(tmp_path):
    human = oslecs.humanoid()
    clip = retarget(human, "walk", human, name="walk2")
    path = save_bvh(with_clip(human, clip), clip, tmp_path / "walk2.bvh")
    back = oslecs.load(path)
    assert back.skeleton.names == human.skeleton.names and list(back.clips) == ["walk2"]
    times = np.unique(clip.times)
    a = sample_world(with_clip(human, clip), "walk2", times)
    b = sample_world(back, "walk2", times)
    np.testing.assert_allclose(b[:, :, :3, 3], a[:, :, :3, 3], atol=1e-4)
    np.testing.assert_allclose(b[:, :, :3, :3], a[:, :, :3, :3], atol=1e-4)  # identity rest rotations here
    assert not list(tmp_path.glob(".*tmp"))
    with pytest.raises(ApiError, match="was not loaded from a .glb"):
        save_gltf_animation(human, clip, tmp_path / "x.glb")


# -- the CLI ---------------------------------------------------------------------------------------

def test_cli_print_map(capsys):
    assert main(["retarget", "humanoid", "humanoid", "--print-map", "--map", "LeftHand="]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split() == ["target", "source", "role", "conf", "why"]
    assert "unmapped target joints (keep their rest rotation): LeftHand" in out


@pytest.mark.parametrize("args, message", [
    (["--map", "LeftHand"], "expected TARGET=SOURCE"),
    (["--map", "Nope=Hips"], "no joint named 'Nope'"),
    (["--clip", "dance"], "no such clip"),
    (["--out", "x.txt"], "expected a .bvh or .glb"),
    (["--out", "x.glb"], "is not one"),
])
def test_cli_bad_arguments_exit_2(capsys, args, message):
    assert main(["retarget", "humanoid", "humanoid", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("oslecs retarget: error:") and message in err[0]


def test_cli_out_bvh(tmp_path, capsys):
    out = tmp_path / "w.bvh"
    assert main(["retarget", "humanoid", "humanoid", "--clip", "wave", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert list(oslecs.load(out).clips) == ["w"]  # a BVH clip is named after its file


# -- shared assets -----------------------------------------------------------------------------------

def _load(path):
    return oslecs.humanoid() if path == "humanoid" else oslecs.load(asset(path))


def test_identity_retarget_of_a_bvh():
    model = oslecs.load(asset("bvh/cmu_motionbuilder/walk.bvh"))
    clip = retarget(model, "walk", model, ground=False)
    times = np.unique(clip.times)[::7]
    np.testing.assert_allclose(sample_world(with_clip(model, clip), clip.name, times),
                               sample_world(model, "walk", times), atol=1e-4 * 17)


def test_save_gltf_animation_round_trip(tmp_path):
    source = oslecs.load(asset("bvh/cmu_motionbuilder/walk.bvh"))
    target = oslecs.load(asset("gltf/khronos/CesiumMan.glb"))
    clip = retarget(source, "walk", target)
    path = save_gltf_animation(target, clip, tmp_path / "cesium_walk.glb")
    back = oslecs.load(path)
    assert list(back.clips) == ["animation_0", "walk@CesiumMan"]
    times = np.unique(clip.times)[::10]
    np.testing.assert_allclose(sample_world(back, clip.name, times),
                               sample_world(with_clip(target, clip), clip.name, times), atol=1e-5)
    # A BVH of the glTF skeleton: the same joint positions; rotations relative to the rest frames.
    bvh = oslecs.load(save_bvh(with_clip(target, clip), clip, tmp_path / "cesium_walk.bvh"))
    a = sample_world(with_clip(target, clip), clip.name, times)
    b = sample_world(bvh, "cesium_walk", times)
    np.testing.assert_allclose(b[:, :, :3, 3], a[:, :, :3, 3], atol=1e-4)
    rest = target.skeleton.rest_world[:, :3, :3]
    rest = rest / np.linalg.norm(rest, axis=-2, keepdims=True)
    lin = a[:, :, :3, :3] / np.linalg.norm(a[:, :, :3, :3], axis=-2, keepdims=True)
    np.testing.assert_allclose(b[:, :, :3, :3], lin @ np.swapaxes(rest, -1, -2)[None], atol=1e-4)


def test_explicit_dict_map_lists_every_pair():
    human = oslecs.humanoid()
    clip = retarget(human, "walk", human, {"Hips": "Hips", "LeftUpLeg": "LeftUpLeg", "LeftLeg": "LeftLeg"})
    sk = human.skeleton
    animated = {sk.names[j] for j in range(sk.num_joints) if clip.track(j, ROTATION) is not None}
    assert animated == {"Hips", "LeftUpLeg", "LeftLeg"}
    with pytest.raises(ApiError, match="JointMap"):
        retarget(human, "walk", human, [("Hips", "Hips")])
