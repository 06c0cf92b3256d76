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


def test_live_views_are_kept_until_the_count_or_a_column_changes():
    from systems.columns import live

    model = random_model(2)
    world = World()
    world.spawn(model, 3, clip="c0")
    table = world.table(model)
    first = live(table, "test", "layer_time", "vertices")
    assert live(table, "test", "layer_time", "vertices") is first  # checked once
    assert first[0].shape[0] == 3 and np.shares_memory(first[0], table.columns["layer_time"])
    world.spawn(model, 2, clip="c0")
    again = live(table, "test", "layer_time", "vertices")
    assert again is not first and again[1].shape[0] == 5
    table.columns["vertices"] = table.columns["vertices"].astype(np.float64)
    with pytest.raises(ValueError, match="test: column 'vertices'"):
        live(table, "test", "layer_time", "vertices")
