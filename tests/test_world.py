"""oslecs.World: spawning, despawning, id-to-row mapping, layers and argument checks."""

import numpy as np
import pytest

from oslecs import ApiError, World, evaluate
from tests.synth import random_model


def test_spawn_returns_fresh_ids_and_rows_follow_entities_through_despawn():
    model = random_model(0, clips=1)
    world = World()
    times = np.linspace(0, 1.5, 10)
    ids = world.spawn(model, 10, clip="c0", time=times, speed=0.0)
    world.step(0.0)
    before = {int(e): world.vertices(model)[r].copy() for r, e in enumerate(world.ids(model))}
    world.despawn(ids[[0, 3, 9, 4]])
    assert world.count(model) == 6
    assert sorted(world.ids(model)) == sorted(set(ids.tolist()) - {ids[0], ids[3], ids[9], ids[4]})
    world.step(0.0)
    for r, e in enumerate(world.ids(model)):
        np.testing.assert_array_equal(world.vertices(model)[r], before[int(e)])
    more = world.spawn(model, 3, clip="c0")
    assert set(more.tolist()).isdisjoint(ids.tolist())
    with pytest.raises(ApiError, match="does not exist"):
        world.despawn(ids[[0]])


def test_spawn_poses_immediately_and_matches_evaluate():
    model = random_model(1, clips=2)
    world = World()
    world.spawn(model, 3, clip="c1", time=[0.0, 0.4, 1.1], speed=0.0, mode="once")
    for row, t in enumerate([0.0, 0.4, 1.1]):
        pose = evaluate(model, "c1", t)
        np.testing.assert_array_equal(world.joint_world_matrices(model)[row], pose.joint_world_matrices)
        np.testing.assert_array_equal(world.vertices(model)[row], np.concatenate(pose.vertices))


def test_many_spawns_grow_tables_and_mixed_models():
    a, b = random_model(2), random_model(3, joints=4)
    world = World()
    for _ in range(5):
        world.spawn(a, 37, clip="c0", time=np.random.default_rng(0).uniform(0, 2, 37))
        world.spawn(b, 11, clip="c1")
    world.step(1 / 30)
    assert world.joint_world_matrices(a).shape == (185, 7, 4, 4)
    assert world.vertices(b).shape == (55, 40, 3)
    assert world.count() == 240
    assert not world.vertices(a).flags.writeable


def test_set_layer_adds_layers_and_checks_arguments():
    model = random_model(4)
    world = World(layers=1)
    ids = world.spawn(model, 4, clip="c0")
    world.set_layer(ids, 2, clip="c1", weight=0.5, time=[0, 1, 2, 3])
    assert world.table(model).layers == 3
    world.step(0.1)
    with pytest.raises(ApiError, match="no clip 'nope'"):
        world.set_layer(ids, 0, clip="nope")
    with pytest.raises(ApiError, match="weight"):
        world.set_layer(ids, 0, weight=-1.0)
    with pytest.raises(ApiError, match="time"):
        world.spawn(model, 2, time=[1, 2, 3])
    with pytest.raises(ApiError, match="mode"):
        world.spawn(model, 1, mode="bounce")
    with pytest.raises(ApiError, match="count"):
        world.spawn(model, -1)
    with pytest.raises(ApiError, match="Model"):
        world.spawn("not a model")


def test_evaluate_rest_pose_and_clamping():
    model = random_model(5)
    rest = evaluate(model)
    np.testing.assert_allclose(rest.joint_world_matrices, model.skeleton.rest_world, atol=1e-5)
    dur = model.clips["c0"].duration
    late = evaluate(model, "c0", dur + 5)
    end = evaluate(model, "c0", dur)
    np.testing.assert_array_equal(late.joint_world_matrices, end.joint_world_matrices)
    assert [len(v) for v in rest.vertices] == [p.vertex_count for p in model.mesh.primitives]


def test_set_skinning_freezes_the_mesh_of_skipped_characters():
    model = random_model(6)
    world = World()
    ids = world.spawn(model, 4, clip="c0")
    world.step(0.1)
    before = world.vertices(model).copy()
    world.set_skinning(ids[[1, 3]], False)
    world.step(0.3)
    after = world.vertices(model)
    np.testing.assert_array_equal(after[[1, 3]], before[[1, 3]])
    assert np.abs(after[[0, 2]] - before[[0, 2]]).max() > 1e-4
    world.set_skinning(ids, [True] * 4)
    world.step(0.0)
    reference = World()
    reference.spawn(model, 1, clip="c0", time=0.4)
    np.testing.assert_allclose(world.vertices(model)[1], reference.vertices(model)[0], atol=1e-5)
    with pytest.raises(ApiError):
        world.set_skinning([99], True)


def test_step_with_timings_times_every_stage_and_changes_nothing():
    """The benchmark's hook: each stage's seconds, summed over tables; the frame's results as untimed."""
    from oslecs.props import box

    model, other, prop = random_model(seed=3), random_model(seed=4), box((0.1, 0.1, 0.1))
    worlds = []
    for _ in range(2):
        w = World()
        ids = w.spawn(model, 5, clip=next(iter(model.clips)), time=np.linspace(0, 1, 5))
        w.spawn(other, 2)
        w.attach(w.spawn(prop, 1), ids[0], model.skeleton.names[-1])
        worlds.append(w)
    timings = {}
    for _ in range(3):
        worlds[0].step(1 / 30, timings=timings)
        worlds[1].step(1 / 30)
    assert set(timings) == {s.name for s in worlds[0].stages} | {"place_props"}
    assert all(v >= 0 for v in timings.values()) and sum(timings.values()) > 0
    for m in worlds[0].models:
        np.testing.assert_array_equal(worlds[0].vertices(m), worlds[1].vertices(m))
        np.testing.assert_array_equal(worlds[0].joint_world_matrices(m), worlds[1].joint_world_matrices(m))


def test_alive_rows_and_move_follow_characters_through_despawn():
    model = random_model(seed=6)
    world = World()
    ids = world.spawn(model, 5, clip=next(iter(model.clips)))
    world.despawn(ids[[0, 2]])
    assert world.alive(np.array([ids[0], ids[1], 99, -1])).tolist() == [False, True, False, False]
    rows = world.rows(ids[[1, 3, 4, 1]])  # rows of the model's arrays; an id may repeat
    assert sorted(set(rows.tolist())) == [0, 1, 2] and rows[0] == rows[3]
    assert np.array_equal(world.ids(model)[rows], ids[[1, 3, 4, 1]])
    before = world.placements(model).copy()
    world.move(ids[[3, 4]], [[1.0, 0, 0], [0, 2.0, 0]])
    after = world.placements(model)
    r1, r3, r4 = world.rows(ids[[1, 3, 4]])
    assert np.allclose(after[r3, :3, 3] - before[r3, :3, 3], [1, 0, 0])
    assert np.allclose(after[r4, :3, 3] - before[r4, :3, 3], [0, 2, 0])
    assert np.array_equal(after[r1], before[r1])
    with pytest.raises(ApiError, match="entity"):
        world.rows(ids[0])
    with pytest.raises(ApiError, match="offsets"):
        world.move(ids[[1]], [1.0, 2.0])
