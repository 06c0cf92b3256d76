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
