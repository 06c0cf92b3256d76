"""Pose sharing (systems.pose_sharing, World.set_pose_sharing): characters playing the same clips at
the same quantised times are sampled and blended once; everything else stays per character."""

import numpy as np
import pytest

from oslecs import ApiError, World
from systems.schedule import FRAME
from systems.skinning import LANES
from tests.synth import ozz_pair, random_model, same_outputs

POSE = ("local_translation", "local_rotation", "local_scale")


def _step_at_times(world, model, sample_time, dt):
    """A frame of ``world`` (no sharing) whose clips are sampled at ``sample_time`` (another world's);
    returns the sample times its clocks gave."""
    world.time += dt
    table = world.table(model)
    table.time = world.time
    for stage in FRAME:
        stage.run(table, dt)
        if stage.name == "advance_clocks":
            raw = table.columns["layer_sample_time"][: table.count].copy()
            table.columns["layer_sample_time"][: table.count] = sample_time
    return raw


def _keys(table):
    """The sharing rows' blend inputs, one tuple per row (what makes two rows share)."""
    c = table.columns
    n = table.count
    out = []
    for i in range(n):
        key = [c["share_step"][i]]
        for layer in range(c["layer_clip"].shape[1]):
            clip = int(c["layer_clip"][i, layer])
            if clip < 0 or c["layer_weight"][i, layer] <= 0:  # not in the blend
                key.append(-1)
            else:
                key += [clip, c["layer_sample_time"][i, layer], c["layer_weight"][i, layer], c["layer_blend"][i, layer],
                        c["layer_mask"][i, layer], c["layer_reference"][i, layer]]
        out.append(tuple(float(x) for x in key))
    return out


def test_sharing_off_is_exactly_the_world_without_it():
    wa, wb, model = ozz_pair(2 * LANES + 5)
    ids = wb.ids(model)
    wb.set_pose_sharing(ids, 0.1)
    wb.set_pose_sharing(ids, 0)  # off again: the stages take their usual rows
    assert not wb.table(model).pose_sharing
    for _ in range(5):
        wa.step(1 / 30)
        wb.step(1 / 30)
        assert same_outputs(wa, wb, model)
        assert wb.pose_sharing_counts(model) == (2 * LANES + 5, 2 * LANES + 5)


@pytest.mark.parametrize("n", [7, 3 * LANES + 2])
def test_a_shared_pose_is_the_exact_pose_at_the_quantised_times(n):
    """With two blended clips, a pre- and a post-effect: every character, leader or follower, is bit
    for bit what the full pipeline gives at its quantised sample times, effects its own."""
    step = 0.5  # coarse, so that the small crowd shares
    wa, wb, model = ozz_pair(n, seed=4)
    wa.set_pose_sharing(wa.ids(model), step)
    ta = wa.table(model)
    shared = 0
    for _ in range(8):
        wa.step(1 / 30)
        quantised = ta.columns["layer_sample_time"][:n].copy()
        raw = _step_at_times(wb, model, quantised, 1 / 30)  # the clocks of both worlds are the same
        assert same_outputs(wa, wb, model)
        posed, poses = wa.pose_sharing_counts(model)
        assert posed == n and poses == len(set(_keys(ta)))
        shared += posed - poses
        # the quantised times: multiples of the step, at most half a step from the clocks' times
        # or, rounded past the end, the clip's duration
        on_grid = np.isclose(quantised / step, np.round(quantised / step), atol=1e-9)
        at_end = quantised == ta.runtime.durations[ta.columns["layer_clip"][:n]]
        assert np.all(on_grid | at_end)
        assert np.all(np.abs(quantised - raw) <= step / 2 + 1e-9)
    assert shared >= n  # followers took leaders' poses in most frames


def test_followers_take_their_leaders_blended_pose_and_keep_their_own_effects():
    wa, _, model = ozz_pair(40, seed=2)
    ids = wa.ids(model)
    wa.set_layer(ids, 1, weight=0.0)  # one clip that counts: many characters share at this step
    wa.set_pose_sharing(ids, 0.2)
    wa.step(1 / 30)
    table = wa.table(model)
    _, rows, followers, leaders = table.shared
    assert len(followers) > 10 and len(rows) + len(followers) == 40
    assert not np.isin(followers, rows).any() and np.isin(leaders, rows).all()
    # the pre-effects (a lean, a look-at, per-character parameters) were applied after the copy
    after = [table.columns[k][:40] for k in POSE]
    assert not np.array_equal(after[1][followers], after[1][leaders])


def test_only_equal_inputs_share():
    """Different weights, steps, clips or masks keep characters apart; step 0 never shares."""
    model = random_model(3, joints=6, vertices=30)
    world = World()
    n = 64
    ids = world.spawn(model, n, clip="c0", time=0.5)  # everyone at one time
    world.set_layer(ids[32:], 1, clip="c1", time=0.5, weight=0.5)
    world.set_layer(ids[48:], 1, weight=0.25)
    steps = np.full(n, 0.1)
    steps[8:16] = 0.2
    steps[:4] = 0.0
    world.set_pose_sharing(ids, steps)
    world.step(1 / 30)
    table = world.table(model)
    posed, poses = world.pose_sharing_counts(model)
    # rows 0-3 alone; 4-7 and 16-31 (step 0.1, one clip); 8-15 (step 0.2); 32-47; 48-63
    assert (posed, poses) == (n, 4 + 4)
    _, rows, followers, leaders = table.shared
    assert set(rows[:4]) == {0, 1, 2, 3}
    keys = _keys(table)
    assert all(keys[f] == keys[l] for f, l in zip(followers, leaders))
    assert len({keys[r] for r in rows[4:]}) == len(rows) - 4


def test_sharing_with_update_rates_poses_only_due_characters():
    n = 2 * LANES + 3
    wa, wb, model = ozz_pair(n, seed=5)
    for w in (wa, wb):
        every = np.where(np.arange(n) % 2 == 0, 1, 3)
        w.set_update_rate(w.ids(model), every)
    wa.set_pose_sharing(wa.ids(model), 0.25)
    for frame in range(7):
        wa.step(1 / 30)
        _step_at_times(wb, model, wa.table(model).columns["layer_sample_time"][:n], 1 / 30)
        assert same_outputs(wa, wb, model)
        due = int(wa.table(model).columns["update_due"][:n].sum())
        posed, poses = wa.pose_sharing_counts(model)
        assert posed == due and poses <= due


def test_spawn_and_despawn_between_frames_with_sharing():
    model = random_model(6, joints=5, vertices=20)
    world = World()
    ids = world.spawn(model, 30, clip="c0", time=np.linspace(0, 1, 30))
    world.set_pose_sharing(ids, 0.5)
    world.step(1 / 30)
    world.despawn(ids[:5])
    more = world.spawn(model, 3, clip="c1")
    world.set_pose_sharing(more, 0.5)
    world.step(1 / 30)
    posed, poses = world.pose_sharing_counts(model)
    assert posed == 28 and poses < 28
    assert np.isfinite(world.vertices(model)).all()


@pytest.mark.parametrize("step, match", [(-0.1, "from 0"), (61, "to 60"), (float("nan"), "seconds"), (True, "seconds"),
                                         ("0.1", "seconds"), ([0.1, 0.2], "one per id")])
def test_bad_steps_are_refused(step, match):
    world = World()
    ids = world.spawn(random_model(1, joints=3, vertices=8), 3, clip="c0")
    with pytest.raises(ApiError, match=match):
        world.set_pose_sharing(ids, step)
    with pytest.raises(ApiError, match="ids"):
        world.set_pose_sharing([99], 0.1)


def test_many_distinct_poses_are_told_apart():
    """Hundreds of keys in one table: rows whose hashes meet are compared field by field, and only
    equal inputs share (the count of poses is the count of distinct blend inputs)."""
    model = random_model(7, joints=5, vertices=20)
    world = World()
    n = 768
    rng = np.random.default_rng(0)
    ids = world.spawn(model, n, clip="c0", time=0.25)
    world.set_layer(ids, 1, clip="c1", time=0.5)
    weights = rng.integers(1, 65, n) / 64
    world.set_layer(ids, 1, weight=weights)
    for k, blend in enumerate(("blend", "override", "additive")):
        world.set_layer(ids[k::3], 1, blend=blend)
    world.set_pose_sharing(ids, 0.1)
    world.step(1 / 30)
    table = world.table(model)
    keys = _keys(table)
    posed, poses = world.pose_sharing_counts(model)
    assert posed == n and poses == len(set(keys)) > 150
    _, _, followers, leaders = table.shared
    assert all(keys[f] == keys[l] for f, l in zip(followers, leaders))


def test_grouping_in_a_crowded_hash_table():
    """The grouping kernel with a table barely larger than the number of poses (most rows probe past
    other poses' slots): the same leaders as with the usual table."""
    from systems.columns import live
    from systems.pose_sharing import _group
    from systems.update_rate import ALL_ROWS

    model = random_model(8, joints=4, vertices=10)
    world = World()
    n = 600
    rng = np.random.default_rng(1)
    ids = world.spawn(model, n, clip="c0", time=rng.integers(0, 4, n) * 0.1)
    world.set_layer(ids, 1, clip="c1", time=0.5, weight=rng.integers(1, 41, n) / 40)
    for k, blend in enumerate(("blend", "override", "additive")):
        world.set_layer(ids[k::3], 1, blend=blend)
    world.set_pose_sharing(ids, 0.1)
    world.step(1 / 30)
    table = world.table(model)
    expected = table.shared
    distinct = len(set(_keys(table)))
    assert len(expected[1]) == distinct > 200
    cols = live(table, "test", "share_step", "layer_clip", "layer_sample_time", "layer_weight", "layer_blend",
                "layer_mask", "layer_reference")
    out = [np.empty(n, np.int64) for _ in range(3)]
    size = 1 << int(distinct).bit_length()  # load above one half
    npose, nfollow = _group(ALL_ROWS, *cols, table.runtime.durations, np.full(size, -1, np.int64), *out)
    assert npose == distinct
    assert np.array_equal(out[0][:npose], expected[1])
    assert np.array_equal(out[1][:nfollow], expected[2]) and np.array_equal(out[2][:nfollow], expected[3])
