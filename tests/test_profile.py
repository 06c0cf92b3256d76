"""The humanoid profile: every naming convention, rest pose, axis and unit; every shared rig."""

import warnings

import numpy as np
import pytest

import oslecs
from oslecs.profile import body_frame, humanoid_profile, model_profile
from tests.rigs import CONVENTIONS, build
from tests.shared import asset

VARIANTS = {
    "T": dict(pose="T"),
    "A": dict(pose="A"),
    "run": dict(pose="run"),
    "z-up cm armature": dict(pose="T", up="+Z", units=100, armature=True),
    "run, bone axes, facing -Z": dict(pose="run", bone_axes=True, facing_back=True),
    "A, z-up, 1/100, bone axes": dict(pose="A", up="+Z", units=0.01, bone_axes=True),
}


def _found(model, prof):
    names = model.skeleton.names
    out = {r: names[j] for r, j in prof.roles.items()}
    out["spine"] = [names[j] for j in prof.chains["spine"]]
    out["neck"] = [names[j] for j in prof.chains["neck"]]
    return out


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("convention", CONVENTIONS)
def test_every_convention_in_every_pose(convention, variant):
    model, roles = build(convention, **VARIANTS[variant])
    prof = model_profile(model)
    found = _found(model, prof)
    assert {r: found.get(r) for r in roles} == roles
    assert set(prof.roles) <= set(roles)  # nothing more: no role on a helper, a finger or an end
    up = np.array([0, 0, 1.0]) if VARIANTS[variant].get("up") == "+Z" else np.array([0, 1.0, 0])
    forward = np.array([0, 0, 1.0]) if not VARIANTS[variant].get("facing_back") else np.array([0, 0, -1.0])
    if VARIANTS[variant].get("up") == "+Z":
        forward = np.array([0, -forward[2], 0])
    np.testing.assert_allclose(prof.up, up, atol=1e-9)
    np.testing.assert_allclose(prof.forward, forward, atol=1e-9)


@pytest.mark.parametrize("convention", [c for c in CONVENTIONS if c not in ("quaternius", "biped", "mixamo",
                                                                             "makehuman")])
@pytest.mark.parametrize("variant", ["T", "run", "z-up cm armature"])
def test_without_names_the_structure_and_the_pose_decide(convention, variant):
    """Joints called j00, j01, ...: the same roles (sides from the toes or knees, clavicles aside:
    without a name a clavicle and a shoulder bone look alike). Left out, because no geometry can
    tell: Biped's pelvis above the branching joint and its neck below the arms, Mixamo's head
    joint below its end leaf, MakeHuman's shoulder bone in line with the upper arm, and joints
    that deform nothing (an unnamed end node of an IK leg) in a model without a skin."""
    plain, roles = build(convention, **VARIANTS[variant])
    rename = {n: f"j{k:02d}" for k, n in enumerate(plain.skeleton.names)}
    model, roles = build(convention, names=rename, **VARIANTS[variant])
    found = _found(model, model_profile(model))
    want = {r: v for r, v in roles.items() if not r.endswith("clavicle")}
    assert {r: found.get(r) for r in want} == want


@pytest.mark.parametrize("convention", [c for c, spec in CONVENTIONS.items() if spec["sided"].get("toe")])
def test_side_names_that_lie_lose_to_the_feet(convention):
    """Names from the viewer's side (Bob's .L limbs are on his right): toes that point forward win."""
    plain, roles = build(convention)
    swap = {}
    for r, name in roles.items():
        if r.startswith("left_"):
            swap[name], swap[roles["right_" + r[5:]]] = roles["right_" + r[5:]], name
    model, _ = build(convention, names=swap)
    prof = model_profile(model)
    names = model.skeleton.names
    for r, name in roles.items():
        if r.startswith(("left_", "right_")):
            assert names[prof.roles[r]] == swap[name], r  # the joint on that side, whatever it is called
            assert prof.confidence[r] < 0.6 and "the pose wins" in prof.notes[r]


def test_knees_bent_forward_tell_the_facing_in_a_running_pose_with_lying_names():
    plain, roles = build("blender", pose="run")
    swap = {}
    for r, name in roles.items():
        if r.startswith("left_"):
            swap[name], swap[roles["right_" + r[5:]]] = roles["right_" + r[5:]], name
    model, _ = build("blender", pose="run", names=swap)
    prof = model_profile(model)
    assert model.skeleton.names[prof.roles["left_upper_leg"]] == "UpperLeg.R"
    assert "knees" in prof.notes["left_upper_leg"]


def test_a_random_skeleton_with_humanoid_names_keeps_its_names():
    """No standing figure (random offsets): the pose is not evidence, the names decide."""
    from tests.test_effects import humanoid

    model = humanoid(3)
    prof = model_profile(model)
    assert model.skeleton.names[prof.roles["left_upper_leg"]] == "LeftUpLeg"


def test_body_frame_from_roles():
    model, _ = build("mixamo", up="+Z", facing_back=True)
    prof = model_profile(model)
    up, forward, left = body_frame(prof.positions, prof.roles)
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(forward, [0, 1, 0], atol=1e-9)  # facing -Z, turned Z-up: +Y
    np.testing.assert_allclose(left, np.cross(up, forward), atol=1e-12)
    tilted = quaternion_tilt(np.radians(20))  # 20 degrees off an axis: snapped
    up2, _, _ = body_frame(prof.positions @ tilted.T, prof.roles)
    np.testing.assert_allclose(up2, [0, 0, 1], atol=1e-9)
    tilted = quaternion_tilt(np.radians(40))  # 40 degrees: kept as it is
    up3, _, _ = body_frame(prof.positions @ tilted.T, prof.roles)
    assert 0.70 < up3 @ [0, 0, 1] < 0.85


def quaternion_tilt(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_helpers_fingers_and_ends_play_no_role():
    model, _ = build("unreal")
    prof = model_profile(model)
    names = {model.skeleton.names[j] for j in prof.roles.values()}
    assert not names & {"ik_foot_root", "ik_foot_l", "upperarm_twist_01_l", "calf_twist_01_l", "middle_01_l"}


def test_no_biped_no_profile():
    sk = oslecs.humanoid().skeleton
    arm = [sk.index(n) for n in ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand")]
    from oslecs.model import Skeleton

    part = Skeleton([sk.names[j] for j in arm], [-1, 0, 1, 2], sk.rest_world[arm, :3, 3] - sk.rest_world[arm[0], :3, 3],
                    np.tile([0, 0, 0, 1.0], (4, 1)), np.ones((4, 3)))
    assert not humanoid_profile(part).ok


# -- every shared rig: the role of every limb, head and hips joint, written down ----------------

def _sided(pattern, roles=("clavicle", "upper_arm", "forearm", "hand", "upper_leg", "lower_leg", "foot", "toe")):
    """``{left_x: name, right_x: name}`` from ``{role: (left, right)}``."""
    out = {}
    for role, (left, right) in pattern.items():
        assert role in roles
        out[f"left_{role}"], out[f"right_{role}"] = left, right
    return out


def _lr(fmt, left, right, **words):
    return {role: (fmt.format(S=left, W=w), fmt.format(S=right, W=w)) for role, w in words.items()}


MB = _lr("{S}{W}", "Left", "Right", clavicle="Shoulder", upper_arm="Arm", forearm="ForeArm", hand="Hand",
         upper_leg="UpLeg", lower_leg="Leg", foot="Foot", toe="ToeBase")
OLD = _lr("{S}{W}", "Left", "Right", clavicle="Collar", upper_arm="Shoulder", forearm="Elbow", hand="Wrist",
          upper_leg="Hip", lower_leg="Knee", foot="Ankle")
CC = _lr("CC_Base_{S}_{W}", "L", "R", clavicle="Clavicle", upper_arm="Upperarm", forearm="Forearm", hand="Hand",
         upper_leg="Thigh", lower_leg="Calf", foot="Foot", toe="ToeBase")
QUATERNIUS = _lr("{W}.{S}", "L", "R", clavicle="Shoulder", upper_arm="UpperArm", forearm="LowerArm",
                 upper_leg="UpperLeg", lower_leg="LowerLeg", foot="Foot")
MIXAMO = {r: tuple(f"mixamorig:{n}" for n in v) for r, v in MB.items()}
CESIUM_LEGS = {"upper_leg": ("leg_joint_L_1", "leg_joint_R_1"), "lower_leg": ("leg_joint_L_2", "leg_joint_R_2"),
               "foot": ("leg_joint_L_3", "leg_joint_R_3"), "toe": ("leg_joint_L_5", "leg_joint_R_5")}

#: What each shared rig's joints are, read off the file (names, tree, and a look at the model).
SHARED_ROLES = {
    "bvh/cmu_motionbuilder/walk.bvh": dict(hips="Hips", chest="Spine1", head="Head", **_sided(MB)),
    "bvh/cmu_motionbuilder/01_01.bvh": dict(hips="Hips", chest="Spine1", head="Head", **_sided(MB)),
    "bvh/cmu_3dsmax/131_01.bvh": dict(hips="Hips", chest="Chest2", head="Head",
                                      **_sided(dict(OLD, toe=("LeftToe", "RightToe")))),
    "bvh/cmu_3dsmax/131_03.bvh": dict(hips="Hips", chest="Chest2", head="Head",
                                      **_sided(dict(OLD, toe=("LeftToe", "RightToe")))),
    "bvh/misc/Boxing_Toes.bvh": dict(hips="Hips", chest="Chest", head="Head",
                                     **_sided(dict(OLD, toe=("LeftToes", "RightToes")))),
    "bvh/cmu_reallusion_cc/002_01.bvh": dict(hips="CC_Base_Hip", chest="CC_Base_Spine02", head="CC_Base_Head",
                                             **_sided(CC)),
    "bvh/cmu_reallusion_cc/002_03.bvh": dict(hips="CC_Base_Hip", chest="CC_Base_Spine02", head="CC_Base_Head",
                                             **_sided(CC)),
    "bvh/cmu_reallusion_cc/005_02.bvh": dict(hips="CC_Base_Hip", chest="CC_Base_Spine02", head="CC_Base_Head",
                                             **_sided(CC)),
    "bvh/bandai_namco/dataset-1_walk_normal_001.bvh": dict(
        hips="Hips", chest="Chest", head="Head",
        **_sided(_lr("{W}_{S}", "L", "R", clavicle="Shoulder", upper_arm="UpperArm", forearm="LowerArm", hand="Hand",
                     upper_leg="UpperLeg", lower_leg="LowerLeg", foot="Foot", toe="Toes"))),
    "bvh/perception_neuron/down_1Char00.bvh": dict(
        hips="Hips", chest="Spine3", head="Head", **_sided({r: v for r, v in MB.items() if r != "toe"})),
    "bvh/pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh": dict(hips="Hips", chest="Spine", head="Head", **_sided(MB)),
    "bvh/hmr_rigify/result.bvh": dict(
        hips="hips", chest="chest", head="head",
        **_sided(_lr("{W}.{S}", "L", "R", clavicle="shoulder", upper_arm="upper_arm", forearm="forearm", hand="hand",
                     upper_leg="thigh", lower_leg="shin", foot="foot", toe="toe"))),
    # No head joint: Neck1's bone runs to the top of the head (Human3.6M-style).
    "bvh/video2bvh/cxk.bvh": dict(hips="Hips", chest="Spine1", head="Neck1",
                                  **_sided({r: v for r, v in MB.items() if r != "toe"})),
    "gltf/khronos/CesiumMan.glb": dict(
        hips="Skeleton_torso_joint_1", chest="torso_joint_3", head="Skeleton_neck_joint_2",
        **_sided(dict(CESIUM_LEGS, upper_arm=("Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_R"),
                      forearm=("Skeleton_arm_joint_L__3_", "Skeleton_arm_joint_R__2_"),
                      hand=("Skeleton_arm_joint_L__2_", "Skeleton_arm_joint_R__3_")))),
    "gltf/khronos/RiggedFigure.glb": dict(
        hips="torso_joint_1", chest="torso_joint_3", head="neck_joint_2",
        **_sided(dict(CESIUM_LEGS, upper_arm=("arm_joint_L_1", "arm_joint_R_1"),
                      forearm=("arm_joint_L_2", "arm_joint_R_2"), hand=("arm_joint_L_3", "arm_joint_R_3")))),
    "gltf/mixamo/Soldier.glb": dict(hips="mixamorig:Hips", chest="mixamorig:Spine2", head="mixamorig:Head",
                                    **_sided(MIXAMO)),
    "gltf/mixamo/Michelle.glb": dict(hips="mixamorig:Hips", chest="mixamorig:Spine2", head="mixamorig:Head",
                                     **_sided(MIXAMO)),
    # IK-target feet hanging from the root; the hips are Body, where legs and spine branch.
    "gltf/quaternius/KnightCharacter.glb": dict(hips="Body", chest="Torso", head="Head",
                                                **_sided(dict(QUATERNIUS, hand=("Palm.L", "Palm.R")))),
    "gltf/quaternius/PlatformerCharacter.glb": dict(hips="Body", chest="Torso", head="Head",
                                                    **_sided(dict(QUATERNIUS, hand=("Fist.L", "Fist.R")))),
    # Three palm bones start at each wrist: any of them is the hand (the map gives all three the
    # source's hand, test_jointmap); the others are the mesh nodes' bones.
    "gltf/quaternius/robot.glb": dict(hips="Body", chest="Torso", head="Head", **_sided(QUATERNIUS)),
    "gltf/quaternius/RobotExpressive.glb": dict(hips="Body", chest="Torso", head="Head", **_sided(QUATERNIUS)),
    # UUID names: structure and geometry only. Its arms have no elbow (a yoke, then the arm);
    # the left one ends in three claws, one of which reads as the hand.
    "gltf/reexported/BrainStem.glb": dict(
        hips="4B61487F-9B4A-47E4-A4A0-1EFFF28DEBE8", chest="04DB266A-6B70-4489-9EDD-FADB222E4103",
        head="B1CFEED7-3FA1-4EEA-A507-BDA9CD0C7A11",
        **_sided({"upper_arm": ("608341CF-4DA5-4F54-A664-4C1FFED36362", "01B9EA20-056E-4737-8135-57A976639E5E"),
                  "forearm": ("A7B62489-380F-4A27-BEC5-C119807B3554", "FC318413-5127-4F92-9C01-047E7F3B212E"),
                  "upper_leg": ("BDE04B4E-9E2F-4F72-930C-4E6B18F1705F", "9375B114-C306-4A9A-84FE-634E9B246642"),
                  "lower_leg": ("B9423002-11BE-44CF-872F-BF2D2E4D9958", "CAE8C114-CEA6-4416-8FFC-2F55B2663CE7"),
                  "foot": ("55D4F8F7-EA06-4A27-B799-E60A1E95F169", "8563313C-CB19-4C36-BB4B-CD7B3CB94FE5"),
                  "toe": ("A1713083-DF8B-45A9-9BEA-3F7EFD640F9F", "F8AD4531-182E-4D13-9CE7-D6E6CD96DBAB")}),
        left_hand="B27E5353-5625-4C3D-9E3C-754645C0D0A7"),
    # A blob with stub feet and flipper hands: hips where feet and body branch.
    "gltf/greenman/greenman.glb": dict(hips="root", chest="body_low", head="body_up",
                                       **_sided({"hand": ("hand_L", "hand_R"), "upper_leg": ("hip_L", "hip_R"),
                                                 "lower_leg": ("leg_L", "leg_R")})),
    # Bob's ".L" limbs are on his right (his toes and his face point -Y): the pose wins.
    "md5/bob/Bob.md5mesh": dict(
        hips="pubis", chest="spine", head="head",
        **_sided(_lr("{W}.{S}", "R", "L", upper_arm="upperarm", forearm="forearm", hand="wrist", upper_leg="thigh",
                     lower_leg="shin", foot="ankle", toe="toe"))),
}
HAND_ANY = {"gltf/quaternius/robot.glb": ("Palm1", "Palm2", "Palm3"),
            "gltf/quaternius/RobotExpressive.glb": ("Palm1", "Palm2", "Palm3")}


def load_shared(path):
    """A shared asset (or ``"humanoid"``), loaded without its format warnings (Boxing_Toes.bvh
    declares one frame fewer than it holds)."""
    if path == "humanoid":
        return oslecs.humanoid()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", oslecs.FormatWarning)
        return oslecs.load(asset(path))


@pytest.mark.parametrize("path", SHARED_ROLES)
def test_every_shared_rig(path):
    model = load_shared(path)
    prof = model_profile(model)
    found = {r: model.skeleton.names[j] for r, j in prof.roles.items()}
    want = dict(SHARED_ROLES[path])
    if path in HAND_ANY:
        for side, s in (("left", "L"), ("right", "R")):
            assert found.pop(f"{side}_hand") in {f"{p}.{s}" for p in HAND_ANY[path]}
    assert found == want


def test_the_fox_is_not_a_standing_figure():
    prof = model_profile(load_shared("gltf/khronos/Fox.glb"))
    assert prof.ok and prof.upright is False


@pytest.mark.parametrize("path", ["bvh/cmu_reallusion_cc/002_01.bvh", "bvh/bandai_namco/dataset-1_walk_normal_001.bvh"])
def test_a_rest_pose_that_is_no_figure_reads_the_first_frame(path):
    """CC_Base offsets are bone-local; Bandai Namco's point along +X (Maya joint orient)."""
    prof = model_profile(load_shared(path))
    assert prof.reference.startswith("clip") and prof.upright
    np.testing.assert_allclose(prof.up, [0, 1, 0])
