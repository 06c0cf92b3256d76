"""Joint masks: a weight per joint that limits which joints an animation layer drives."""

from __future__ import annotations

from typing import Iterable

import numpy as np

from .errors import ApiError
from .model import COMPONENT_BITS, Clip, Skeleton


class JointMask:
    """Per-joint weights in [0, 1] for one skeleton, used by :meth:`World.set_layer` (``mask=``).

    What a mask weight means depends on the layer's blend mode (see :mod:`systems.blending`):
    in a ``"blend"`` layer it scales the layer's weight in the normalised blend of that joint
    (0.5: the layer counts half as much there); in an ``"override"`` layer it is how much of the
    joint the layer takes over (0.5: half-way between what lies below and the layer's pose); in an
    ``"additive"`` layer it scales the delta (0.5: half of the clip's offset from its reference).

    Build masks with :meth:`joints`, :meth:`subtree` or :meth:`from_clip`, and combine them:
    ``a | b`` (maximum), ``a & b`` (minimum), ``~a`` (1 - w), ``a * 0.5`` (scaled).

    >>> arm = JointMask.subtree(skeleton, "RightShoulder")                  # doctest: +SKIP
    >>> upper = JointMask.subtree(skeleton, "Spine") & ~JointMask.subtree(skeleton, "LeftShoulder")
    """

    def __init__(self, skeleton: Skeleton, weights, name: str = "mask"):
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape != (skeleton.num_joints,):
            raise ApiError(f"mask {name!r}: expected {skeleton.num_joints} joint weights, got {w.shape[0]}")
        if not np.all(np.isfinite(w)) or w.min(initial=0) < 0 or w.max(initial=0) > 1:
            raise ApiError(f"mask {name!r}: joint weights must be finite numbers in [0, 1]")
        self.skeleton = skeleton
        self.name = name
        self.weights = w.astype(np.float32)
        self.weights.setflags(write=False)

    def key(self):
        """Hashable identity of the weights (equal masks share one row of the mask bank)."""
        return (self.skeleton.num_joints, self.weights.tobytes())

    @classmethod
    def joints(cls, skeleton: Skeleton, names: Iterable[str | int], weight: float = 1.0,
               name: str | None = None) -> "JointMask":
        """``weight`` on the listed joints (names or indices), 0 elsewhere."""
        w = np.zeros(skeleton.num_joints)
        for n in names:
            w[skeleton.joint(n, 'mask')] = weight
        return cls(skeleton, w, name or "joints")

    @classmethod
    def subtree(cls, skeleton: Skeleton, root: str | int, weight: float = 1.0, include_root: bool = True,
                name: str | None = None) -> "JointMask":
        """``weight`` on ``root`` (unless ``include_root`` is False) and everything below it."""
        j = skeleton.joint(root, 'mask')
        w = np.zeros(skeleton.num_joints)
        w[skeleton.descendants(j)] = weight
        if include_root:
            w[j] = weight
        return cls(skeleton, w, name or f"subtree({skeleton.names[j]})")

    @classmethod
    def from_clip(cls, skeleton: Skeleton, clip: Clip, channels: Iterable[str] = ("translation", "rotation", "scale"),
                  name: str | None = None) -> "JointMask":
        """1 on the joints ``clip`` animates, 0 elsewhere.

        For an MD5 clip these are the joints whose animation bits are set (the file's own
        flags); for other formats, the joints whose keys actually change over the clip
        (:attr:`Clip.moving_flags`, computed once at load), so a glTF wave that stores every
        joint but only moves an arm masks the arm. ``channels`` limits which channels count.
        """
        if clip.num_joints != skeleton.num_joints:
            raise ApiError(f"mask from clip {clip.name!r}: it has {clip.num_joints} joints, the skeleton "
                           f"{skeleton.num_joints}")
        index = {"translation": 0, "rotation": 1, "scale": 2}
        bits = 0
        for c in channels:
            if c not in index:
                raise ApiError(f"mask from clip: unknown channel {c!r}; expected translation, rotation or scale")
            bits |= COMPONENT_BITS[index[c]]
        flags = clip.component_flags if clip.flag_source == "bits" else clip.moving_flags
        return cls(skeleton, (flags & bits) != 0, name or f"clip({clip.name})")

    def _other(self, other) -> np.ndarray:
        if not isinstance(other, JointMask) or other.skeleton.num_joints != self.skeleton.num_joints:
            raise ApiError("masks can only be combined with masks of the same skeleton")
        return other.weights

    def __or__(self, other):
        return JointMask(self.skeleton, np.maximum(self.weights, self._other(other)), f"({self.name} | {other.name})")

    def __and__(self, other):
        return JointMask(self.skeleton, np.minimum(self.weights, self._other(other)), f"({self.name} & {other.name})")

    def __invert__(self):
        return JointMask(self.skeleton, 1.0 - self.weights, f"~{self.name}")

    def __mul__(self, factor: float):
        return JointMask(self.skeleton, np.clip(self.weights * float(factor), 0, 1), f"{self.name} * {factor}")

    __rmul__ = __mul__

    def __repr__(self):
        return f"JointMask({self.name!r}, {int((self.weights > 0).sum())} of {len(self.weights)} joints)"
