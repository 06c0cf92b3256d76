"""Seeded, counter-based distributions for per-character effect parameters.

A draw is a pure function of ``(seed, stream, key, component)``: a splitmix64-style hash of the
four integers mapped to a uniform number in ``[0, 1)``. No generator state is carried, so

- the same seed and keys give bit-identical values, on any machine and in any order;
- a character's value depends on its own key only: adding characters (new keys) does not change
  anyone else's draw;
- different streams (the effect kind and parameter name, e.g. ``"sway.amplitude"``) are
  independent, so two parameters of one effect are not correlated.

>>> from oslecs.random import Normal, Uniform
>>> Uniform(0.5, 1.5).draw(seed=7, stream="lean.angle", keys=np.arange(4)).shape
(4,)
>>> a = Normal(0.0, 1.0, clip=(-2, 2)).draw(7, "x", np.arange(1000))
>>> bool(a.min() >= -2 and a.max() <= 2)
True
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .errors import ApiError

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on a uint64 array (wrapping arithmetic)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def stream_id(stream: str) -> int:
    """A stable 64-bit id of a stream name (not Python's per-process ``hash``)."""
    b = str(stream).encode("utf-8")
    return (zlib.crc32(b) << 32) | zlib.adler32(b)


def _as_u64(values) -> np.ndarray:
    a = np.asarray(values)
    if a.dtype.kind not in "iu":
        raise ApiError(f"random: keys and seeds must be integers, got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.int64).view(np.uint64) if a.dtype.kind == "i" else a.astype(np.uint64)


def derive_seed(*parts) -> int:
    """A seed in 0 .. 2**31 - 1 made from ``parts`` (a group's seed from the scene seed and its index)."""
    return zlib.crc32(repr(parts).encode()) & 0x7FFFFFFF


def _seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ApiError(f"seed: expected an integer, got {seed!r}")
    return int(seed)


def uniform01(seed: int, stream: str, keys: ArrayLike, component: int = 0) -> np.ndarray:
    """``(len(keys),) float64`` uniform numbers in ``[0, 1)``, one per key (53 random bits each)."""
    keys = _as_u64(np.asarray(keys).reshape(-1))
    with np.errstate(over="ignore"):
        h = _mix(_as_u64(np.array([_seed(seed)])) * _GOLDEN + np.uint64(stream_id(stream)))
        h = _mix(h ^ (keys * _M2 + _GOLDEN))
        h = _mix(h ^ (np.uint64(component + 1) * _M1))
    return (h >> _S11).astype(np.float64) * (1.0 / 9007199254740992.0)


class Distribution:
    """Base class: ``draw(seed, stream, keys) -> (len(keys),) float64``."""

    def draw(self, seed: int, stream: str, keys) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


def _number(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ApiError(f"{what}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ApiError(f"{what}: expected a finite number, got {v}")
    return v


@dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on ``[low, high)``."""

    low: float
    high: float

    def __post_init__(self):
        object.__setattr__(self, "low", _number(self.low, "Uniform.low"))
        object.__setattr__(self, "high", _number(self.high, "Uniform.high"))
        if self.high < self.low:
            raise ApiError(f"Uniform: high ({self.high}) must not be below low ({self.low})")

    def draw(self, seed, stream, keys):
        return self.low + (self.high - self.low) * uniform01(seed, stream, keys)


@dataclass(frozen=True)
class Normal(Distribution):
    """Normal with ``mean`` and ``std`` (Box-Muller from two hashed uniforms of the same key).

    ``clip=(lo, hi)`` clamps the draws into ``[lo, hi]`` (values outside become the bound, so the
    bounds carry the tail mass; resampling would break the one-key-one-value rule cheaply kept here).
    """

    mean: float
    std: float
    clip: tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "mean", _number(self.mean, "Normal.mean"))
        object.__setattr__(self, "std", _number(self.std, "Normal.std"))
        if self.std < 0:
            raise ApiError(f"Normal: std must not be negative, got {self.std}")
        if self.clip is not None:
            try:
                lo, hi = self.clip
            except (TypeError, ValueError):
                raise ApiError(f"Normal.clip: expected (low, high), got {self.clip!r}") from None
            lo, hi = _number(lo, "Normal.clip low"), _number(hi, "Normal.clip high")
            if hi < lo:
                raise ApiError(f"Normal.clip: high ({hi}) must not be below low ({lo})")
            object.__setattr__(self, "clip", (lo, hi))

    def draw(self, seed, stream, keys):
        u1 = uniform01(seed, stream, keys, 0)
        u2 = uniform01(seed, stream, keys, 1)
        z = np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)  # 1 - u1 is in (0, 1]
        out = self.mean + self.std * z
        if self.clip is not None:
            out = np.clip(out, self.clip[0], self.clip[1])
        return out


@dataclass(frozen=True)
class Choice(Distribution):
    """One of ``values``, with probabilities proportional to ``weights`` (equal by default)."""

    values: tuple
    weights: tuple | None = None

    def __post_init__(self):
        vals = tuple(_number(v, "Choice.values") for v in np.asarray(self.values, dtype=object).reshape(-1))
        if not vals:
            raise ApiError("Choice: needs at least one value")
        object.__setattr__(self, "values", vals)
        if self.weights is not None:
            w = tuple(_number(v, "Choice.weights") for v in np.asarray(self.weights, dtype=object).reshape(-1))
            if len(w) != len(vals) or min(w) < 0 or sum(w) <= 0:
                raise ApiError(f"Choice: weights must be {len(vals)} non-negative numbers with a positive sum, "
                               f"got {self.weights!r}")
            object.__setattr__(self, "weights", w)

    def draw(self, seed, stream, keys):
        w = np.ones(len(self.values)) if self.weights is None else np.asarray(self.weights)
        edges = np.cumsum(w) / np.sum(w)
        idx = np.searchsorted(edges, uniform01(seed, stream, keys), side="right")
        return np.asarray(self.values)[np.minimum(idx, len(self.values) - 1)]


@dataclass(frozen=True)
class Constant(Distribution):
    """The same value ``v`` for every character."""

    v: float

    def __post_init__(self):
        object.__setattr__(self, "v", _number(self.v, "Constant.v"))

    def draw(self, seed, stream, keys):
        return np.full(np.asarray(keys).reshape(-1).shape[0], self.v)


@dataclass(frozen=True)
class Pick:
    """One of ``items`` of any kind (clip names, colours) per character, with probabilities
    proportional to ``weights`` (equal by default): a :class:`Choice` of their indices."""

    items: tuple
    weights: tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "items", tuple(self.items))
        index = Choice(tuple(range(len(self.items))), weights=self.weights)  # checks both
        object.__setattr__(self, "weights", index.weights)

    def draw(self, seed: int, stream: str, keys: ArrayLike) -> list:
        """The item of each key (a list, in key order)."""
        idx = Choice(tuple(range(len(self.items))), weights=self.weights).draw(seed, stream, keys)
        return [self.items[int(k)] for k in idx]


def draw_value(value, seed: int, stream: str, keys: ArrayLike, size: int = 1) -> np.ndarray:
    """Per-character values ``(m, size) float64`` of a parameter given as any accepted form.

    ``value`` is a number; a :class:`Distribution`; for ``size == 1`` an ``(m,)`` array; for
    ``size > 1`` a ``(size,)`` vector (the same for everyone; this reading wins when m == size),
    an ``(m, size)`` array, or a sequence of ``size`` numbers or distributions (one per
    component). Component ``c`` of a vector parameter draws from stream ``f"{stream}[{c}]"``.
    Raises ApiError on a wrong shape or a non-finite value.
    """
    keys = np.asarray(keys).reshape(-1)
    m = keys.shape[0]
    if isinstance(value, Distribution):
        cols = [value.draw(seed, stream if size == 1 else f"{stream}[{c}]", keys) for c in range(size)]
        out = np.stack(cols, axis=1) if m else np.zeros((0, size))
    elif (size > 1 and isinstance(value, (list, tuple)) and len(value) == size
          and any(isinstance(v, Distribution) for v in value)):
        out = np.stack([draw_value(v, seed, f"{stream}[{c}]", keys, 1)[:, 0] for c, v in enumerate(value)], axis=1)
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ApiError(f"{stream}: expected a number, an array or an oslecs.random distribution, "
                           f"got {value!r}") from None
        if arr.ndim == 0:
            out = np.full((m, size), float(arr))
        elif size > 1 and arr.shape == (size,):
            out = np.broadcast_to(arr, (m, size)).copy()
        elif size == 1 and arr.shape == (m,):
            out = arr.reshape(m, 1)
        elif arr.shape == (m, size):
            out = arr.copy()
        else:
            want = f"({m},)" if size == 1 else f"({size},) or ({m}, {size})"
            raise ApiError(f"{stream}: expected a number or an array of shape {want} for {m} characters, "
                           f"got shape {arr.shape}")
    out = np.asarray(out, dtype=np.float64).reshape(m, size)
    if not np.all(np.isfinite(out)):
        raise ApiError(f"{stream}: values must be finite numbers")
    return out
