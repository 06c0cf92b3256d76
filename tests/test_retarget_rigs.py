"""Retargeting onto rigs as people export them, and saying when a result is implausible.

The issue's story: a character exported from Blender (an ``Armature`` node with its own rotation
and scale above plain-named bones, two mesh nodes, IK helpers without weights, a running rest
pose) and one whose feet are IK targets parented to the root, animated by a CMU walk with the
automatic map and with a map given by hand; judged by tests.motion from joint positions. Then
warnings and --strict in the API, the CLI and scene files, and the side-by-side preview."""

import re
import warnings

import numpy as np
import pytest

import oslecs
from oslecs import ApiError
from oslecs.cli import main
from oslecs.jointmap import auto_map
from oslecs.retarget import RetargetWarning, retarget
from tests.motion import check_motion
from tests.rigs import CONVENTIONS, build, write_glb
from tests.shared import asset

WALK = "bvh/cmu_motionbuilder/walk.bvh"
CMU = dict(hips="Hips", chest="Spine1", head="Head",
           **{f"{side}_{role}": f"{s}{w}" for side, s in (("left", "Left"), ("right", "Right"))
              for role, w in (("upper_arm", "Arm"), ("forearm", "ForeArm"), ("hand", "Hand"), ("upper_leg", "UpLeg"),
                              ("lower_leg", "Leg"), ("foot", "Foot"), ("toe", "ToeBase"))})
#: Blender's export of a Z-up scene: the armature turned -90 degrees about X; centimetres.
Z_UP = (-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))


def _walk():
    return oslecs.load(asset(WALK))


def _path(relpath):
    return str(asset(relpath))


def _exported(tmp_path, convention, pose, rotation=Z_UP, scale=0.01):
    model, roles = build(convention, pose=pose)
    path = tmp_path / f"{convention}.glb"
    write_glb(model, path, inert=CONVENTIONS[convention].get("helpers", ()), armature_rotation=rotation,
              armature_scale=scale)
    return oslecs.load(path), roles


def _sided_roles(roles):
    return {k: v for k, v in roles.items() if isinstance(v, str)}


@pytest.mark.parametrize("convention, pose", [("blender", "run"), ("blender", "T"), ("quaternius", "run"),
                                              ("quaternius", "A")])
@pytest.mark.parametrize("how", ["auto", "given"])
def test_a_blender_export_walks_upright_on_the_ground(tmp_path, convention, pose, how):
    source = _walk()
    target, roles = _exported(tmp_path, convention, pose)
    want = _sided_roles(roles)
    if how == "auto":
        jm = auto_map(source, target, source_clip="walk")
        for role, name in want.items():
            if role in CMU:
                assert jm.pairs[name] == CMU[role], (role, name, jm.pairs[name])
        # the armature, the mesh nodes and the IK helpers play no role and stay unmapped
        for name in {"Armature", "Body", "Eyes", *CONVENTIONS[convention].get("helpers", ())} - set(want.values()):
            assert jm.pairs[name] is None, name
        joint_map = jm
    else:  # the explicit map: every limb, head and hips joint named
        joint_map = {name: CMU[role] for role, name in want.items() if role in CMU}
    with warnings.catch_warnings():
        warnings.simplefilter("error", RetargetWarning)
        result = retarget(source, "walk", target, joint_map, fps=30)
    check_motion(source, "walk", target, result, CMU, want, locomotion=True)


@pytest.mark.parametrize("pose", ["T", "A", "run"])
@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_every_convention_walks(tmp_path, convention, pose):
    """The CMU walk onto a rig of each naming convention (tests/rigs.py); the running rest pose
    written as a Blender export (armature turned Z-up, centimetres, mesh nodes, inert helpers)."""
    source = _walk()
    if pose == "run":
        target, roles = _exported(tmp_path, convention, pose)
    else:
        target, roles = build(convention, pose=pose)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RetargetWarning)
        result = retarget(source, "walk", target, fps=30)
    check_motion(source, "walk", target, result, CMU, _sided_roles(roles), locomotion=True)


@pytest.mark.parametrize("pose", ["T", "run"])
@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_every_convention_as_a_source(tmp_path, convention, pose):
    """Motion capture named in each convention: the CMU walk put on a rig of the convention, saved
    as BVH, read back and retargeted onto Cesium Man (whose names say little)."""
    from oslecs.export import save_bvh
    from oslecs.retarget import with_clip
    from tests.test_profile import SHARED_ROLES

    rig, roles = build(convention, pose=pose)
    walk = retarget(_walk(), "walk", rig, fps=30)
    path = tmp_path / f"{convention}.bvh"
    save_bvh(with_clip(rig, walk), walk, path)
    source = oslecs.load(path)
    clip = next(iter(source.clips))
    cesium = oslecs.load(asset("gltf/khronos/CesiumMan.glb"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RetargetWarning)
        result = retarget(source, clip, cesium, fps=30)
    check_motion(source, clip, cesium, result, _sided_roles(roles), SHARED_ROLES["gltf/khronos/CesiumMan.glb"],
                 locomotion=True)


def test_ik_target_feet_end_their_legs(tmp_path):
    source = _walk()
    target, roles = _exported(tmp_path, "quaternius", "run")
    result = retarget(source, "walk", target, fps=30)
    from oslecs.retarget import sample_world, with_clip

    sk = target.skeleton
    times = np.unique(result.times).astype(float)
    world = sample_world(with_clip(target, result), result.name, times)
    rest = sk.rest_world
    for side in ("left", "right"):
        lo, f = sk.index(roles[f"{side}_lower_leg"]), sk.index(roles[f"{side}_foot"])
        assert sk.parents[f] not in (lo,)  # the foot hangs from the root, not from the shin
        offset = np.linalg.solve(rest[lo], rest[f][:, 3])  # where the foot sits in the shin's frame
        want = np.einsum("fab,b->fa", world[:, lo], offset)[:, :3]
        assert np.abs(world[:, f, :3, 3] - want).max() < 1e-4 * np.ptp(rest[:, :3, 3])
        assert np.ptp(world[:, f, :3, 3], axis=0).max() > 0.1 * np.ptp(rest[:, :3, 3])  # and it moves


def _bad_map(source, target):
    """Arms and legs swapped: a map a user might get wrong."""
    pairs = dict(auto_map(source, target, source_clip="walk").pairs)
    for side in ("Left", "Right"):
        for leg, arm in (("UpLeg", "Arm"), ("Leg", "ForeArm"), ("Foot", "Hand")):
            pairs[f"{side}{leg}"], pairs[f"{side}{arm}"] = f"{side}{arm}", f"{side}{leg}"
    return pairs


def test_an_implausible_result_warns_naming_joints_and_strict_raises():
    source, target = _walk(), oslecs.humanoid()
    pairs = _bad_map(source, target)
    with pytest.warns(RetargetWarning, match=r"walk:walk onto humanoid looks implausible: .*foot \(LeftHand\)"):
        retarget(source, "walk", target, pairs, fps=30)
    with pytest.raises(ApiError, match=r"looks implausible: .*below the ground"):
        retarget(source, "walk", target, pairs, fps=30, strict=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RetargetWarning)
        retarget(source, "walk", target, pairs, fps=30, check=False)  # asked not to judge
        retarget(source, "walk", target, fps=30)  # the automatic map is fine


def test_a_quadruped_is_said_to_be_one():
    fox = oslecs.load(asset("gltf/khronos/Fox.glb"))
    with pytest.warns(RetargetWarning, match="the target is no standing figure .* the clip stands it up"):
        retarget(_walk(), "walk", fox, fps=30)


def _map_args(pairs, base):
    return [a for t, s in pairs.items() if s != base[t] for a in ("--map", f"{t}={s or ''}")]


def test_cli_warns_and_strict_fails_without_writing(tmp_path, capsys):
    source, target = _walk(), oslecs.humanoid()
    base = auto_map(source, target, source_clip="walk").pairs
    args = ["retarget", _path(WALK), "humanoid", "--fps", "30", *_map_args(_bad_map(source, target), base)]
    out = tmp_path / "bad.bvh"
    assert main([*args, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "LeftHand" in err and out.exists()
    out.unlink()
    assert main([*args, "--out", str(out), "--strict"]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "implausible" in err and "--strict: nothing written" in err
    assert not out.exists()


def test_cli_print_map_shows_confidences(capsys):
    assert main(["retarget", _path(WALK), _path("gltf/khronos/CesiumMan.glb"), "--print-map"]) == 0
    text = capsys.readouterr().out
    header = next(line for line in text.splitlines() if line.startswith("target"))
    assert "conf" in header
    rows = {m.group(1): m.groups() for m in re.finditer(r"^(\S+) +(\S+) +(\S+) +([0-9.]+\??) ", text, re.M)}
    assert rows["Skeleton_neck_joint_2"][1:3] == ("Head", "head")  # its head, by the structure
    conf = {t: float(r[3].rstrip("?")) for t, r in rows.items()}
    assert all(0.0 < c <= 1.0 for c in conf.values())
    # a pair whose names agree with the structure is surer than one the structure alone found
    assert conf["leg_joint_L_2"] > conf["Skeleton_neck_joint_2"]
    flagged = {t for t, r in rows.items() if r[3].endswith("?")}
    listed = next(line for line in text.splitlines() if line.startswith("doubtful pairs"))
    assert flagged and flagged == set(listed.split(": ", 1)[1].split(", "))
    assert all(conf[t] < 0.6 for t in flagged) and all(conf[t] >= 0.6 for t in conf.keys() - flagged)


def test_preview_shows_the_skeleton_beside_the_character(tmp_path, monkeypatch):
    from PIL import Image

    from oslecs.retarget_preview import preview

    source, target = _walk(), oslecs.load(asset("gltf/khronos/CesiumMan.glb"))
    result = retarget(source, "walk", target, fps=30)
    out = tmp_path / "frames"
    summary = preview(source, "walk", target, result, out, size=(192, 108), seconds=0.3)
    files = sorted(out.iterdir())
    assert summary["frames"] == len(files) == 9
    img = np.asarray(Image.open(files[-1]).convert("RGB")).astype(int)
    sky, ground = img[2, 96], img[-3, 96]
    figure = (np.abs(img - sky).sum(axis=2) > 60) & (np.abs(img - ground).sum(axis=2) > 60)
    cols = np.flatnonzero(figure.any(axis=0))
    assert len(cols) and cols.min() < 96 < cols.max()  # something on each side of the middle
    assert figure[:, :80].sum() > 20 and figure[:, 112:].sum() > 20
    # and through the command line (its length capped for the test)
    import oslecs.retarget_preview as rp

    monkeypatch.setattr(rp, "MAX_SECONDS", 0.2)
    gif = tmp_path / "side.gif"
    assert main(["retarget", _path(WALK), _path("gltf/khronos/CesiumMan.glb"), "--preview", str(gif)]) == 0
    assert gif.stat().st_size > 0
    assert main(["retarget", _path(WALK), "humanoid", "--preview", str(tmp_path / "x.avi")]) == 2


SCENE = """
[models.walker]
path = "procedural:humanoid"

[[models.walker.retarget]]
source = "{source}"
name = "cmu"
map = {{ {pairs} }}{strict}

[[crowd]]
model = "walker"
clip = "cmu"

[output]
path = "out.mp4"
duration = 1
"""


def test_scene_files_warn_about_an_implausible_retarget_and_strict_makes_it_an_error(tmp_path, capsys):
    source, target = _walk(), oslecs.humanoid()
    base = auto_map(source, target, source_clip="walk").pairs
    bad = {t: s for t, s in _bad_map(source, target).items() if s != base[t]}
    pairs = ", ".join(f'"{t}" = "{s}"' for t, s in bad.items())
    path = tmp_path / "bad.toml"
    path.write_text(SCENE.format(source=asset(WALK), pairs=pairs, strict=""))
    assert main(["validate", str(path)]) == 0
    err = capsys.readouterr().err
    assert "warning: models.walker.retarget[0]: retargeting walk:walk onto humanoid looks implausible" in err
    assert "(line 5)" in err
    path.write_text(SCENE.format(source=asset(WALK), pairs=pairs, strict="\nstrict = true"))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "models.walker.retarget[0]" in err and "implausible" in err and "strict = true" in err


def test_the_three_rig_scene_walks_every_rig_the_way_the_source_goes():
    from pathlib import Path

    from oslecs.profile import model_profile
    from oslecs.runner import build as build_run
    from oslecs.scene import read_scene

    asset(WALK)
    scene = read_scene(Path(__file__).resolve().parents[1] / "scenes" / "retarget_rigs.toml")
    assert not scene.warnings
    run = build_run(scene)
    start, end = {}, {}
    for f in range(80):
        run.world.step(1 / 30 if f else 0.0)
        for g in run.groups:
            hips = model_profile(g.model).roles["hips"]
            p = run.world.joint_world_matrices(g.model)[0, hips, :3, 3].astype(float)
            (start if f == 0 else end)[g.model.name] = p
    assert len(start) == 4
    for name in start:
        d = end[name] - start[name]
        assert d[2] > 1.0 and abs(d[0]) < 0.3 * d[2], (name, d)  # all walk towards +z, side by side
    xs = sorted(p[0] for p in start.values())
    assert min(np.diff(xs)) > 1.0  # apart
