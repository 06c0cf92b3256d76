"""Animation control of a World's characters: layers, masks, cross-fades, triggered actions, sync."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from systems.blending import BLEND_MODES
from systems.clock import MAX_SYNC_GROUPS, MODES

from .errors import ApiError
from .masks import JointMask


def per_instance(value, count: int, name: str, dtype) -> np.ndarray:
    """``value`` as ``(count,)`` of ``dtype``: a number broadcast, or an array checked for length."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(count, float(arr))
    if arr.shape != (count,):
        raise ApiError(f"{name}: expected a number or an array of {count} values, got shape {arr.shape}")
    with np.errstate(over="ignore"):
        out = arr.astype(dtype)
    if not np.all(np.isfinite(out)):
        raise ApiError(f"{name}: values must be finite numbers (within float32's range where stored as float32)")
    return out


def _non_negative(value, count, name):
    out = per_instance(value, count, name, np.float32)
    if np.any(out < 0):
        raise ApiError(f"{name}: must not be negative")
    return out


def blend1d(value, points) -> np.ndarray:
    """Weights ``(N, K)`` of K clips placed at ``points`` on a 1-D parameter (a blend space).

    ``value`` (N,) or scalar is clamped to the points' range; between two neighbouring points
    the weights are linear, and they sum to 1. ``blend1d(speed, [1.0, 3.0])`` gives walk/run
    weights for a speed in m/s.

    >>> blend1d([0.5, 2.0, 5.0], [1.0, 3.0]).tolist()
    [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1)
    if len(p) < 1 or np.any(np.diff(p) <= 0) or not np.all(np.isfinite(p)):
        raise ApiError(f"blend1d: points must be finite and strictly increasing, got {p.tolist()}")
    v = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if not np.all(np.isfinite(v)):
        raise ApiError("blend1d: values must be finite")
    out = np.zeros((len(v), len(p)))
    if len(p) == 1:
        out[:, 0] = 1.0
        return out
    v = np.clip(v, p[0], p[-1])
    k = np.clip(np.searchsorted(p, v, side="right") - 1, 0, len(p) - 2)
    s = (v - p[k]) / (p[k + 1] - p[k])
    rows = np.arange(len(v))
    out[rows, k] = 1.0 - s
    out[rows, k + 1] += s
    return out


class LayerControl:
    """Methods of :class:`oslecs.World` that drive animation layers (mixed into World).

    A character has ``L`` layers (added on demand). Each layer: a clip and its clock (time,
    speed, loop mode), a weight, a blend mode (``"blend"``, ``"override"``, ``"additive"``; see
    :func:`systems.blending.blend_layers` for the exact rules), an optional :class:`JointMask`,
    an optional phase-sync group, and a weight fade.
    """

    @staticmethod
    def _layer_index(table, layer, what):
        if isinstance(layer, bool) or not isinstance(layer, (int, np.integer)) or layer < 0:
            raise ApiError(f"{what}: layer must be a non-negative integer, got {layer!r}")
        if layer >= table.layers:
            table.reserve(table.capacity, int(layer) + 1)
        return int(layer)

    def set_layer(self, ids: ArrayLike, layer: int, *, clip=..., time: ArrayLike | None = None,
                  speed: ArrayLike | None = None, weight: ArrayLike | None = None, mode: str | None = None,
                  blend: str | None = None, mask=..., sync=..., reference_time: float | None = None) -> None:
        """Set fields of layer ``layer`` of the characters ``ids`` (all of one model).

        Parameters left out keep their values. ``clip=None`` empties the layer; ``mask=None``
        removes its mask; ``sync`` is a phase-sync group number (0..7) or None; ``blend`` is
        ``"blend"``, ``"override"`` or ``"additive"``; ``reference_time`` picks the additive
        reference pose (the clip sampled there; default the clip's first frame). Setting
        ``weight`` stops a running fade. Layers beyond the current count are added, empty.
        Takes effect at the next :meth:`step`.
        """
        ids, table, rows = self._one_model(ids, "set_layer")
        if table is None:
            return
        layer = self._layer_index(table, layer, "set_layer")
        c = table.columns
        n = len(ids)
        if clip is not ...:
            c["layer_clip"][rows, layer] = self._clip_id(table, clip)
        if time is not None:
            c["layer_time"][rows, layer] = per_instance(time, n, "time", np.float64)
        if speed is not None:
            c["layer_speed"][rows, layer] = per_instance(speed, n, "speed", np.float32)
        if weight is not None:
            w = _non_negative(weight, n, "weight")
            c["layer_weight"][rows, layer] = w
            c["layer_weight_target"][rows, layer] = w
            c["layer_fade_rate"][rows, layer] = 0.0
        if mode is not None:
            c["layer_mode"][rows, layer] = self._mode_id(mode)
        if blend is not None:
            if blend not in BLEND_MODES:
                raise ApiError(f"blend: expected one of {', '.join(BLEND_MODES)}, got {blend!r}")
            c["layer_blend"][rows, layer] = BLEND_MODES[blend]
        if mask is not ...:
            c["layer_mask"][rows, layer] = self._mask_row(table, mask)
        if sync is not ...:
            c["layer_sync"][rows, layer] = self._sync_group(sync)
        if reference_time is not None:
            refs = np.empty(n, np.int32)
            times = per_instance(reference_time, n, "reference_time", np.float64)
            clips = c["layer_clip"][rows, layer]
            for k in range(n):
                if clips[k] < 0:
                    raise ApiError("reference_time: the layer has no clip to take a reference pose from")
                refs[k] = table.runtime.reference_id(int(clips[k]), float(times[k]))
            c["layer_reference"][rows, layer] = refs
        elif clip is not ...:
            c["layer_reference"][rows, layer] = -1

    def blend_by(self, ids: ArrayLike, value: ArrayLike, layers, points) -> np.ndarray:
        """Set the weights of ``layers`` from a 1-D blend space (:func:`blend1d`); returns them.

        ``world.blend_by(ids, speed, layers=[0, 1], points=[1.0, 3.0])`` blends walk (layer 0)
        and run (layer 1) by each character's speed; with both layers in one sync group the
        blended cycle length follows the weights.
        """
        ids = self._check_ids(ids)
        layers = list(layers)
        weights = blend1d(per_instance(value, len(ids), "value", np.float64), points)
        if weights.shape[1] != len(layers):
            raise ApiError(f"blend_by: {len(layers)} layers but {weights.shape[1]} points")
        for k, layer in enumerate(layers):
            self.set_layer(ids, layer, weight=weights[:, k])
        return weights

    def layer_state(self, ids: ArrayLike, layer: int) -> dict:
        """Current clip names, times, speeds, weights and fade rates of one layer, for inspection."""
        ids, table, rows = self._one_model(ids, "layer_state")
        if table is None or layer >= table.layers:
            return {}
        c = table.columns
        names = table.runtime.clip_names
        clips = c["layer_clip"][rows, layer]
        return {
            "clip": [names[k] if k >= 0 else None for k in clips],
            "time": c["layer_time"][rows, layer].copy(),
            "sample_time": c["layer_sample_time"][rows, layer].copy(),
            "speed": c["layer_speed"][rows, layer].copy(),
            "weight": c["layer_weight"][rows, layer].copy(),
            "fade_rate": c["layer_fade_rate"][rows, layer].copy(),
        }

    def crossfade(self, ids: ArrayLike, clip: str, duration: float, *, layer: int = 0, time: ArrayLike | None = None,
                  speed: ArrayLike | None = None) -> None:
        """Fade layer ``layer`` of ``ids`` from its clip to ``clip`` over ``duration`` seconds.

        The outgoing clip keeps playing on a free layer while its weight falls to 0 (then that
        layer is released); the new clip's weight rises from 0 to the layer's old weight. With a
        phase-synced layer the new clip starts at the same normalised phase (unless ``time`` is
        given), so walk to run in 0.3 s keeps the feet in step. Can be started at any time, even
        during another fade.
        """
        ids, table, rows = self._one_model(ids, "crossfade")
        if table is None:
            return
        layer = self._layer_index(table, layer, "crossfade")
        duration = float(duration)
        if not np.isfinite(duration) or duration < 0:
            raise ApiError(f"crossfade: duration must be a non-negative number of seconds, got {duration}")
        new_clip = self._clip_id(table, clip)
        out = self._free_layer(table, rows, exclude=layer)
        c = table.columns
        for name, arr in c.items():
            if name.startswith("layer_") and arr.ndim >= 2:
                arr[rows, out] = arr[rows, layer]
        old_w = c["layer_weight"][rows, layer].copy()
        target = np.maximum(c["layer_weight_target"][rows, layer], old_w)
        rt = table.runtime
        if time is None:
            old_clip = c["layer_clip"][rows, layer]
            synced = c["layer_sync"][rows, layer] >= 0
            dur_old = np.where(old_clip >= 0, rt.durations[np.maximum(old_clip, 0)], 0.0)
            phase = np.where(dur_old > 0, c["layer_time"][rows, layer] / np.where(dur_old > 0, dur_old, 1), 0.0)
            new_time = np.where(synced, phase * rt.durations[new_clip] if new_clip >= 0 else 0.0, 0.0)
        else:
            new_time = per_instance(time, len(ids), "time", np.float64)
        if duration == 0:
            c["layer_clip"][rows, out] = -1
            c["layer_weight"][rows, layer] = target
            c["layer_fade_rate"][rows, layer] = 0.0
        else:
            c["layer_fade_rate"][rows, out] = -old_w / duration
            c["layer_fade_out"][rows, out] = 0.0
            c["layer_weight"][rows, layer] = 0.0
            c["layer_fade_rate"][rows, layer] = target / duration
        c["layer_weight_target"][rows, layer] = target
        c["layer_clip"][rows, layer] = new_clip
        c["layer_reference"][rows, layer] = -1
        c["layer_time"][rows, layer] = new_time
        if speed is not None:
            c["layer_speed"][rows, layer] = per_instance(speed, len(ids), "speed", np.float32)

    def play(self, ids: ArrayLike, clip: str, *, mask: JointMask | None = None, blend: str = "override",
             weight: float = 1.0, speed: float = 1.0, fade_in: float = 0.2, fade_out: float = 0.2,
             layer: int | None = None) -> int:
        """Trigger a one-shot action (a wave) on a free layer of ``ids``; returns the layer used.

        The clip plays once from its start, fading in over ``fade_in`` seconds and out over the
        last ``fade_out`` seconds, after which the layer is released. ``blend="override"`` with a
        mask gives the action priority on the masked joints and leaves the others exactly as the
        layers below have them.
        """
        ids, table, rows = self._one_model(ids, "play")
        if table is None:
            return -1
        for name, v in (("fade_in", fade_in), ("fade_out", fade_out)):
            if not np.isfinite(float(v)) or float(v) < 0:
                raise ApiError(f"play: {name} must be a non-negative number of seconds, got {v}")
        layer = self._free_layer(table, rows, exclude=0) if layer is None else self._layer_index(table, layer, "play")
        self.set_layer(ids, layer, clip=clip, time=0.0, speed=speed, mode="once", blend=blend, mask=mask, sync=None,
                       weight=weight)
        c = table.columns
        target = c["layer_weight"][rows, layer].copy()
        if fade_in > 0:
            c["layer_weight"][rows, layer] = 0.0
            c["layer_fade_rate"][rows, layer] = target / float(fade_in)
        c["layer_fade_out"][rows, layer] = float(fade_out)
        return layer

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _free_layer(table, rows, exclude: int) -> int:
        """A layer index empty for all ``rows`` (other than ``exclude``), added if there is none."""
        clips = table.columns["layer_clip"][rows]
        for layer in range(table.layers):
            if layer != exclude and np.all(clips[:, layer] < 0):
                return layer
        layer = table.layers
        table.reserve(table.capacity, layer + 1)
        return layer

    @staticmethod
    def _mask_row(table, mask) -> int:
        if mask is None:
            return -1
        if not isinstance(mask, JointMask):
            raise ApiError(f"mask: expected an oslecs.JointMask or None, got {type(mask).__name__}")
        if mask.skeleton.num_joints != table.runtime.num_joints:
            raise ApiError(f"mask {mask.name!r} has {mask.skeleton.num_joints} joints, the model "
                           f"{table.runtime.num_joints}")
        return table.runtime.mask_id(mask)

    @staticmethod
    def _sync_group(sync) -> int:
        if sync is None:
            return -1
        if isinstance(sync, bool) or not isinstance(sync, (int, np.integer)) or not 0 <= sync < MAX_SYNC_GROUPS:
            raise ApiError(f"sync: expected a group number 0..{MAX_SYNC_GROUPS - 1} or None, got {sync!r}")
        return int(sync)

    @staticmethod
    def _mode_id(mode) -> int:
        try:
            return MODES[mode]
        except (KeyError, TypeError):
            raise ApiError(f"mode: expected one of {', '.join(MODES)}, got {mode!r}") from None
