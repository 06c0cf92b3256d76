"""oslecs.footplant on synthetic feet whose contacts are known: detection (height and speed, a
toe standing, drift, noise, any units and up axis), the ground under clips made in place, the
floor's tilt, and the locks' targets and ramps."""

import numpy as np
import pytest

from oslecs.footplant import (
    BLEND_S,
    MAX_DRIFT,
    MAX_FLOOR_TILT_DEG,
    contact_runs,
    contact_weights,
    floor_heights,
    foot_contacts,
    ground_velocity,
    lock_targets,
)

FPS = 30.0
LEG = 0.9


def _walk(steps=4, stance=0.6, swing=0.4, stride=0.7, lift=0.15, z_up=False, unit=1.0):
    """An ankle walking along x: still on the ground in stance, lifted and moving in swing.
    Returns ``(times, positions, stance mask, up)``."""
    t = np.arange(0, steps * (stance + swing), 1 / FPS)
    phase = (t % (stance + swing))
    planted = phase < stance
    k = np.floor(t / (stance + swing))
    s = np.clip((phase - stance) / swing, 0, 1)
    x = stride * (k + np.where(planted, 0.0, 0.5 - 0.5 * np.cos(np.pi * s)))
    h = np.where(planted, 0.0, lift * np.sin(np.pi * s)) + 0.08
    p = np.stack([x, h, 0.2 * np.ones_like(x)], axis=1)
    up = np.array([0, 1.0, 0])
    if z_up:
        p = p[:, [0, 2, 1]]
        up = np.array([0, 0, 1.0])
    return t, p * unit, planted, up


def _agree(found, truth, frames=2):
    """Every true contact run is found, each end within ``frames``; nothing found outside them."""
    runs_f, runs_t = contact_runs(found), contact_runs(truth)
    assert len(runs_f) == len(runs_t), (runs_f, runs_t)
    for (a, b), (c, d) in zip(runs_f, runs_t):
        assert abs(a - c) <= frames and abs(b - d) <= frames, ((a, b), (c, d))


@pytest.mark.parametrize("z_up, unit", [(False, 1.0), (True, 1.0), (False, 100.0), (True, 2.54)])
def test_contacts_of_a_walk_in_any_units_and_up_axis(z_up, unit):
    t, p, truth, up = _walk(z_up=z_up, unit=unit)
    _agree(foot_contacts(p, up, LEG * unit, t), truth)


def test_contacts_survive_capture_noise():
    t, p, truth, up = _walk()
    rng = np.random.default_rng(0)
    noisy = p + rng.normal(scale=0.002 * LEG, size=p.shape)  # 2 mm on a 0.9 m leg
    _agree(foot_contacts(noisy, up, LEG, t), truth)


def test_a_foot_on_its_toe_is_planted_when_the_toe_is_given():
    t, p, truth, up = _walk()
    toe = p + np.array([0.15, -0.07, 0.0])
    runs = contact_runs(truth)
    raised = p.copy()
    for a, b in runs[1:3]:  # two of the four stances on the ball of the foot, heel up
        raised[a:b, 1] += 0.1 * LEG
        toe[a:b, 1] = p[a:b, 1] - 0.07
    without = contact_runs(foot_contacts(raised, up, LEG, t))
    assert len(without) == 2  # the ankle alone misses the stances on the toe
    _agree(foot_contacts(raised, up, LEG, t, toe=toe), truth)


def test_a_foot_that_drifts_has_moved_on():
    t = np.arange(0, 3, 1 / FPS)
    speed = 0.25 * LEG  # slower than a step, faster than a planted foot's noise
    p = np.stack([speed * t, np.full_like(t, 0.08), np.zeros_like(t)], axis=1)
    c = foot_contacts(p, [0, 1, 0], LEG, t)
    runs = contact_runs(c)
    assert len(runs) >= 2  # split, instead of one lock dragging the foot along
    for a, b in runs:
        assert np.ptp(p[a:b, 0]) <= MAX_DRIFT * LEG + speed / FPS
    # a still foot over the same time is one contact
    still = foot_contacts(np.stack([np.zeros_like(t), np.full_like(t, 0.08), np.zeros_like(t)], axis=1),
                          [0, 1, 0], LEG, t)
    assert contact_runs(still) == [(0, len(t))]


def test_the_ground_of_a_clip_made_in_place():
    t, p, truth, up = _walk()
    v = 0.7 / 1.0  # the walk's speed: a stride a second
    # in place: the body stays, so a planted foot slides back at the walking speed
    in_place = p - np.outer(t, [v, 0, 0])
    g = ground_velocity([in_place], up, LEG, t)
    assert np.allclose(g, [-v, 0, 0], atol=0.02)
    found = foot_contacts(in_place, up, LEG, t, ground=g)
    _agree(found, truth)
    assert not np.any(ground_velocity([p], up, LEG, t))  # a walk that travels: the ground is still


def test_lock_targets_hold_still_and_ramp_over_the_blend_time():
    t, p, truth, up = _walk()
    heights = np.full(len(t), 0.05)
    targets, weights = lock_targets(p, truth, up, t, heights)
    # expected: 1 in a contact, falling linearly to 0 over BLEND_S from its nearest contact frame
    inside = np.flatnonzero(truth)
    gap = np.abs(t[:, None] - t[inside][None, :]).min(axis=1)
    assert np.allclose(weights, np.clip(1 - gap / BLEND_S, 0, 1))
    assert np.allclose(contact_weights(truth, t), weights)
    for a, b in contact_runs(truth):
        assert np.allclose(weights[a:b], 1.0)
        flat = targets[a:b] - np.outer(targets[a:b] @ up, up)
        assert np.ptp(flat, axis=0).max() < 1e-12  # one place per contact
        assert np.allclose(flat[0], (p[a:b] - np.outer(p[a:b] @ up, up)).mean(axis=0))
        assert np.allclose(targets[a:b] @ up, 0.05)
        if b < len(t):  # linear ramp to 0 over BLEND_S after the contact
            after = np.flatnonzero((t > t[b - 1]) & (t < t[b - 1] + BLEND_S - 1e-9))
            assert np.allclose(weights[after], 1 - (t[after] - t[b - 1]) / BLEND_S)
    gaps = ~truth & (weights == 0)
    assert np.allclose(targets[gaps], p[gaps])  # far from a contact: the free foot


@pytest.mark.parametrize("tilt, fitted", [(0.0, True), (5.0, True), (MAX_FLOOR_TILT_DEG + 8, False)])
def test_the_floor_is_levelled_when_it_tilts_a_little(tilt, fitted):
    rng = np.random.default_rng(2)
    xy = rng.uniform(-2, 2, size=(60, 2))
    h = np.tan(np.radians(tilt)) * xy[:, 0] + 0.1
    pts = np.stack([xy[:, 0], h, xy[:, 1]], axis=1)
    at = np.array([[1.5, 0, 0.3], [-1.0, 0, 1.0]])
    got = floor_heights(pts, [0, 1, 0], at, LEG)
    want = np.tan(np.radians(tilt)) * at[:, 0] + 0.1 if fitted else np.full(2, np.median(h))
    assert np.allclose(got, want, atol=1e-9)
