"""One model's rows: the struct-of-arrays table the frame's stages run over, and posing a model
at given clip times through that same frame (:func:`sample_world`)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from numpy.typing import ArrayLike

from systems.clock import MODES
from systems.columns import Columns, column_specs
from systems.schedule import FRAME

from .errors import ApiError
from .limits import MAX_LAYERS, MemoryBudget, format_bytes, row_bytes
from .model import Model, SkinnedMesh
from .runtime import ModelRuntime

_MIN_CAPACITY = 16


class Table:
    """The rows of one model: ``columns[name][:count]`` are the live instances.

    Attributes
    ----------
    model : Model
    runtime : ModelRuntime
    count : int
        Number of live rows.
    layers : int
        Animation layers per row (grows on demand, :meth:`reserve`).
    columns : systems.columns.Columns (a dict of str to ndarray)
        Each column has the instance axis first and ``capacity`` rows.
    entity : (capacity,) int64
        Entity id of each row.
    """

    def __init__(self, model: Model, layers: int, budget: MemoryBudget | None = None):
        self.model = model
        self.budget = budget  # checked before every allocation (oslecs.limits.MemoryBudget)
        self.runtime = ModelRuntime(model)
        self.count = 0
        self.layers = layers
        self.capacity = 0
        self.columns = Columns()
        self.entity = np.zeros(0, np.int64)
        self.effects = []  # effect groups (oslecs.effects.EffectGroup), applied in this order
        self.feet = None  # the feet group (oslecs.feet.FeetGroup), run by systems.feet
        self.ground = None  # the world's ground (oslecs.ground.HeightField); None: flat
        self.time = 0.0  # world time in seconds, as of the last step
        self.reduced_rate = False  # some row may have update_every > 1 (systems.update_rate)
        self.frame = 0  # frames scheduled so far (systems.update_rate)
        self.due = None  # this frame's due rows, (count, rows), written by schedule_updates
        self.pose_sharing = False  # some row may have share_step > 0 (systems.pose_sharing)
        self.shared = None  # this frame's shared poses, written by share_poses
        self.skin_due = None  # held rows moved this frame (systems.update_rate.move_held_poses)
        self.instance_shared = False  # followers of shared poses drawn from their leader's mesh
        self.instanced = None  # this frame's such rows (systems.skinning.instanced_followers)
        self.reserve(_MIN_CAPACITY)

    @property
    def nbytes(self) -> int:
        """Bytes of the table's columns (every row of its capacity)."""
        rt = self.runtime
        return self.capacity * row_bytes(self.layers, rt.num_joints, rt.num_vertices, rt.num_level_vertices,
                                         rt.morph_count)

    def _specs(self, layers: int) -> dict:
        rt = self.runtime
        return column_specs(layers, rt.num_joints, rt.num_vertices, rt.num_level_vertices, rt.morph_count)

    def _allocate(self, capacity: int, layers: int) -> dict:
        # np.zeros: pages of unused capacity stay uncommitted; only non-zero initial values are written
        cols = Columns()
        for name, (shape, dtype, fill) in self._specs(layers).items():
            arr = cols[name] = np.zeros((capacity,) + shape, dtype=dtype)
            if fill is None:
                arr[:] = np.eye(4, dtype=dtype)
            elif fill != 0:
                arr[:] = fill
        return cols

    def reset(self, columns: dict, start: int, stop: int) -> None:
        """Give rows ``start:stop`` of ``columns`` their initial values (in place, no allocation)."""
        for name, (_, dtype, fill) in self._specs(columns["layer_clip"].shape[1]).items():
            columns[name][start:stop] = np.eye(4, dtype=dtype) if fill is None else fill

    def reserve(self, capacity: int, layers: int | None = None) -> None:
        """Room for ``capacity`` rows of ``layers`` layers (at least the present ones), live rows kept."""
        layers = self.layers if layers is None else layers
        if capacity <= self.capacity and layers == self.layers:
            return
        capacity = max(capacity, self.capacity)
        if layers > MAX_LAYERS:
            raise ApiError(f"layer {layers - 1}: at most {MAX_LAYERS} layers per character (0 to {MAX_LAYERS - 1})")
        if self.budget is not None:
            rt = self.runtime
            each = row_bytes(layers, rt.num_joints, rt.num_vertices, rt.num_level_vertices)
            self.budget.check(capacity * each, f"{capacity:,} characters of {self.model.name!r} ({format_bytes(each)} "
                                               f"each, {layers} layers)")
        new = self._allocate(capacity, layers)
        n = self.count
        for name, arr in self.columns.items():
            if arr.ndim >= 2 and name.startswith("layer_") and layers != self.layers:
                new[name][:n, : self.layers] = arr[:n]
            else:
                new[name][:n] = arr[:n]
        entity = np.zeros(capacity, np.int64)
        entity[:n] = self.entity[:n]
        self.columns, self.entity, self.capacity, self.layers = new, entity, capacity, layers

    def append(self, ids: np.ndarray, clip_id: int, times: ArrayLike, speeds: ArrayLike, weights: ArrayLike,
               mode_id: int, placements: ArrayLike) -> tuple[int, int]:
        """New rows ``start:stop`` for entities ``ids`` ((n,) int64) at their initial values, layer 0
        playing ``clip_id`` (``times``, ``speeds``, ``weights``: (n,) or scalars) placed at
        ``placements`` ((n, 4, 4)); returns ``(start, stop)``. The rows are not posed (:meth:`pose`)."""
        start = self.count
        stop = start + len(ids)
        if stop > self.capacity:
            self.reserve(max(stop, 2 * self.capacity))
        c = self.columns
        self.reset(c, start, stop)
        c["layer_clip"][start:stop, 0] = clip_id
        c["layer_time"][start:stop, 0] = times
        c["layer_speed"][start:stop, 0] = speeds
        c["layer_weight"][start:stop, 0] = weights
        c["layer_weight_target"][start:stop, 0] = weights
        c["layer_mode"][start:stop, 0] = mode_id
        c["placement"][start:stop] = placements
        self.entity[start:stop] = ids
        self.count = stop
        self.due = self.shared = None
        return start, stop

    def pose(self, start: int, stop: int) -> None:
        """Run the frame with ``dt = 0`` over rows ``start:stop`` alone (new rows posed at once)."""
        run_frame(self.view(start, stop), 0.0)

    def view(self, start: int, stop: int) -> "TableView":
        """Rows ``start:stop`` as a table the stages can run on."""
        return TableView(self.runtime, Columns({k: v[start:stop] for k, v in self.columns.items()}), stop - start,
                         self.time)


class TableView:
    """A slice of a table's rows, with the same interface the stages read (no effects)."""

    def __init__(self, runtime, columns, count, time):
        self.runtime, self.columns, self.count, self.time = runtime, columns, count, time
        self.effects = ()
        self.feet = self.ground = None
        self.reduced_rate = self.pose_sharing = self.instance_shared = False
        self.frame = 0
        self.due = self.shared = self.skin_due = self.instanced = None
        self.entity = None


def run_frame(table: Table | TableView, dt: float, stages: tuple = FRAME, timings: dict | None = None) -> None:
    """Every stage of ``stages`` (the frame, :data:`systems.schedule.FRAME`), in order, over
    ``table``; with ``timings``, each stage's seconds are added to ``timings[name]``."""
    if timings is None:
        for stage in stages:
            stage.run(table, dt)
        return
    clock = time.perf_counter
    for stage in stages:
        start = clock()
        stage.run(table, dt)
        timings[stage.name] = timings.get(stage.name, 0.0) + (clock() - start)


def skeleton_only(model: Model) -> Model:
    """``model`` with a one-vertex mesh: posing it skips skinning (joint matrices are the same)."""
    mesh = SkinnedMesh(positions=np.zeros((1, 3)), normals=np.array([[0.0, 1.0, 0.0]]),
                       influence_joints=np.zeros((1, 1)), influence_weights=np.ones((1, 1)),
                       palette_joints=np.zeros(1), palette_inverse_bind=np.eye(4)[None])
    return dataclasses.replace(model, mesh=mesh, metadata={}, levels=())


def sample_world(model: Model, clip: str, times: ArrayLike) -> np.ndarray:
    """``(F, J, 4, 4) float64`` world matrices of ``model`` playing ``clip`` at each time (seconds),
    through the crowd's own frame (one row per time, clock stopped, played once)."""
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    posable = skeleton_only(model)
    table = Table(posable, 1)
    n = len(times)
    if n == 0:
        return np.zeros((0, model.skeleton.num_joints, 4, 4))
    try:
        clip_id = table.runtime.clip_id(clip)
    except KeyError as e:
        raise ApiError(e.args[0]) from None
    table.append(np.arange(n, dtype=np.int64), clip_id, times, np.float32(0.0),
                 np.float32(1.0), MODES["once"], np.eye(4, dtype=np.float32))
    table.pose(0, n)
    return table.columns["world_matrices"][:n].astype(np.float64)
