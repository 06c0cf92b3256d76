"""The asset model: skeletons, clips, skinned meshes and models, immutable after loading.

Every loader in :mod:`oslecs.formats` returns a :class:`Model`; every instance of a model in a
:class:`oslecs.World` shares it. Arrays are laid out the way the per-frame kernels read them and
are made read-only when the object is built.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .errors import ApiError, did_you_mean
from .transforms import compose_trs, world_matrices

#: Channel indices of a track: which part of a joint's local transform it animates.
TRANSLATION, ROTATION, SCALE = 0, 1, 2
CHANNEL_NAMES = ("translation", "rotation", "scale")
CHANNEL_WIDTH = (3, 4, 3)

#: Interpolation codes stored in :attr:`Clip.track_interp`.
STEP, LINEAR, CUBICSPLINE = 0, 1, 2
INTERPOLATIONS = {"STEP": STEP, "LINEAR": LINEAR, "CUBICSPLINE": CUBICSPLINE}

#: Animated-component bits of :attr:`Clip.component_flags` (the MD5 "animation bits", extended
#: with three scale bits): Tx Ty Tz Qx Qy Qz Sx Sy Sz.
COMPONENT_BITS = {TRANSLATION: 0b000000111, ROTATION: 0b000111000, SCALE: 0b111000000}


def _frozen(a, dtype) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=dtype)
    if out is a:
        out = out.copy()
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joints in depth-first order.

    Attributes
    ----------
    names : tuple of str, length J
    parents : (J,) int32
        ``parents[j] < j``; -1 for roots.
    rest_translation : (J, 3) float32
    rest_rotation : (J, 4) float32, xyzw unit quaternions
    rest_scale : (J, 3) float32
    inverse_bind : (J, 4, 4) float32
        Inverse of each joint's bind-pose world matrix (from the skin that binds it, else the
        inverse of its rest world matrix).
    """

    names: tuple
    parents: np.ndarray
    rest_translation: np.ndarray
    rest_rotation: np.ndarray
    rest_scale: np.ndarray
    inverse_bind: np.ndarray = None

    def __post_init__(self):
        n = len(self.names)
        parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        if parents.shape != (n,):
            raise ValueError(f"skeleton: {n} names but {parents.shape[0]} parents")
        for j, p in enumerate(parents):
            if not -1 <= p < j:
                raise ValueError(
                    f"skeleton: joint {j} ({self.names[j]!r}) has parent {p}; parents must "
                    "come before their children (depth-first order) or be -1"
                )
        object.__setattr__(self, "names", tuple(str(s) for s in self.names))
        object.__setattr__(self, "parents", _frozen(parents, np.int32))
        t = np.asarray(self.rest_translation, dtype=np.float64).reshape(n, 3)
        q = np.asarray(self.rest_rotation, dtype=np.float64).reshape(n, 4)
        s = np.asarray(self.rest_scale, dtype=np.float64).reshape(n, 3)
        norms = np.linalg.norm(q, axis=1, keepdims=True)
        q = np.where(norms > 0, q / np.where(norms > 0, norms, 1), [0, 0, 0, 1])
        object.__setattr__(self, "rest_translation", _frozen(t, np.float32))
        object.__setattr__(self, "rest_rotation", _frozen(q, np.float32))
        object.__setattr__(self, "rest_scale", _frozen(s, np.float32))
        rest_world = world_matrices(parents, compose_trs(t, q, s)) if n else np.zeros((0, 4, 4))
        object.__setattr__(self, "_rest_world", _frozen(rest_world, np.float64))
        ib = self.inverse_bind
        if ib is None:
            ib = np.linalg.inv(rest_world) if n else np.zeros((0, 4, 4))
        object.__setattr__(self, "inverse_bind", _frozen(np.asarray(ib).reshape(n, 4, 4), np.float32))
        object.__setattr__(self, "_index", {name: j for j, name in reversed(list(enumerate(self.names)))})

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def rest_world(self) -> np.ndarray:
        """(J, 4, 4) float64 world matrices of the rest pose (every joint at its rest TRS)."""
        return self._rest_world

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (the first one, if names repeat)."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no joint named {name!r} in this skeleton") from None

    def joint(self, name, what: str = "joint") -> int:
        """Index of a joint given as a name, ``"name@index"`` (names that repeat) or an index;
        an ApiError naming ``what`` (the argument or key) and the closest name when unknown."""
        n = self.num_joints
        if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
            if 0 <= name < n:
                return int(name)
            raise ApiError(f"{what}: joint index {name} is outside the skeleton (0..{n - 1})")
        if not isinstance(name, str):
            raise ApiError(f"{what}: expected a joint name or index, got {name!r}")
        if name in self._index:
            return self._index[name]
        m = re.fullmatch(r"(.*)@(\d+)", name)
        if m and int(m.group(2)) < n and self.names[int(m.group(2))] == m.group(1):
            return int(m.group(2))
        hint = did_you_mean(name, self.names) or "; the joints are: " + ", ".join(self.names[:12]) + (
            ", ..." if n > 12 else "")
        raise ApiError(f"{what}: no joint named {name!r}{hint}")

    def children(self, joint: int) -> np.ndarray:
        """Indices of the direct children of ``joint``."""
        return np.flatnonzero(self.parents == joint)

    def descendants(self, joint: int) -> np.ndarray:
        """Indices of every joint below ``joint`` (not including it), in depth-first order."""
        inside = np.zeros(self.num_joints, dtype=bool)
        inside[joint] = True
        for j in range(joint + 1, self.num_joints):
            p = self.parents[j]
            inside[j] = p >= 0 and inside[p]
        inside[joint] = False
        return np.flatnonzero(inside)


#: Relative change of a key component below which it does not count as moving.
MOVING_TOLERANCE = 1e-5


def _moving_bits(values: np.ndarray, channel: int, interp: int) -> int:
    """Component bits of one track whose key values change (tangents of cubic keys ignored)."""
    keys = values[1::3] if interp == CUBICSPLINE else values
    if len(keys) < 2:
        return 0
    if channel == ROTATION:
        keys = keys * np.where(keys @ keys[0] < 0, -1.0, 1.0)[:, None]
        span = np.ptp(keys[:, :3], axis=0)
        changing = span > MOVING_TOLERANCE
    else:
        span = np.ptp(keys[:, :3], axis=0)
        changing = span > MOVING_TOLERANCE * (1.0 + np.abs(keys[:, :3]).max(axis=0))
    base = {TRANSLATION: 0, ROTATION: 3, SCALE: 6}[channel]
    return int(sum(1 << (base + a) for a in range(3) if changing[a]))


@dataclass(frozen=True, eq=False)
class Clip:
    """A keyframe clip: per joint and channel, a track of keys (runtime form, immutable).

    Build one with :meth:`Clip.from_tracks`. Tracks are concatenated:

    Attributes
    ----------
    name : str
    duration : float
        Seconds; the clip's timeline is ``[0, duration]``.
    num_joints : int
    track_key_start : (J, 3) int32
        First key of the track of (joint, channel) in :attr:`times`; -1 if not animated.
    track_key_count : (J, 3) int32
    track_interp : (J, 3) int8
        :data:`STEP`, :data:`LINEAR` or :data:`CUBICSPLINE`.
    track_value_start : (J, 3) int32
        First row in :attr:`values`; cubic-spline tracks hold three rows per key
        (in-tangent, value, out-tangent), the others one.
    times : (K,) float32
        Key times in seconds, strictly increasing within a track. Tracks with the same key times
        share them (the same start), so a sampler searches them once per character.
    values : (R, 4) float32
        Key values; translation and scale use the first three columns, rotations are xyzw.
    component_flags : (J,) uint16
        Which components the source declares animated per joint (:data:`COMPONENT_BITS`): the MD5
        animation bits, the BVH channels, the glTF channels present.
    moving_flags : (J,) uint16
        Which components actually change over the clip (computed once when the clip is built).
    flag_source : str
        ``"bits"`` when :attr:`component_flags` are authored animation bits (MD5), else
        ``"channels"`` (BVH) or ``"tracks"`` (glTF, synthetic clips).
    morph : tuple of oslecs.morph.MorphTrack
        Morph target weights the clip animates (glTF ``weights`` channels); empty: none.
    frame_count : int
        Number of distinct key times over all tracks (a BVH/MD5 clip: its frames).
    """

    name: str
    duration: float
    num_joints: int
    track_key_start: np.ndarray
    track_key_count: np.ndarray
    track_interp: np.ndarray
    track_value_start: np.ndarray
    times: np.ndarray
    values: np.ndarray
    component_flags: np.ndarray
    moving_flags: np.ndarray
    frame_count: int = 0
    flag_source: str = "tracks"
    morph: tuple = ()

    @classmethod
    def from_tracks(cls, name: str, num_joints: int, tracks: Mapping, *, duration: float | None = None,
                    component_flags=None, frame_count: int | None = None, flag_source: str = "tracks") -> "Clip":
        """Build a clip from authoring tracks.

        Parameters
        ----------
        tracks : mapping ``(joint, channel) -> (times, values, interpolation)``
            ``times`` (K,) seconds, strictly increasing, finite; ``values`` (K, w) or, for
            ``"CUBICSPLINE"``, (3K, w) as in glTF (in-tangent, value, out-tangent per key), where
            w is 3 (translation, scale) or 4 (rotation, xyzw); interpolation is one of
            ``"STEP"``, ``"LINEAR"``, ``"CUBICSPLINE"``.
        duration : float, optional
            Defaults to the last key time over all tracks (0 for a clip without keys).
        component_flags : (J,) int, optional
            Defaults to every component of every animated channel.

        Raises ValueError naming the track when a track is malformed.
        """
        start = np.full((num_joints, 3), -1, np.int32)
        count = np.zeros((num_joints, 3), np.int32)
        interp = np.full((num_joints, 3), LINEAR, np.int8)
        vstart = np.full((num_joints, 3), -1, np.int32)
        flags = np.zeros(num_joints, np.uint16)
        moving = np.zeros(num_joints, np.uint16)
        all_times, all_values = [], []
        shared_times = {}  # float32 bytes of a track's key times -> their start in the bank
        nkeys = nrows = 0
        last = 0.0
        for (joint, channel), (times, values, how) in sorted(tracks.items()):
            label = f"clip {name!r}, joint {joint}, {CHANNEL_NAMES[channel]}"
            if not 0 <= joint < num_joints:
                raise ValueError(f"{label}: joint index {joint} is outside the skeleton (0..{num_joints - 1})")
            code = INTERPOLATIONS.get(how) if isinstance(how, str) else how
            if code not in (STEP, LINEAR, CUBICSPLINE):
                raise ValueError(f"{label}: unknown interpolation {how!r}")
            times = np.asarray(times, dtype=np.float64).reshape(-1)
            width = CHANNEL_WIDTH[channel]
            values = np.asarray(values, dtype=np.float64)
            per_key = 3 if code == CUBICSPLINE else 1
            if values.ndim != 2 or values.shape != (per_key * len(times), width):
                raise ValueError(
                    f"{label}: expected values of shape ({per_key * len(times)}, {width}) for "
                    f"{len(times)} keys, got {values.shape}"
                )
            if not np.all(np.isfinite(times)) or not np.all(np.isfinite(values)):
                raise ValueError(f"{label}: key times or values are not finite (NaN or infinity)")
            if len(times) > 1 and np.any(np.diff(times) <= 0):
                k = int(np.flatnonzero(np.diff(times) <= 0)[0])
                raise ValueError(f"{label}: key times must increase, key {k + 1} ({times[k + 1]}) "
                                 f"follows {times[k]}")
            if len(times) == 0:
                continue
            if channel == ROTATION:
                if code == CUBICSPLINE:
                    vals = values
                else:
                    norms = np.linalg.norm(values, axis=1, keepdims=True)
                    vals = np.where(norms > 0, values / np.where(norms > 0, norms, 1), [0, 0, 0, 1])
            else:
                vals = np.concatenate([values, np.zeros((len(values), 1))], axis=1)
            key = np.asarray(times, np.float32).tobytes()  # tracks with the same key times share them
            if key not in shared_times:
                shared_times[key] = nkeys
                all_times.append(times)
                nkeys += len(times)
            start[joint, channel] = shared_times[key]
            count[joint, channel] = len(times)
            interp[joint, channel] = code
            vstart[joint, channel] = nrows
            flags[joint] |= COMPONENT_BITS[channel]
            moving[joint] |= _moving_bits(vals, channel, code)
            all_values.append(vals)
            nrows += len(vals)
            last = max(last, float(times[-1]))
        times_flat = np.concatenate(all_times) if all_times else np.zeros(0)
        if duration is None:
            duration = last
        if component_flags is not None:
            flags = np.asarray(component_flags, dtype=np.uint16).reshape(num_joints)
        if frame_count is None:
            frame_count = len(np.unique(times_flat))
        return cls(
            name=str(name),
            duration=float(duration),
            num_joints=int(num_joints),
            track_key_start=_frozen(start, np.int32),
            track_key_count=_frozen(count, np.int32),
            track_interp=_frozen(interp, np.int8),
            track_value_start=_frozen(vstart, np.int32),
            times=_frozen(times_flat, np.float32),
            values=_frozen(np.concatenate(all_values) if all_values else np.zeros((0, 4)), np.float32),
            component_flags=_frozen(flags, np.uint16),
            moving_flags=_frozen(moving, np.uint16),
            frame_count=int(frame_count),
            flag_source=str(flag_source),
        )

    def track(self, joint: int, channel: int):
        """``(times, values, interp)`` of one track, or None if that channel is not animated."""
        k = int(self.track_key_start[joint, channel])
        if k < 0:
            return None
        n = int(self.track_key_count[joint, channel])
        v = int(self.track_value_start[joint, channel])
        code = int(self.track_interp[joint, channel])
        rows = n * (3 if code == CUBICSPLINE else 1)
        width = CHANNEL_WIDTH[channel]
        return self.times[k:k + n], self.values[v:v + rows, :width], code

    @property
    def animated_joints(self) -> np.ndarray:
        """Indices of the joints the clip has any track for."""
        return np.flatnonzero(self.component_flags)


@dataclass(frozen=True, eq=False)
class Texture:
    """An image as stored in the source: encoded bytes (PNG, JPEG, ...) and/or a file path."""

    name: str
    mime_type: str = ""
    data: bytes | None = None
    path: str | None = None


@dataclass(frozen=True, eq=False)
class Material:
    """Surface appearance of a primitive (base colour factor times an optional texture)."""

    name: str
    base_color: tuple = (1.0, 1.0, 1.0, 1.0)
    texture: Texture | None = None
    double_sided: bool = False
    tinted: bool = True  # per-character tints multiply this material's colour (False: skin, hair, ...)


@dataclass(frozen=True, eq=False)
class Primitive:
    """One drawable part of a mesh: a vertex range of :class:`SkinnedMesh` and its triangles.

    Attributes
    ----------
    name : str
        e.g. ``"<mesh name>/<primitive index>"`` (glTF) or the MD5 shader.
    vertex_start, vertex_count : int
        The primitive's vertices are ``mesh.positions[vertex_start:vertex_start + vertex_count]``.
    triangles : (T, 3) int32
        Vertex indices relative to ``vertex_start``.
    material : Material or None
    """

    name: str
    vertex_start: int
    vertex_count: int
    triangles: np.ndarray
    material: Material | None = None

    def __post_init__(self):
        tri = np.asarray(self.triangles, dtype=np.int64).reshape(-1, 3)
        if tri.size and (tri.min() < 0 or tri.max() >= self.vertex_count):
            raise ValueError(
                f"primitive {self.name!r}: triangle index {int(tri.max())} is outside its "
                f"{self.vertex_count} vertices"
            )
        object.__setattr__(self, "triangles", _frozen(tri, np.int32))


@dataclass(frozen=True, eq=False)
class SkinnedMesh:
    """Every primitive of a model, concatenated, skinned through one matrix palette.

    A palette entry ``p`` is a skeleton joint and an inverse bind matrix; a vertex is posed as
    ``sum_k w[v, k] * world[palette_joints[j]] @ palette_inverse_bind[j] @ v`` with
    ``j = influence_joints[v, k]``. Rigid parts (a glTF mesh on a plain node, the procedural
    bone mesh) are palette entries with weight 1, so one kernel poses everything.

    Attributes
    ----------
    positions : (V, 3) float32
        Bind-pose positions (the space the inverse bind matrices map from).
    normals : (V, 3) float32
        Unit normals (computed from the triangles when the source has none).
    uvs : (V, 2) float32 or None
    colors : (V, 4) float32 or None
    influence_joints : (V, K) int32
        Palette indices; K is the largest influence count of any vertex, padded with weight 0.
    influence_weights : (V, K) float32
        Each row sums to 1.
    palette_joints : (P,) int32
    palette_inverse_bind : (P, 4, 4) float32
    primitives : tuple of Primitive
    morphs : oslecs.morph.MorphTargets or None
        Morph targets (blend shapes) applied before skinning; None: none.
    """

    positions: np.ndarray
    normals: np.ndarray
    influence_joints: np.ndarray
    influence_weights: np.ndarray
    palette_joints: np.ndarray
    palette_inverse_bind: np.ndarray
    primitives: tuple = ()
    uvs: np.ndarray | None = None
    colors: np.ndarray | None = None
    morphs: object = None

    def __post_init__(self):
        v = np.asarray(self.positions).reshape(-1, 3).shape[0]
        if self.morphs is not None and self.morphs.vertices.size and int(self.morphs.vertices.max()) >= v:
            raise ValueError(f"mesh: a morph target moves vertex {int(self.morphs.vertices.max())} of {v}")
        object.__setattr__(self, "positions", _frozen(np.asarray(self.positions).reshape(v, 3), np.float32))
        object.__setattr__(self, "normals", _frozen(np.asarray(self.normals).reshape(v, 3), np.float32))
        ij = np.asarray(self.influence_joints, dtype=np.int64)
        iw = np.asarray(self.influence_weights, dtype=np.float64)
        if ij.ndim != 2 or ij.shape[0] != v or iw.shape != ij.shape:
            raise ValueError(f"mesh: influences must be (V, K) arrays for {v} vertices, got {ij.shape} and {iw.shape}")
        if v and ij.shape[1] == 0:
            raise ValueError(f"mesh: {v} vertices but no influences; rigid parts need one influence of weight 1")
        p = np.asarray(self.palette_joints).reshape(-1).shape[0]
        if ij.size and (ij.min() < 0 or ij.max() >= p):
            raise ValueError(f"mesh: influence index {int(ij.max())} is outside the palette of {p} entries")
        sums = iw.sum(axis=1, keepdims=True) if iw.size else np.ones((v, 1))
        iw = np.where(sums > 0, iw / np.where(sums > 0, sums, 1), 0.0)
        object.__setattr__(self, "influence_joints", _frozen(ij, np.int32))
        object.__setattr__(self, "influence_weights", _frozen(iw, np.float32))
        object.__setattr__(self, "palette_joints", _frozen(np.asarray(self.palette_joints).reshape(p), np.int32))
        object.__setattr__(self, "palette_inverse_bind",
                           _frozen(np.asarray(self.palette_inverse_bind).reshape(p, 4, 4), np.float32))
        if self.uvs is not None:
            object.__setattr__(self, "uvs", _frozen(np.asarray(self.uvs).reshape(v, 2), np.float32))
        if self.colors is not None:
            object.__setattr__(self, "colors", _frozen(np.asarray(self.colors).reshape(v, 4), np.float32))
        object.__setattr__(self, "primitives", tuple(self.primitives))

    @property
    def num_vertices(self) -> int:
        return self.positions.shape[0]

    @property
    def num_triangles(self) -> int:
        return sum(len(p.triangles) for p in self.primitives)

    @property
    def max_influences(self) -> int:
        return self.influence_joints.shape[1]


@dataclass(frozen=True, eq=False)
class Model:
    """Skeleton + skinned mesh + clips, as one file (or file pair) describes them.

    Attributes
    ----------
    name : str
    skeleton : Skeleton
    mesh : SkinnedMesh
    clips : mapping of str to Clip (read-only, in file order)
    units : str
        The source's length unit as written (``"m"`` for glTF, ``"file units"`` otherwise).
    up_axis : str
        ``"+Y"``, ``"+Z"``, ... as the source defines or customarily uses; never converted.
    source : str
        Path the model was loaded from.
    metadata : mapping
        Format-specific extras (frame time of a BVH, the md5 command line, ...).
    levels : tuple of oslecs.lod.MeshLevel
        Simplified meshes, finest first, for distant characters (:func:`oslecs.lod.with_mesh_levels`);
        empty: the full mesh only.
    skinning : str
        ``"linear"`` (linear blend skinning) or ``"dual_quaternion"`` (:mod:`systems.dq_skinning`;
        :func:`with_skinning`).
    """

    name: str
    skeleton: Skeleton
    mesh: SkinnedMesh
    clips: Mapping = field(default_factory=dict)
    units: str = "file units"
    up_axis: str = "+Y"
    source: str = ""
    metadata: Mapping = field(default_factory=dict)
    levels: tuple = ()
    skinning: str = "linear"

    def __post_init__(self):
        clips = dict(self.clips)
        for name, clip in clips.items():
            if clip.num_joints != self.skeleton.num_joints:
                raise ValueError(f"clip {name!r} has {clip.num_joints} joints, the skeleton {self.skeleton.num_joints}")
        pj = self.mesh.palette_joints
        if pj.size and (pj.min() < 0 or pj.max() >= self.skeleton.num_joints):
            raise ValueError(f"mesh palette names joint {int(pj.max())}, outside the skeleton")
        object.__setattr__(self, "clips", MappingProxyType(clips))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        object.__setattr__(self, "levels", tuple(self.levels))
        if self.skinning not in SKINNING_METHODS:
            raise ValueError(f"model {self.name!r}: skinning {self.skinning!r} is not one of "
                             f"{', '.join(map(repr, SKINNING_METHODS))}")
        for level in self.levels:
            if level.mesh.palette_joints.shape != pj.shape or np.any(level.mesh.palette_joints != pj):
                raise ValueError(f"model {self.name!r}: a mesh level's palette is not the mesh's")

    def clip(self, name: str) -> Clip:
        """The clip called ``name``; the error lists the clips there are."""
        try:
            return self.clips[name]
        except KeyError:
            raise KeyError(f"model {self.name!r} has no clip {name!r}; its clips: "
                           f"{', '.join(self.clips) or '(none)'}") from None

    def __repr__(self):
        return (f"Model({self.name!r}, joints={self.skeleton.num_joints}, vertices={self.mesh.num_vertices}, "
                f"clips={list(self.clips)})")


#: The skin stage's methods (Model.skinning).
SKINNING_METHODS = ("linear", "dual_quaternion")


def with_skinning(model: Model, method: str) -> Model:
    """``model`` skinned by ``method``: ``"linear"`` or ``"dual_quaternion"`` (which keeps the volume
    of twisted joints; :mod:`systems.dq_skinning`)."""
    if not isinstance(model, Model):
        raise ApiError(f"with_skinning: expected an oslecs Model, got {type(model).__name__}")
    if method not in SKINNING_METHODS:
        raise ApiError(f"skinning: expected one of {', '.join(map(repr, SKINNING_METHODS))}, got {method!r}")
    return dataclasses.replace(model, skinning=method)


def with_clip(model: Model, clip: Clip) -> Model:
    """``model`` with ``clip`` added (replacing a clip of the same name)."""
    if not isinstance(model, Model) or not isinstance(clip, Clip):
        raise ApiError("with_clip: expected an oslecs Model and a Clip")
    if clip.num_joints != model.skeleton.num_joints:
        raise ApiError(f"with_clip: clip {clip.name!r} has {clip.num_joints} joints, model {model.name!r} "
                       f"{model.skeleton.num_joints}")
    clips = dict(model.clips)
    clips[clip.name] = clip
    return dataclasses.replace(model, clips=clips)
