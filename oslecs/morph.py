"""Morph targets (blend shapes): sparse vertex deltas mixed by weights, applied before skinning.

A mesh's targets are *channels* ``m = 0 .. M-1``, each a named set of position (and normal)
deltas on some of its vertices; a character's mesh is ``bind + sum_m w_m delta_m``, then skinned.
The weights come from, in order (:mod:`systems.morph`):

1. the model's defaults (glTF ``node.weights``, else ``mesh.weights``, else 0);
2. the clips its layers play (a clip's :class:`MorphTrack`, e.g. glTF ``weights`` channels),
   blended like joint tracks: "blend" layers averaged by weight, "override" layers lerped,
   "additive" layers adding their offset from the clip's first key; a layer's mask applies to a
   channel through the joint that carries its mesh;
3. per-character overrides (:meth:`oslecs.World.set_morph_weights`; a scene's ``morph`` key with
   seeded distributions), which replace a channel's weight whatever the clips say.

Storage is sparse (compressed by channel): a face with 50 expressions, each moving a few hundred
of its vertices, costs what those vertices cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import CUBICSPLINE, LINEAR, STEP, _frozen

INTERPOLATIONS = {"STEP": STEP, "LINEAR": LINEAR, "CUBICSPLINE": CUBICSPLINE}
#: Largest weight a character may be given (:meth:`oslecs.World.set_morph_weights`): glTF allows
#: any, a face pushed a thousand times past its target is a mistake.
MAX_WEIGHT = 1e3


@dataclass(frozen=True, eq=False)
class MorphTargets:
    """The morph channels of a :class:`~oslecs.model.SkinnedMesh`.

    Attributes
    ----------
    names : tuple of str
        One per channel, unique.
    defaults : (M,) float32
        Weights when nothing else sets them.
    joints : (M,) int32
        Skeleton joint of the node whose mesh the channel deforms (a layer's mask applies through it).
    offsets : (M + 1,) int64
        Channel ``m``'s entries are ``offsets[m]:offsets[m + 1]`` of the arrays below.
    vertices : (E,) int32
        Mesh vertex of each entry.
    positions : (E, 3) float32
        Position delta of each entry (bind-pose space).
    normals : (E, 3) float32
        Normal delta of each entry (zeros where the source has none); the normal is renormalised
        after it is applied.
    """

    names: tuple
    defaults: np.ndarray
    joints: np.ndarray
    offsets: np.ndarray
    vertices: np.ndarray
    positions: np.ndarray
    normals: np.ndarray

    def __post_init__(self):
        m = len(self.names)
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        if len(set(self.names)) != m:
            raise ValueError(f"morph targets: channel names are not unique: {list(self.names)}")
        offsets = np.asarray(self.offsets, np.int64).reshape(-1)
        if offsets.shape != (m + 1,) or offsets[0] != 0 or np.any(np.diff(offsets) < 0):
            raise ValueError(f"morph targets: offsets must be {m + 1} non-decreasing numbers from 0")
        e = int(offsets[-1])
        vertices = np.asarray(self.vertices, np.int64).reshape(-1)
        if vertices.shape != (e,) or (e and vertices.min() < 0):
            raise ValueError(f"morph targets: expected {e} vertex indices >= 0")
        for name, shape in (("defaults", (m,)), ("joints", (m,)), ("positions", (e, 3)), ("normals", (e, 3))):
            if np.asarray(getattr(self, name)).shape != shape:
                raise ValueError(f"morph targets: {name} must be {shape}, got {np.asarray(getattr(self, name)).shape}")
        object.__setattr__(self, "offsets", _frozen(offsets, np.int64))
        object.__setattr__(self, "vertices", _frozen(vertices, np.int32))
        object.__setattr__(self, "defaults", _frozen(self.defaults, np.float32))
        object.__setattr__(self, "joints", _frozen(self.joints, np.int32))
        object.__setattr__(self, "positions", _frozen(self.positions, np.float32))
        object.__setattr__(self, "normals", _frozen(self.normals, np.float32))

    @property
    def count(self) -> int:
        return len(self.names)

    def dense(self, num_vertices: int) -> tuple:
        """``(positions (M, V, 3), normals (M, V, 3))`` float64: every channel's deltas on every vertex."""
        pos = np.zeros((self.count, num_vertices, 3))
        nrm = np.zeros((self.count, num_vertices, 3))
        for m in range(self.count):
            a, b = self.offsets[m], self.offsets[m + 1]
            np.add.at(pos[m], self.vertices[a:b], self.positions[a:b])
            np.add.at(nrm[m], self.vertices[a:b], self.normals[a:b])
        return pos, nrm

    def touched(self) -> np.ndarray:
        """``(T,) int32``: every vertex some channel moves, sorted."""
        return np.unique(self.vertices).astype(np.int32)

    def on_vertices(self, source: np.ndarray) -> "MorphTargets":
        """These channels on a mesh made of vertices ``source`` of this one (a mesh level keeps
        original vertices: :mod:`oslecs.lod`): the entries of the vertices kept, renumbered."""
        source = np.asarray(source, np.int64)
        new = np.full(int(max(source.max(initial=-1), self.vertices.max(initial=-1))) + 1, -1, np.int64)
        new[source] = np.arange(len(source))
        at = new[self.vertices]
        keep = at >= 0
        channel = np.repeat(np.arange(self.count), np.diff(self.offsets))
        offsets = np.concatenate([[0], np.cumsum(np.bincount(channel[keep], minlength=self.count))])
        return MorphTargets(names=self.names, defaults=self.defaults, joints=self.joints, offsets=offsets,
                            vertices=at[keep], positions=self.positions[keep], normals=self.normals[keep])


@dataclass(frozen=True, eq=False)
class MorphTrack:
    """Keys of some of a model's morph channels in a clip: weights of channels
    ``channels[0] .. channels[-1]`` at ``times``.

    Attributes
    ----------
    channels : (C,) int32
        Morph channels (indices into :attr:`MorphTargets.names`) this track animates.
    times : (K,) float32
        Strictly increasing.
    values : (K, C) float32, or (3K, C) for CUBICSPLINE (in-tangent, value, out-tangent per key)
    interpolation : int
        :data:`~oslecs.model.STEP`, :data:`~oslecs.model.LINEAR` or :data:`~oslecs.model.CUBICSPLINE`.
    """

    channels: np.ndarray
    times: np.ndarray
    values: np.ndarray
    interpolation: int = LINEAR

    def __post_init__(self):
        channels = np.asarray(self.channels, np.int64).reshape(-1)
        times = np.asarray(self.times, np.float64).reshape(-1)
        per_key = 3 if self.interpolation == CUBICSPLINE else 1
        values = np.asarray(self.values, np.float64).reshape(per_key * len(times), len(channels))
        if len(times) == 0 or (len(times) > 1 and np.any(np.diff(times) <= 0)) or not np.all(np.isfinite(times)):
            raise ValueError("morph track: key times must be finite and strictly increasing, at least one")
        if not np.all(np.isfinite(values)):
            raise ValueError("morph track: weights must be finite")
        if self.interpolation not in (STEP, LINEAR, CUBICSPLINE):
            raise ValueError(f"morph track: unknown interpolation {self.interpolation!r}")
        object.__setattr__(self, "channels", _frozen(channels, np.int32))
        object.__setattr__(self, "times", _frozen(times, np.float32))
        object.__setattr__(self, "values", _frozen(values, np.float32))

    def sample(self, t: float) -> np.ndarray:
        """``(C,)`` float64 weights at clip time ``t`` (clamped to the keys), by the glTF rules."""
        times = self.times.astype(np.float64)
        values = self.values.astype(np.float64)
        cubic = self.interpolation == CUBICSPLINE
        key = (lambda k: values[3 * k + 1]) if cubic else (lambda k: values[k])
        if t <= times[0] or len(times) == 1:
            return key(0).copy()
        if t >= times[-1]:
            return key(len(times) - 1).copy()
        k = int(np.searchsorted(times, t, side="right")) - 1
        dt = times[k + 1] - times[k]
        s = (t - times[k]) / dt
        if self.interpolation == STEP:
            return key(k).copy()
        if self.interpolation == LINEAR:
            return (1 - s) * key(k) + s * key(k + 1)
        s2, s3 = s * s, s * s * s
        out_tangent, in_tangent = values[3 * k + 2], values[3 * (k + 1)]
        return ((2 * s3 - 3 * s2 + 1) * key(k) + (s3 - 2 * s2 + s) * dt * out_tangent
                + (-2 * s3 + 3 * s2) * key(k + 1) + (s3 - s2) * dt * in_tangent)


def morph_names(model) -> tuple:
    """The morph channel names of ``model`` (empty without morph targets)."""
    morphs = model.mesh.morphs
    return () if morphs is None else morphs.names
