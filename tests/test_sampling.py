"""systems.sampling against the numpy reference sampler, with edge cases."""

import numpy as np
import pytest

from oslecs import World
from oslecs.model import ROTATION, Clip, Model
from oslecs.procedural import bone_mesh
from systems.clock import advance_clocks
from systems.sampling import sample_clips
from tests.npref import sample_track
from tests.synth import random_model, random_skeleton


def sampled_layer(model, clip, times, layer=0):
    world = World(layers=1)
    world.spawn(model, len(times), clip=clip, time=times, speed=0.0, mode="once")
    table = world.table(model)
    advance_clocks(table, 0.0)
    sample_clips(table)
    c = table.columns
    n = table.count
    return (c["layer_translation"][:n, layer], c["layer_rotation"][:n, layer], c["layer_scale"][:n, layer])


def expected(model, clip_name, t):
    sk = model.skeleton
    clip = model.clips[clip_name]
    out = [sk.rest_translation.astype(float).copy(), sk.rest_rotation.astype(float).copy(),
           sk.rest_scale.astype(float).copy()]
    for j in range(sk.num_joints):
        for ch in range(3):
            tr = clip.track(j, ch)
            if tr is not None:
                out[ch][j] = sample_track(*tr[:2], tr[2], ch, t)
    return out


def same_rotation(a, b, atol):
    """q and -q are the same rotation."""
    d = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    return d.max() <= atol


@pytest.mark.parametrize("seed", range(4))
def test_random_clips_match_reference(seed):
    model = random_model(seed, joints=9)
    for name, clip in model.clips.items():
        keys = np.unique(clip.times.astype(float))
        times = np.concatenate([[0.0, clip.duration], keys[:6], np.linspace(0, clip.duration, 17)])
        t, q, s = sampled_layer(model, name, times)
        for i, ti in enumerate(times):
            et, eq, es = expected(model, name, min(max(ti, 0.0), clip.duration))
            np.testing.assert_allclose(t[i], et, atol=2e-5, rtol=1e-5)
            np.testing.assert_allclose(s[i], es, atol=2e-5, rtol=1e-5)
            assert same_rotation(q[i], eq, 2e-5), (name, ti)


def test_before_first_and_after_last_key_hold_the_end_values():
    sk = random_skeleton(np.random.default_rng(1), 2)
    clip = Clip.from_tracks("c", 2, {(1, 0): ([0.5, 1.0], [[1, 2, 3], [4, 5, 6]], "LINEAR")}, duration=2.0)
    model = Model("m", sk, bone_mesh(sk), {"c": clip})
    t, _, _ = sampled_layer(model, "c", np.array([0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0]))
    np.testing.assert_allclose(t[:, 1], [[1, 2, 3], [1, 2, 3], [1, 2, 3], [2.5, 3.5, 4.5], [4, 5, 6],
                                         [4, 5, 6], [4, 5, 6]], atol=1e-6)
    np.testing.assert_array_equal(t[:, 0], np.broadcast_to(sk.rest_translation[0], (7, 3)))


def test_clip_with_no_keys_gives_rest_pose_and_one_key_is_constant():
    sk = random_skeleton(np.random.default_rng(2), 3)
    empty = Clip.from_tracks("empty", 3, {})
    one = Clip.from_tracks("one", 3, {(2, ROTATION): ([0.3], [[0, 0, 1, 0]], "LINEAR")})
    model = Model("m", sk, bone_mesh(sk), {"empty": empty, "one": one})
    assert empty.duration == 0.0
    t, q, s = sampled_layer(model, "empty", np.array([0.0, 5.0]))
    np.testing.assert_array_equal(q, np.broadcast_to(sk.rest_rotation, q.shape))
    np.testing.assert_array_equal(t, np.broadcast_to(sk.rest_translation, t.shape))
    _, q, _ = sampled_layer(model, "one", np.array([0.0, 0.3, 9.0]))
    np.testing.assert_allclose(q[:, 2], np.broadcast_to([0, 0, 1, 0], (3, 4)))
    np.testing.assert_array_equal(q[:, 0], np.broadcast_to(sk.rest_rotation[0], (3, 4)))


def test_step_holds_and_cubic_hits_keys():
    sk = random_skeleton(np.random.default_rng(3), 1)
    step = Clip.from_tracks("s", 1, {(0, 0): ([0, 1, 2], [[0, 0, 0], [1, 1, 1], [2, 2, 2]], "STEP")})
    cubic_vals = [[0, 0, 0], [0, 0, 0], [3, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]]
    cubic = Clip.from_tracks("c", 1, {(0, 0): ([0, 1], cubic_vals, "CUBICSPLINE")})
    model = Model("m", sk, bone_mesh(sk), {"s": step, "c": cubic})
    t, _, _ = sampled_layer(model, "s", np.array([0.0, 0.99, 1.0, 1.5, 2.0]))
    np.testing.assert_array_equal(t[:, 0, 0], [0, 0, 1, 1, 2])
    t, _, _ = sampled_layer(model, "c", np.array([0.0, 0.5, 1.0]))
    # p(s) = (s^3 - 2 s^2 + s) * 3 + (-2 s^3 + 3 s^2) * 1, at s = 0.5: 0.125 * 3 + 0.5
    np.testing.assert_allclose(t[:, 0, 0], [0.0, 0.875, 1.0], atol=1e-6)


@pytest.mark.parametrize("spacing", ["uniform", "uneven", "clustered"])
def test_segment_finds_the_key_before_t_like_searchsorted(spacing):
    from systems.sampling import _segment

    rng = np.random.default_rng(7)
    n = 50
    if spacing == "uniform":
        times = (np.arange(n) / 24.0 + 1 / 24).astype(np.float32)
    elif spacing == "uneven":
        times = np.cumsum(rng.uniform(0.01, 0.3, n)).astype(np.float32)
    else:
        times = np.sort(np.concatenate([rng.uniform(0, 0.1, n - 5), rng.uniform(5, 6, 5)])).astype(np.float32)
        times = np.unique(times)
    padded = np.concatenate([np.zeros(3, np.float32), times])  # the track starts at k0 = 3
    ts = np.concatenate([times.astype(np.float64), rng.uniform(times[0] - 1, times[-1] + 1, 500),
                         np.nextafter(times.astype(np.float64), np.inf)])
    for t in ts:
        k, s = _segment(padded, 3, len(times), t)
        if t <= times[0]:
            assert (k, s) == (0, 0.0)
        elif t >= times[-1]:
            assert (k, s) == (len(times) - 1, 0.0)
        else:
            want = int(np.searchsorted(times, t, side="right") - 1)
            assert k == want and 0.0 <= s < 1.0, (t, k, want)


def test_slerp_matches_the_trigonometric_formula_at_every_angle():
    """slerp_into's polynomial weights (angles up to SERIES_ABOVE) and its acos/sin branch both
    give sin((1 - s) theta) a + sin(s theta) b over sin(theta), in float64."""
    from numba import njit

    from systems._quat import SERIES_ABOVE, slerp_into

    @njit
    def many(a, b, s, out):
        for i in range(a.shape[0]):
            slerp_into(out[i], a[i], b[i], s[i])

    rng = np.random.default_rng(5)
    m = 4000
    a = rng.normal(size=(m, 4))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    # b at 4-D angles from 1e-4 rad to nearly pi/2 away from a (and its negation: the shorter arc)
    angle = np.concatenate([np.geomspace(1e-4, 1.5, m // 2), np.arccos(SERIES_ABOVE) + rng.uniform(-1e-3, 1e-3, m // 2)])
    perp = rng.normal(size=(m, 4))
    perp -= np.sum(perp * a, axis=1, keepdims=True) * a
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    b = np.cos(angle)[:, None] * a + np.sin(angle)[:, None] * perp
    b[::3] *= -1
    s = rng.uniform(0, 1, m)
    out = np.zeros((m, 4))
    many(a, b, s, out)
    bb = np.where(np.sum(a * b, axis=1, keepdims=True) < 0, -b, b)
    theta = np.arccos(np.clip(np.sum(a * bb, axis=1), -1, 1))[:, None]
    expect = (np.sin((1 - s[:, None]) * theta) * a + np.sin(s[:, None] * theta) * bb) / np.sin(theta)
    np.testing.assert_allclose(out, expect, atol=2e-9)


def test_tracks_with_the_same_key_times_share_them_and_sample_alike():
    from oslecs.model import SCALE, TRANSLATION

    sk = random_skeleton(np.random.default_rng(2), 4)
    rng = np.random.default_rng(3)
    a = np.array([0.0, 0.3, 0.5, 1.2])
    b = np.array([0.0, 0.4, 1.2])
    quats = rng.normal(size=(4, 4))
    tracks = {(0, TRANSLATION): (a, rng.normal(size=(4, 3)), "LINEAR"),
              (1, ROTATION): (a.copy(), quats, "LINEAR"),  # equal times, another array
              (2, SCALE): (b, rng.uniform(0.5, 2, size=(3, 3)), "LINEAR"),
              (3, ROTATION): (b, quats[:3], "STEP"),
              (3, TRANSLATION): (a[:3], rng.normal(size=(3, 3)), "LINEAR")}  # a prefix of a: not shared
    clip = Clip.from_tracks("c", 4, tracks)
    start = clip.track_key_start
    assert start[0, TRANSLATION] == start[1, ROTATION] and start[2, SCALE] == start[3, ROTATION]
    assert len({start[0, TRANSLATION], start[2, SCALE], start[3, TRANSLATION]}) == 3
    assert len(clip.times) == 4 + 3 + 3
    for j, ch in tracks:
        np.testing.assert_allclose(clip.track(j, ch)[0], tracks[j, ch][0])
    model = Model(name="m", skeleton=sk, mesh=bone_mesh(sk), clips={"c": clip})
    times = np.linspace(-0.1, 1.3, 29)
    t, q, s = sampled_layer(model, "c", times)
    for i, ti in enumerate(times):
        et, eq, es = expected(model, "c", min(max(ti, 0.0), 1.2))
        np.testing.assert_allclose(t[i], et, atol=2e-5, rtol=1e-5)
        np.testing.assert_allclose(s[i], es, atol=2e-5, rtol=1e-5)
        assert same_rotation(q[i], eq, 2e-5), ti
