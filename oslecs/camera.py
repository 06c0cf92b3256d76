"""Camera and lights of a rendered view: plain dataclasses and the matrices the renderer draws with (no GL)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .errors import ApiError


def _vec3(value, name: str) -> tuple:
    v = np.asarray(value, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ApiError(f"{name}: expected 3 finite numbers, got {value!r}")
    return tuple(float(x) for x in v)


@dataclass(frozen=True)
class Camera:
    """A perspective camera looking from ``position`` at ``target``; world up is +Y.

    Attributes
    ----------
    position, target, up : 3 floats
        World-space eye, look-at point and up hint (must not be parallel to the view direction).
    yfov_deg : float
        Vertical field of view in degrees, in (0, 180).
    znear, zfar : float
        Clip distances, ``0 < znear < zfar``.
    """

    position: tuple = (0.0, 1.5, 6.0)
    target: tuple = (0.0, 1.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    yfov_deg: float = 40.0
    znear: float = 0.05
    zfar: float = 500.0

    def __post_init__(self):
        for name in ("position", "target", "up"):
            object.__setattr__(self, name, _vec3(getattr(self, name), name))
        if not 0.0 < float(self.yfov_deg) < 180.0:
            raise ApiError(f"yfov_deg: expected degrees in (0, 180), got {self.yfov_deg}")
        if not 0.0 < float(self.znear) < float(self.zfar) or not math.isfinite(float(self.zfar)):
            raise ApiError(f"znear, zfar: expected 0 < znear < zfar < inf, got {self.znear}, {self.zfar}")
        forward = np.subtract(self.target, self.position)
        if np.linalg.norm(forward) <= 0:
            raise ApiError("position and target coincide: the camera has no view direction")
        if np.linalg.norm(np.cross(forward, self.up)) <= 1e-9 * np.linalg.norm(forward) * np.linalg.norm(self.up):
            raise ApiError(f"up {self.up} is parallel to the view direction {tuple(forward)}: pick another up")

    @classmethod
    def framing(cls, points: ArrayLike, *, direction: ArrayLike = (0.0, 0.35, 1.0), yfov_deg: float = 40.0,
                aspect: float = 16 / 9,
                margin: float = 1.1) -> "Camera":
        """A camera looking along ``-direction`` that fits every point of ``points (n, 3)`` in view."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not len(p) or not np.all(np.isfinite(p)):
            raise ApiError("framing: expected one or more finite points")
        d = np.asarray(_vec3(direction, "direction"))
        d = d / np.linalg.norm(d)
        centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
        radius = max(float(np.linalg.norm(p - centre, axis=1).max()), 1e-3)
        half = math.radians(yfov_deg) / 2
        half = min(half, math.atan(math.tan(half) * aspect))
        dist = margin * radius / math.sin(half)
        return cls(tuple(centre + dist * d), tuple(centre), yfov_deg=yfov_deg, znear=max(dist - 2 * radius, dist * 1e-3),
                   zfar=dist + 200 * radius)

    def view_matrix(self) -> np.ndarray:
        """``(4, 4) float64`` world-to-camera matrix (the camera looks down its -Z, +Y up)."""
        eye = np.asarray(self.position)
        f = np.asarray(self.target) - eye
        f /= np.linalg.norm(f)
        s = np.cross(f, self.up)
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ eye
        return m

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """``(4, 4) float64`` OpenGL perspective matrix for ``aspect = width / height``."""
        t = 1.0 / math.tan(math.radians(self.yfov_deg) / 2)
        n, f = float(self.znear), float(self.zfar)
        m = np.zeros((4, 4))
        m[0, 0] = t / float(aspect)
        m[1, 1] = t
        m[2, 2] = (f + n) / (n - f)
        m[2, 3] = 2 * f * n / (n - f)
        m[3, 2] = -1.0
        return m

    def project(self, points: ArrayLike, width: int, height: int) -> np.ndarray:
        """Pixel coordinates of world points as the renderer draws them.

        Returns ``xy (n, 2) float64`` (x right, y down; pixel ``(col, row)`` covers
        ``[col, col + 1) x [row, row + 1)``) and ``depth (n,) float64`` (distance in front of the
        camera along its view axis; points with ``depth <= 0`` are behind it and their ``xy`` is
        meaningless).
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        cam = p @ self.view_matrix()[:3, :3].T + self.view_matrix()[:3, 3]
        clip = np.concatenate([cam, np.ones((len(p), 1))], axis=1) @ self.projection_matrix(width / height).T
        with np.errstate(divide="ignore", invalid="ignore"):
            ndc = clip[:, :2] / clip[:, 3:4]
        xy = np.empty((len(p), 2))
        xy[:, 0] = (ndc[:, 0] + 1.0) * 0.5 * width
        xy[:, 1] = (1.0 - ndc[:, 1]) * 0.5 * height
        return xy, -cam[:, 2]


@dataclass(frozen=True)
class DirectionalLight:
    """Parallel light travelling along ``direction`` (e.g. ``(0, -1, 0)`` shines straight down)."""

    direction: tuple = (-0.35, -1.0, -0.45)
    color: tuple = (1.0, 0.97, 0.92)
    intensity: float = 3.0

    def __post_init__(self):
        object.__setattr__(self, "direction", _vec3(self.direction, "direction"))
        object.__setattr__(self, "color", _vec3(self.color, "color"))
        if np.linalg.norm(self.direction) <= 0:
            raise ApiError("direction: must not be the zero vector")


@dataclass(frozen=True)
class PointLight:
    """Light radiating from ``position``; ``intensity`` in candela (falls off with distance squared)."""

    position: tuple = (0.0, 5.0, 0.0)
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 50.0

    def __post_init__(self):
        object.__setattr__(self, "position", _vec3(self.position, "position"))
        object.__setattr__(self, "color", _vec3(self.color, "color"))


@dataclass(frozen=True)
class AmbientLight:
    """Constant light from every direction (added to every lit surface, no shading)."""

    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 0.35

    def __post_init__(self):
        object.__setattr__(self, "color", _vec3(self.color, "color"))


#: Lights used when :meth:`oslecs.render.Renderer.render` gets ``lights=None``.
DEFAULT_LIGHTS = (DirectionalLight(), AmbientLight())
