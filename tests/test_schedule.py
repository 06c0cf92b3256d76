"""systems.schedule: the frame's stages, their column checks, and zero-instance tables."""

import numpy as np
import pytest

from oslecs import World
from systems.schedule import FRAME
from tests.synth import random_model


def test_frame_order():
    assert [name for name, _ in FRAME] == ["schedule_updates", "advance_clocks", "share_poses", "sample_clips",
                                           "blend_layers", "copy_shared_poses", "apply_pre_effects", "local_to_model",
                                           "apply_post_effects", "move_held_poses", "skin_meshes"]


@pytest.mark.parametrize("name, stage", FRAME)
def test_every_stage_runs_on_zero_instances(name, stage):
    model = random_model(0)
    world = World()
    table = world.table(model)
    assert table.count == 0
    stage(table, 1 / 30)


@pytest.mark.parametrize("name, stage", FRAME)
def test_stages_reject_a_broken_column(name, stage):
    model = random_model(1)
    world = World()
    ids = world.spawn(model, 3, clip="c0")
    world.set_update_rate(ids, [1, 2, 2])  # a held row, so that the update-rate stages run too
    world.set_pose_sharing(ids, 0.5)  # and the pose-sharing ones
    table = world.table(model)
    FRAME[0][1](table, 0.0)  # schedule_updates: row 1 held this frame
    dict(FRAME)["share_poses"](table, 0.0)  # rows 0 and 2 share a pose: copy_shared_poses has work
    assert len(table.shared[2]) == 1
    table.columns["placement"][1, 0, 3] = 1.0  # and moved: move_held_poses has work
    rejected = 0
    for column in list(table.columns):
        saved = table.columns[column]
        table.columns[column] = saved.astype(np.float16)
        try:
            stage(table, 0.0)
        except ValueError as e:
            assert name in str(e) and column in str(e)
            rejected += 1
        finally:
            table.columns[column] = saved
    # the columns each stage reads and writes
    assert rejected >= {"schedule_updates": 2, "copy_shared_poses": 3}.get(name, 4)
    stage(table, 0.0)


def _three_characters():
    """``(model, world, table)``: a world with three characters of one model."""
    model = random_model(2)
    world = World()
    world.spawn(model, 3, clip="c0")
    return model, world, world.table(model)


def test_live_views_are_kept_until_the_count_or_a_column_changes():
    from systems.columns import live

    model, world, table = _three_characters()
    first = live(table, "test", "layer_time", "vertices")
    assert live(table, "test", "layer_time", "vertices") is first  # checked once
    assert first[0].shape[0] == 3 and np.shares_memory(first[0], table.columns["layer_time"])
    world.spawn(model, 2, clip="c0")
    again = live(table, "test", "layer_time", "vertices")
    assert again is not first and again[1].shape[0] == 5
    table.columns["vertices"] = table.columns["vertices"].astype(np.float64)
    with pytest.raises(ValueError, match="test: column 'vertices'"):
        live(table, "test", "layer_time", "vertices")


def _mutations():
    """Each way to change a dict's entries, as ``(name, change(columns, spare_array))``."""
    return [
        ("setitem", lambda c, a: c.__setitem__("vertices", a)),
        ("update", lambda c, a: c.update(vertices=a)),
        ("ior", lambda c, a: c.__ior__({"vertices": a})),
        ("setdefault", lambda c, a: (c.pop("vertices"), c.setdefault("vertices", a))),
        ("delitem", lambda c, a: (c.__delitem__("vertices"), dict.__setitem__(c, "vertices", a))),
        ("pop", lambda c, a: (c.pop("vertices"), dict.__setitem__(c, "vertices", a))),
        ("popitem", lambda c, a: (dict.__setitem__(c, *c.popitem()), dict.__setitem__(c, "vertices", a))),
        ("clear", lambda c, a: (saved := dict(c), c.clear(), dict.update(c, saved),
                                dict.__setitem__(c, "vertices", a))),
    ]


@pytest.mark.parametrize("name, change", _mutations(), ids=[m[0] for m in _mutations()])
def test_live_sees_every_change_of_a_world_tables_columns(name, change):
    # a world's table keeps its columns in a systems.columns.Columns, whose stamp live() compares
    # instead of each array: every way of changing the dict must give it a new stamp
    from systems.columns import Columns, live

    _, _, table = _three_characters()
    assert isinstance(table.columns, Columns)
    first = live(table, "test", "layer_time", "vertices")
    assert live(table, "test", "layer_time", "vertices") is first
    stamp = table.columns.stamp
    change(table.columns, table.columns["vertices"].astype(np.float64))
    assert table.columns.stamp != stamp
    with pytest.raises(ValueError, match="test: column 'vertices'"):
        live(table, "test", "layer_time", "vertices")


def test_live_of_new_or_copied_columns_checks_afresh():
    import copy
    import pickle

    from systems.columns import Columns, live

    model, world, table = _three_characters()
    first = live(table, "test", "layer_time", "vertices")
    # a whole new dict, a copy and a pickled one: stamps never seen before, so each is checked (a
    # column replaced behind the dict's back, with no stamp of its own, shows that they are)
    for make in (lambda c: Columns(c), copy.copy, lambda c: pickle.loads(pickle.dumps(c))):
        old = table.columns
        table.columns = make(old)
        assert isinstance(table.columns, Columns) and table.columns.stamp != old.stamp
        dict.__setitem__(table.columns, "vertices", old["vertices"].astype(np.float64))
        with pytest.raises(ValueError, match="test: column 'vertices'"):
            live(table, "test", "layer_time", "vertices")
        table.columns = old
        assert live(table, "test", "layer_time", "vertices") is first  # the old dict, unchanged
    # a plain dict (a table object of a test, say): each array is compared
    table.columns = dict(table.columns)
    assert live(table, "test", "layer_time", "vertices") is first  # the same arrays
    table.columns["vertices"] = table.columns["vertices"].astype(np.float64)
    with pytest.raises(ValueError, match="test: column 'vertices'"):
        live(table, "test", "layer_time", "vertices")
    # the same stage name asking for other columns
    table.columns = Columns(world.table(model).columns)
    table.columns["vertices"] = table.columns["vertices"].astype(np.float32)
    a = live(table, "test", "layer_time")
    b = live(table, "test", "layer_time", "normals")
    assert len(a) == 1 and len(b) == 2 and b[1].shape == (3, model.mesh.num_vertices, 3)
