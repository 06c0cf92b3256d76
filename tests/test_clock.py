"""systems.clock: loop, once and ping-pong clocks against plain formulas."""

import numpy as np
import pytest

from oslecs import ApiError, World
from oslecs.model import Clip, Model
from oslecs.procedural import bone_mesh
from systems.clock import advance_clocks
from tests.synth import random_skeleton


def clock_model(duration):
    sk = random_skeleton(np.random.default_rng(0), 2)
    keys = [0.0, duration] if duration > 0 else [0.0]
    clip = Clip.from_tracks("c", 2, {(0, 0): (keys, np.zeros((len(keys), 3)), "LINEAR")})
    return Model("m", sk, bone_mesh(sk), {"c": clip})


def reference_sample_time(t, mode, dur):
    if dur <= 0:
        return 0.0
    if mode == "once":
        return min(max(t, 0.0), dur)
    if mode == "pingpong":
        p = t % (2 * dur)
        return p if p <= dur else 2 * dur - p
    return t % dur


@pytest.mark.parametrize("mode", ["loop", "once", "pingpong"])
@pytest.mark.parametrize("speed", [1.0, -1.0, 2.5, 0.0, -0.3])
def test_clock_follows_formula_over_many_frames(mode, speed):
    dur = 0.7
    model = clock_model(dur)
    world = World(layers=1)
    starts = np.array([0.0, 0.1, 0.69, 0.35])
    world.spawn(model, len(starts), clip="c", time=starts, speed=speed, mode=mode)
    table = world.table(model)
    dt = 1 / 30
    unclamped = starts.copy()
    for _ in range(50):
        advance_clocks(table, dt)
        unclamped = unclamped + speed * dt
        if mode == "once":
            unclamped = np.clip(unclamped, 0.0, dur)
        got = table.columns["layer_sample_time"][: table.count, 0]
        want = np.array([reference_sample_time(u, mode, dur) for u in unclamped])
        err = np.abs(got - want)
        if mode == "loop":  # 0 and the duration are the same point of a loop
            err = np.minimum(err, dur - err)
            assert np.all((got >= 0) & (got < dur))
        assert err.max() < 1e-6


def test_clip_shorter_than_a_frame_and_zero_duration():
    short = clock_model(0.001)
    world = World(layers=1)
    world.spawn(short, 3, clip="c", time=[0.0, 0.0005, 0.0009])
    table = world.table(short)
    for _ in range(5):
        advance_clocks(table, 1 / 30)
        st = table.columns["layer_sample_time"][:3, 0]
        assert np.all((st >= 0) & (st < 0.001))
    zero = clock_model(0.0)
    world.spawn(zero, 2, clip="c", time=[0.0, 3.0], speed=[1.0, -2.0])
    advance_clocks(world.table(zero), 1 / 30)
    np.testing.assert_array_equal(world.table(zero).columns["layer_sample_time"][:2, 0], [0.0, 0.0])


def test_zero_instances_and_bad_dt():
    model = clock_model(1.0)
    world = World()
    assert len(world.spawn(model, 0, clip="c")) == 0
    world.step(0.1)
    assert world.vertices(model).shape[0] == 0
    with pytest.raises(ApiError, match="dt"):
        world.step(float("nan"))


@pytest.mark.parametrize("dt", [float("nan"), float("inf"), -float("inf")])
def test_the_clock_stage_rejects_a_step_that_is_not_finite(dt):
    model = clock_model(0.7)
    world = World(layers=1)
    world.spawn(model, 2, clip="c", time=0.2)
    table = world.table(model)
    time_before = table.columns["layer_time"][:2].copy()
    with pytest.raises(ValueError, match="dt must be a finite number"):
        advance_clocks(table, dt)
    np.testing.assert_array_equal(table.columns["layer_time"][:2], time_before)  # nothing advanced


def _random_clock_state(rng, n, layers=4, clips=3):
    """Every branch of the clock kernel: free, synced (two groups) and silent synced layers, loop,
    once and ping-pong, forward, backward and stopped, fades in and out, once-layers fading out by
    themselves, layers without a clip and clips of zero duration."""
    durations = np.array([0.8, 1.3, 0.0][:clips], np.float64)
    cols = {
        "clip": rng.integers(-1, clips, (n, layers)).astype(np.int32),
        "time": rng.uniform(-1, 3, (n, layers)),
        "speed": rng.choice([1.0, -0.7, 0.0, 2.5], (n, layers)).astype(np.float32),
        "mode": rng.integers(0, 3, (n, layers)).astype(np.int8),
        "sync": rng.choice([-1, -1, 0, 1], (n, layers)).astype(np.int8),
        "weight": rng.choice([0.0, 0.3, 1.0], (n, layers)).astype(np.float32),
        "fade_rate": rng.choice([0.0, 0.0, 2.0, -3.0], (n, layers)).astype(np.float32),
        "target": rng.uniform(0.2, 1.0, (n, layers)).astype(np.float32),
        "fade_out": rng.choice([0.0, 0.4], (n, layers)).astype(np.float32),
    }
    return cols, durations


def test_one_thread_and_parallel_clock_kernels_agree_bit_for_bit():
    # tables of up to SERIAL_MAX rows advance on one thread (a parallel region costs more than
    # their clocks): a row's result must not depend on which kernel its table's size chose
    from systems import clock

    rng = np.random.default_rng(3)
    n = 3 * clock.SERIAL_MAX + 5
    cols, durations = _random_clock_state(rng, n)
    a = {k: v.copy() for k, v in cols.items()}
    b = {k: v.copy() for k, v in cols.items()}
    out_a, out_b = np.zeros((n, 4)), np.zeros((n, 4))
    for dt in (1 / 30, 0.25, 1 / 30, 0.7):
        clock._advance(*a.values(), durations, dt, out_a)
        clock._advance_serial(*b.values(), durations, dt, out_b)
        for k, v in a.items():
            np.testing.assert_array_equal(v, b[k], err_msg=k)
        np.testing.assert_array_equal(out_a, out_b)
    assert (a["clip"] == -1).sum() > (cols["clip"] == -1).sum()  # some fades ran out
    assert not np.array_equal(a["time"], cols["time"]) and np.any(out_a != 0)


def test_the_clock_stage_picks_the_kernel_by_table_size(monkeypatch):
    from systems import clock

    model = clock_model(1.0)
    calls = []
    for name in ("_advance", "_advance_serial"):
        real = getattr(clock, name)
        monkeypatch.setattr(clock, name, lambda *a, real=real, name=name: (calls.append(name), real(*a)))
    for n, want in ((1, "_advance_serial"), (clock.SERIAL_MAX, "_advance_serial"), (clock.SERIAL_MAX + 1, "_advance")):
        world = World()
        world.spawn(model, n, clip="c", time=np.linspace(0, 0.9, n))
        calls.clear()
        world.step(0.25)
        assert calls == [want]
        t = world.table(model).columns["layer_sample_time"][:n, 0]
        np.testing.assert_allclose(t, (np.linspace(0, 0.9, n) + 0.25) % 1.0, atol=1e-12)
