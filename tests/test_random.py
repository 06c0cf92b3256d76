"""oslecs.random: counter-based seeded draws (reproducible, per key, independent per stream)."""

import numpy as np
import pytest

from oslecs import ApiError
from oslecs.random import Choice, Constant, Normal, Uniform, draw_value, stream_id, uniform01


def test_same_seed_and_keys_give_bit_identical_draws():
    keys = np.arange(500)
    for dist in (Uniform(-1, 3), Normal(1, 2, clip=(-1, 4)), Choice([1, 2, 5], [1, 2, 1]), Constant(7)):
        a = dist.draw(11, "s", keys)
        b = dist.draw(11, "s", keys.copy())
        assert a.dtype == np.float64 and a.shape == (500,)
        assert np.array_equal(a, b)


def test_a_new_key_does_not_change_the_others():
    a = Normal(0, 1).draw(3, "lean.angle", np.arange(10))
    b = Normal(0, 1).draw(3, "lean.angle", np.arange(20))
    c = Normal(0, 1).draw(3, "lean.angle", np.arange(20)[::-1])
    assert np.array_equal(a, b[:10])
    assert np.array_equal(b, c[::-1])  # a value depends on its key, not on its position


def test_seeds_and_streams_differ_and_are_uncorrelated():
    keys = np.arange(4000)
    a = uniform01(0, "sway.amplitude", keys)
    b = uniform01(0, "sway.frequency", keys)
    c = uniform01(1, "sway.amplitude", keys)
    assert not np.array_equal(a, b) and not np.array_equal(a, c)
    for x, y in ((a, b), (a, c), (a[:-1], a[1:])):
        assert abs(np.corrcoef(x, y)[0, 1]) < 0.06
    assert stream_id("x") == stream_id("x") and stream_id("x") != stream_id("y")


def test_distribution_shapes_and_moments():
    keys = np.arange(20000)
    u = Uniform(2, 5).draw(0, "u", keys)
    assert u.min() >= 2 and u.max() < 5 and abs(u.mean() - 3.5) < 0.05
    z = Normal(1.0, 2.0).draw(0, "n", keys)
    assert abs(z.mean() - 1.0) < 0.06 and abs(z.std() - 2.0) < 0.06
    zc = Normal(0.0, 1.0, clip=(-0.5, 0.5)).draw(0, "n", keys)
    assert zc.min() == -0.5 and zc.max() == 0.5  # clamped, not resampled
    ch = Choice([10, 20, 30], weights=[1, 0, 3]).draw(0, "c", keys)
    assert set(np.unique(ch)) == {10.0, 30.0} and abs(np.mean(ch == 30) - 0.75) < 0.02
    assert np.all(Constant(4).draw(0, "k", keys[:3]) == 4)
    assert uniform01(0, "neg", np.array([-3, 2**62])).shape == (2,)


def test_draw_value_forms():
    keys = np.arange(4)
    assert draw_value(2.5, 0, "p", keys).tolist() == [[2.5]] * 4
    assert draw_value([1, 2, 3, 4], 0, "p", keys)[:, 0].tolist() == [1, 2, 3, 4]
    v = draw_value((1, 2, 3), 0, "t", keys, 3)
    assert v.shape == (4, 3) and np.all(v == [1, 2, 3])
    v = draw_value(Uniform(0, 1), 0, "t", keys, 3)
    assert v.shape == (4, 3) and len(np.unique(v)) == 12  # components drawn from their own streams
    v = draw_value([0.0, Uniform(5, 6), 1.0], 0, "t", keys, 3)
    assert np.all(v[:, 0] == 0) and np.all((v[:, 1] >= 5) & (v[:, 1] < 6))


@pytest.mark.parametrize("value, size, match", [
    ([1, 2, 3], 1, "shape"), (np.ones((4, 2)), 3, "shape"), (np.nan, 1, "finite"), ([1, np.inf, 0, 0], 1, "finite"),
    ("abc", 1, "expected a number"),
])
def test_draw_value_rejects(value, size, match):
    with pytest.raises(ApiError, match=match):
        draw_value(value, 0, "p", np.arange(4), size)


def test_bad_distribution_arguments():
    with pytest.raises(ApiError):
        Uniform(2, 1)
    with pytest.raises(ApiError):
        Normal(0, -1)
    with pytest.raises(ApiError):
        Normal(0, 1, clip=(1, 0))
    with pytest.raises(ApiError):
        Choice([])
    with pytest.raises(ApiError):
        Choice([1, 2], weights=[1])
    with pytest.raises(ApiError):
        Uniform(0, float("nan"))
    with pytest.raises(ApiError, match="seed"):
        uniform01(1.5, "x", np.arange(3))
    with pytest.raises(ApiError, match="integers"):
        uniform01(1, "x", np.array([0.5]))
