"""Foot contacts: when a foot is planted (height and speed), and where a planted foot is locked.

:func:`foot_contacts` reads contacts off a motion (any skeleton, any units: thresholds are in
leg lengths); :func:`lock_targets` turns them into per-frame targets and weights for the
``two_bone_ik`` effect (:mod:`oslecs.effects_library`), which :func:`oslecs.retarget.retarget`
applies to the retargeted legs and bakes into the clip.

A clip made *in place* (a walk whose hips do not travel, as game clips often are) moves its
planted feet backwards at the walking speed, as on a treadmill. :func:`ground_velocity` finds
that speed from the low frames of the feet, and contacts and locks are then taken in the frame
of that moving ground: a planted foot is still relative to it, and stays so on the target.
"""

from __future__ import annotations

import numpy as np

#: A foot is planted when its ankle is within this many leg lengths of its lowest height ...
CONTACT_HEIGHT = 0.06
#: ... and moves horizontally slower than this many leg lengths per second.
CONTACT_SPEED = 0.6
#: Contacts and gaps shorter than this (seconds) are noise.
MIN_CONTACT_S = 0.06
#: A planted foot that drifts this far (leg lengths) from where it was planted has moved on: the
#: contact ends there, and a new one may begin a blend time later (video estimates shuffle).
MAX_DRIFT = 0.25
_EPS_S = 1e-4  # times compared with a tolerance: key times may be float32 copies of these
#: Planted feet blend in and out of the lock over this long (seconds).
BLEND_S = 0.1
#: A motion's floor is taken as tilted by at most this much (degrees); steeper is terrain.
MAX_FLOOR_TILT_DEG = 10.0


def _runs(mask):
    """``[(start, stop)]`` of the runs of True in ``mask`` (stop exclusive)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def contact_runs(contact) -> list:
    """``[(start, stop)]`` frame ranges of a contact mask (stop exclusive)."""
    return _runs(contact)


def _velocity(flat, t):
    n = len(flat)
    return np.gradient(flat, t, axis=0) if n > 2 else np.diff(flat, axis=0, prepend=flat[:1]) / max(t[-1] - t[0], 1e-9)


def _low(h, leg_length, height):
    return h - np.percentile(h, 5) < height * leg_length


def ground_velocity(feet, up, leg_length, times, *, height=CONTACT_HEIGHT, speed=CONTACT_SPEED) -> np.ndarray:
    """``(3,)``: the velocity of the ground under a clip made in place (zero for one that is not).

    ``feet``: ``(F, 3)`` positions of each ankle. Where the ankles are low, they all move with
    the ground: if the median of their horizontal velocities there is faster than ``speed`` leg
    lengths per second and most of those frames move with it (within half of it), that median
    is the ground's velocity.
    """
    t = np.asarray(times, np.float64)
    up = np.asarray(up, np.float64)
    vs = []
    for p in feet:
        p = np.asarray(p, np.float64)
        if len(p) < 3:
            continue
        h = p @ up
        v = _velocity(p - h[:, None] * up, t)
        vs.append(v[_low(h, leg_length, height)])
    if not vs or leg_length <= 0:
        return np.zeros(3)
    v = np.concatenate(vs)
    if len(v) < 3:
        return np.zeros(3)
    vc = np.median(v, axis=0)
    speed_c = float(np.linalg.norm(vc))
    if speed_c < speed * leg_length or np.mean(np.linalg.norm(v - vc, axis=1) < 0.5 * speed_c) < 0.6:
        return np.zeros(3)
    return vc


def low_frames(positions, up, leg_length, *, height=CONTACT_HEIGHT) -> np.ndarray:
    """``(F,) bool``: frames where the joint at ``positions (F, 3)`` is within ``height`` leg
    lengths of its lowest height in the clip (its 5th percentile, robust to a glitch or an added
    T-pose frame)."""
    return _low(np.asarray(positions, np.float64) @ np.asarray(up, np.float64), leg_length, height)


def foot_contacts(positions, up, leg_length, times, *, toe=None, height=CONTACT_HEIGHT, speed=CONTACT_SPEED,
                  min_time=MIN_CONTACT_S, drift=MAX_DRIFT, ground=None) -> np.ndarray:
    """``(F,) bool``: frames where the joint at ``positions (F, 3)`` (an ankle) is planted.

    Planted: the ankle, or the ``toe (F, 3)`` if given (a foot standing on its ball, heel
    raised), within ``height`` leg lengths of its lowest height in the clip (:func:`low_frames`),
    and the ankle moving horizontally slower than ``speed`` leg lengths per second; gaps
    shorter than ``min_time`` seconds are closed; a contact ends
    where the foot has drifted ``drift`` leg lengths from where it was planted (the next may
    start :data:`BLEND_S` later); contacts shorter than ``min_time`` are dropped. ``ground``:
    the ground's velocity (:func:`ground_velocity`; default still): speeds and drifts are taken
    relative to it.
    """
    p = np.asarray(positions, np.float64)
    t = np.asarray(times, np.float64)
    n = len(p)
    if n < 2 or leg_length <= 0:
        return np.zeros(n, bool)
    up = np.asarray(up, np.float64)
    h = p @ up
    flat = p - h[:, None] * up
    if ground is not None:
        flat = flat - np.outer(t - t[0], ground)
    v = _velocity(flat, t)
    low = _low(h, leg_length, height)
    if toe is not None:
        low |= low_frames(toe, up, leg_length, height=height)
    c = low & (np.linalg.norm(v, axis=1) < speed * leg_length)
    for a, b in _runs(~c):  # short gaps inside a contact
        if 0 < a and b < n and t[b - 1] - t[a] < min_time - _EPS_S:
            c[a:b] = True
    for a, b in _runs(c):  # a foot that drifts has moved on: split there, free for a blend time
        k = a
        while k < b:
            far = np.flatnonzero(np.linalg.norm(flat[k:b] - flat[k], axis=1) > drift * leg_length)
            if not len(far):
                break
            stop = k + int(far[0])
            resume = min(b, int(np.searchsorted(t, t[stop] + BLEND_S - _EPS_S)))
            c[stop:resume] = False
            k = resume
    for a, b in _runs(c):  # short contacts
        if t[b - 1] - t[a] < min_time - _EPS_S:
            c[a:b] = False
    return c


def floor_heights(points, up, at, leg_length):
    """Height of the floor under the positions ``at (F, 3)``: the plane fitted (least squares) to
    ``points (N, 3)``, the planted ankles, when they spread over at least a leg length and the
    fit tilts by at most :data:`MAX_FLOOR_TILT_DEG`; else their median height. Mocap floors are
    often a little tilted: heights above this floor level them."""
    pts = np.asarray(points, np.float64)
    up = np.asarray(up, np.float64)
    h = pts @ up
    at = np.asarray(at, np.float64)
    flat = pts - np.outer(h, up)
    if len(pts) >= 3 and np.ptp(flat, axis=0).max() > leg_length:
        e1 = np.linalg.svd(flat - flat.mean(axis=0))[2][0]
        e2 = np.cross(up, e1)
        m = np.stack([flat @ e1, flat @ e2, np.ones(len(pts))], axis=1)
        coef = np.linalg.lstsq(m, h, rcond=None)[0]
        if np.degrees(np.arctan(np.hypot(coef[0], coef[1]))) <= MAX_FLOOR_TILT_DEG:
            q = at - np.outer(at @ up, up)
            return coef[0] * (q @ e1) + coef[1] * (q @ e2) + coef[2]
    return np.full(len(at), float(np.median(h)))


def contact_weights(contact, times, *, blend=BLEND_S) -> np.ndarray:
    """``(F,)``: 1 during a contact, ramping linearly to 0 over ``blend`` seconds on each side
    (the weight of :func:`lock_targets`' locks)."""
    t = np.asarray(times, np.float64)
    weights = np.zeros(len(t))
    for a, b in _runs(contact):
        dist = np.where(t < t[a], t[a] - t, np.where(t > t[b - 1], t - t[b - 1], 0.0))
        w = np.clip(1.0 - dist / blend, 0.0, 1.0) if blend > 0 else (dist == 0).astype(float)
        weights = np.maximum(weights, w)
    return weights


def lock_targets(free, contact, up, times, heights, *, blend=BLEND_S, ground=None):
    """Per-frame ``(targets (F, 3), weights (F,))`` that hold a foot still while it is planted.

    ``free (F, 3)``: where the foot is without the lock; ``heights (F,)``: the height it must
    have. Each contact holds the foot at its mean horizontal position over the contact (relative
    to the ``ground`` moving at that velocity, if given), at the frame's height (so a heel may
    lift as the source's does); the weight is 1 during a contact and ramps linearly to 0 over
    ``blend`` seconds on each side, towards the nearest contact's lock.
    """
    free = np.asarray(free, np.float64)
    t = np.asarray(times, np.float64)
    up = np.asarray(up, np.float64)
    h = np.asarray(heights, np.float64)
    n = len(free)
    moving = np.zeros((n, 3)) if ground is None else np.outer(t - t[0], ground)
    targets, weights = free.copy(), np.zeros(n)
    best = np.full(n, np.inf)  # distance in seconds to the contact a frame's target comes from
    for a, b in _runs(contact):
        flat = free[a:b] - np.outer(free[a:b] @ up, up) - moving[a:b]
        lock = flat.mean(axis=0)
        dist = np.where(t < t[a], t[a] - t, np.where(t > t[b - 1], t - t[b - 1], 0.0))
        w = np.clip(1.0 - dist / blend, 0.0, 1.0) if blend > 0 else (dist == 0).astype(float)
        take = (w > 0) & (dist < best)
        targets[take] = lock + moving[take] + np.outer(h[take], up)
        weights[take] = w[take]
        best[take] = dist[take]
    return targets, weights
