"""The built-in effect kinds: lean, sway, limp, look_at, jitter, proportions, two_bone_ik, aim_chain.

Each kind below is documented with its parameters (per character, any value form of
:func:`oslecs.random.draw_value`) and static options (the same for the whole group). Angles are
degrees in parameters and radians inside the functions; "rest frame" is the joint's frame in the
rest pose without its own scale (:func:`oslecs.effects.rest_frames`). Default joints come from
the model's humanoid profile (:mod:`oslecs.profile`), so they are found whatever the rig calls
them: the head of CesiumMan is ``Skeleton_neck_joint_2``.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np
from numba import njit

from .effects import EFFECT_JIT, EffectKind, Option, Param, local_axes, rotate_local, rotate_world
from .errors import ApiError
from .ik import rest_bend, solve_aim_chain, solve_two_bone

_DEG = math.pi / 180.0
_TWO_PI = 2.0 * math.pi


def _axis_and_weights(skeleton, joints, options):
    """``(K, 4)``: the ``axis`` option in each joint's rest frame, and equal weights ``1 / K``."""
    axes = local_axes(skeleton, joints, options["axis"])
    return np.concatenate([axes, np.full((len(joints), 1), 1.0 / len(joints))], axis=1)


def _axis_only(skeleton, joints, options):
    return local_axes(skeleton, joints, options["axis"])


# -- lean ----------------------------------------------------------------------------------------

@njit(**EFFECT_JIT)
def lean_fn(time, phase, params, k, joint_data, translation, rotation, scale):
    rotate_local(rotation, joint_data[0], joint_data[1], joint_data[2], params[0] * _DEG * joint_data[3])


LEAN = EffectKind(
    "lean", "pre", lean_fn,
    params=(Param("angle", 10.0, "degrees", "total forward lean, spread equally over the joints"),),
    options=(Option("axis", (1.0, 0.0, 0.0), "model-space rotation axis (default: the lateral axis +X)"),),
    joint_data=_axis_and_weights, default_roles=("spine", "chest"),
    doc="Tired forward lean of the spine: joint k turns by angle / K about the model-space axis "
        "(expressed in its rest frame). Default joints: the profile's spine chain and chest.")


# -- sway ----------------------------------------------------------------------------------------

@njit(**EFFECT_JIT)
def sway_fn(time, phase, params, k, joint_data, translation, rotation, scale):
    angle = params[0] * _DEG * joint_data[3] * math.sin(_TWO_PI * params[1] * time + params[2])
    rotate_local(rotation, joint_data[0], joint_data[1], joint_data[2], angle)


SWAY = EffectKind(
    "sway", "pre", sway_fn,
    params=(Param("amplitude", 4.0, "degrees", "peak total sway angle, spread equally over the joints"),
            Param("frequency", 0.3, "Hz", "oscillations per second of world time"),
            Param("phase", 0.0, "radians", "phase of the oscillation at time 0")),
    options=(Option("axis", (0.0, 0.0, 1.0), "model-space sway axis (default: the forward axis +Z)"),),
    joint_data=_axis_and_weights, default_roles=("spine", "chest", "neck"),
    doc="Drunken sway: joint k turns by amplitude / K * sin(2 pi frequency time + phase) about the axis. "
        "Default joints: the profile's spine chain, chest and neck chain.")


# -- limp ----------------------------------------------------------------------------------------

@njit(**EFFECT_JIT)
def limp_fn(time, phase, params, k, joint_data, translation, rotation, scale):
    lock = params[1]
    factor = 1.0 - lock + lock * 0.5 * (1.0 + math.sin(_TWO_PI * (phase + params[2])))
    rotate_local(rotation, joint_data[0], joint_data[1], joint_data[2], params[0] * _DEG * factor)


LIMP = EffectKind(
    "limp", "pre", limp_fn,
    params=(Param("angle", 12.0, "degrees", "rotation offset of the leg"),
            Param("gait_lock", 1.0, "0 or 1", "1: scale the offset by 0.5 (1 + sin(2 pi (phase + phase_offset))), "
                  "following the gait phase; 0: constant offset (values between mix the two)"),
            Param("phase_offset", 0.0, "cycles", "where in the gait cycle the offset peaks (0.25: at phase 0)")),
    options=(Option("axis", (1.0, 0.0, 0.0), "model-space rotation axis (default: the lateral axis +X)"),),
    joint_data=_axis_only, default_roles=("left_upper_leg",),
    doc="Limp: a rotation offset on one leg joint, optionally locked to the gait phase (layer 0's normalised "
        "clip time). Default joint: the profile's left upper leg.")


# -- look_at (post) ------------------------------------------------------------------------------

@njit(**EFFECT_JIT)
def look_at_fn(time, phase, params, k, joint_data, world):
    fx = world[0, 0] * joint_data[0] + world[0, 1] * joint_data[1] + world[0, 2] * joint_data[2]
    fy = world[1, 0] * joint_data[0] + world[1, 1] * joint_data[1] + world[1, 2] * joint_data[2]
    fz = world[2, 0] * joint_data[0] + world[2, 1] * joint_data[1] + world[2, 2] * joint_data[2]
    dx, dy, dz = params[0] - world[0, 3], params[1] - world[1, 3], params[2] - world[2, 3]
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    nd = math.sqrt(dx * dx + dy * dy + dz * dz)
    if nf < 1e-12 or nd < 1e-12:
        return
    fx, fy, fz = fx / nf, fy / nf, fz / nf
    dx, dy, dz = dx / nd, dy / nd, dz / nd
    ax, ay, az = fy * dz - fz * dy, fz * dx - fx * dz, fx * dy - fy * dx
    na = math.sqrt(ax * ax + ay * ay + az * az)
    if na < 1e-12:  # already looking at it, or straight away from it (no defined turn)
        return
    angle = math.atan2(na, fx * dx + fy * dy + fz * dz)
    weight = min(max(params[4], 0.0), 1.0)
    rotate_world(world, ax / na, ay / na, az / na, min(angle, max(params[3], 0.0) * _DEG) * weight)


def _forward_axes(skeleton, joints, options):
    """``(K, 3)``: the model-space ``forward`` of the rest pose in each joint's frame (through the
    inverse of its rest world 3x3, so ``world[:3, :3] @ f`` is the joint's current forward)."""
    lin = skeleton.rest_world[np.asarray(joints), :3, :3]
    f = np.linalg.solve(lin, np.broadcast_to(np.asarray(options["forward"], np.float64), (len(joints), 3))[..., None])
    f = f[..., 0]
    n = np.linalg.norm(f, axis=1, keepdims=True)
    if np.any(n == 0):
        raise ApiError("effect 'look_at': forward must not be the zero vector")
    return f / n


LOOK_AT = EffectKind(
    "look_at", "post", look_at_fn,
    params=(Param("target", (0.0, 0.0, 0.0), "world units", "point to look at (x, y, z)", size=3),
            Param("limit", 60.0, "degrees", "largest turn away from the animated direction"),
            Param("weight", 1.0, "0..1", "fraction of the (limited) turn applied")),
    options=(Option("forward", (0.0, 0.0, 1.0), "the joint's forward direction in model space, rest pose"),),
    joint_data=_forward_axes, default_roles=("head",),
    doc="Head look-at: turns the joint's world matrix about its origin, from its animated forward towards the "
        "target, by min(angle, limit) * weight; its descendants follow. Default joint: the profile's head.")


# -- jitter --------------------------------------------------------------------------------------

@njit(**EFFECT_JIT)
def jitter_fn(time, phase, params, k, joint_data, translation, rotation, scale):
    base = 1 + 3 * k
    z = 1.0 - 2.0 * params[base]
    r = math.sqrt(max(0.0, 1.0 - z * z))
    phi = _TWO_PI * params[base + 1]
    rotate_local(rotation, r * math.cos(phi), r * math.sin(phi), z, params[0] * _DEG * params[base + 2])


JITTER = EffectKind(
    "jitter", "pre", jitter_fn,
    params=(Param("amplitude", 3.0, "degrees", "largest jitter angle"),),
    random_per_joint=3,
    doc="Random static per-joint rotation jitter: per character and joint a fixed rotation in the joint's "
        "frame, direction uniform on the sphere (z = 1 - 2 u0, azimuth 2 pi u1), angle amplitude * u2 with "
        "u0, u1, u2 uniform from the seed. Default joints: all.")


# -- proportions ---------------------------------------------------------------------------------

@njit(**EFFECT_JIT)
def proportions_fn(time, phase, params, k, joint_data, translation, rotation, scale):
    f = params[0]
    translation[0] = translation[0] * f
    translation[1] = translation[1] * f
    translation[2] = translation[2] * f


PROPORTIONS = EffectKind(
    "proportions", "pre", proportions_fn,
    params=(Param("scale", 1.0, "factor", "bone-length scale: multiplies the joints' local translation"),),
    doc="Per-character proportions: scales the bone offset (local translation) of the joints; give a body "
        "part with joints=subtree(skeleton, 'LeftUpLeg', include_root=False) or names. Default joints: all.")


# -- two_bone_ik (post, chain) -------------------------------------------------------------------

@njit(**EFFECT_JIT)
def two_bone_ik_fn(time, phase, params, joint_data, joints, pose):
    solve_two_bone(pose, joints[0], joints[1], joints[2], params[0], params[1], params[2], params[3], params[4],
                   joint_data[0, 0], joint_data[0, 1], joint_data[0, 2], params[5], params[6], params[7], params[8],
                   joint_data[0, 3])


def _two_bone_data(skeleton, joints, options):
    """``(3, 4)``: row 0 is the bend direction in the upper joint's rest frame and keep_end."""
    if len(joints) != 3:
        raise ApiError(f"effect 'two_bone_ik': takes 3 joints (upper, middle, end: hip, knee, ankle), "
                       f"got {len(joints)}")
    u, m, e = (int(j) for j in joints)
    if m not in skeleton.descendants(u).tolist():
        raise ApiError(f"effect 'two_bone_ik': the middle joint {skeleton.names[m]!r} is not below the upper joint "
                       f"{skeleton.names[u]!r}")
    bend = np.asarray(options["bend"], np.float64)
    if not np.any(bend):
        off = rest_bend(skeleton, u, m, e)
        bend = off if off is not None else np.array([0.0, 0.0, 1.0])  # bent at rest: bend the same way
    local = np.linalg.solve(skeleton.rest_world[u, :3, :3], bend)
    out = np.zeros((3, 4))
    out[0, :3] = local / max(np.linalg.norm(local), 1e-12)
    out[0, 3] = float(options["keep_end"])
    return out


TWO_BONE_IK = EffectKind(
    "two_bone_ik", "post", two_bone_ik_fn, scope="chain",
    params=(Param("target", (0.0, 0.0, 0.0), "world units", "where the end joint goes (x, y, z)", size=3),
            Param("weight", 1.0, "0..1", "0: the animated pose, 1: the end at the target"),
            Param("soft", 0.02, "fraction", "share of the chain's length over which an out-of-reach target is "
                  "approached softly (0: straighten fully and stop)"),
            Param("pole", (0.0, 0.0, 0.0), "world units", "a point the middle joint turns towards", size=3),
            Param("pole_weight", 0.0, "0..1", "0: keep the animated bend plane, 1: bend towards the pole")),
    options=(Option("bend", (0.0, 0.0, 0.0), "model-space direction the middle joint moves when a straight chain "
                    "bends (default: as bent at rest, else +Z)"),
             Option("keep_end", 1.0, "1: the end keeps its world rotation (a planted foot stays flat); 0: it turns "
                    "with the middle bone")),
    joint_data=_two_bone_data, default_roles=("left_upper_leg", "left_lower_leg", "left_foot"),
    doc="Two-bone IK (oslecs.ik.solve_two_bone): hip, knee and ankle (or shoulder, elbow, wrist) turned so that the "
        "end reaches the target, bone lengths kept, no hyper-extension. Default joints: the profile's left leg.")


# -- aim_chain (post, chain) ---------------------------------------------------------------------

@njit(**EFFECT_JIT)
def aim_chain_fn(time, phase, params, joint_data, joints, pose):
    k = joints.shape[0] - 1
    solve_aim_chain(pose, joints, joint_data[:, 3], joint_data[k, 0], joint_data[k, 1], joint_data[k, 2],
                    params[0], params[1], params[2], params[3] * _DEG, params[4])


def _aim_data(skeleton, joints, options):
    """``(K, 4)``: the rest forward in each joint's frame, and its share of the turn."""
    f = np.asarray(options["forward"], np.float64)
    if not np.any(f):
        raise ApiError("effect 'aim_chain': forward must not be the zero vector")
    lin = skeleton.rest_world[np.asarray(joints), :3, :3]
    local = np.linalg.solve(lin, np.broadcast_to(f, (len(joints), 3))[..., None])[..., 0]
    local /= np.maximum(np.linalg.norm(local, axis=1, keepdims=True), 1e-12)
    ramp = np.linspace(1.0, float(options["top_share"]), len(joints)) if len(joints) > 1 else np.ones(1)
    return np.concatenate([local, (ramp / ramp.sum())[:, None]], axis=1)


AIM_CHAIN = EffectKind(
    "aim_chain", "post", aim_chain_fn, scope="chain",
    params=(Param("target", (0.0, 0.0, 0.0), "world units", "point to look at (x, y, z)", size=3),
            Param("limit", 70.0, "degrees", "largest total turn away from the animated direction"),
            Param("weight", 1.0, "0..1", "fraction of the (limited) turn applied")),
    options=(Option("forward", (0.0, 0.0, 1.0), "the last joint's forward direction in model space, rest pose"),
             Option("top_share", 2.0, "how much more the last joint turns than the first (shares ramp linearly)")),
    joint_data=_aim_data, default_roles=("spine", "chest", "neck", "head"),
    doc="Look-at spread over a chain (oslecs.ik.solve_aim_chain): the last joint faces the target, the turn shared "
        "from the first joint to the last. Default joints: the profile's spine, chest, neck and head.")


#: The built-in kinds by name; :meth:`oslecs.World.effect_kinds` starts from a copy.
BUILTIN_EFFECTS = MappingProxyType({k.name: k for k in (LEAN, SWAY, LIMP, LOOK_AT, JITTER, PROPORTIONS, TWO_BONE_IK,
                                                        AIM_CHAIN)})
