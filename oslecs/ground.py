"""The ground characters stand on: flat at y = 0, or a height field.

A :class:`HeightField` is a grid of heights ``heights (nz, nx)`` (metres, world up +y): row ``i``
lies at ``z = origin[1] + i * spacing``, column ``k`` at ``x = origin[0] + k * spacing``. Between
samples the height is bilinear; outside the grid it is the nearest edge's (the field extends
flat). :meth:`oslecs.World.set_ground` makes it the world's ground: agents stand on it, and
characters whose feet are planted (:meth:`oslecs.World.plant_feet`) put their feet on it.

The kernels take a field as plain arrays, :meth:`HeightField.arrays`; the flat ground is a
one-sample field of height 0 (:data:`FLAT`), so every kernel has one code path.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from .errors import ApiError
from .limits import MAX_MAGNITUDE

__all__ = ["HeightField", "height_at", "normal_at"]

#: Grids larger than this many samples are refused (a 4k x 4k field is 128 MiB of float64).
MAX_SAMPLES = 16_000_000


class HeightField:
    """Heights on a regular grid (see the module doc).

    Parameters
    ----------
    heights : (nz, nx) array of finite numbers, nz, nx >= 2, metres
    origin : (x, z) of sample [0, 0], metres
    spacing : distance between neighbouring samples, metres (> 0)
    """

    def __init__(self, heights: ArrayLike, *, origin: ArrayLike = (0.0, 0.0), spacing: float = 1.0):
        try:
            h = np.asarray(heights, np.float64)
        except (TypeError, ValueError):
            raise ApiError("heights: expected a 2-D grid of numbers (rows along z, columns along x)") from None
        if h.ndim != 2 or min(h.shape) < 2:
            raise ApiError(f"heights: expected a 2-D grid of at least 2 x 2 numbers (rows along z, columns "
                           f"along x), got shape {h.shape}")
        if h.size > MAX_SAMPLES:
            raise ApiError(f"heights: {h.shape[0]} x {h.shape[1]} samples is more than the {MAX_SAMPLES:,} allowed")
        bad = np.argwhere(~np.isfinite(h) | (np.abs(np.nan_to_num(h)) > MAX_MAGNITUDE))
        if len(bad):
            raise ApiError(f"heights: row {int(bad[0][0])}, column {int(bad[0][1])} is {h[tuple(bad[0])]}; "
                           f"every height must be a finite number of magnitude at most {MAX_MAGNITUDE:g}")
        o = np.asarray(origin, np.float64).reshape(-1)
        if o.shape != (2,) or not np.all(np.isfinite(o)):
            raise ApiError(f"origin: expected [x, z], two finite numbers, got {origin!r}")
        try:
            s = float(spacing)
        except (TypeError, ValueError):
            s = math.nan
        if not (math.isfinite(s) and s > 0):
            raise ApiError(f"spacing: expected a positive distance in metres, got {spacing!r}")
        self.heights = np.ascontiguousarray(h)
        self.heights.setflags(write=False)
        self.origin = (float(o[0]), float(o[1]))
        self.spacing = s

    @property
    def extent(self) -> tuple:
        """``(x0, z0, x1, z1)``: the grid's corners."""
        nz, nx = self.heights.shape
        x0, z0 = self.origin
        return x0, z0, x0 + (nx - 1) * self.spacing, z0 + (nz - 1) * self.spacing

    def arrays(self) -> tuple:
        """``(heights (nz, nx) float64, x0, z0, inverse spacing)``: what the kernels take."""
        return self.heights, self.origin[0], self.origin[1], 1.0 / self.spacing

    def height(self, x: ArrayLike, z: ArrayLike) -> np.ndarray:
        """Heights at points (numpy broadcasting of ``x`` and ``z``)."""
        x, z = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(z, np.float64))
        out = np.empty(x.shape)
        h, x0, z0, inv = self.arrays()
        _heights(h, x0, z0, inv, x.reshape(-1), z.reshape(-1), out.reshape(-1))
        return out

    def normal(self, x: ArrayLike, z: ArrayLike) -> np.ndarray:
        """``(..., 3)`` unit normals at points (of the bilinear surface; +y where it is flat)."""
        x, z = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(z, np.float64))
        h, x0, z0, inv = self.arrays()
        out = np.empty(x.shape + (3,))
        flat = out.reshape(-1, 3)
        for k, (a, b) in enumerate(zip(x.reshape(-1), z.reshape(-1), strict=True)):
            flat[k] = normal_at(h, x0, z0, inv, a, b)
        return out

    def is_flat(self) -> bool:
        return bool(np.ptp(self.heights) == 0.0)

    def mesh(self, *, subdivide: int = 1):
        """The surface as a ``trimesh.Trimesh`` (two triangles per cell, ``subdivide`` x
        ``subdivide`` quads per cell, bilinear heights), normals up."""
        import trimesh

        nz, nx = self.heights.shape
        k = max(1, int(subdivide))
        x0, z0, x1, z1 = self.extent
        xs = np.linspace(x0, x1, (nx - 1) * k + 1)
        zs = np.linspace(z0, z1, (nz - 1) * k + 1)
        gx, gz = np.meshgrid(xs, zs)
        verts = np.stack([gx, self.height(gx, gz), gz], axis=-1).reshape(-1, 3)
        w = len(xs)
        i, j = np.meshgrid(np.arange(len(zs) - 1), np.arange(w - 1), indexing="ij")
        a = (i * w + j).reshape(-1)
        b, c, d = a + 1, a + w, a + w + 1
        faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
        return trimesh.Trimesh(verts, faces, process=False)

    def __repr__(self) -> str:
        nz, nx = self.heights.shape
        return (f"HeightField({nz} x {nx}, origin={self.origin}, spacing={self.spacing:g}, heights "
                f"{self.heights.min():.3g}..{self.heights.max():.3g} m)")


#: The flat ground y = 0 as kernel arrays.
FLAT = (np.zeros((1, 1)), 0.0, 0.0, 1.0)


def ground_arrays(ground) -> tuple:
    """Kernel arrays of a ground: :data:`FLAT` for None."""
    return FLAT if ground is None else ground.arrays()


@njit(inline="always", nogil=True, cache=True)
def _cell(h, x0, z0, inv, x, z):
    """``(i, k, fz, fx)``: the cell of (x, z) and the position in it (clamped to the grid)."""
    nz, nx = h.shape
    u = (x - x0) * inv
    v = (z - z0) * inv
    u = min(max(u, 0.0), nx - 1.0)
    v = min(max(v, 0.0), nz - 1.0)
    k = min(int(u), max(nx - 2, 0))
    i = min(int(v), max(nz - 2, 0))
    return i, k, v - i, u - k


@njit(nogil=True, cache=True)
def height_at(h, x0, z0, inv, x, z):
    """The bilinear height of the field ``(h, x0, z0, inv)`` at (x, z) (edges extend flat)."""
    nz, nx = h.shape
    if nz < 2 or nx < 2:
        return h[0, 0]
    i, k, fz, fx = _cell(h, x0, z0, inv, x, z)
    a = h[i, k] + (h[i, k + 1] - h[i, k]) * fx
    b = h[i + 1, k] + (h[i + 1, k + 1] - h[i + 1, k]) * fx
    return a + (b - a) * fz


@njit(nogil=True, cache=True)
def normal_at(h, x0, z0, inv, x, z):
    """``(nx, ny, nz)``: the unit normal of the bilinear surface at (x, z); +y outside the grid."""
    nz, nx = h.shape
    if nz < 2 or nx < 2:
        return 0.0, 1.0, 0.0
    u = (x - x0) * inv
    v = (z - z0) * inv
    i, k, fz, fx = _cell(h, x0, z0, inv, x, z)
    dx = ((h[i, k + 1] - h[i, k]) * (1.0 - fz) + (h[i + 1, k + 1] - h[i + 1, k]) * fz) * inv
    dz = ((h[i + 1, k] - h[i, k]) * (1.0 - fx) + (h[i + 1, k + 1] - h[i, k + 1]) * fx) * inv
    if u <= 0.0 or u >= nx - 1.0:
        dx = 0.0
    if v <= 0.0 or v >= nz - 1.0:
        dz = 0.0
    n = math.sqrt(dx * dx + 1.0 + dz * dz)
    return -dx / n, 1.0 / n, -dz / n


@njit(nogil=True, cache=True)
def _heights(h, x0, z0, inv, x, z, out):
    for q in range(x.shape[0]):
        out[q] = height_at(h, x0, z0, inv, x[q], z[q])
