"""Synthetic humanoid rigs in the naming and structure conventions people's files use.

:func:`build` makes a rig of a convention in a rest pose (T, A, or a running pose), with
optional arbitrary bone axes, up axis, units and an armature root with its own rotation and
scale, and returns the Model with the roles it was built with (the expected answer of the
humanoid profile). :func:`write_glb` writes one as a skinned glTF file with the nodes a
Blender export adds (an armature node, mesh nodes, IK targets and poles without weights).
"""

from __future__ import annotations

import numpy as np

from oslecs.model import Model, Skeleton
from oslecs.procedural import bone_mesh
from oslecs.transforms import matrix_to_quat, quat_from_axis_angle, quat_to_matrix


def local_rest(parents, positions, frames):
    """``(translations (J, 3), rotations (J, 4) xyzw)``: the local rest transforms that put joint ``j``
    at ``positions[j]`` with the world frame ``frames[j]`` (3, 3), parents before children."""
    t = np.empty_like(positions)
    q = np.empty((len(parents), 4))
    for j, p in enumerate(parents):
        if p < 0:
            t[j], r = positions[j], frames[j]
        else:
            t[j] = frames[p].T @ (positions[j] - positions[p])
            r = frames[p].T @ frames[j]
        q[j] = matrix_to_quat(r)
    return t, q

# Canonical T-pose, metres, Y up, facing +Z, the figure's left towards +X (left side given).
_LEFT = {
    "pelvis_side": (0.05, 0.93, 0.0), "upper_leg": (0.09, 0.90, 0.0), "lower_leg": (0.09, 0.50, 0.012),
    "foot": (0.09, 0.08, -0.01), "toe": (0.09, 0.02, 0.13), "toe_end": (0.09, 0.02, 0.20),
    "clavicle": (0.03, 1.42, 0.02), "upper_arm": (0.17, 1.45, 0.0), "forearm": (0.45, 1.45, -0.012),
    "hand": (0.70, 1.45, 0.0), "finger1": (0.78, 1.45, 0.0), "finger2": (0.82, 1.45, 0.0),
    "thumb": (0.73, 1.44, 0.04),
}
_CENTRE = {"root": (0.0, 0.0, 0.0), "hips": (0.0, 0.95, 0.0), "pelvis_single": (0.0, 0.93, 0.0),
           "chest": (0.0, 1.35, 0.0), "head": (0.0, 1.60, 0.01), "head_end": (0.0, 1.78, 0.01)}
SIDES = ("left", "right")


def _sided(fmt: dict):
    return lambda slot, side: fmt[slot][0 if side == "left" else 1] if fmt.get(slot) else None


def _pair(pattern, left, right):
    return (pattern.format(S=left), pattern.format(S=right))


def _limbs(pattern, left, right, names):
    """``{slot: (left name, right name)}`` from ``{slot: word}`` and a ``"{S}"`` pattern."""
    return {slot: _pair(pattern.replace("{W}", word), left, right) if word else None for slot, word in names.items()}


#: Conventions: centre names, spine/neck chains, sided names, structure quirks.
CONVENTIONS = {
    "mixamo": dict(
        hips="mixamorig:Hips", spine=["mixamorig:Spine", "mixamorig:Spine1"], chest="mixamorig:Spine2",
        neck=["mixamorig:Neck"], head="mixamorig:Head", head_end="mixamorig:HeadTop_End",
        sided=_limbs("mixamorig:{S}{W}", "Left", "Right", dict(
            clavicle="Shoulder", upper_arm="Arm", forearm="ForeArm", hand="Hand", finger1="HandMiddle1",
            finger2="HandMiddle2", thumb="HandThumb1", upper_leg="UpLeg", lower_leg="Leg", foot="Foot", toe="ToeBase",
            toe_end="Toe_End"))),
    "humanik": dict(
        hips="Hips", spine=["Spine", "Spine1", "Spine2"], chest="Spine3", neck=["Neck", "Neck1"], head="Head",
        sided=_limbs("{S}{W}", "Left", "Right", dict(
            clavicle="Shoulder", upper_arm="Arm", forearm="ForeArm", hand="Hand", finger1="HandIndex1",
            finger2="HandIndex2", thumb="HandThumb1", upper_leg="UpLeg", lower_leg="Leg", foot="Foot", toe="ToeBase")),
        twists={"upper_arm": _pair("{S}ArmRoll", "Left", "Right"),
                "upper_leg": _pair("{S}UpLegRoll", "Left", "Right")}),
    "biped": dict(
        root="Bip01", hips="Bip01 Pelvis", spine=["Bip01 Spine", "Bip01 Spine1"], chest="Bip01 Spine2",
        neck=["Bip01 Neck"], head="Bip01 Head", head_end="Bip01 HeadNub", legs_from="spine0", arms_from="neck0",
        root_at="hips",
        sided=_limbs("Bip01 {S} {W}", "L", "R", dict(
            clavicle="Clavicle", upper_arm="UpperArm", forearm="Forearm", hand="Hand", finger1="Finger2",
            finger2="Finger21", thumb="Finger0", upper_leg="Thigh", lower_leg="Calf", foot="Foot", toe="Toe0",
            toe_end="Toe0Nub"))),
    "unreal": dict(
        root="root", hips="pelvis", spine=["spine_01", "spine_02"], chest="spine_03", neck=["neck_01"], head="head",
        sided=_limbs("{W}_{S}", "l", "r", dict(
            clavicle="clavicle", upper_arm="upperarm", forearm="lowerarm", hand="hand", finger1="middle_01",
            finger2="middle_02", thumb="thumb_01", upper_leg="thigh", lower_leg="calf", foot="foot", toe="ball")),
        twists={"upper_arm": _pair("upperarm_twist_01_{S}", "l", "r"),
                "lower_leg": _pair("calf_twist_01_{S}", "l", "r")},
        helpers=["ik_foot_root", "ik_foot_l", "ik_foot_r"]),
    "rigify": dict(
        hips="DEF-spine", spine=["DEF-spine.001", "DEF-spine.002"], chest="DEF-spine.003",
        neck=["DEF-spine.004", "DEF-spine.005"], head="DEF-spine.006",
        sided=_limbs("DEF-{W}.{S}", "L", "R", dict(
            clavicle="shoulder", upper_arm="upper_arm", forearm="forearm", hand="hand", finger1="f_middle.01",
            finger2="f_middle.02", thumb="thumb.01", upper_leg="thigh", lower_leg="shin", foot="foot", toe="toe")),
        segments={"upper_arm": _pair("DEF-upper_arm.{S}.001", "L", "R"),
                  "upper_leg": _pair("DEF-thigh.{S}.001", "L", "R")},
        leaves={"hips": _pair("DEF-pelvis.{S}", "L", "R")}),
    "vrm": dict(
        hips="hips", spine=["spine", "chest"], chest="upperChest", neck=["neck"], head="head",
        sided=_limbs("{S}{W}", "left", "right", dict(
            clavicle="Shoulder", upper_arm="UpperArm", forearm="LowerArm", hand="Hand", finger1="MiddleProximal",
            finger2="MiddleIntermediate", thumb="ThumbProximal", upper_leg="UpperLeg", lower_leg="LowerLeg",
            foot="Foot", toe="Toes"))),
    "vroid": dict(
        hips="J_Bip_C_Hips", spine=["J_Bip_C_Spine", "J_Bip_C_Chest"], chest="J_Bip_C_UpperChest",
        neck=["J_Bip_C_Neck"], head="J_Bip_C_Head",
        sided=_limbs("J_Bip_{S}_{W}", "L", "R", dict(
            clavicle="Shoulder", upper_arm="UpperArm", forearm="LowerArm", hand="Hand", finger1="Middle1",
            finger2="Middle2", thumb="Thumb1", upper_leg="UpperLeg", lower_leg="LowerLeg", foot="Foot",
            toe="ToeBase"))),
    "smpl": dict(
        hips="Pelvis", spine=["Spine1", "Spine2"], chest="Spine3", neck=["Neck"], head="Head",
        sided=_limbs("{S}_{W}", "L", "R", dict(
            clavicle="Collar", upper_arm="Shoulder", forearm="Elbow", hand="Wrist", finger1="Hand", finger2=None,
            thumb=None, upper_leg="Hip", lower_leg="Knee", foot="Ankle", toe="Foot"))),
    "reallusion": dict(
        root="CC_Base_BoneRoot", hips="CC_Base_Hip", pelvis_single="CC_Base_Pelvis",
        spine=["CC_Base_Waist", "CC_Base_Spine01"], chest="CC_Base_Spine02",
        neck=["CC_Base_NeckTwist01", "CC_Base_NeckTwist02"], head="CC_Base_Head",
        sided=_limbs("CC_Base_{S}_{W}", "L", "R", dict(
            clavicle="Clavicle", upper_arm="Upperarm", forearm="Forearm", hand="Hand", finger1="Mid1", finger2="Mid2",
            thumb="Thumb1", upper_leg="Thigh", lower_leg="Calf", foot="Foot", toe="ToeBase")),
        twists={"upper_arm": _pair("CC_Base_{S}_UpperarmTwist01", "L", "R"),
                "upper_leg": _pair("CC_Base_{S}_ThighTwist01", "L", "R")}),
    "daz": dict(
        hips="hip", pelvis_single="pelvis", spine=["abdomenLower", "abdomenUpper", "chestLower"], chest="chestUpper",
        neck=["neckLower", "neckUpper"], head="head",
        sided=_limbs("{S}{W}", "l", "r", dict(
            clavicle="Collar", upper_arm="ShldrBend", forearm="ForearmBend", hand="Hand", finger1="Mid1",
            finger2="Mid2", thumb="Thumb1", upper_leg="ThighBend", lower_leg="Shin", foot="Foot", toe="Toe")),
        segments={"upper_arm": _pair("{S}ShldrTwist", "l", "r"), "forearm": _pair("{S}ForearmTwist", "l", "r"),
                  "upper_leg": _pair("{S}ThighTwist", "l", "r")}),
    "biovision": dict(  # old mocap: a joint named after where its bone starts
        hips="Hips", spine=[], chest="Chest", neck=["Neck"], head="Head",
        sided=_limbs("{S}{W}", "Left", "Right", dict(
            clavicle="Collar", upper_arm="Shoulder", forearm="Elbow", hand="Wrist", finger1=None, finger2=None,
            thumb=None, upper_leg="Hip", lower_leg="Knee", foot="Ankle", toe="Toe"))),
    "kinect": dict(
        hips="SpineBase", spine=["SpineMid"], chest="SpineShoulder", neck=["Neck"], head="Head",
        sided=_limbs("{W}{S}", "Left", "Right", dict(
            clavicle=None, upper_arm="Shoulder", forearm="Elbow", hand="Wrist", finger1="Hand", finger2="HandTip",
            thumb="Thumb", upper_leg="Hip", lower_leg="Knee", foot="Ankle", toe="Foot"))),
    "xsens": dict(
        hips="Pelvis", spine=["L5", "L3", "T12"], chest="T8", neck=["Neck"], head="Head",
        sided=_limbs("{S}{W}", "Left", "Right", dict(
            clavicle="Shoulder", upper_arm="UpperArm", forearm="ForeArm", hand="Hand", finger1=None, finger2=None,
            thumb=None, upper_leg="UpperLeg", lower_leg="LowerLeg", foot="Foot", toe="Toe"))),
    "optitrack": dict(
        hips="Hip", spine=["Ab"], chest="Chest", neck=["Neck"], head="Head",
        sided=_limbs("{S}{W}", "L", "R", dict(
            clavicle="Shoulder", upper_arm="UArm", forearm="FArm", hand="Hand", finger1=None, finger2=None, thumb=None,
            upper_leg="Thigh", lower_leg="Shin", foot="Foot", toe="Toe"))),
    "makehuman": dict(
        hips="root", spine=["spine05", "spine04", "spine03", "spine02"], chest="spine01", neck=["neck01", "neck02"],
        head="head",
        sided=_limbs("{W}.{S}", "L", "R", dict(
            clavicle="clavicle", upper_arm="upperarm01", forearm="lowerarm01", hand="wrist", finger1="finger3-1",
            finger2="finger3-2", thumb="finger1-1", upper_leg="upperleg01", lower_leg="lowerleg01", foot="foot",
            toe="toe1-1")),
        pelvis_side=_pair("pelvis.{S}", "L", "R"),
        before={"upper_arm": _pair("shoulder01.{S}", "L", "R")}),
    "source": dict(
        hips="ValveBiped.Bip01_Pelvis", spine=["ValveBiped.Bip01_Spine", "ValveBiped.Bip01_Spine1",
                                               "ValveBiped.Bip01_Spine2"], chest="ValveBiped.Bip01_Spine4",
        neck=["ValveBiped.Bip01_Neck1"], head="ValveBiped.Bip01_Head1",
        sided=_limbs("ValveBiped.Bip01_{S}_{W}", "L", "R", dict(
            clavicle="Clavicle", upper_arm="UpperArm", forearm="Forearm", hand="Hand", finger1="Finger2",
            finger2="Finger21", thumb="Finger0", upper_leg="Thigh", lower_leg="Calf", foot="Foot", toe="Toe0"))),
    "cmu": dict(  # MotionBuilder-friendly CMU: hip bones from the hips to each thigh
        hips="Hips", spine=["LowerBack", "Spine"], chest="Spine1", neck=["Neck", "Neck1"], head="Head",
        sided=_limbs("{S}{W}", "Left", "Right", dict(
            clavicle="Shoulder", upper_arm="Arm", forearm="ForeArm", hand="Hand", finger1="HandIndex1", finger2=None,
            thumb=None, upper_leg="UpLeg", lower_leg="Leg", foot="Foot", toe="ToeBase")),
        pelvis_side=_pair("{S}HipJoint", "L", "R")),
    "quaternius": dict(  # Blender (FBX2glTF) export with IK-target feet hanging from the root
        root="Root", hips="Body", spine=["Hips", "Abdomen"], chest="Torso", neck=["Neck"], head="Head",
        ik_feet=True,
        sided=_limbs("{W}.{S}", "L", "R", dict(
            clavicle="Shoulder", upper_arm="UpperArm", forearm="LowerArm", hand="Palm", finger1="Index1",
            finger2="Index2", thumb="Thumb1", upper_leg="UpperLeg", lower_leg="LowerLeg", foot="Foot", toe=None)),
        helpers=["PoleTarget.L", "PoleTarget.R"]),
    "blender": dict(  # the rig of the issue: plain names, the hips bone called Root
        hips="Root", spine=["LowerSpine", "UpperSpine"], chest="Chest", neck=["Neck"], head="Head",
        sided=_limbs("{W}.{S}", "L", "R", dict(
            clavicle="Shoulder", upper_arm="UpperArm", forearm="LowerArm", hand="Hand", finger1=None, finger2=None,
            thumb=None, upper_leg="UpperLeg", lower_leg="LowerLeg", foot="Foot", toe="Toe")),
        helpers=["IKLegPole.L", "IKLegTarget.L", "IKLegPole.R", "IKLegTarget.R"], helpers_from="hips"),
    "numbered": dict(  # Cesium-like: a body-part word and a number
        hips="torso_joint_1", spine=["torso_joint_2"], chest="torso_joint_3", neck=["neck_joint_1"],
        head="neck_joint_2",
        sided={"upper_arm": ("arm_joint_L_1", "arm_joint_R_1"), "forearm": ("arm_joint_L_2", "arm_joint_R_2"),
               "hand": ("arm_joint_L_3", "arm_joint_R_3"), "upper_leg": ("leg_joint_L_1", "leg_joint_R_1"),
               "lower_leg": ("leg_joint_L_2", "leg_joint_R_2"), "foot": ("leg_joint_L_3", "leg_joint_R_3"),
               "toe": ("leg_joint_L_5", "leg_joint_R_5")}),
}
LIMB_SLOTS = ("clavicle", "upper_arm", "forearm", "hand", "upper_leg", "lower_leg", "foot", "toe")


def _pose_rotations(pose: str) -> dict:
    """Local rotations (3x3, in figure axes, about each joint) of a rest pose, by slot and side."""
    if pose == "T":
        return {}
    rot = {}

    def r(axis, deg):
        return quat_to_matrix(quat_from_axis_angle(np.array(axis, float), np.radians(deg)))

    if pose == "A":
        rot[("upper_arm", "left")] = r([0, 0, 1], -45)
        rot[("upper_arm", "right")] = r([0, 0, 1], 45)
    elif pose == "run":  # one leg forward, the other bent back; arms down and forward, elbows bent
        rot[("upper_leg", "left")] = r([1, 0, 0], -35)
        rot[("lower_leg", "left")] = r([1, 0, 0], 40)
        rot[("upper_leg", "right")] = r([1, 0, 0], 25)
        rot[("lower_leg", "right")] = r([1, 0, 0], 85)
        rot[("foot", "right")] = r([1, 0, 0], 30)
        for side, sign in (("left", -1), ("right", 1)):
            rot[("upper_arm", side)] = r([0, 1, 0], sign * 35) @ r([0, 0, 1], sign * 70)
            rot[("forearm", side)] = r([0, 1, 0], sign * 60)
        rot[("spine", 0)] = r([1, 0, 0], 10)
    else:
        raise ValueError(pose)
    return rot


def build(convention: str, pose: str = "T", *, up: str = "+Y", units: float = 1.0, armature: bool = False,
          bone_axes: bool = False, facing_back: bool = False, names=None, seed: int = 0):
    """``(model, roles)``: a rig of ``convention`` and the joint name of every role it has.

    ``roles`` holds ``hips``, ``chest``, ``head``, ``spine`` and ``neck`` (lists) and
    ``left_upper_arm``, ... for the sided roles the convention has. ``up`` "+Z" turns the figure
    Z-up; ``units`` scales it (100: centimetres); ``armature`` puts those in the rest transform of
    an extra root joint (as FBX2glTF exports do) instead of in the positions; ``facing_back``
    turns the figure to face -Z; ``names`` maps names to other names (say, lies about sides).
    """
    c = CONVENTIONS[convention]
    sided = c["sided"]
    joints = []  # (name, parent name, figure position, slot, side)

    def add(name, parent, pos, slot=None, side=None):
        joints.append((name, parent, np.array(pos, float), slot, side))
        return name

    centre = dict(_CENTRE)
    root_parent = None
    if c.get("root"):
        at = centre["hips"] if c.get("root_at") == "hips" else centre["root"]
        root_parent = add(c["root"], None, at, "root")
    hips = add(c["hips"], root_parent, centre["hips"], "hips")
    chain = c["spine"]
    spine_names = []
    prev = hips
    n = len(chain) + 1
    for k, name in enumerate(chain):
        prev = add(name, prev, (0.0, centre["hips"][1] + (k + 1) * (centre["chest"][1] - centre["hips"][1]) / n, 0.0),
                   "spine", k)
        spine_names.append(name)
    chest = add(c["chest"], prev, centre["chest"], "chest")
    prev = chest
    necks = c["neck"]
    for k, name in enumerate(necks):
        prev = add(name, prev, (0.0, centre["chest"][1] + (k + 1) * (centre["head"][1] - centre["chest"][1])
                                / (len(necks) + 1), 0.005), "neck", k)
    head = add(c["head"], prev, centre["head"], "head")
    if c.get("head_end"):
        add(c["head_end"], head, centre["head_end"], "head_end")
    legs_parent = spine_names[0] if c.get("legs_from") == "spine0" else hips
    arms_parent = necks[0] if c.get("arms_from") == "neck0" else chest
    if c.get("pelvis_single"):
        legs_parent = add(c["pelvis_single"], legs_parent, centre["pelvis_single"], "pelvis_single")
    for si, side in enumerate(SIDES):
        sign = 1.0 if side == "left" else -1.0

        def p(slot):
            x, y, z = _LEFT[slot]
            return (sign * x, y, z)

        def nm(slot):
            v = sided.get(slot)
            return v[si] if v else None

        def limb(parent, bones, side, si):
            """The joints of ``bones`` ((slot, next slot) pairs) below ``parent``, with the
            convention's twist joints beside and segment joints between them; the last parent."""
            for slot, nxt in bones:
                parent = add(nm(slot), parent, p(slot), slot, side)
                middle = (np.array(p(slot)) + np.array(p(nxt))) / 2
                if c.get("twists", {}).get(slot):
                    add(c["twists"][slot][si], parent, middle + [0, 0, 0.001], "twist", side)
                if c.get("segments", {}).get(slot):
                    parent = add(c["segments"][slot][si], parent, middle, "segment", side)
            return parent

        # arm
        parent = arms_parent
        if nm("clavicle"):
            parent = add(nm("clavicle"), parent, p("clavicle"), "clavicle", side)
        if c.get("before", {}).get("upper_arm"):
            mid = (np.array(p("clavicle")) + np.array(p("upper_arm"))) / 2
            parent = add(c["before"]["upper_arm"][si], parent, mid + [0, 0.01, 0], "before_upper_arm", side)
        parent = limb(parent, (("upper_arm", "forearm"), ("forearm", "hand")), side, si)
        hand = add(nm("hand"), parent, p("hand"), "hand", side)
        if nm("finger1"):
            f1 = add(nm("finger1"), hand, p("finger1"), "finger", side)
            if nm("finger2"):
                add(nm("finger2"), f1, p("finger2"), "finger", side)
        if nm("thumb"):
            add(nm("thumb"), hand, p("thumb"), "finger", side)
        # leg
        parent = legs_parent
        if c.get("pelvis_side"):
            parent = add(c["pelvis_side"][si], parent, p("pelvis_side"), "pelvis_side", side)
        parent = limb(parent, (("upper_leg", "lower_leg"), ("lower_leg", "foot")), side, si)
        if c.get("ik_feet"):
            add(f"{nm('lower_leg')}_end", parent, p("foot"), "end", side)
            parent = root_parent
        foot = add(nm("foot"), parent, p("foot"), "foot", side)
        if nm("toe"):
            toe = add(nm("toe"), foot, p("toe"), "toe", side)
            if nm("toe_end"):
                add(nm("toe_end"), toe, p("toe_end"), "toe_end", side)
        else:
            add(f"{nm('foot')}_end", foot, p("toe_end"), "end", side)
        for leaf in c.get("leaves", {}).get("hips", ()) if si == 0 else ():
            add(leaf, hips, (0.06 if leaf.endswith("L") else -0.06, 0.9, -0.03), "leaf", None)
    for k, name in enumerate(c.get("helpers", [])):  # IK targets and poles that reach the ground
        parent = hips if c.get("helpers_from") == "hips" else (root_parent or hips)
        if name == "ik_foot_root":
            add(name, parent, (0.0, 0.0, 0.0), "helper")
            continue
        x = (0.09 if ("L" in name.split(".")[-1] or name.endswith("_l")) else -0.09)
        pole = "pole" in name.lower()
        par = "ik_foot_root" if name.startswith("ik_foot_") else parent
        add(name, par, (x, 0.5 if pole else 0.08, 0.4 if pole else -0.01), "helper")
    return _assemble(c, joints, pose, up, units, armature, bone_axes, facing_back, names, seed)


def _assemble(c, joints, pose, up, units, armature, bone_axes, facing_back, names, seed):
    index = {j[0]: k for k, j in enumerate(joints)}
    parents = [index[j[1]] if j[1] is not None else -1 for j in joints]
    pos = np.array([j[2] for j in joints])
    rots = _pose_rotations(pose)
    world = np.tile(np.eye(3), (len(joints), 1, 1))
    posed = pos.copy()
    for k, (name, parent, _, slot, side) in enumerate(joints):
        key = (slot, side)
        local = rots.get(key, np.eye(3))
        p = parents[k]
        if p >= 0:
            world[k] = world[p] @ local
            posed[k] = posed[p] + world[p] @ (pos[k] - pos[p])
        else:
            world[k] = local
    if c.get("ik_feet"):  # the IK foot sits at the posed end of its lower leg
        for k, (name, parent, _, slot, side) in enumerate(joints):
            if slot == "foot":
                end = next(i for i, j in enumerate(joints) if j[3] == "end" and j[4] == side and "LowerLeg" in j[0])
                shift = posed[end] - posed[k]
                for d in [k] + [i for i in range(len(joints)) if _below(parents, i, k)]:
                    posed[d] += shift
    turn = np.eye(3)
    if facing_back:
        turn = quat_to_matrix(quat_from_axis_angle(np.array([0.0, 1, 0]), np.pi))
    if up == "+Z":
        turn = quat_to_matrix(quat_from_axis_angle(np.array([1.0, 0, 0]), np.pi / 2)) @ turn
    rng = np.random.default_rng(seed)
    frames = quat_to_matrix(rng.normal(size=(len(joints), 4))) if bone_axes else np.tile(np.eye(3), (len(joints), 1, 1))
    fig = posed @ (turn.T if not armature else np.eye(3))
    if not armature:
        fig = fig * units
    frames = np.array([(turn if not armature else np.eye(3)) @ f for f in frames])
    t, q = local_rest(parents, fig, frames)
    all_names = [(names or {}).get(j[0], j[0]) for j in joints]
    scale = np.ones((len(joints), 3))
    if armature:  # an extra root carrying the up axis and the units, as FBX2glTF writes
        all_names = ["Armature"] + all_names
        parents = [-1] + [p + 1 for p in parents]
        t = np.concatenate([np.zeros((1, 3)), t])
        q = np.concatenate([matrix_to_quat(turn)[None], q])
        scale = np.concatenate([np.full((1, 3), units), scale])
    sk = Skeleton(all_names, parents, t, q, scale)
    model = Model(f"synthetic_{c['hips']}", sk, bone_mesh(sk), {}, up_axis=up)
    return model, _roles(c, joints, names)


def _below(parents, i, k):
    p = parents[i]
    while p >= 0:
        if p == k:
            return True
        p = parents[p]
    return False


def _roles(c, joints, names):
    rename = names or {}
    out = {"hips": c["hips"], "chest": c["chest"], "head": c["head"], "spine": list(c["spine"]),
           "neck": list(c["neck"])}
    for si, side in enumerate(SIDES):
        for slot in LIMB_SLOTS:
            v = c["sided"].get(slot)
            if v:
                out[f"{side}_{slot}"] = v[si]
    return {k: ([rename.get(x, x) for x in v] if isinstance(v, list) else rename.get(v, v)) for k, v in out.items()}


def write_glb(model, path, *, inert=(), armature_rotation=(0.0, 0.0, 0.0, 1.0), armature_scale=1.0):
    """Write ``model``'s skeleton as a skinned glTF binary, the way Blender exports a character:
    an ``Armature`` node (with ``armature_rotation`` xyzw and ``armature_scale``) above the
    bones, two mesh nodes (``Body``, ``Eyes``) beside them, every bone in the skin, and a box of
    vertices weighted to each bone but those named in ``inert`` (IK targets, poles: no weight)."""
    import json
    import struct

    sk = model.skeleton
    n = sk.num_joints
    rest = sk.rest_world
    q = np.asarray(armature_rotation, float)
    arm = np.eye(4)
    arm[:3, :3] = quat_to_matrix(q) * armature_scale
    world = np.einsum("ab,jbc->jac", arm, rest)
    blob = bytearray()
    views, accessors = [], []

    def add(array, ctype, kind, target=None, minmax=False):
        while len(blob) % 4:
            blob.append(0)
        raw = np.ascontiguousarray(array).tobytes()
        view = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw)}
        if target:
            view["target"] = target
        views.append(view)
        blob.extend(raw)
        acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": int(len(array)), "type": kind}
        if minmax:
            acc["min"], acc["max"] = array.min(axis=0).tolist(), array.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6),
             (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    pos, jnt, tri = [], [], []
    size = float(np.ptp(rest[:, :3, 3], axis=0).max()) * 0.01
    for j in range(n):
        if sk.names[j] in inert:
            continue
        kids = sk.children(j)
        end = rest[kids[0], :3, 3] if len(kids) else rest[j, :3, 3]
        centre = (rest[j, :3, 3] + end) / 2
        base = len(pos)
        pos.extend(centre + size * corners)
        jnt.extend([j] * 8)
        tri.extend([(base + a, base + b, base + c) for a, b, c in faces])
    pos = (np.asarray(pos) @ arm[:3, :3].T + arm[:3, 3]).astype(np.float32)
    joints = np.zeros((len(pos), 4), np.uint16)
    joints[:, 0] = jnt
    weights = np.zeros((len(pos), 4), np.float32)
    weights[:, 0] = 1.0
    p_acc = add(pos, 5126, "VEC3", 34962, minmax=True)
    j_acc = add(joints, 5123, "VEC4", 34962)
    w_acc = add(weights, 5126, "VEC4", 34962)
    i_acc = add(np.asarray(tri, np.uint16).reshape(-1), 5123, "SCALAR", 34963)
    eye = (pos[:3] + 0.001).astype(np.float32)
    e_acc = add(eye, 5126, "VEC3", 34962, minmax=True)
    ej_acc = add(joints[:3], 5123, "VEC4", 34962)
    ew_acc = add(weights[:3], 5126, "VEC4", 34962)
    ibm = np.linalg.inv(world).transpose(0, 2, 1).astype(np.float32).reshape(n, 16)  # column-major
    ibm_acc = add(ibm, 5126, "MAT4")
    nodes = [{"name": "Armature", "rotation": q.tolist(), "scale": [armature_scale] * 3, "children": []}]
    for j in range(n):
        node = {"name": sk.names[j], "translation": sk.rest_translation[j].tolist(),
                "rotation": sk.rest_rotation[j].tolist(), "scale": sk.rest_scale[j].tolist()}
        kids = [int(k) + 1 for k in sk.children(j)]
        if kids:
            node["children"] = kids
        nodes.append(node)
        if sk.parents[j] < 0:
            nodes[0]["children"].append(j + 1)
    nodes.append({"name": "Body", "mesh": 0, "skin": 0})
    nodes.append({"name": "Eyes", "mesh": 1, "skin": 0})
    nodes[0]["children"] += [n + 1, n + 2]
    doc = {
        "asset": {"version": "2.0", "generator": "oslecs tests (Blender-like layout)"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes,
        "meshes": [{"name": "Body", "primitives": [{"attributes": {"POSITION": p_acc, "JOINTS_0": j_acc,
                                                                     "WEIGHTS_0": w_acc}, "indices": i_acc}]},
                   {"name": "Eyes", "primitives": [{"attributes": {"POSITION": e_acc, "JOINTS_0": ej_acc,
                                                                     "WEIGHTS_0": ew_acc}}]}],
        "skins": [{"joints": list(range(1, n + 1)), "inverseBindMatrices": ibm_acc, "skeleton": 0}],
        "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(blob)}],
    }
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    while len(blob) % 4:
        blob.append(0)
    out = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + 8 + len(blob))
    out += struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + bytes(blob)
    with open(path, "wb") as f:
        f.write(out)
    return path
