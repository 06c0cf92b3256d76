"""Crowd layouts and headings: where each character of a group stands and which way it faces."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .random import uniform01

UP_ROTATIONS = {  # rotation taking the file's up axis to +Y
    "+Y": np.eye(3),
    "-Y": np.diag([1.0, -1.0, -1.0]),
    "+Z": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
    "-Z": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]),
    "+X": np.array([[0, 1.0, 0], [-1.0, 0, 0], [0, 0, 1.0]]),
    "-X": np.array([[0, -1.0, 0], [1.0, 0, 0], [0, 0, 1.0]]),
}


@dataclass(frozen=True)
class Placement:
    """A validated ``placement`` table (see scene_schema.PLACEMENT for each field's meaning)."""

    kind: str = "grid"
    origin: list = (0.0, 0.0, 0.0)
    spacing: float = 1.5
    columns: int | None = None
    size: list | None = None
    radius: float | None = None
    min_spacing: float = 0.0
    start: list | None = None
    end: list | None = None
    points: list | None = None
    positions: list | None = None

    def capacity(self) -> int | None:
        """How many characters this layout can place (None: any number)."""
        return len(self.positions) if self.kind == "list" and self.positions is not None else None


@dataclass(frozen=True)
class Facing:
    """A validated ``facing`` value: ``fixed`` (angle in degrees), ``random``, ``along`` or ``toward`` a point."""

    kind: str
    angle: float = 0.0
    point: list | None = None

    def __str__(self) -> str:  # the value as a scene file spells it
        if self.kind == "fixed":
            return f"{self.angle:g}"
        return f"{{toward = {list(self.point)}}}" if self.kind == "toward" else f'"{self.kind}"'


def positions(spec: Placement, count: int, seed: int, keys: np.ndarray) -> np.ndarray:
    """``(count, 3)`` ground positions for a validated placement table (see scene_schema.PLACEMENT)."""
    kind = spec.kind
    origin = np.asarray(spec.origin, dtype=np.float64)
    if count == 0:
        return np.zeros((0, 3))
    if kind == "grid":
        cols = spec.columns or max(1, math.ceil(math.sqrt(count)))
        rows = math.ceil(count / cols)
        k = np.arange(count)
        x = (k % cols - (cols - 1) / 2) * spec.spacing
        z = (k // cols - (rows - 1) / 2) * spec.spacing
        return origin + np.stack([x, np.zeros(count), z], axis=1)
    if kind in ("random", "disc"):
        return origin + _scatter(spec, count, seed, keys)
    if kind == "line":
        a, b = np.asarray(spec.start), np.asarray(spec.end)
        s = np.linspace(0, 1, count) if count > 1 else np.array([0.5])
        return a + s[:, None] * (b - a)
    if kind == "path":
        return _along_path(np.asarray(spec.points, dtype=np.float64), count)[0]
    pos = np.asarray(spec.positions, dtype=np.float64)
    if len(pos) < count:
        raise ValueError(f"placement: {len(pos)} positions listed for {count} characters")
    return pos[:count]


def _scatter(spec, count, seed, keys):
    """Uniform in a rectangle or disc, rejecting points nearer than ``min_spacing``: each character
    takes the first of its 64 seeded candidates far enough from those placed before it (the last
    candidate when none is: dense crowds still place everyone). The candidates are drawn for all
    characters at once; the check runs over the 64 of one character at a time."""
    tries = 64
    u = np.stack([uniform01(seed, f"placement.{a}.u", keys) for a in range(tries)])  # (tries, count)
    v = np.stack([uniform01(seed, f"placement.{a}.v", keys) for a in range(tries)])
    cand = np.zeros((tries, count, 3))
    if spec.kind == "random":
        w, d = spec.size
        cand[:, :, 0] = (u - 0.5) * w
        cand[:, :, 2] = (v - 0.5) * d
    else:
        r = [spec.radius * math.sqrt(x) for x in u.ravel()]
        a = [2 * math.pi * x for x in v.ravel()]
        cand[:, :, 0] = np.reshape([ri * math.cos(ai) for ri, ai in zip(r, a)], u.shape)
        cand[:, :, 2] = np.reshape([ri * math.sin(ai) for ri, ai in zip(r, a)], u.shape)
    min_d = spec.min_spacing
    if min_d <= 0 or count == 0:
        return cand[0]
    out = np.zeros((count, 3))
    out[0] = cand[0, 0]
    x, z = out[:, 0], out[:, 2]  # (y is 0: the distance on the ground is the distance)
    for k in range(1, count):
        if np.sqrt(np.min((x[:k] - cand[0, k, 0]) ** 2 + (z[:k] - cand[0, k, 2]) ** 2)) >= min_d:
            out[k] = cand[0, k]  # the usual case: the first candidate fits
            continue
        dx = x[None, :k] - cand[1:, k, 0, None]
        dz = z[None, :k] - cand[1:, k, 2, None]
        ok = np.flatnonzero(np.sqrt(np.min(dx * dx + dz * dz, axis=1)) >= min_d)
        out[k] = cand[ok[0] + 1 if len(ok) else tries - 1, k]
    return out


def _along_path(points, count):
    seg = np.diff(points, axis=0)
    length = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    s = np.linspace(0, cum[-1], count) if count > 1 else np.array([cum[-1] / 2])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    f = np.where(length[k] > 0, (s - cum[k]) / np.where(length[k] > 0, length[k], 1), 0)
    pos = points[k] + f[:, None] * seg[k]
    return pos, seg[k]


def headings(spec: Facing, placement: Placement, pos: np.ndarray, seed: int, keys: np.ndarray) -> np.ndarray:
    """Heading angles (radians about +Y, 0 faces +Z) for each character."""
    n = len(pos)
    kind = spec.kind
    if kind == "fixed":
        return np.full(n, math.radians(spec.angle))
    if kind == "random":
        return 2 * math.pi * uniform01(seed, "facing", keys)
    if kind == "toward":
        d = np.asarray(spec.point) - pos
        return np.arctan2(d[:, 0], d[:, 2])
    # along: the direction of the line or path, else +Z
    if placement.kind == "line":
        d = np.asarray(placement.end) - np.asarray(placement.start)
        return np.full(n, math.atan2(d[0], d[2]))
    if placement.kind == "path":
        _, d = _along_path(np.asarray(placement.points, dtype=np.float64), n)
        return np.arctan2(d[:, 0], d[:, 2])
    return np.zeros(n)


def placement_matrices(pos: np.ndarray, heading: np.ndarray, scale: float, up: str) -> np.ndarray:
    """``(n, 4, 4)`` model-to-world transforms: ``T(pos) @ R_y(heading) @ S(scale) @ R_up``."""
    n = len(pos)
    c, s = np.cos(heading), np.sin(heading)
    ry = np.zeros((n, 3, 3))
    ry[:, 0, 0] = c
    ry[:, 0, 2] = s
    ry[:, 1, 1] = 1.0
    ry[:, 2, 0] = -s
    ry[:, 2, 2] = c
    m = np.zeros((n, 4, 4))
    m[:, :3, :3] = ry @ (scale * UP_ROTATIONS[up])
    m[:, :3, 3] = pos
    m[:, 3, 3] = 1.0
    return m
