"""A model compiled for the kernels: every clip in one key bank, the rest pose, the skin palette."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from systems.columns import aligned_zeros
from systems.skinning import compact_influences, scratch_shape, visit_order

from .model import Model

if TYPE_CHECKING:
    from .masks import JointMask


class ModelRuntime:
    """Flat, contiguous arrays of one model, built once per world and shared by all its rows.

    Attributes
    ----------
    clip_names : tuple of str; clip index c is ``clip_names[c]``
    durations : (C,) float64
    track_key_start, track_key_count, track_value_start : (C, J, 3) int32, into the bank
    track_interp : (C, J, 3) int8
    times : (K,) float32, values : (R, 4) float32 (every clip's keys, concatenated)
    parents : (J,) int32
    rest_translation (J, 3), rest_rotation (J, 4), rest_scale (J, 3) : float32
    palette_joints : (P,) int32, palette_inverse_bind : (P, 3, 4) float32 (the last row is 0 0 0 1)
    bind_positions, bind_normals : (V, 3) float32
    influence_joints : (V, K) int32, influence_weights : (V, K) float32
    skin_count : (V,) int32, skin_joints : (V, max(K, 4)) int32, skin_weights : (V, max(K, 4)) float32
        the same influences with the zero weights left out (:func:`systems.skinning.compact_influences`)
    skin_visit : (V,) int32, the order a block of characters visits the vertices in
        (:func:`systems.skinning.visit_order`)
    levels : tuple of LevelSkin, the skinning arrays of each mesh level (:mod:`oslecs.lod`)
    level_offsets : (L,) int64, where each level's vertices start in a row's ``level_vertices``
    num_level_vertices : int, their sum
    level_errors : (L + 1,) float64, each level's error (0 for the full mesh; ascending)
    """

    def __init__(self, model: Model):
        sk = model.skeleton
        mesh = model.mesh
        self.model = model
        self.num_joints = sk.num_joints
        clips = list(model.clips.values())
        self.clip_names = tuple(model.clips)
        self.clip_index = {name: c for c, name in enumerate(self.clip_names)}
        j = sk.num_joints
        nc = len(clips)
        self.durations = np.array([c.duration for c in clips], dtype=np.float64)
        self.track_key_start = np.full((nc, j, 3), -1, np.int32)
        self.track_key_count = np.zeros((nc, j, 3), np.int32)
        self.track_value_start = np.full((nc, j, 3), -1, np.int32)
        self.track_interp = np.zeros((nc, j, 3), np.int8)
        key_base = row_base = 0
        for c, clip in enumerate(clips):
            animated = clip.track_key_start >= 0
            self.track_key_start[c] = np.where(animated, clip.track_key_start + key_base, -1)
            self.track_value_start[c] = np.where(animated, clip.track_value_start + row_base, -1)
            self.track_key_count[c] = clip.track_key_count
            self.track_interp[c] = clip.track_interp
            key_base += len(clip.times)
            row_base += len(clip.values)
        self.times = np.ascontiguousarray(np.concatenate([c.times for c in clips]) if clips else np.zeros(0),
                                          dtype=np.float32)
        self.values = np.ascontiguousarray(np.concatenate([c.values for c in clips]) if clips
                                           else np.zeros((0, 4)), dtype=np.float32)
        self.parents = np.ascontiguousarray(sk.parents, dtype=np.int32)
        self.rest_translation = np.ascontiguousarray(sk.rest_translation)
        self.rest_rotation = np.ascontiguousarray(sk.rest_rotation)
        self.rest_scale = np.ascontiguousarray(sk.rest_scale)
        self.palette_joints = np.ascontiguousarray(mesh.palette_joints, dtype=np.int32)
        self.palette_inverse_bind = np.ascontiguousarray(mesh.palette_inverse_bind[:, :3, :], dtype=np.float32)
        self.bind_positions = np.ascontiguousarray(mesh.positions)
        self.bind_normals = np.ascontiguousarray(mesh.normals)
        self.influence_joints = np.ascontiguousarray(mesh.influence_joints)
        self.influence_weights = np.ascontiguousarray(mesh.influence_weights)
        self.skin_count, self.skin_joints, self.skin_weights = compact_influences(self.influence_joints,
                                                                                   self.influence_weights)
        self.skin_visit = visit_order(self.skin_count)
        self._skin_scratch = None
        self.num_vertices = mesh.num_vertices
        self.num_palette = len(self.palette_joints)
        self.primitive_ranges = tuple((p.vertex_start, p.vertex_start + p.vertex_count) for p in mesh.primitives)
        self.dual_quaternion = model.skinning == "dual_quaternion"  # systems.dq_skinning
        self._dq_scratch = None
        self._morph_bank(model, clips)
        self.levels = tuple(LevelSkin(level.mesh) for level in model.levels)
        counts = [level.num_vertices for level in self.levels]
        self.level_offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64) if counts else \
            np.zeros(0, np.int64)
        self.num_level_vertices = int(sum(counts))
        self.level_errors = np.maximum.accumulate(np.array([0.0] + [lv.error for lv in model.levels]))
        # Masks used by this model's layers: (M, J) per-joint weights, grown by mask_id().
        self.masks = np.zeros((0, j), np.float32)
        self._mask_rows = {}
        # Additive reference poses: row c < C is clip c's first frame; more rows by reference_id().
        self.reference_translation = np.zeros((0, j, 3), np.float32)
        self.reference_rotation = np.zeros((0, j, 4), np.float32)
        self.reference_scale = np.zeros((0, j, 3), np.float32)
        self._reference_rows = {}
        for c in range(nc):
            self.reference_id(c, 0.0)

    def skin_scratch(self) -> np.ndarray:
        """Working memory of the skinning kernel (a few blocks' palettes), allocated on first use."""
        if self._skin_scratch is None:
            import numba

            shape = scratch_shape(self.num_palette, numba.config.NUMBA_NUM_THREADS)  # a chunk per thread
            self._skin_scratch = aligned_zeros(shape, np.float32)  # see systems.columns.ALIGN
        return self._skin_scratch

    def dq_scratch(self) -> np.ndarray:
        """Working memory of the dual-quaternion kernel (a palette per thread), allocated on first use."""
        if self._dq_scratch is None:
            import numba

            from systems.dq_skinning import scratch_size

            self._dq_scratch = np.zeros((numba.config.NUMBA_NUM_THREADS, scratch_size(self.num_palette)))
        return self._dq_scratch

    def _morph_bank(self, model, clips) -> None:
        """The morph channels and every clip's morph tracks, flat (:mod:`systems.morph`): per (clip,
        channel) its first key in ``morph_times``, its key count, its first value in
        ``morph_values`` (cubic: three values a key) and interpolation; -1: not animated."""
        from systems.morph import MorphSkin

        morphs = model.mesh.morphs
        m = 0 if morphs is None else morphs.count
        self.morph_count = m
        self.morph = None if morphs is None else MorphSkin(morphs)
        self.morph_defaults = np.zeros(m, np.float32) if morphs is None else np.ascontiguousarray(morphs.defaults)
        self.morph_joints = np.zeros(m, np.int32) if morphs is None else np.ascontiguousarray(morphs.joints)
        self.morph_reference = np.zeros((0, m), np.float32)
        nc = len(clips)
        self.morph_key_start = np.full((nc, m), -1, np.int32)
        self.morph_key_count = np.zeros((nc, m), np.int32)
        self.morph_value_start = np.full((nc, m), -1, np.int32)
        self.morph_interp = np.zeros((nc, m), np.int8)
        times, values, nt, nv = [], [], 0, 0
        for c, clip in enumerate(clips):
            for track in clip.morph if m else ():
                for k, channel in enumerate(track.channels):
                    self.morph_key_start[c, channel] = nt
                    self.morph_key_count[c, channel] = len(track.times)
                    self.morph_value_start[c, channel] = nv
                    self.morph_interp[c, channel] = track.interpolation
                    times.append(track.times)
                    values.append(track.values[:, k])
                    nt += len(track.times)
                    nv += len(track.values)
        self.morph_times = np.ascontiguousarray(np.concatenate(times) if times else np.zeros(0), np.float32)
        self.morph_values = np.ascontiguousarray(np.concatenate(values) if values else np.zeros(0), np.float32)
        self._morph_scratch = None

    def sample_morphs(self, clip: int, time: float) -> np.ndarray:
        """``(M,) float32``: clip ``clip``'s morph weights at ``time`` (the defaults where it animates none)."""
        out = self.morph_defaults.copy()
        if clip < 0 or not self.morph_count:  # a mesh without the targets (a skeleton-only copy): none
            return out
        for track in self.model.clips[self.clip_names[clip]].morph:
            out[track.channels] = track.sample(time)
        return out

    def morph_scratch(self, touched: int) -> np.ndarray:
        """Working memory of the skin stage's morph pass (:mod:`systems.morph`), a row's worth per thread."""
        from systems.morph import scratch_size

        size = scratch_size(touched, self.num_palette)
        if self._morph_scratch is None or self._morph_scratch.shape[1] < size:
            import numba

            self._morph_scratch = np.zeros((numba.config.NUMBA_NUM_THREADS, size))
        return self._morph_scratch

    def mask_id(self, mask: JointMask) -> int:
        """Row of ``mask`` (a :class:`oslecs.masks.JointMask`) in :attr:`masks`, added on first use."""
        key = mask.key()
        row = self._mask_rows.get(key)
        if row is None:
            row = len(self.masks)
            self.masks = np.ascontiguousarray(np.vstack([self.masks, mask.weights[None].astype(np.float32)]))
            self._mask_rows[key] = row
        return row

    def reference_id(self, clip: int, time: float) -> int:
        """Row of the additive reference pose "clip ``clip`` sampled at ``time``", added on first use."""
        key = (int(clip), float(time))
        row = self._reference_rows.get(key)
        if row is None:
            from systems.sampling import sample_pose

            t, q, s = sample_pose(self, int(clip), float(time))
            row = len(self.reference_translation)
            self.reference_translation = np.ascontiguousarray(np.concatenate([self.reference_translation, t[None]]))
            self.reference_rotation = np.ascontiguousarray(np.concatenate([self.reference_rotation, q[None]]))
            self.reference_scale = np.ascontiguousarray(np.concatenate([self.reference_scale, s[None]]))
            weights = self.sample_morphs(int(clip), float(time))
            self.morph_reference = np.ascontiguousarray(np.concatenate([self.morph_reference, weights[None]]))
            self._reference_rows[key] = row
        return row

    def clip_id(self, name: str | None) -> int:
        """Index of a clip by name (None -> -1, the empty layer)."""
        if name is None:
            return -1
        try:
            return self.clip_index[name]
        except (KeyError, TypeError):
            raise KeyError(f"model {self.model.name!r} has no clip {name!r}; its clips: "
                           f"{', '.join(self.clip_names) or '(none)'}") from None


class LevelSkin:
    """The skinning arrays of one mesh level (as :class:`ModelRuntime`'s for the full mesh)."""

    def __init__(self, mesh):
        self.bind_positions = np.ascontiguousarray(mesh.positions)
        self.bind_normals = np.ascontiguousarray(mesh.normals)
        self.skin_count, self.skin_joints, self.skin_weights = compact_influences(mesh.influence_joints,
                                                                                   mesh.influence_weights)
        self.skin_visit = visit_order(self.skin_count)
        self.num_vertices = mesh.num_vertices
        from systems.morph import MorphSkin

        self.morph = None if mesh.morphs is None else MorphSkin(mesh.morphs)
