"""What a joint's name says: its side, the body part it names, and whether it is a helper.

Names are split into words (separators, camel case, digits), namespaces and rig prefixes are
dropped (``mixamorig:``, ``Armature|``, ``CC_Base_``, ``Bip01``, ``ValveBiped.``, ``DEF-``,
``J_Bip_C_``, ...), and a side is read from a word (``L``, ``Left``, ``r``, ``right``) wherever
it stands, or from a letter glued to a body word (``lShldr``, ``LThumb``, ``RHipJoint``,
``lhand``). :data:`VOCABULARY` then says which humanoid roles the remaining word can play, with a
strength: 1.0 for a name that only ever means that role, less for names whose meaning depends on
the convention. The conventions covered, and how they differ:

===============================  ==========================================================
convention                       upper arm / forearm / thigh / shin / foot / toe (clavicle)
===============================  ==========================================================
Mixamo, HumanIK, MotionBuilder   Arm / ForeArm / UpLeg / Leg / Foot / ToeBase (Shoulder)
3ds Max Biped, Source engine     UpperArm / Forearm / Thigh / Calf / Foot / Toe0 (Clavicle)
Unreal mannequin                 upperarm_l / lowerarm_l / thigh_l / calf_l / foot_l / ball_l
Blender, Rigify, Quaternius      upper_arm.L / forearm.L / thigh.L / shin.L / foot.L / toe.L
VRM humanoid, VRoid              leftUpperArm / leftLowerArm / leftUpperLeg / leftLowerLeg
Reallusion CC                    CC_Base_L_Upperarm / _Forearm / _Thigh / _Calf / _Foot / _ToeBase
Daz, Poser                       lShldr(Bend) / lForearm(Bend) / lThigh(Bend) / lShin / lFoot / lToe
Xsens MVN, OptiTrack             RightUpperArm / RightForeArm, LUArm / LFArm, LThigh / LShin
Kinect                           ShoulderLeft / ElbowLeft / HipLeft / KneeLeft / AnkleLeft / FootLeft
SMPL, old mocap (CMU 3ds Max,    the joint a bone starts at: L_Shoulder / L_Elbow, LeftHip /
Biovision, Boxing)               LeftKnee / LeftAnkle, and SMPL's L_Foot is the toe (L_Collar)
===============================  ==========================================================

So ``Shoulder`` may be the clavicle or the upper arm, ``Hip`` (with a side) the thigh, ``Leg``
the shin or the thigh, ``Foot`` the foot or the toe, ``Hand`` the hand or the joint after the
wrist: such words get two roles at lower strength, and the chain they sit in decides
(:mod:`oslecs.profile`). Helpers (twist, roll, share bones, IK targets and poles, controls, end
markers) and fingers, eyes, jaws, tails and props play no role.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ARM_ROLES = ("clavicle", "upper_arm", "forearm", "hand")
LEG_ROLES = ("upper_leg", "lower_leg", "foot", "toe")
SIDED_ROLES = ARM_ROLES + LEG_ROLES

# word -> {role: strength}. Sided words name sided roles only when the name has a side.
VOCABULARY = {
    # hips
    "hips": {"hips": 1.0}, "pelvis": {"hips": 0.9}, "cog": {"hips": 0.6}, "centerofgravity": {"hips": 0.6},
    "centerofmass": {"hips": 0.6}, "spinebase": {"hips": 0.8}, "hipsroot": {"hips": 0.8}, "root": {"hips": 0.3},
    "boneroot": {"hips": 0.2},
    # spine and chest
    "spine": {"spine": 0.8, "chest": 0.3, "hips": 0.1}, "lowerspine": {"spine": 1.0}, "midspine": {"spine": 1.0},
    "spinemid": {"spine": 1.0}, "upperspine": {"spine": 0.9, "chest": 0.5}, "spinelower": {"spine": 1.0},
    "spineupper": {"spine": 0.9, "chest": 0.5}, "back": {"spine": 0.8}, "lowerback": {"spine": 1.0},
    "upperback": {"spine": 0.8, "chest": 0.5}, "abdomen": {"spine": 1.0}, "abdomenlower": {"spine": 1.0},
    "abdomenupper": {"spine": 1.0}, "ab": {"spine": 0.8}, "abs": {"spine": 0.8}, "waist": {"spine": 0.9},
    "belly": {"spine": 0.8}, "stomach": {"spine": 0.8}, "lumbar": {"spine": 0.9}, "torso": {"spine": 0.5, "chest": 0.5},
    "chest": {"chest": 1.0, "spine": 0.3}, "upperchest": {"chest": 0.9, "spine": 0.4},
    "chestupper": {"chest": 0.9, "spine": 0.4}, "chestlower": {"chest": 0.6, "spine": 0.6}, "thorax": {"chest": 0.9},
    "ribcage": {"chest": 0.9}, "ribs": {"chest": 0.8}, "spineshoulder": {"chest": 0.9}, "breastbone": {"chest": 0.7},
    "sternum": {"chest": 0.7}, "body": {"hips": 0.15, "spine": 0.15},
    # neck and head
    "neck": {"neck": 1.0}, "lowerneck": {"neck": 1.0}, "upperneck": {"neck": 1.0}, "necklower": {"neck": 1.0},
    "neckupper": {"neck": 1.0}, "cervical": {"neck": 0.8}, "head": {"head": 1.0}, "skull": {"head": 0.9},
    "cranium": {"head": 0.9},
    # arms
    "clavicle": {"clavicle": 1.0}, "collar": {"clavicle": 1.0}, "collarbone": {"clavicle": 1.0},
    "scapula": {"clavicle": 0.9}, "shoulderblade": {"clavicle": 0.9},
    "shoulder": {"clavicle": 0.6, "upper_arm": 0.6}, "shldr": {"upper_arm": 0.9},
    "upperarm": {"upper_arm": 1.0}, "uparm": {"upper_arm": 1.0}, "armupper": {"upper_arm": 1.0},
    "uarm": {"upper_arm": 0.9}, "humerus": {"upper_arm": 0.9}, "arm": {"upper_arm": 0.8, "forearm": 0.2},
    "bicep": {"upper_arm": 0.7}, "forearm": {"forearm": 1.0}, "lowerarm": {"forearm": 1.0},
    "armlower": {"forearm": 1.0},
    "loarm": {"forearm": 1.0}, "farm": {"forearm": 0.9}, "elbow": {"forearm": 0.9}, "radius": {"forearm": 0.6},
    "ulna": {"forearm": 0.6}, "wrist": {"hand": 1.0}, "hand": {"hand": 0.9}, "palm": {"hand": 0.6},
    "fist": {"hand": 0.7}, "carpal": {"hand": 0.6}, "mitt": {"hand": 0.5},
    # legs
    "thigh": {"upper_leg": 1.0}, "upleg": {"upper_leg": 1.0}, "upperleg": {"upper_leg": 1.0},
    "legupper": {"upper_leg": 1.0}, "uleg": {"upper_leg": 0.9}, "femur": {"upper_leg": 0.9},
    "hip": {"upper_leg": 0.85}, "hipjoint": {"upper_leg": 0.2},
    "leg": {"lower_leg": 0.6, "upper_leg": 0.35}, "lowerleg": {"lower_leg": 1.0}, "leglower": {"lower_leg": 1.0},
    "loleg": {"lower_leg": 1.0}, "shin": {"lower_leg": 1.0}, "calf": {"lower_leg": 1.0}, "knee": {"lower_leg": 0.9},
    "tibia": {"lower_leg": 0.9}, "crus": {"lower_leg": 0.8},
    "ankle": {"foot": 1.0}, "foot": {"foot": 0.9, "toe": 0.45}, "tarsal": {"foot": 0.5},
    "toe": {"toe": 1.0}, "toes": {"toe": 1.0}, "toebase": {"toe": 1.0}, "ball": {"toe": 0.9},
    "metatarsals": {"toe": 0.4, "foot": 0.2}, "forefoot": {"toe": 0.7},
    # vertebrae (Xsens MVN): lumbar and thoracic spine segments
    "l5": {"spine": 0.8}, "l3": {"spine": 0.8}, "l1": {"spine": 0.8}, "t12": {"spine": 0.8},
    "t8": {"chest": 0.6, "spine": 0.5},
    "pubis": {"hips": 0.6},
}

#: Sided words whose meaning changes without a side (``Hip`` alone is the hips).
_UNSIDED_MEANING = {"hip": {"hips": 0.9}}

#: Words that make a joint a helper: it keeps its place in the tree but plays no role.
HELPER_WORDS = frozenset({
    "twist", "roll", "share", "sharebone", "helper", "adjust", "corrective", "ik", "pole", "target", "end", "site",
    "nub", "ctrl", "control", "controller", "mch", "null", "dummy", "tip", "top", "aux", "driver", "locator", "loc",
    "goal", "effector", "handle", "socket", "attach", "attachment", "grip", "prop", "weapon", "holster", "offset",
    "jiggle", "physics", "dyn", "dynamic", "heel", "bank", "pivot", "rig", "marker", "ref",
})
#: Words of body parts the profile does not use (a name with one plays no role).
OTHER_PART_WORDS = frozenset({
    "thumb", "index", "middle", "ring", "pinky", "pinkie", "little", "finger", "fingers", "digit", "thm", "fingerstip",
    "inhand", "eye", "eyes", "eyelid", "eyebrow", "brow", "ear", "ears", "jaw", "chin", "tongue", "teeth", "tooth",
    "lip", "lips", "mouth", "nose", "cheek", "hair", "ponytail", "braid", "tail", "breast", "boob", "butt", "buttock",
    "belt", "bag", "cape", "skirt", "cloth", "hat", "helmet", "sword", "gun", "shield", "lamp", "sheath", "mesh",
    "geometry", "geo", "armature", "camera", "light", "wing", "antenna",
})
_FILLER = frozenset({"joint", "jnt", "jt", "bone", "bn", "j", "b", "def", "deform", "org", "bip", "c", "m", "bind",
                     "sk", "skin", "main", "bend", "node"})
_NAMESPACE = re.compile(r"^.*[:|]")
_PREFIX = re.compile(r"^(mixamorig\d*|cc_base|rl|bip0*1|valvebiped|armature|skeleton|def|org|orig|j_bip)"
                     r"(?=[_\s.\-]|$|[A-Z])[_\s.\-]*", re.IGNORECASE)
_SPLIT = re.compile(r"[_\s.\-:|]+")
_TOKENS = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")
_VERTEBRA = re.compile(r"^[LTCS]\d+$")  # Xsens L5, L3, T12, T8, C7: spine segments, not sides
_SIDE_WORDS = {"l": "left", "left": "left", "lt": "left", "r": "right", "right": "right", "rt": "right"}
_BODY_WORDS = frozenset(set(VOCABULARY) | OTHER_PART_WORDS) - {"ab", "abs", "back", "ball", "body", "root", "c"}


@dataclass(frozen=True)
class NameInfo:
    """A joint name, normalised.

    Attributes
    ----------
    side : str
        ``"left"``, ``"right"`` or ``""``.
    core : str
        Every word but the side, lower case, digits kept (``"spine1"``, ``"armjoint4"``).
    word : str
        The words that name a body part: the core without digits, filler and helper words.
    helper : bool
        A helper (twist, IK target, end marker, control, ...): it never plays a role.
    other_part : bool
        A finger, eye, jaw, tail, prop ...: a real joint, but of a part no role names.
    """

    side: str
    core: str
    word: str
    helper: bool
    other_part: bool = False

    @property
    def key(self) -> str:
        return f"{self.side}:{self.core}"


def _words(name: str) -> list:
    s = _NAMESPACE.sub("", str(name))
    for _ in range(3):
        s2 = _PREFIX.sub("", s)
        if s2 == s or not s2:
            break
        s = s2
    out = []
    for piece in _SPLIT.split(s):
        if _VERTEBRA.match(piece):
            out.append(piece.lower())
            continue
        out.extend(_TOKENS.findall(piece))
    return out


def _glued_side(low: str):
    """``(side, rest)`` when ``low`` is a side prefix glued to a body word (``lhand``), else ``("", low)``."""
    for prefix in ("left", "right", "l", "r"):
        if low.startswith(prefix) and low[len(prefix):] in _BODY_WORDS:
            return _SIDE_WORDS[prefix], low[len(prefix):]
    return "", low


def normalize_name(name: str) -> NameInfo:
    """Split ``name`` into side, core, body-part word and helper flags (see the module doc)."""
    tokens = _words(name)
    side, rest = "", []
    for tok in tokens:
        low = tok.lower()
        if not side and low in _SIDE_WORDS:
            side = _SIDE_WORDS[low]
            continue
        if not side and len(low) > 1:
            side, low = _glued_side(low)
        rest.append(low)
    if not side and rest:  # a side letter glued to a word of another token: LUArm, LFArm
        side, glued = _glued_side("".join(t for t in rest if not t.isdigit()))
        if side:
            rest = [glued] + [t for t in rest if t.isdigit()]
    core = "".join(rest)
    words = [t for t in rest if not t.isdigit() and t not in _FILLER]
    if "hip" in words and "joint" in rest:  # CMU's LHipJoint: the pelvis bone before the thigh
        words[words.index("hip")] = "hipjoint"
    helper = any(t in HELPER_WORDS for t in words) or (not words and bool(rest) and core.isdigit())
    body = [w for w in words if w not in HELPER_WORDS]
    other = any(w in OTHER_PART_WORDS for w in body)
    return NameInfo(side, core, "".join(body), helper, other)


def role_strengths(info: NameInfo) -> dict:
    """``{role: strength}`` the name suggests, roles without side (``"hand"``, ``"hips"``); empty
    for helpers, other body parts and names the vocabulary does not know."""
    if info.helper or info.other_part or not info.word:
        return {}
    w = info.word
    if not info.side and w in _UNSIDED_MEANING:
        return dict(_UNSIDED_MEANING[w])
    found = VOCABULARY.get(w)
    if found is None:  # a compound the table lacks: its longest known part, a little weaker
        parts = [p for p in sorted(VOCABULARY, key=len, reverse=True) if len(p) >= 4 and p in w]
        found = {r: 0.8 * s for r, s in VOCABULARY[parts[0]].items()} if parts else {}
    out = {}
    for role, strength in found.items():
        sided = role in SIDED_ROLES
        if sided == bool(info.side) or (sided and not info.side and strength >= 0.9):
            out[role] = strength if sided == bool(info.side) else 0.5 * strength
    return out


def name_roles(name: str) -> set:
    """Roles the name alone suggests, with their side (``"left_hand"``, ``"hips"``)."""
    info = normalize_name(name)
    return {f"{info.side}_{r}" if r in SIDED_ROLES and info.side else r for r in role_strengths(info)}
