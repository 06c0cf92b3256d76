"""Procedural clips of :mod:`oslecs.humanoid`: walk, run, idle (loops) and a right-arm wave.

Poses are authored as joint rotations (plus the root translation) sampled at about 30 keys per
second and stored as LINEAR tracks. Legs are solved with analytic two-bone inverse kinematics
from foot paths: a planted foot moves backwards at exactly the clip's speed (the clips are in
place), rolls over its heel and then over the ball of the foot, and never goes below the ground.
Every rest rotation of the humanoid is the identity, so local rotations here are rotations
about the model axes of the parent's frame.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .model import ROTATION, TRANSLATION, Clip, Skeleton
from .transforms import quat_between, quat_conjugate, quat_from_axis_angle, quat_multiply, quat_rotate, quat_slerp

KEYS_PER_SECOND = 30
_X, _Y, _Z = np.eye(3)


class FootShape(NamedTuple):
    """Where the shoe touches the ground, relative to the ankle joint (z) and the ground (y)."""

    heel: float  # z of the back of the flat sole
    heel_back: float  # z of the back of the shoe
    toe: float  # z of the tip of the shoe
    sole: float  # y of the sole

    def scaled(self, k: float) -> "FootShape":
        return FootShape(*(k * np.array(self)))


# -- quaternion helpers (vectorised over keys, float64) ----------------------------------------------

def _rot(axis, degrees) -> np.ndarray:
    return quat_from_axis_angle(np.asarray(axis, float), np.radians(np.asarray(degrees, float)))


def _mul(*qs) -> np.ndarray:
    out = qs[0]
    for q in qs[1:]:
        out = quat_multiply(out, q)
    return out


def _ease(x):
    x = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _times(duration: float, rate: float = KEYS_PER_SECOND) -> np.ndarray:
    return np.linspace(0.0, duration, max(2, int(round(duration * rate))) + 1)


# -- the figure ------------------------------------------------------------------------------------

class _Rig:
    """Joint indices, rest offsets and lengths the clip generators need."""

    def __init__(self, skeleton: Skeleton, height: float, foot: FootShape):
        self.sk = skeleton
        self.k = height / 1.75
        self.foot = foot
        self.t = skeleton.rest_translation.astype(np.float64)
        self.world = skeleton.rest_world[:, :3, 3]
        self.j = skeleton.index

    def arm_dir(self, side):
        """Rest direction of the forearm in its parent's frame (unit)."""
        v = self.t[self.j(side + "Hand")]
        return v / np.linalg.norm(v)


def _arm(rig, side, keys, *, down, swing, elbow):
    """Rotations of Arm and ForeArm: lower from the A-pose by ``down``, swing forward by ``swing``.

    Angles in degrees, arrays over keys; ``elbow`` bends the forearm forward.
    """
    sign = 1.0 if side == "Left" else -1.0
    q_arm = _mul(_rot(_X, -np.asarray(swing) * np.ones(keys)), _rot(_Z, -sign * np.asarray(down) * np.ones(keys)))
    d0 = rig.arm_dir(side)
    axis = np.cross(d0, _Z)
    axis /= np.linalg.norm(axis)
    q_fore = _rot(axis, np.asarray(elbow) * np.ones(keys))
    return q_arm, q_fore


def _leg_ik(rig, side, hips_t, hips_q, ankle, pitch, toe):
    """UpLeg, Leg, Foot and ToeBase rotations putting the ankle at ``ankle`` (model space).

    ``pitch`` (degrees, positive: heel up) is the foot's rotation about X in model space and
    ``toe`` the ToeBase's bend back towards flat (degrees).
    """
    j = rig.j
    up, knee, foot = j(side + "UpLeg"), j(side + "Leg"), j(side + "Foot")
    t1, t2 = rig.t[knee], rig.t[foot]
    l1, l2 = np.linalg.norm(t1), np.linalg.norm(t2)
    hip = hips_t + quat_rotate(hips_q, rig.t[up])
    v = quat_rotate(quat_conjugate(hips_q), ankle - hip)
    dist = np.linalg.norm(v, axis=-1)
    reach = np.clip(dist, abs(l1 - l2) + 1e-4, 0.9995 * (l1 + l2))
    cos_knee = np.clip((reach ** 2 - l1 ** 2 - l2 ** 2) / (2.0 * l1 * l2), -1.0, 1.0)
    bend = np.degrees(np.arccos(cos_knee))
    q_knee = _rot(_X, bend)
    u = t1 + quat_rotate(q_knee, t2)
    q_up = quat_between(u / np.linalg.norm(u, axis=-1, keepdims=True), v / dist[:, None])
    q_leg_world = _mul(hips_q, q_up, q_knee)
    q_foot = _mul(quat_conjugate(q_leg_world), _rot(_X, pitch))
    q_toe = _rot(_X, -np.asarray(toe))
    return {up: q_up, knee: q_knee, foot: q_foot, j(side + "ToeBase"): q_toe}


def _foot_path(rig, side, phase, p):
    """Ankle position (K, 3), foot pitch and toe bend (degrees) of one foot over gait phase ``phase``.

    Stance is ``phase < duty``: the foot lands toes-up on its heel, rolls flat, moves backwards
    at the gait's speed, then rolls over the ball of the foot; the swing carries it forward.
    """
    k, f = rig.k, rig.foot
    j = rig.j
    ankle0 = rig.world[j(side + "Foot")]
    ball0 = rig.world[j(side + "ToeBase")]
    stride, duty = p["stride"] * k, p["duty"]
    z_front = p["reach"] * k
    heel_dz, ball_dz = f.heel, ball0[2] - ankle0[2]
    roll_end, lift_start = p["heel_roll"] * duty, p["heel_off"] * duty

    def planted(z_flat, pitch):
        """Ankle (y, z) for a flat-foot ankle z and a pitch, pivoting on the heel or the ball."""
        pitch = np.radians(pitch)
        c, s = np.cos(pitch), np.sin(pitch)
        on_heel = pitch < 0
        py = np.where(on_heel, f.sole, ball0[1])
        pz = z_flat + np.where(on_heel, heel_dz, ball_dz)
        oy = ankle0[1] - py
        oz = np.where(on_heel, -heel_dz, -ball_dz)
        return py + c * oy - s * oz, pz + s * oy + c * oz

    stance = phase < duty
    x = np.full(len(phase), ankle0[0])
    y = np.empty(len(phase))
    z = np.empty(len(phase))
    pitch = np.empty(len(phase))
    toe = np.zeros(len(phase))
    # stance
    ps = np.where(stance, phase, 0.0)
    z_flat = z_front - stride * ps
    pitch_s = np.where(ps < roll_end, -p["strike_deg"] * (1.0 - _ease(ps / roll_end)),
                       p["toe_off_deg"] * _ease((ps - lift_start) / (duty - lift_start)))
    ys, zs = planted(z_flat, pitch_s)
    # swing: from the toe-off pose to the heel-strike pose
    sw = np.where(stance, 0.0, (phase - duty) / (1.0 - duty))
    y0, z0 = planted(np.array([z_front - stride * duty]), np.array([p["toe_off_deg"]]))
    y1, z1 = planted(np.array([z_front]), np.array([-p["strike_deg"]]))
    m = -stride * (1.0 - duty) * p["swing_tangent"]
    # cubic Hermite: the foot leaves and lands moving backwards (a fraction of the ground speed)
    h00, h01 = 2 * sw ** 3 - 3 * sw ** 2 + 1, -2 * sw ** 3 + 3 * sw ** 2
    h10, h11 = sw ** 3 - 2 * sw ** 2 + sw, sw ** 3 - sw ** 2
    zw = h00 * z0 + h10 * m + h01 * z1 + h11 * m
    peak = p["lift_peak"]
    bump = np.sin(np.pi * np.clip(sw, 0, 1) ** (np.log(0.5) / np.log(peak)))
    yw = y0 + (y1 - y0) * _ease(sw) + p["lift"] * k * bump
    pitch_w = p["toe_off_deg"] + (-p["strike_deg"] - p["toe_off_deg"]) * _ease(np.clip(sw / 0.7, 0, 1))
    toe_w = p["toe_off_deg"] * (1.0 - _ease(np.clip(sw / 0.35, 0, 1)))
    y[:] = np.where(stance, ys, yw)
    z[:] = np.where(stance, zs, zw)
    pitch[:] = np.where(stance, pitch_s, pitch_w)
    toe[:] = np.where(stance, np.where(pitch_s > 0, pitch_s, 0.0), toe_w)
    # keep every sole landmark (heel back, heel, ball, toe tip) on or above the ground
    r = np.radians(pitch)
    c, s = np.cos(r), np.sin(r)
    need = np.zeros(len(phase))
    for lz, ly, on_toe in ((f.heel_back, 0.3 * (ankle0[1] - f.sole), False), (f.heel, 0.0, False),
                           (ball_dz, 0.0, False), (f.toe, 0.0, True)):
        oy = f.sole + ly - ankle0[1]
        if on_toe:  # the toe tip turns with the ToeBase about the ball
            rb = np.radians(pitch - toe)
            by = c * (ball0[1] - ankle0[1]) - s * ball_dz
            low = by + np.cos(rb) * (f.sole - ball0[1]) - np.sin(rb) * (lz - ball_dz)
        else:
            low = c * oy - s * lz
        need = np.maximum(need, f.sole - low)
    clearance = np.where(stance, 0.0, p["clearance"] * k * np.sin(np.pi * sw))
    y = np.maximum(y, need + clearance)
    return np.stack([x, y, z], 1), pitch, toe


# Gait parameters. Lengths are metres for a 1.75 m figure (scaled with height), angles degrees;
# period in seconds; duty, reach, heel_roll, heel_off, bob_phase and lift_peak are fractions
# (of the cycle, of the stance, or of the swing).
_WALK = dict(period=1.05, keys_per_second=KEYS_PER_SECOND, stride=1.19, duty=0.6, reach=0.27, heel_roll=0.12,
             heel_off=0.55, strike_deg=12.0, toe_off_deg=32.0, swing_tangent=0.4, lift=0.06, lift_peak=0.35,
             clearance=0.02,
             hips_drop=0.035, bob=0.02, bob_phase=0.05, sway=0.022, yaw=5.0, roll=3.0, lean=3.0,
             arm_down=34.0, arm_swing=16.0, arm_bias=2.0, elbow=14.0, elbow_swing=8.0)
# the run's feet turn fast: twice the key rate keeps the interpolated ball of the foot planted
_RUN = dict(period=0.70, keys_per_second=2 * KEYS_PER_SECOND, stride=1.95, duty=0.36, reach=0.22, heel_roll=0.15,
            heel_off=0.45, strike_deg=6.0, toe_off_deg=38.0, swing_tangent=0.55, lift=0.30, lift_peak=0.4,
            clearance=0.03,
            hips_drop=0.075, bob=0.03, bob_phase=0.18, sway=0.015, yaw=7.0, roll=2.5, lean=9.0,
            arm_down=32.0, arm_swing=32.0, arm_bias=8.0, elbow=80.0, elbow_swing=12.0)


def _locomotion(rig: _Rig, name: str, p: dict):
    k, j = rig.k, rig.j
    period = p["period"]
    t = _times(period, p["keys_per_second"])
    n = len(t)
    ph = t / period
    two_pi = 2.0 * np.pi
    hips_y = rig.world[j("Hips")][1] - p["hips_drop"] * k - p["bob"] * k * np.cos(2 * two_pi * (ph - p["bob_phase"]))
    hips_x = -p["sway"] * k * np.cos(two_pi * (ph - 0.5 * p["duty"]))
    hips_t = np.stack([hips_x, hips_y, np.zeros(n)], 1)
    yaw = p["yaw"] * np.cos(two_pi * ph)
    roll = -p["roll"] * np.cos(two_pi * (ph - 0.5 * p["duty"]))
    hips_q = _mul(_rot(_Y, yaw), _rot(_Z, roll))
    rot = {j("Hips"): hips_q}
    for side, offset in (("Right", 0.0), ("Left", 0.5)):
        ankle, pitch, toe = _foot_path(rig, side, (ph + 1.0 - offset) % 1.0, p)
        rot.update(_leg_ik(rig, side, hips_t, hips_q, ankle, pitch, toe))
    lean = p["lean"]
    spine_yaw = -1.6 * yaw / 3.0
    for name_ in ("Spine", "Spine1", "Spine2"):
        rot[j(name_)] = _mul(_rot(_Y, spine_yaw), _rot(_X, lean / 3.0 * np.ones(n)), _rot(_Z, -roll / 3.0))
    rot[j("Neck")] = _mul(_rot(_Y, 0.3 * yaw), _rot(_X, -0.5 * lean * np.ones(n)))
    rot[j("Head")] = _mul(_rot(_Y, 0.3 * yaw), _rot(_X, -0.5 * lean + 1.5 * np.cos(2 * two_pi * (ph - p["bob_phase"]))))
    swing = np.cos(two_pi * ph)  # left arm forward when the right leg is forward
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        a = p["arm_bias"] + p["arm_swing"] * sgn * swing
        elbow = p["elbow"] + p["elbow_swing"] * np.maximum(sgn * swing, 0.0)
        q_arm, q_fore = _arm(rig, side, n, down=p["arm_down"], swing=a, elbow=elbow)
        rot[j(side + "Arm")], rot[j(side + "ForeArm")] = q_arm, q_fore
        rot[j(side + "Shoulder")] = _rot(_X, -1.5 * sgn * swing)
    clip = _clip(rig, name, t, rot, {j("Hips"): hips_t}, loop=True)
    return clip, p["stride"] * k / period


def _idle(rig: _Rig):
    k, j = rig.k, rig.j
    period = 3.5
    t = _times(period)
    n = len(t)
    w = 2.0 * np.pi * t / period
    sway = 0.022 * k * np.sin(w)
    breath = np.sin(w)  # one breath per loop
    hips_t = np.stack([sway, np.full(n, rig.world[j("Hips")][1] - 0.012 * k) + 0.002 * k * np.sin(2 * w),
                       np.zeros(n)], 1)
    hips_q = _mul(_rot(_Z, -2.0 * np.sin(w)), _rot(_Y, 2.0 * np.sin(w + 0.6)))
    rot = {j("Hips"): hips_q}
    for side in ("Left", "Right"):
        ankle = np.tile(rig.world[j(side + "Foot")], (n, 1))
        rot.update(_leg_ik(rig, side, hips_t, hips_q, ankle, np.zeros(n), np.zeros(n)))
    rot[j("Spine")] = _mul(_rot(_Z, 1.2 * np.sin(w)), _rot(_Y, -1.0 * np.sin(w + 0.6)))
    rot[j("Spine1")] = _mul(_rot(_X, 0.8 * breath), _rot(_Z, 0.6 * np.sin(w)))
    rot[j("Spine2")] = _rot(_X, -1.2 * breath)
    rot[j("Neck")] = _rot(_X, 0.6 * breath)
    rot[j("Head")] = _mul(_rot(_Y, 16.0 * np.sin(w - 0.8)), _rot(_X, 3.0 * np.sin(2 * w)), _rot(_Z, 2.0 * np.sin(w)))
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        q_arm, q_fore = _arm(rig, side, n, down=37.0 + 1.5 * sgn * np.sin(w), swing=2.0 + 1.5 * np.sin(w + sgn),
                             elbow=12.0 + 2.0 * breath)
        rot[j(side + "Arm")], rot[j(side + "ForeArm")] = q_arm, q_fore
        rot[j(side + "Shoulder")] = _rot(_Z, sgn * 1.0 * breath)
    return _clip(rig, "idle", t, rot, {j("Hips"): hips_t}, loop=True)


def _wave(rig: _Rig):
    """Right arm: raise (0-0.5 s), wave the forearm and hand 2.5 times, lower (1.5-2 s)."""
    j = rig.j
    duration = 2.0
    t = _times(duration)
    n = len(t)
    env = _ease(t / 0.5) * (1.0 - _ease((t - 1.5) / 0.5))
    hold = _ease((t - 0.45) / 0.15) * (1.0 - _ease((t - 1.4) / 0.15))
    wave = 20.0 * np.sin(2.0 * np.pi * 2.5 * (t - 0.5)) * hold
    arm0, fore0 = _arm(rig, "Right", n, down=37.0, swing=2.0, elbow=12.0)
    arm1 = np.tile(_mul(_rot(_Y, 22.0), _rot(_Z, -58.0)), (n, 1))
    shoulder = _rot(_Z, -10.0 * env)
    q_arm = quat_slerp(arm0, arm1, env)
    # the raised forearm points up, swinging side to side in the frontal plane
    target = quat_rotate(_rot(_Z, wave), np.array([-0.08, 1.0, 0.15]) / np.linalg.norm([-0.08, 1.0, 0.15]))
    parent = _mul(shoulder, arm1)
    fore1 = quat_between(np.tile(rig.arm_dir("Right"), (n, 1)), quat_rotate(quat_conjugate(parent), target))
    q_fore = quat_slerp(fore0, fore1, env)
    q_hand = _rot(_Z, 0.6 * wave + 8.0 * env)
    rot = {j("RightShoulder"): shoulder, j("RightArm"): q_arm, j("RightForeArm"): q_fore, j("RightHand"): q_hand}
    return _clip(rig, "wave", t, rot, {}, loop=False)


def _clip(rig, name, t, rotations, translations, *, loop):
    tracks = {}
    for joint, q in rotations.items():
        q = np.array(q, dtype=np.float64).reshape(len(t), 4)
        q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
        if loop:
            q[-1] = q[0]
        tracks[(joint, ROTATION)] = (t, q, "LINEAR")
    for joint, v in translations.items():
        v = np.array(v, dtype=np.float64).reshape(len(t), 3)
        if loop:
            v[-1] = v[0]
        tracks[(joint, TRANSLATION)] = (t, v, "LINEAR")
    return Clip.from_tracks(name, rig.sk.num_joints, tracks, duration=float(t[-1]))


def build_clips(skeleton: Skeleton, height: float, foot: FootShape):
    """``({name: Clip}, metadata)`` for the humanoid skeleton of ``height`` metres."""
    rig = _Rig(skeleton, height, foot)
    walk, walk_speed = _locomotion(rig, "walk", _WALK)
    run, run_speed = _locomotion(rig, "run", _RUN)
    clips = {"walk": walk, "run": run, "idle": _idle(rig), "wave": _wave(rig)}
    info = {"walk_speed": float(walk_speed), "run_speed": float(run_speed),
            "root_motion": "none: walk and run are in place; move the character forward (+Z) at "
                           "walk_speed / run_speed metres per second so the planted feet stay put"}
    return clips, info
