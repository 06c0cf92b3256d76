"""systems.schedule: the stages' declarations against what each stage does, the order's check,
column checks, zero-instance tables, and live() views."""

import dataclasses

import numpy as np
import pytest

from numba import njit

from oslecs import World
from oslecs.effects import EffectKind
from oslecs.ground import HeightField
from oslecs.lod import MeshLevel
from systems.schedule import BETWEEN_FRAMES, FRAME, REPOSE, TABLE_STATE, check
from tests.synth import random_model


@njit
def _grow(time, phase, params, k, joint_data, translation, rotation, scale):
    """A pre-effect that changes a joint's whole local pose (every pre-effect may)."""
    translation[0] += 0.01
    scale[0] *= 1.01


class _Spy:
    """A table whose state reads and writes are recorded (its columns' too: a recording dict)."""

    def __init__(self, table):
        object.__setattr__(self, "_table", table)
        object.__setattr__(self, "got", set())
        object.__setattr__(self, "put", set())

    def __getattr__(self, name):
        self.got.add(name)
        return getattr(self._table, name)

    def __setattr__(self, name, value):
        self.put.add(name)
        setattr(self._table, name, value)


class _Recording(dict):
    """Columns that remember which were asked for (live() asks with .get)."""

    def __init__(self, columns):
        super().__init__(columns)
        self.asked = set()

    def get(self, name, default=None):
        self.asked.add(name)
        return super().get(name, default)


def _world(rates: bool, sharing: bool):
    """A world with two layers, pre- and post-effects, and, as asked, update rates (with held rows
    that move) and pose sharing among rows of one clip."""
    from tests.test_morph import _morph_model

    model = _morph_model(5, joints=9)  # with morph targets: the weights stage and the skin's morph pass run
    # a mesh level (the mesh itself will do): some rows are skinned at it, some are impostors
    model = dataclasses.replace(model, levels=(MeshLevel(model.mesh, np.arange(model.mesh.num_vertices), 0.0, 0.5),))
    world = World()
    ids = world.spawn(model, 12, clip="c0", time=np.repeat([0.0, 0.5, 1.0], 4))
    world.set_layer(ids, 1, clip="c1", weight=0.5)
    world.add_effect(ids, "lean", joints=["j1"], angle=5.0)
    world.register_effect(EffectKind("grow", "pre", _grow))  # the built-in kinds leave scale alone
    world.add_effect(ids, "grow", joints=["j2"])
    world.add_effect(ids, "look_at", joints=["j3"], target=[0.0, 1.0, 3.0])
    world.play(ids[:4], "c1", fade_in=0.05, fade_out=0.05)  # fades that start and end
    world.set_ground(HeightField([[0.0, 0.2], [0.1, 0.4]], origin=(-1.0, -1.0), spacing=2.0))  # feet follow it
    world.plant_feet(ids, legs=[["j4", "j5", "j8"], ["j1", "j2", "j3"]])
    world.set_mesh_level(ids, [0, 1, 0, -1] * 3)
    world.set_morph_weights(ids[::2], {"m1": 0.7})
    if rates:
        world.set_update_rate(ids, [1, 2, 3] * 4)
    if sharing:
        world.set_pose_sharing(ids[6:], 0.25)
        world.set_instanced_sharing(True)
    return world, world.table(model)


def test_each_stage_touches_exactly_the_columns_and_state_it_declares():
    """Every stage run on a recording table, in worlds with and without update rates and pose
    sharing: what it asked for, changed, read and set of the table's state, over all of them."""
    asked = {s.name: set() for s in FRAME}
    changed = {s.name: set() for s in FRAME}
    got = {s.name: set() for s in FRAME}
    put = {s.name: set() for s in FRAME}
    for rates in (False, True):
        for sharing in (False, True):
            world, table = _world(rates, sharing)
            table.columns = _Recording(table.columns)
            for _ in range(6):
                world.time += 1 / 30
                table.time = world.time
                table.columns["placement"][: table.count, 0, 3] += 0.1  # held rows move
                for s in FRAME:
                    spy = _Spy(table)
                    before = {k: v.copy() for k, v in table.columns.items()}
                    table.columns.asked.clear()
                    s.run(spy, 1 / 30)
                    asked[s.name] |= table.columns.asked
                    changed[s.name] |= {k for k, v in table.columns.items() if v.tobytes() != before[k].tobytes()}
                    got[s.name] |= spy.got & set(TABLE_STATE)
                    put[s.name] |= spy.put & set(TABLE_STATE)
    for s in FRAME:
        assert asked[s.name] == set(s.reads) | set(s.writes), s.name
        assert changed[s.name] == set(s.writes), s.name  # (the test's worlds give every stage work)
        assert got[s.name] <= set(s.state_reads) | set(s.state_writes), s.name
        assert set(s.state_reads) <= got[s.name], s.name
        assert put[s.name] == set(s.state_writes), s.name


def test_the_frame_and_the_repose_path_read_only_what_is_there():
    assert check() == []
    # a re-pose runs between frames, after World._repose cleared the due rows and the shared poses
    assert check(REPOSE, BETWEEN_FRAMES + ("due", "skin_due", "shared")) == []
    assert [s.name for s in REPOSE] == [s.name for s in FRAME[[s.name for s in FRAME].index("local_to_model"):]]


def test_a_stage_that_reads_state_before_it_is_written_is_found():
    order = list(FRAME)
    order.append(order.pop(0))  # schedule_updates last: the due rows are read before they are made
    problems = check(order)
    assert any("share_poses reads 'due'" in p for p in problems), problems
    bad = dataclasses.replace(FRAME[3], reads=("layer_clips",), state_reads=("sharing",))
    assert check([bad], TABLE_STATE) == ["sample_clips: 'layer_clips' is not a column",
                                         "sample_clips: 'sharing' is not table state",
                                         "sample_clips reads 'sharing', which no earlier stage writes"]


def test_a_new_table_holds_every_piece_of_state():
    world = World()
    table = world.table(random_model(0))
    assert all(hasattr(table, name) for name in TABLE_STATE)


@pytest.mark.parametrize("stage", FRAME, ids=[s.name for s in FRAME])
def test_every_stage_runs_on_zero_instances(stage):
    model = random_model(0)
    world = World()
    table = world.table(model)
    assert table.count == 0
    stage.run(table, 1 / 30)


@pytest.mark.parametrize("stage", FRAME, ids=[s.name for s in FRAME])
def test_stages_reject_a_broken_column(stage):
    from tests.test_morph import _morph_model

    model = _morph_model(1, joints=7)  # with morph targets, so that their stage and pass run
    world = World()
    ids = world.spawn(model, 3, clip="c0")
    world.set_morph_weights(ids[:1], {"m0": 0.5})
    world.set_update_rate(ids, [1, 2, 2])  # a held row, so that the update-rate stages run too
    world.set_pose_sharing(ids, 0.5)  # and the pose-sharing ones
    table = world.table(model)
    by_name = {s.name: s for s in FRAME}
    by_name["schedule_updates"].run(table, 0.0)  # row 1 held this frame
    by_name["share_poses"].run(table, 0.0)  # rows 0 and 2 share a pose: copy_shared_poses has work
    assert len(table.shared[2]) == 1
    table.columns["placement"][1, 0, 3] = 1.0  # and moved: move_held_poses has work
    rejected = set()
    for column in list(table.columns):
        saved = table.columns[column]
        table.columns[column] = saved.astype(np.float16)
        try:
            stage.run(table, 0.0)
        except ValueError as e:
            assert stage.name in str(e) and column in str(e)
            rejected.add(column)
        finally:
            table.columns[column] = saved
    assert rejected == set(stage.reads) | set(stage.writes)  # every column it uses is checked
    stage.run(table, 0.0)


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
