"""Update-rate optimisation (systems.update_rate, World.set_update_rate): characters posed every k-th
frame, exactly as at full rate on the frames they are posed, held in between, and carried along
with their placement while held."""

import numpy as np
import pytest

from oslecs import ApiError, World
from oslecs.transforms import compose_trs
from systems.local_to_model import local_to_model
from systems.skinning import LANES, skin_meshes
from tests.synth import outputs, ozz_pair, random_model, same_outputs


def _due(frame, ids, every):
    return (every <= 1) | ((frame + ids) % every == 0)


def _turn(angle, x, z):
    c, s = np.cos(angle), np.sin(angle)
    return compose_trs((x, 0.0, z), (0.0, s, 0.0, c), (1.0, 1.0, 1.0)).astype(np.float32)


def test_rate_one_is_exactly_the_full_rate_world():
    wa, wb, model = ozz_pair(2 * LANES + 5)
    ids = wb.ids(model)
    wb.set_update_rate(ids, 3)
    wb.set_update_rate(ids, 1)  # back to every frame: the table runs every stage on every row again
    assert not wb.table(model).reduced_rate
    for _ in range(5):
        wa.step(1 / 30)
        wb.step(1 / 30)
        assert same_outputs(wa, wb, model)


@pytest.mark.parametrize("n", [5, 2 * LANES + 7])
def test_posed_frames_match_full_rate_and_held_frames_hold(n):
    """With effects and two blended clips: a character's pose on its own frames is bit for bit the
    full-rate pose (clocks, fades and effect time advance every frame); between them it holds."""
    wa, wb, model = ozz_pair(n, seed=3)
    ids = wb.ids(model)
    every = np.random.default_rng(1).choice([1, 2, 3, 4, 7], size=n)
    every[0] = 2
    wb.set_update_rate(ids, every)
    assert np.array_equal(wb.update_rates(model), every)
    before = outputs(wb, model)
    held_seen = posed_seen = 0
    for frame in range(15):
        wa.step(1 / 30)
        wb.step(1 / 30)
        due = _due(frame, ids, every)
        full, now = outputs(wa, model), outputs(wb, model)
        for a, b, old in zip(full, now, before):
            assert np.array_equal(a[due], b[due])
            assert np.array_equal(b[~due], old[~due])
        held_seen += int((~due).sum())
        posed_seen += int((due & (every > 1)).sum())
        before = now
    assert held_seen > n and posed_seen > n  # both cases were exercised many times


def test_rates_take_turns_and_setting_them_again_keeps_the_schedule():
    model = random_model(4, joints=5, vertices=20)
    world = World()
    ids = world.spawn(model, 1000, clip="c0")
    world.set_update_rate(ids, 4)
    table = world.table(model)
    posed = np.zeros(1000, int)
    for frame in range(8):
        world.set_update_rate(ids, 4)  # e.g. a level-of-detail pass every frame
        world.step(1 / 30)
        due = table.columns["update_due"][:1000] == 1
        assert due.sum() == 250  # a quarter each frame: the load is spread over the frames
        assert np.array_equal(due, _due(frame, ids, 4))
        posed += due
    assert np.all(posed == 2)


def test_held_characters_move_with_their_placement():
    """A held character that walks moves every frame: its held pose at the new placement, what forward
    kinematics and skinning of its held local pose there give (up to rounding)."""
    model = random_model(5, joints=9, vertices=60, influences=4)
    n = LANES + 3
    wa, wb = World(), World()
    rng = np.random.default_rng(2)
    times = rng.uniform(0, 2, n)
    for w in (wa, wb):
        w.spawn(model, n, clip="c0", time=times)
    ids = wb.ids(model)
    every = np.where(np.arange(n) % 3 == 0, 1, 4)
    wb.set_update_rate(ids, every)
    tb = wb.table(model)
    moved = 0
    for frame in range(10):
        places = np.stack([_turn(0.1 * frame + i, 0.3 * frame + i, -0.2 * frame) for i in range(n)])
        for w in (wa, wb):
            w.table(model).columns["placement"][:n] = places  # as the scene runner moves walkers
            w.step(1 / 30)
        due = _due(frame, ids, every)
        assert same_outputs(wa, wb, model, due)
        now = outputs(wb, model)
        tb.due = None  # re-pose every row from its (held) local pose at its current placement
        local_to_model(tb)
        skin_meshes(tb)
        for b, fresh in zip(now, outputs(wb, model)):
            assert np.array_equal(b[due], fresh[due])
            scale = max(1.0, float(np.abs(fresh).max()))
            np.testing.assert_allclose(b[~due], fresh[~due], rtol=0, atol=2e-5 * scale)
        for arr, name in zip(now, ("world_matrices", "vertices", "normals")):  # keep the moved pose
            tb.columns[name][:n] = arr
        moved += int((~due).sum())
    assert moved > 2 * n
    assert np.array_equal(tb.columns["placement_posed"][:n], tb.columns["placement"][:n])


def test_held_rows_with_skinning_off_keep_their_mesh_but_move_their_joints():
    model = random_model(6, joints=6, vertices=30)
    world = World()
    ids = world.spawn(model, 4, clip="c0")
    world.step(1 / 30)
    world.set_update_rate(ids, 1000)
    world.set_skinning(ids[:2], False)
    table = world.table(model)
    verts = world.vertices(model).copy()
    joints = world.joint_world_matrices(model).copy()
    table.columns["placement"][:4, 0, 3] += 2.0
    world.step(1 / 30)
    due = table.columns["update_due"][:4] == 1
    held = ~due
    assert held.sum() >= 2
    off = held & (np.arange(4) < 2)
    assert np.array_equal(world.vertices(model)[off], verts[off])
    moved = world.joint_world_matrices(model)
    np.testing.assert_allclose(moved[held][..., 0, 3], joints[held][..., 0, 3] + 2.0, atol=1e-5)
    np.testing.assert_allclose(moved[held][..., 1:3, :], joints[held][..., 1:3, :], atol=1e-6)


def test_spawn_and_despawn_between_frames_of_reduced_rates():
    wa, wb, model = ozz_pair(20, seed=5)
    every = np.arange(20) % 4 + 1
    wb.set_update_rate(wb.ids(model), every)
    for w in (wa, wb):
        w.step(1 / 30)
        w.despawn(w.ids(model)[[0, 3, 7, 19]])
        w.step(1 / 30)
        new = w.spawn(model, 6, clip="walk", time=0.25)  # posed at once, at rate 1
        assert np.all(w.update_rates(model)[-6:] == 1) and len(new) == 6
    assert np.array_equal(wa.ids(model), wb.ids(model))
    ids, tb = wb.ids(model), wb.table(model)
    rates = wb.update_rates(model).copy()
    for _ in range(6):
        wa.step(1 / 30)
        wb.step(1 / 30)
        due = tb.columns["update_due"][: tb.count] == 1
        assert (~due).any() and np.all(due[rates == 1])
        assert same_outputs(wa, wb, model, due)
    assert len(ids) == 22


def test_rates_by_distance():
    model = random_model(7, joints=4, vertices=10)
    world = World()
    xs = np.arange(100, dtype=float)
    places = np.stack([compose_trs((x, 0.0, 0.0), (0, 0, 0, 1), (1, 1, 1)) for x in xs])
    other = random_model(8, joints=4, vertices=10)
    world.spawn(model, 100, clip="c0", placement=places)
    world.spawn(other, 3, clip="c0", placement=places[90:93])
    world.set_update_rate_by_distance((0.0, 0.0, 0.0), distances=[10, 50], every=[1, 2, 4], model=model)
    expected = np.where(xs < 10, 1, np.where(xs < 50, 2, 4))
    assert np.array_equal(world.update_rates(model), expected)
    assert np.all(world.update_rates(other) == 1)  # another model's characters untouched
    world.set_update_rate_by_distance((95.0, 0.0, 0.0), distances=[10], every=[1, 8])
    assert np.array_equal(world.update_rates(other), [1, 1, 1])
    assert world.update_rates(model)[0] == 8 and world.update_rates(model)[99] == 1


@pytest.mark.parametrize("every, match", [(0, "from 1"), (-2, "from 1"), (1.5, "whole"), ("2", "whole"),
                                          (True, "whole"), ([1, 2], "one per id"), (np.nan, "whole"),
                                          ([[2, 2, 2]], "one per id")])
def test_bad_rates_are_refused(every, match):
    model = random_model(9, joints=4, vertices=10)
    world = World()
    ids = world.spawn(model, 3, clip="c0")
    with pytest.raises(ApiError, match=match):
        world.set_update_rate(ids, every)
    assert np.all(world.update_rates(model) == 1)  # nothing changed


def test_bad_distance_bands_are_refused():
    world = World()
    world.spawn(random_model(10, joints=4, vertices=10), 2, clip="c0")
    with pytest.raises(ApiError, match="eye"):
        world.set_update_rate_by_distance((0, 0), [5], [1, 2])
    with pytest.raises(ApiError, match="ascending"):
        world.set_update_rate_by_distance((0, 0, 0), [5, 5], [1, 2, 4])
    with pytest.raises(ApiError, match="one more than distances"):
        world.set_update_rate_by_distance((0, 0, 0), [5, 10], [1, 2])
    with pytest.raises(ApiError, match="ids"):
        world.set_update_rate([7], 2)
