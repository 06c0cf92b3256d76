"""The ECS world: one struct-of-arrays table per model, entities as integer ids mapped to rows."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from systems.pose_sharing import shared_count
from systems.schedule import FRAME

from .agents import AgentControl
from .attachments import AttachmentControl
from .entities import Entities
from .errors import ApiError
from .feet import FeetControl
from .layers import LayerControl, per_instance
from .limits import MAX_LAYERS, MemoryBudget
from .model import Model
from .morph import MAX_WEIGHT
from .table import Table, run_frame

if TYPE_CHECKING:
    from .effects import EffectGroup, EffectKind


class World(LayerControl, AttachmentControl, AgentControl, FeetControl):
    """Characters of any number of models, animated together by the frame's systems.

    >>> world = World()
    >>> ids = world.spawn(model, count=1000, clip="Walk", time=np.random.rand(1000))  # doctest: +SKIP
    >>> world.step(1 / 30)                                                         # doctest: +SKIP
    >>> world.vertices(model).shape                                                # doctest: +SKIP
    (1000, 1728, 3)

    Spawning and despawning happen between frames (``step`` is never interrupted); newly spawned
    rows are posed at their spawn time immediately, so every read is consistent. Tables run in
    an order where a model's table runs after the tables of the models that carry it
    (:meth:`attach`, :mod:`oslecs.attachments`).
    """

    def __init__(self, layers: int = 2, *, max_memory: int | None = None):
        if isinstance(layers, bool) or not isinstance(layers, (int, np.integer)) or not 1 <= layers <= MAX_LAYERS:
            raise ApiError(f"layers: expected 1 to {MAX_LAYERS}, got {layers!r}")
        self._layers = int(layers)
        #: The memory limit every table allocation is checked against (``max_memory`` bytes; None:
        #: each allocation must fit in the memory the machine has available).
        self.memory = MemoryBudget(max_memory, in_use=lambda: sum(t.nbytes for t in self._table_list))
        self._tables: dict[int, Table] = {}
        self._table_list: list[Table] = []
        self._instance_shared = False  # World.set_instanced_sharing
        self._entities = Entities()  # each id's table slot (an index into _table_list) and row
        self._effect_kinds = None  # name -> EffectKind, the built-in ones first (created on first use)
        self._attachments = {}  # (id(parent model), id(prop model)) -> AttachmentGroup
        self._agents = None  # the agents table (oslecs.agents.Agents), made on first use
        self._ground = None  # the ground (oslecs.ground.HeightField); None: flat at y = 0
        self._structure = 0  # changes with every spawn and despawn (rows of agents' characters may move)
        self.time = 0.0
        #: The stages :meth:`step` runs over each table, in order (:data:`systems.schedule.FRAME`;
        #: a benchmark may time a variant of one stage).
        self.stages = FRAME

    # -- tables ------------------------------------------------------------------------------
    @property
    def models(self) -> list:
        return [t.model for t in self._table_list]

    def table(self, model: Model) -> Table:
        """The table of ``model`` (created empty on first use)."""
        if not isinstance(model, Model):
            raise ApiError(f"expected an oslecs.Model, got {type(model).__name__}")
        t = self._tables.get(id(model))
        if t is None:
            t = Table(model, self._layers, self.memory)
            t.ground = self._ground
            t.instance_shared = self._instance_shared
            self._tables[id(model)] = t
            self._table_list.append(t)
        return t

    def count(self, model: Model | None = None) -> int:
        """Live characters of ``model`` (of every model when None)."""
        if model is None:
            return sum(t.count for t in self._table_list)
        t = self._tables.get(id(model))
        return 0 if t is None else t.count

    def ids(self, model: Model) -> np.ndarray:
        """Entity ids of ``model``'s characters, in row order (the order of every per-model array)."""
        t = self.table(model)
        return t.entity[: t.count].copy()

    def alive(self, ids: ArrayLike) -> np.ndarray:
        """``(n,) bool``: which of the integer ``ids`` are characters of this world now (a despawned
        or never-spawned id: False)."""
        return self._entities.alive(ids)

    def rows(self, ids: ArrayLike) -> np.ndarray:
        """``(n,) int64``: each character's row in its model's arrays (:meth:`vertices`,
        :meth:`joint_world_matrices`, ...); rows change when characters are despawned."""
        return self._entities.row[self._entities.check(ids, unique=False)]

    def move(self, ids: ArrayLike, offsets: ArrayLike) -> None:
        """Translate characters in the world: ``offsets`` (3,) or (n, 3), added to each placement's
        translation (takes effect at the next :meth:`step`)."""
        ids = self._check_ids(ids)
        off = np.asarray(offsets, dtype=np.float64)
        if off.shape == (3,):
            off = np.broadcast_to(off, (len(ids), 3))
        if off.shape != (len(ids), 3) or not np.all(np.isfinite(off)):
            raise ApiError(f"offsets: expected a finite (3,) or ({len(ids)}, 3) array, got shape {off.shape}")
        slots = self._entities.slot[ids]
        for slot in np.unique(slots):
            sel = slots == slot
            place = self._table_list[int(slot)].columns["placement"]
            place[self._entities.row[ids[sel]], :3, 3] += off[sel].astype(np.float32)

    # -- structural changes ------------------------------------------------------------------
    def spawn(self, model: Model, count: int = 1, *, clip: str | None = None, time: ArrayLike = 0.0,
              speed: ArrayLike = 1.0, mode: str = "loop", weight: ArrayLike = 1.0,
              placement: ArrayLike | None = None) -> np.ndarray:
        """Add ``count`` characters of ``model``; returns their entity ids ``(count,) int64``.

        Parameters
        ----------
        clip : str or None
            Clip of layer 0 (None: no clip, the rest pose).
        time, speed, weight : float or (count,) array
            Layer 0's clock time (seconds on the clip's timeline), playback rate (negative plays
            backwards) and blend weight.
        mode : "loop", "once" or "pingpong"
        placement : (4, 4) or (count, 4, 4) array, optional
            Model-to-world transform of each character (identity by default).
        """
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
            raise ApiError(f"count: expected a non-negative integer, got {count!r}")
        count = int(count)
        table = self.table(model)
        clip_id = self._clip_id(table, clip)
        mode_id = self._mode_id(mode)
        times = per_instance(time, count, "time", np.float64)
        speeds = per_instance(speed, count, "speed", np.float32)
        weights = per_instance(weight, count, "weight", np.float32)
        if np.any(weights < 0):
            raise ApiError("weight: blend weights must not be negative")
        places = self._placements(placement, count)
        if count == 0:
            return np.zeros(0, np.int64)
        ids = self._entities.new(count, self._table_list.index(table), table.count)
        self._structure += 1
        start, stop = table.append(ids, clip_id, times, speeds, weights, mode_id, places)
        table.pose(start, stop)
        return ids

    def despawn(self, ids: ArrayLike) -> None:
        """Remove characters; rows are compacted (the last rows move into the holes).

        Attachments of a removed prop go with it; the props of a removed parent are detached and
        stay where they were.
        """
        ids = self._check_ids(ids)
        self._remove_agents(ids)
        self._structure += 1
        reg = self._entities
        slots = reg.slot[ids]
        for slot in np.unique(slots):
            table = self._table_list[slot]
            rows = np.sort(reg.row[ids[slots == slot]])
            keep = np.ones(table.count, bool)
            keep[rows] = False
            new_count = table.count - len(rows)
            holes = rows[rows < new_count]
            movers = np.flatnonzero(keep[new_count:]) + new_count
            for arr in table.columns.values():
                arr[holes] = arr[movers]
            table.entity[holes] = table.entity[movers]
            reg.row[table.entity[holes]] = holes
            table.count = new_count
            table.due = table.shared = None
        reg.kill(ids)
        for slot in np.unique(slots):
            for group in self._table_list[slot].effects:
                group.keep(reg.alive(group.entities))
                group.rows = reg.row[group.entities]
            self._update_feet(slot)
        self._prune_attachments()

    # -- the frame ---------------------------------------------------------------------------
    def step(self, dt: float, *, timings: dict | None = None) -> None:
        """Run one frame of the whole schedule (:data:`systems.schedule.FRAME`) for every character.

        Tables run one after another, parents before the props they carry; an attached prop is
        placed at its parent's joint (after the parent's post-effects) just before its table runs.
        ``timings`` (a dict) receives the frame's seconds per stage, summed over tables, added to
        ``timings[name]`` (``"place_props"`` for placing attached props): the benchmark's hook.
        """
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ApiError(f"dt: expected a number of seconds, got {dt!r}") from None
        if not math.isfinite(dt):  # math, not numpy, for a float: 0.08 against 1.6 us a call
            raise ApiError(f"dt: expected a finite number of seconds, got {dt}")
        self.time += dt
        self._step_agents(dt, timings)
        for table in self._frame_order():
            table.time = self.time
            if table.count:
                if timings is None or not self._attachments:
                    self._place_props(table)
                else:
                    start = time.perf_counter()
                    self._place_props(table)
                    timings["place_props"] = timings.get("place_props", 0.0) + (time.perf_counter() - start)
                run_frame(table, dt, self.stages, timings)

    # -- effects -----------------------------------------------------------------------------
    def effect_kinds(self) -> dict:
        """Effect kinds this world knows, by name: the built-in library and registered ones."""
        if self._effect_kinds is None:
            from .effects_library import BUILTIN_EFFECTS

            self._effect_kinds = dict(BUILTIN_EFFECTS)
        return self._effect_kinds

    def register_effect(self, kind: EffectKind) -> None:
        """Make a user effect kind (:class:`oslecs.effects.EffectKind`) usable by name."""
        from .effects import EffectKind

        if not isinstance(kind, EffectKind):
            raise ApiError(f"register_effect: expected an oslecs.effects.EffectKind, got {type(kind).__name__}")
        self.effect_kinds()[kind.name] = kind

    def add_effect(self, ids: ArrayLike, kind: str | EffectKind, joints=None, *, seed: int = 0,
                   keys: ArrayLike | None = None, **params) -> EffectGroup:
        """Attach an effect to the characters ``ids`` (all of one model); see :mod:`oslecs.effects`.

        ``kind`` is a name (built-in or registered) or an EffectKind; ``joints`` the joint names
        (default: the kind's own choice for the skeleton); each parameter a number, a per-character
        array or a seeded distribution (:mod:`oslecs.random`), drawn with ``seed`` and per-character
        ``keys`` (default: 0..len(ids)-1, so adding characters does not change the others' draws).
        Returns the effect group; takes effect at the next :meth:`step`.
        """
        from .effects import create_group

        ids, table, rows = self._one_model(ids, "add_effect")
        if table is None:
            raise ApiError("add_effect: ids must be one or more characters of one model")
        if isinstance(kind, str):
            kinds = self.effect_kinds()
            if kind not in kinds:
                raise ApiError(f"add_effect: unknown effect {kind!r}; known: {', '.join(sorted(kinds))}")
            kind = kinds[kind]
        group = create_group(kind, table.model, ids, rows, joints=joints, seed=seed, keys=keys,
                             params=params)
        table.effects.append(group)
        return group

    def remove_effect(self, group: EffectGroup) -> None:
        """Detach an effect group returned by :meth:`add_effect`."""
        for table in self._table_list:
            if any(g is group for g in table.effects):
                table.effects = [g for g in table.effects if g is not group]
                return
        raise ApiError("remove_effect: that effect group is not in this world")

    def set_skinning(self, ids: ArrayLike, enabled: ArrayLike) -> None:
        """Turn skinning on or off per character (e.g. off for characters that will not be drawn).

        A character with skinning off keeps the vertices and normals of its last skinned frame;
        its joints are still animated. ``enabled`` is a bool or one bool per id. With every
        character on (the default) results are exactly those of a world that never used this.
        """
        ids = self._check_ids(ids)
        self._set_per_character(ids, "skin_enabled", np.broadcast_to(np.asarray(enabled, dtype=bool), ids.shape))

    def set_morph_weights(self, ids: ArrayLike, weights) -> None:
        """Fix morph target weights of characters (:mod:`oslecs.morph`), whatever their clips say.

        ``weights``: a mapping of channel name (:func:`oslecs.morph.morph_names`) to a number or
        one number per id (nan: back to the clips' weight), or None to give every channel back to
        the clips. Takes effect from the characters' next step.
        """
        ids = self._check_ids(ids)
        slots = self._entities.slot[ids]
        for slot in np.unique(slots):
            sel = slots == slot
            table = self._table_list[int(slot)]
            names = table.runtime.model.mesh.morphs.names if table.runtime.morph_count else ()
            rows = self._entities.row[ids[sel]]
            column = table.columns["morph_override"]
            if weights is None:
                column[rows] = np.nan
                continue
            if not isinstance(weights, Mapping):
                raise ApiError(f"set_morph_weights: expected a mapping of morph target name to weight, or None; "
                               f"got {type(weights).__name__}")
            for name, value in weights.items():
                if name not in names:
                    raise ApiError(f"set_morph_weights: model {table.runtime.model.name!r} has no morph target "
                                   f"{name!r}; its morph targets: {', '.join(map(repr, names)) or '(none)'}")
                raw = np.asarray(value)
                if raw.dtype.kind not in "iuf" or np.any(np.isinf(raw)) or np.any(np.abs(raw) > MAX_WEIGHT) \
                        or raw.ndim > 1 or (raw.ndim == 1 and raw.shape != ids.shape):
                    raise ApiError(f"set_morph_weights: {name!r}: expected a number within +-{MAX_WEIGHT:g} (nan: "
                                   f"the clips' weight) or one per id ({len(ids)}), got {value!r}")
                column[rows, names.index(name)] = np.broadcast_to(raw.astype(np.float64), ids.shape)[sel]

    def morph_weights(self, model: Model) -> np.ndarray:
        """``(N, M) float32``: the morph target weights ``model``'s characters were last skinned with
        (channels in :func:`oslecs.morph.morph_names` order)."""
        return self._column(model, "morph_weights")

    def set_mesh_level(self, ids: ArrayLike, level: ArrayLike) -> None:
        """Skin and draw characters at mesh level ``level`` (0: the full mesh; k: the model's
        ``levels[k - 1]``, :func:`oslecs.lod.with_mesh_levels`), an integer or one per id; a level
        past a character's model's last is that last one.

        A character at level k > 0 is skinned into :meth:`level_vertices` ``(model, k)`` from its
        next step on; its other levels keep the meshes they last had. Level -1
        (:data:`oslecs.impostors.IMPOSTOR`): not skinned at all, drawn by a renderer as an
        impostor. With every character at 0 (the default) results are exactly those of a world
        that never used this.
        """
        ids = self._check_ids(ids)
        values = self._numbers(ids, level, "level", "whole numbers >= -1")
        if np.any(values != np.round(values)) or np.any(values < -1):
            raise ApiError(f"level: expected whole numbers >= -1 (-1: an impostor), got {level!r}")
        values = values.astype(np.int64)
        slots = self._entities.slot[ids]
        for t in np.unique(slots):
            table = self._table_list[int(t)]
            top = len(table.runtime.levels)
            values[slots == t] = np.minimum(values[slots == t], top)
        self._set_per_character(ids, "mesh_level", values.astype(np.int8))

    def mesh_levels(self, model: Model) -> np.ndarray:
        """``(N,) int8``: the mesh level each of ``model``'s characters is skinned at (:meth:`set_mesh_level`)."""
        return self._column(model, "mesh_level")

    def set_update_rate(self, ids: ArrayLike, every: ArrayLike) -> None:
        """Animate characters only every ``every``-th frame (update-rate optimisation, e.g. for far
        or off-screen characters); ``every`` is an integer >= 1 or one per id (1: every frame).

        A character at rate k is posed in one frame of k (the characters of one rate take turns, by
        entity id, so each frame poses about 1/k of them) and holds its pose in between: local
        pose, joint matrices and mesh. Its clocks, fades and effect time advance every frame, so
        each pose it does make is exactly the one it would have at full rate; a held character whose
        placement changes is carried along rigidly (it moves every frame, only its pose is held).
        Changes to its layers or effects show at its next update. Setting the same rates again
        (every frame, say) does not change the schedule. With every character at 1 (the default)
        results are exactly those of a world that never used this. See :mod:`systems.update_rate`.
        """
        ids = self._check_ids(ids)
        values = self._numbers(ids, every, "every", "whole numbers of frames >= 1")
        if np.any(values != np.round(values)) or np.any(values < 1) or np.any(values > 1 << 20):
            raise ApiError(f"every: expected whole numbers of frames from 1 to {1 << 20}, got {every!r}")
        for table in self._set_per_character(ids, "update_every", values.astype(np.int32)):
            table.reduced_rate = bool(np.any(table.columns["update_every"][: table.count] > 1))
            if not table.reduced_rate:
                table.columns["update_due"][: table.count] = 1  # every row due from now on

    def set_update_rate_by_distance(self, eye: ArrayLike, distances: ArrayLike, every: ArrayLike,
                                    model: Model | None = None) -> None:
        """Rates by distance from ``eye`` (a point, world units) to each character's placement origin:
        ``every[k]`` closer than ``distances[k]`` (ascending), ``every[-1]`` beyond the last; for every
        character, or ``model``'s only. Cheap enough to call every frame with a moving camera.

        >>> world.set_update_rate_by_distance(camera_eye, distances=[15, 40], every=[1, 2, 4])  # doctest: +SKIP
        """
        for ids, values in self._by_distance(eye, distances, every, "every", model):
            self.set_update_rate(ids, values)

    def _by_distance(self, eye, distances, values, what, model):
        """``(ids, value per id)`` per table: ``values[k]`` for characters closer to ``eye`` than
        ``distances[k]`` (ascending), ``values[-1]`` beyond the last."""
        eye = np.asarray(eye, dtype=np.float64)
        d = np.asarray(distances, dtype=np.float64)
        bands = np.asarray(values)
        if eye.shape != (3,) or not np.all(np.isfinite(eye)):
            raise ApiError(f"eye: expected a finite point (x, y, z), got {eye.tolist()}")
        if d.ndim != 1 or not np.all(np.isfinite(d)) or np.any(np.diff(d) <= 0):
            raise ApiError(f"distances: expected finite distances in ascending order, got {np.ravel(d).tolist()}")
        if bands.ndim != 1 or len(bands) != len(d) + 1:
            raise ApiError(f"{what}: expected {len(d) + 1} values (one more than distances), "
                           f"got {np.ravel(bands).tolist()}")
        out = []
        for table in self._table_list if model is None else [self.table(model)]:
            n = table.count
            if n:
                far = np.linalg.norm(table.columns["placement"][:n, :3, 3] - eye, axis=1)
                out.append((table.entity[:n], bands[np.searchsorted(d, far, side="right")]))
        return out

    def set_pose_sharing(self, ids: ArrayLike, step: ArrayLike) -> None:
        """Let characters share poses (animation sharing, e.g. for a crowd far away): ``step`` is a
        time quantum in seconds (> 0, at most 60), one or one per id; 0 turns sharing off.

        Each frame a sharing character's clips are sampled at their times rounded to a multiple
        of its step, and characters whose layers are then equal (the same clips at the same
        rounded times, weights, blend modes, masks and references, and the same step) are sampled
        and blended once: the first of them, the others take its blended local pose. Effects,
        forward kinematics and skinning stay per character, so characters sharing a pose still
        differ by their effects and placements. The rounding shifts a pose by at most half a step
        in time (the pre-effects see the rounded phase); a character's per-layer sampled poses
        are written only when it is the one sampled. With every character at 0 (the default)
        results are exactly those of a world that never used this. See :mod:`systems.pose_sharing`.
        """
        ids = self._check_ids(ids)
        values = self._numbers(ids, step, "step", "a time step in seconds (0 to 60)")
        if np.any(values < 0) or np.any(values > 60):
            raise ApiError(f"step: expected time steps in seconds from 0 (not shared) to 60, got {step!r}")
        for table in self._set_per_character(ids, "share_step", values):
            table.pose_sharing = bool(np.any(table.columns["share_step"][: table.count] > 0))
            table.shared = None

    def set_instanced_sharing(self, on: bool = True, model: Model | None = None) -> None:
        """Draw characters that take a shared pose from their leader's mesh (the one sampled),
        moved by their own placement, instead of skinning their own (``model``'s, or every
        model's): :class:`oslecs.render.Renderer` draws them instanced. Characters with effects
        or planted feet are still skinned (their pose changes after the copy).

        While on, :meth:`vertices` and :meth:`normals` of such a character hold its last own
        mesh, not this frame's: :meth:`instanced` names them and their leaders.
        """
        if model is None:
            self._instance_shared = bool(on)  # and the tables of models spawned later
        for table in self._table_list if model is None else [self.table(model)]:
            table.instance_shared = bool(on)
            table.instanced = None

    def instanced(self, model: Model) -> tuple:
        """``(rows (k,), leaders (k,))``: the characters of ``model`` drawn from another's mesh this
        frame (:meth:`set_instanced_sharing`), as table rows (the order of :meth:`ids`); each one's
        mesh is its leader's moved by ``placements[row] @ inv(placements[leader])``."""
        table = self.table(model)
        inst = table.instanced
        if inst is None or inst[0] != table.count:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return inst[1].copy(), inst[2].copy()

    def set_pose_sharing_by_distance(self, eye: ArrayLike, distances: ArrayLike, step: ArrayLike,
                                     model: Model | None = None) -> None:
        """Pose-sharing steps by distance from ``eye``, as :meth:`set_update_rate_by_distance` sets
        rates: ``step[k]`` seconds closer than ``distances[k]``, ``step[-1]`` beyond the last (0: not shared).

        >>> world.set_pose_sharing_by_distance(camera_eye, distances=[15, 40], step=[0, 0.05, 0.1])  # doctest: +SKIP
        """
        for ids, values in self._by_distance(eye, distances, step, "step", model):
            self.set_pose_sharing(ids, values)

    def pose_sharing_counts(self, model: Model) -> tuple:
        """``(characters posed, poses sampled and blended)`` for ``model`` in the last frame: the
        second is smaller by the characters that took a shared pose (:meth:`set_pose_sharing`)."""
        return shared_count(self.table(model))

    # -- reads -------------------------------------------------------------------------------
    def _column(self, model, name):
        t = self._tables.get(id(model)) if isinstance(model, Model) else None
        if t is None:
            raise ApiError(f"{getattr(model, 'name', model)!r}: not a model of this world (spawn it first)")
        out = t.columns[name][: t.count].view()
        out.setflags(write=False)
        return out

    def joint_world_matrices(self, model: Model) -> np.ndarray:
        """``(N, J, 4, 4) float32`` world matrices of every joint of ``model``'s characters."""
        return self._column(model, "world_matrices")

    def placements(self, model: Model) -> np.ndarray:
        """``(N, 4, 4) float32`` model-to-world transform of each of ``model``'s characters."""
        return self._column(model, "placement")

    def update_rates(self, model: Model) -> np.ndarray:
        """``(N,) int32``: each of ``model``'s characters is posed every that many frames (:meth:`set_update_rate`)."""
        return self._column(model, "update_every")

    def vertices(self, model: Model) -> np.ndarray:
        """``(N, V, 3) float32`` posed vertices, every primitive concatenated (mesh order)."""
        return self._column(model, "vertices")

    def normals(self, model: Model) -> np.ndarray:
        """``(N, V, 3) float32`` posed unit normals."""
        return self._column(model, "normals")

    def level_vertices(self, model: Model, level: int) -> np.ndarray:
        """``(N, V_k, 3) float32`` posed vertices of mesh level ``level`` (0: :meth:`vertices`),
        current for the characters skinned at that level (:meth:`set_mesh_level`)."""
        return self._level_column(model, level, "vertices")

    def level_normals(self, model: Model, level: int) -> np.ndarray:
        """``(N, V_k, 3) float32`` posed unit normals of mesh level ``level`` (0: :meth:`normals`)."""
        return self._level_column(model, level, "normals")

    def _level_column(self, model, level, name):
        if level == 0:
            return self._column(model, name)
        rt = self.table(model).runtime
        if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or not 0 < level <= len(rt.levels):
            raise ApiError(f"level: {model.name!r} has mesh levels 0 to {len(rt.levels)}, got {level!r}")
        start = int(rt.level_offsets[level - 1])
        return self._column(model, "level_" + name)[:, start:start + rt.levels[level - 1].num_vertices]

    # -- helpers -----------------------------------------------------------------------------
    def _set_per_character(self, ids, column: str, values) -> list:
        """``column`` of each of the checked ``ids`` := its entry of ``values``; the tables written."""
        tables = []
        slots = self._entities.slot[ids]
        for slot in np.unique(slots):
            sel = slots == slot
            table = self._table_list[int(slot)]
            table.columns[column][self._entities.row[ids[sel]]] = values[sel]
            tables.append(table)
        return tables

    @staticmethod
    def _numbers(ids, value, what: str, expect: str) -> np.ndarray:
        """``value`` (a finite number, or one per id) as ``(len(ids),) float64``; ApiError naming ``what``."""
        raw = np.asarray(value)
        if raw.dtype == bool or raw.dtype.kind not in "iuf" or not np.all(np.isfinite(raw)):
            raise ApiError(f"{what}: expected {expect}, got {value!r}")
        if raw.ndim > 1 or (raw.ndim == 1 and raw.shape != ids.shape):
            raise ApiError(f"{what}: expected one number or one per id ({len(ids)}), got shape {raw.shape}")
        return np.broadcast_to(raw, ids.shape).astype(np.float64)

    @staticmethod
    def _clip_id(table: Table, clip) -> int:
        if clip is not None and not isinstance(clip, str):
            raise ApiError(f"clip: expected a clip name or None, got {clip!r}")
        try:
            return table.runtime.clip_id(clip)
        except KeyError as e:
            raise ApiError(e.args[0]) from None

    @staticmethod
    def _placements(placement, count):
        if placement is None:
            return np.broadcast_to(np.eye(4, dtype=np.float32), (count, 4, 4))
        p = np.asarray(placement, dtype=np.float64)
        if p.shape == (4, 4):
            p = np.broadcast_to(p, (count, 4, 4))
        if p.shape != (count, 4, 4):
            raise ApiError(f"placement: expected a (4, 4) or ({count}, 4, 4) array, got shape {p.shape}")
        with np.errstate(over="ignore"):
            p = p.astype(np.float32)  # (beyond float32's range is inf: refused below)
        bad = ~np.isfinite(p).all(axis=(1, 2))
        if bad.any():
            raise ApiError(f"placement: {int(bad.sum())} of the {count} matrices hold nan or inf or numbers beyond "
                           f"float32 (the first: index {int(np.argmax(bad))})")
        return p

    def _one_model(self, ids, what):
        """``(ids, table, rows)`` for characters of one model; ``table`` is None for no ids."""
        ids = self._check_ids(ids)
        slots = np.unique(self._entities.slot[ids])
        if len(slots) > 1:
            raise ApiError(f"{what}: ids must all belong to one model")
        if len(ids) == 0:
            return ids, None, None
        return ids, self._table_list[int(slots[0])], self._entities.row[ids]

    def _check_ids(self, ids) -> np.ndarray:
        return self._entities.check(ids)
