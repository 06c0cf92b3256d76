"""Automatic joint maps: name normalisation, the humanoid profile from topology, overrides."""

import numpy as np
import pytest

import oslecs
from oslecs import ApiError, Skeleton
from oslecs.joint_names import name_roles, normalize_name
from oslecs.jointmap import auto_map
from oslecs.profile import humanoid_profile, model_profile
from oslecs.transforms import quat_from_axis_angle, quat_to_matrix
from tests.rigs import local_rest
from tests.shared import asset


@pytest.mark.parametrize("name, side, core, helper", [
    ("mixamorig:LeftUpLeg", "left", "upleg", False),
    ("CC_Base_L_Thigh", "left", "thigh", False),
    ("CC_Base_R_ThighTwist01", "right", "thightwist01", True),
    ("CC_Base_L_ToeBaseShareBone", "left", "toebasesharebone", True),
    ("Bip01 L Thigh", "left", "thigh", False),
    ("Bip001 R Forearm", "right", "forearm", False),
    ("upperarm.L", "left", "upperarm", False),
    ("hand_r", "right", "hand", False),
    ("l_foot", "left", "foot", False),
    ("lhand", "left", "hand", False),
    ("RThumb", "right", "thumb", False),
    ("lowerback", "", "lowerback", False),
    ("Skeleton_arm_joint_L__4_", "left", "armjoint4", False),
    ("RL_BoneRoot", "", "boneroot", False),
    ("HeadTop_End", "", "headtopend", True),
    ("LeftToeBase_EndSite", "left", "toebaseendsite", True),
])
def test_normalize_name(name, side, core, helper):
    info = normalize_name(name)
    assert (info.side, info.core, info.helper) == (side, core, helper)


def test_name_roles_synonyms():
    assert name_roles("LeftHip") == {"left_upper_leg"}          # 3dsMax: the thigh
    assert name_roles("Hips") == {"hips"}
    assert name_roles("LeftShoulder") == {"left_clavicle", "left_upper_arm"}  # topology decides
    assert name_roles("RightCollar") == {"right_clavicle"}
    assert name_roles("thigh.R") == {"right_upper_leg"}
    assert name_roles("CC_Base_L_CalfTwist01") == set()


HUMANOID_ROLES = {
    "hips": "Hips", "chest": "Spine2", "head": "Head",
    "left_clavicle": "LeftShoulder", "left_upper_arm": "LeftArm", "left_forearm": "LeftForeArm",
    "left_hand": "LeftHand", "right_hand": "RightHand", "left_upper_leg": "LeftUpLeg",
    "left_lower_leg": "LeftLeg", "left_foot": "LeftFoot", "left_toe": "LeftToeBase", "right_toe": "RightToeBase",
}


def test_profile_of_the_procedural_humanoid():
    sk = oslecs.humanoid().skeleton
    p = humanoid_profile(sk)
    roles = {r: sk.names[j] for r, j in p.roles.items()}
    for role, name in HUMANOID_ROLES.items():
        assert roles[role] == name, role
    assert [sk.names[j] for j in p.chains["spine"]] == ["Spine", "Spine1"]
    assert [sk.names[j] for j in p.chains["neck"]] == ["Neck"]
    np.testing.assert_allclose(p.up, [0, 1, 0])
    np.testing.assert_allclose(p.forward, [0, 0, 1])


def _rotated_skeleton(sk, rot, names=None, rest_rotations=None):
    """``sk`` turned rigidly by the 3x3 ``rot``; optional new names and per-joint world frames."""
    world = sk.rest_world
    pos = world[:, :3, 3] @ rot.T
    frames = np.array([rot @ w[:3, :3] for w in world])
    if rest_rotations is not None:
        frames = frames @ rest_rotations
    t, q = local_rest(sk.parents, pos, frames)
    return Skeleton(names=names or sk.names, parents=sk.parents, rest_translation=t, rest_rotation=q,
                    rest_scale=np.ones((sk.num_joints, 3)))


def test_topology_decides_for_generic_names_and_z_up():
    sk = oslecs.humanoid().skeleton
    names = [f"bone{j:02d}" for j in range(sk.num_joints)]
    z_up = quat_to_matrix(quat_from_axis_angle([1.0, 0, 0], np.pi / 2))  # +Y -> +Z, +Z (forward) -> -Y
    other = _rotated_skeleton(sk, z_up, names)
    p = humanoid_profile(other)
    np.testing.assert_allclose(p.up, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(p.forward, [0, -1, 0], atol=1e-9)
    for role, name in HUMANOID_ROLES.items():
        if role != "head":  # without names the top leaf (HeadTop_End) is the head; Head is a neck joint
            assert p.roles[role] == sk.index(name), role
    assert p.roles["head"] == sk.index("HeadTop_End")
    jm = auto_map(sk, other)
    assert jm.source_of.tolist()[:5] == [0, 1, 2, 3, 4] and jm.pairs["bone06"] == "Head"
    assert jm.pairs["bone08"] == "LeftArm" and jm.pairs["bone19"] == "RightUpLeg"


def test_identity_map_and_describe():
    m = oslecs.humanoid()
    jm = auto_map(m, m)
    assert all(k == j for j, k in enumerate(jm.source_of) if m.skeleton.names[j] != "HeadTop_End")
    assert jm.pairs["HeadTop_End"] == "HeadTop_End"  # no role, the same name
    text = jm.describe()
    assert text.splitlines()[0].split() == ["target", "source", "role", "conf", "why"]
    assert "unmapped target joints" in text and "23 of 23 target joints mapped" in text


def test_overrides():
    m = oslecs.humanoid()
    jm = auto_map(m, m, overrides={"LeftHand": None, "RightHand": "LeftHand"})
    assert jm.pairs["LeftHand"] is None and jm.pairs["RightHand"] == "LeftHand"
    assert "LeftHand" in jm.unmapped_target
    assert jm.reasons[m.skeleton.index("RightHand")] == "override"
    with pytest.raises(ApiError, match="no joint named 'Nope'"):
        auto_map(m, m, overrides={"Nope": "Hips"})
    with pytest.raises(ApiError, match="source joint"):
        auto_map(m, m, overrides={"Hips": "Nope"})
    with pytest.raises(ApiError, match="dict"):
        auto_map(m, m, overrides=[("Hips", "Hips")])


# -- shared assets ---------------------------------------------------------------------------------

def _roles(model, clip=None):
    p = model_profile(model, clip)
    return {r: model.skeleton.names[j] for r, j in p.roles.items()}, p


def test_cmu_motionbuilder_profile():
    roles, p = _roles(oslecs.load(asset("bvh/cmu_motionbuilder/walk.bvh")))
    assert roles["hips"] == "Hips" and roles["chest"] == "Spine1" and roles["head"] == "Head"
    assert roles["left_clavicle"] == "LeftShoulder" and roles["left_upper_arm"] == "LeftArm"
    assert roles["left_hand"] == "LeftHand" and roles["right_upper_leg"] == "RightUpLeg"
    assert roles["left_toe"] == "LeftToeBase" and p.reference == "rest"


def test_cmu_3dsmax_shifted_names():
    roles, _ = _roles(oslecs.load(asset("bvh/cmu_3dsmax/131_01.bvh")))
    assert roles["left_upper_leg"] == "LeftHip" and roles["left_lower_leg"] == "LeftKnee"
    assert roles["left_foot"] == "LeftAnkle" and roles["left_toe"] == "LeftToe"
    assert roles["left_clavicle"] == "LeftCollar" and roles["left_upper_arm"] == "LeftShoulder"
    assert roles["left_forearm"] == "LeftElbow" and roles["right_upper_arm"] == "RightShoulder"
    jm = auto_map(oslecs.load(asset("bvh/cmu_3dsmax/131_01.bvh")), oslecs.humanoid())
    assert jm.pairs["LeftUpLeg"] == "LeftHip" and jm.pairs["LeftArm"] == "LeftShoulder"
    assert jm.pairs["LeftShoulder"] == "LeftCollar" and jm.pairs["RightLeg"] == "RightKnee"


@pytest.mark.parametrize("path", ["bvh/cmu_reallusion_cc/002_01.bvh", "bvh/cmu_reallusion_cc/005_02.bvh"])
def test_reallusion_cc_base(path):
    model = oslecs.load(asset(path))
    roles, p = _roles(model)
    assert p.reference.startswith("clip")  # the BVH rest offsets are bone-local: first frame used
    np.testing.assert_allclose(p.up, [0, 1, 0])
    assert roles["hips"] == "CC_Base_Hip" and roles["chest"] == "CC_Base_Spine02" and roles["head"] == "CC_Base_Head"
    for side, s in (("left", "L"), ("right", "R")):
        assert roles[f"{side}_upper_leg"] == f"CC_Base_{s}_Thigh"
        assert roles[f"{side}_lower_leg"] == f"CC_Base_{s}_Calf"
        assert roles[f"{side}_foot"] == f"CC_Base_{s}_Foot"
        assert roles[f"{side}_toe"] == f"CC_Base_{s}_ToeBase"
        assert roles[f"{side}_clavicle"] == f"CC_Base_{s}_Clavicle"
        assert roles[f"{side}_upper_arm"] == f"CC_Base_{s}_Upperarm"
        assert roles[f"{side}_forearm"] == f"CC_Base_{s}_Forearm"
        assert roles[f"{side}_hand"] == f"CC_Base_{s}_Hand"
    jm = auto_map(model, oslecs.humanoid())
    assert jm.pairs["Neck"] == "CC_Base_NeckTwist01"  # CC names its neck bones "twist"
    assert not any(("Twist" in (s or "") and "Neck" not in s) or "Share" in (s or "") for s in jm.pairs.values())


@pytest.mark.parametrize("path, prefix", [("gltf/khronos/CesiumMan.glb", "Skeleton_"), ("gltf/khronos/RiggedFigure.glb", "")])
def test_cesium_rigs_by_topology(path, prefix):
    model = oslecs.load(asset(path))
    roles, _ = _roles(model)
    assert roles["hips"] == f"{prefix}torso_joint_1" and roles["chest"] == "torso_joint_3"
    assert roles["head"] == f"{prefix}neck_joint_2"
    assert roles["left_upper_leg"] == "leg_joint_L_1" and roles["left_lower_leg"] == "leg_joint_L_2"
    assert roles["left_foot"] == "leg_joint_L_3" and roles["left_toe"] == "leg_joint_L_5"
    assert roles["right_foot"] == "leg_joint_R_3"
    assert roles["left_upper_arm"].startswith(f"{prefix}arm_joint_L") and "left_clavicle" not in roles
    assert roles["right_hand"].startswith(f"{prefix}arm_joint_R")
    jm = auto_map(oslecs.load(asset("bvh/cmu_motionbuilder/walk.bvh")), model)
    assert jm.pairs["leg_joint_L_1"] == "LeftUpLeg" and jm.pairs["leg_joint_R_5"] == "RightToeBase"
    assert jm.pairs[f"{prefix}torso_joint_1"] == "Hips" and jm.pairs["torso_joint_3"] == "Spine1"


def test_bob_md5_z_up_and_sides_from_the_pose():
    model = oslecs.load(asset("md5/bob/Bob.md5mesh"))
    roles, p = _roles(model)
    np.testing.assert_allclose(p.up, [0, 0, 1])
    np.testing.assert_allclose(p.forward, [0, -1, 0])
    assert roles["hips"] == "pubis" and roles["chest"] == "spine" and roles["head"] == "head"
    # Facing -Y with Z up, the character's left is +X, where Bob's ".R" joints are.
    assert roles["left_upper_arm"] == "upperarm.R" and roles["left_hand"] == "wrist.R"
    assert roles["left_upper_leg"] == "thigh.R" and roles["right_foot"] == "ankle.L" and roles["right_toe"] == "toe.L"
    assert "the pose wins" in p.notes["left_hand"]


def test_robot_ik_rig():
    model = oslecs.load(asset("gltf/quaternius/robot.glb"))
    roles, p = _roles(model)
    sk = model.skeleton
    assert roles["hips"] == "Body" and roles["chest"] == "Torso" and roles["head"] == "Head"
    assert roles["left_upper_leg"] == "UpperLeg.L" and roles["left_lower_leg"] == "LowerLeg.L"
    assert roles["left_clavicle"] == "Shoulder.L" and roles["left_upper_arm"] == "UpperArm.L"
    # No one hand joint: three palm bones start at the wrist. One plays the role; the map gives
    # the source's hand to all three, so the fingers turn together.
    assert roles["left_forearm"] == "LowerArm.L" and roles["left_hand"] in ("Palm1.L", "Palm2.L", "Palm3.L")
    jm = auto_map(oslecs.load(asset("bvh/cmu_motionbuilder/walk.bvh")), model)
    assert {jm.pairs[f"Palm{k}.L"] for k in (1, 2, 3)} == {"LeftHand"}
    # The feet hang from the root (IK): found by name, the bone and not the mesh node of that name.
    foot = p.roles["left_foot"]
    assert sk.names[foot] == "Foot.L" and sk.names[sk.parents[foot]] == "Bone"
    assert "IK-target foot" in p.notes["left_foot"] and p.ik_feet == ("left", "right")


def test_every_listed_skeleton_maps_onto_the_humanoid():
    target = oslecs.humanoid()
    for path in ["bvh/cmu_motionbuilder/walk.bvh", "bvh/cmu_3dsmax/131_01.bvh", "bvh/cmu_reallusion_cc/002_01.bvh",
                 "gltf/khronos/CesiumMan.glb", "gltf/khronos/RiggedFigure.glb", "md5/bob/Bob.md5mesh",
                 "gltf/quaternius/robot.glb"]:
        jm = auto_map(oslecs.load(asset(path)), target)
        for name in ["Hips", "Spine2", "Head", "LeftArm", "LeftForeArm", "LeftHand", "RightUpLeg", "RightLeg"]:
            assert jm.pairs[name] is not None, (path, name)
