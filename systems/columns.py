"""The columns of a model table: names, shapes, dtypes and initial values, and their checks."""

from __future__ import annotations

from functools import lru_cache
from operator import is_

import numpy as np


def column_specs(layers: int, joints: int, vertices: int, level_vertices: int = 0, morphs: int = 0) -> dict:
    """name -> (shape after the instance axis, dtype, initial value; None: identity matrix). The
    skinning palette has no column: the skinning kernel keeps it in its scratch. ``level_vertices``:
    the vertices of the model's mesh levels, all together (:mod:`oslecs.lod`); ``morphs``: its
    morph channels (:mod:`oslecs.morph`)."""
    j, v, lv, m = joints, vertices, level_vertices, morphs
    return {
        # clock and layers
        "layer_clip": ((layers,), np.int32, -1),
        "layer_time": ((layers,), np.float64, 0.0),
        "layer_sample_time": ((layers,), np.float64, 0.0),
        "layer_speed": ((layers,), np.float32, 1.0),
        "layer_mode": ((layers,), np.int8, 0),
        "layer_weight": ((layers,), np.float32, 1.0),
        "layer_blend": ((layers,), np.int8, 0),  # BLEND, OVERRIDE or ADDITIVE (systems.blending)
        "layer_mask": ((layers,), np.int32, -1),  # row of the model's mask bank; -1: every joint 1
        "layer_reference": ((layers,), np.int32, -1),  # additive reference pose; -1: the clip's first frame
        "layer_sync": ((layers,), np.int8, -1),  # phase-sync group; -1: free-running
        "layer_fade_rate": ((layers,), np.float32, 0.0),  # weight change per second while fading
        "layer_weight_target": ((layers,), np.float32, 1.0),  # where a fade-in stops
        "layer_fade_out": ((layers,), np.float32, 0.0),  # seconds before the end of a "once" clip
        # sampled layers
        "layer_translation": ((layers, j, 3), np.float32, 0.0),
        "layer_rotation": ((layers, j, 4), np.float32, 0.0),
        "layer_scale": ((layers, j, 3), np.float32, 1.0),
        # blended local pose, placement, model-space matrices
        "local_translation": ((j, 3), np.float32, 0.0),
        "local_rotation": ((j, 4), np.float32, 0.0),
        "local_scale": ((j, 3), np.float32, 1.0),
        "placement": ((4, 4), np.float32, None),
        # update rate (systems.update_rate): pose every k-th frame; the placement the pose was made with
        "update_every": ((), np.int32, 1),
        "update_due": ((), np.int8, 1),
        "placement_posed": ((4, 4), np.float32, None),
        # pose sharing (systems.pose_sharing): quantum of the shared sample times in seconds; 0: not shared
        "share_step": ((), np.float64, 0.0),
        "world_matrices": ((j, 4, 4), np.float32, 0.0),
        # morph target weights (systems.morph): this frame's, and the per-character overrides (nan: none)
        "morph_weights": ((m,), np.float32, 0.0),
        "morph_override": ((m,), np.float32, np.nan),
        # skinned mesh (the skinning matrices live only in the skinning kernel's scratch)
        "skin_enabled": ((), np.int8, 1),  # 0: not drawn, keep the last skinned mesh (skinning skipped)
        "vertices": ((v, 3), np.float32, 0.0),
        "normals": ((v, 3), np.float32, 0.0),
        # mesh levels (oslecs.lod): the level a row is skinned and drawn at (0: the full mesh), and the
        # meshes of levels 1, 2, ... one after the other (runtime.level_offsets)
        "mesh_level": ((), np.int8, 0),
        "level_vertices": ((lv, 3), np.float32, 0.0),
        "level_normals": ((lv, 3), np.float32, 0.0),
    }


def agent_column_specs() -> dict:
    """The agents table's columns (:mod:`oslecs.agents`): name -> (shape after the agent axis,
    dtype, initial value). Positions and velocities are on the ground plane, ``(x, z)`` in metres
    and metres per second; headings in radians about +y (0 faces +z, pi/2 faces +x)."""
    return {
        "agent_entity": ((), np.int64, -1),  # the character (entity id) the agent moves
        "agent_position": ((2,), np.float64, 0.0),
        "agent_velocity": ((2,), np.float64, 0.0),
        "agent_preferred": ((2,), np.float64, 0.0),  # velocity toward the goal (steer)
        "agent_new_velocity": ((2,), np.float64, 0.0),  # velocity avoidance permits (avoid)
        "agent_heading": ((), np.float64, 0.0),
        "agent_radius": ((), np.float64, 0.3),
        "agent_speed": ((), np.float64, 1.3),  # preferred speed
        "agent_max_speed": ((), np.float64, 2.0),
        "agent_max_accel": ((), np.float64, 3.0),  # m/s^2 toward the preferred velocity
        "agent_turn_rate": ((), np.float64, 4.7),  # rad/s (270 degrees a second)
        "agent_goal": ((), np.int32, -1),  # row of the goal bank; -1: no goal (stand)
        "agent_cursor": ((), np.int32, 0),  # waypoint, path segment, exit or wander draw reached
        "agent_arrived": ((), np.int8, 0),
        "agent_lateral": ((), np.float64, 0.0),  # offset to the left of a path
        "agent_target": ((2,), np.float64, 0.0),  # the point steered for
        "agent_key": ((), np.int64, 0),  # random stream of the agent (wander targets)
        "agent_gait_speed": ((), np.float64, 0.0),  # speed the locomotion plays at (smoothed)
        "agent_base": ((3, 3), np.float64, 0.0),  # placement's linear part at heading 0
        "agent_height": ((), np.float64, 0.0),  # placement's y over the ground
    }


#: Alignment in bytes of the arrays the kernels stream through: a cache line (and an AVX-512
#: register). numpy aligns to 16 bytes, so a vector of 8 or 16 float32 in an array's row straddled
#: two cache lines one time in two or every time, depending on where malloc put the array.
ALIGN = 64


def aligned_zeros(shape, dtype, align: int = ALIGN) -> np.ndarray:
    """``np.zeros(shape, dtype)`` whose first element is ``align``-byte aligned (a C-contiguous view
    into a slightly larger zeroed buffer: pages of it that are never written stay uncommitted).

    A skinning scratch 16 or 48 bytes past a cache line made the stage 1.25-1.6x slower, depending
    on where malloc put it (figures: benchmarks/RESULTS.md, "Why the constants").
    """
    dtype = np.dtype(dtype)
    shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    count = int(np.prod(shape, dtype=np.int64))
    raw = np.zeros(count * dtype.itemsize + align, np.uint8)
    skip = -raw.ctypes.data % align
    return raw[skip: skip + count * dtype.itemsize].view(dtype).reshape(shape)


@lru_cache(maxsize=256)
def _checks(layers: int, joints: int, vertices: int, level_vertices: int, morphs: int) -> dict:
    """name -> (shape, dtype) of :func:`column_specs`, once per table shape (``live`` runs per stage
    and frame)."""
    return {name: (shape, np.dtype(dtype)) for name, (shape, dtype, _) in
            column_specs(layers, joints, vertices, level_vertices, morphs).items()}


class Columns(dict):
    """A table's columns (name -> array): a dict that stamps itself afresh whenever an entry is set,
    replaced or removed, so that :func:`live` sees in one comparison that none was.

    A stamp is a new object, compared by identity: no other dict, and no later state of this one,
    can show a stamp that :func:`live` still holds. (Changing an array in place, its values, is
    not a change of the dict.)
    """

    __slots__ = ("stamp",)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.stamp = object()

    def _changed(self):
        self.stamp = object()

    def __setitem__(self, key, value):
        super().__setitem__(key, value)
        self._changed()

    def __delitem__(self, key):
        super().__delitem__(key)
        self._changed()

    def __ior__(self, other):
        super().__ior__(other)
        self._changed()
        return self

    def update(self, *args, **kwargs):
        super().update(*args, **kwargs)
        self._changed()

    def setdefault(self, key, default=None):
        if key not in self:
            self[key] = default
        return self[key]

    def pop(self, *args):
        try:
            return super().pop(*args)
        finally:
            self._changed()

    def popitem(self):
        try:
            return super().popitem()
        finally:
            self._changed()

    def clear(self):
        super().clear()
        self._changed()

    def __reduce__(self):  # a copy (pickled, or copy.copy) is a new dict: a new stamp
        return (Columns, (dict(self),))


def live(table, stage: str, *names):
    """The live rows ``[:table.count]`` of the named columns (a tuple of views), after checking
    what a kernel assumes.

    Raises ValueError naming the stage and column when a column is missing, has the wrong dtype,
    fewer rows than ``table.count``, or is not C-contiguous. The views are kept on the table and
    given again while its count and those column arrays stay the same (the checks and slicing
    cost a small crowd's stage a few microseconds per frame); a column replaced in
    ``table.columns`` is checked afresh. With ``table.columns`` a :class:`Columns` (a world's
    tables), "the same" is one comparison of its stamp (0.6 against 1.8 us for ten columns,
    measured); with a plain dict, each array is compared.
    """
    n = table.count
    columns = table.columns
    cache = getattr(table, "_live_views", None)
    hit = cache.get(stage) if cache is not None else None
    if hit is not None and hit[0] == n and hit[1] == names:
        stamp = getattr(columns, "stamp", None)
        if stamp is not None:
            if hit[2] is stamp:
                return hit[4]
        elif all(map(is_, map(columns.get, names), hit[3])):  # no Python frames
            return hit[4]
    rt = table.runtime
    specs = _checks(columns["layer_clip"].shape[1], rt.num_joints, rt.num_vertices, rt.num_level_vertices,
                    rt.morph_count)
    arrays = []
    for name in names:
        arr = columns.get(name)
        shape, dtype = specs[name]
        if arr is None:
            raise ValueError(f"{stage}: the table has no column {name!r}")
        if arr.dtype != dtype or arr.shape[1:] != shape or arr.shape[0] < n or not arr.flags.c_contiguous:
            raise ValueError(f"{stage}: column {name!r} must be a C-contiguous {np.dtype(dtype).name} array of "
                             f"shape (>= {n},) + {shape}, got {arr.dtype} {arr.shape}")
        arrays.append(arr)
    views = tuple(arr[:n] for arr in arrays)
    if cache is None:
        try:
            table._live_views = cache = {}
        except AttributeError:  # a table object that takes no attributes: nothing kept
            return views
    cache[stage] = (n, names, getattr(columns, "stamp", None), tuple(arrays), views)
    return views
