"""One character, one time: the pose of a model through the same systems as a crowd."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ApiError
from .model import Model
from .world import World


@dataclass(frozen=True)
class Pose:
    """The evaluated pose of one character.

    Attributes
    ----------
    joint_world_matrices : (J, 4, 4) float32
        Column-vector convention, translation in ``[:3, 3]``, source units and axes.
    vertices : list of (V_p, 3) float32
        Posed vertex positions, one array per mesh primitive in model order.
    normals : list of (V_p, 3) float32
    """

    joint_world_matrices: np.ndarray
    vertices: list
    normals: list

    @property
    def joint_world_positions(self) -> np.ndarray:
        """``(J, 3)`` joint origins."""
        return self.joint_world_matrices[:, :3, 3]


def evaluate(model: Model, clip: str | None = None, time: float = 0.0) -> Pose:
    """Pose ``model`` playing ``clip`` at ``time`` seconds of the clip's timeline (clamped to it).

    ``clip=None`` gives the rest pose (every joint at its rest transform). Runs one character
    through :class:`World` and :data:`systems.schedule.FRAME`, the crowd code path.
    """
    if not isinstance(model, Model):
        raise ApiError(f"evaluate: expected an oslecs.Model, got {type(model).__name__}")
    world = World(layers=1)
    world.spawn(model, 1, clip=clip, time=time, speed=0.0, mode="once")
    verts = world.vertices(model)[0]
    normals = world.normals(model)[0]
    ranges = world.table(model).runtime.primitive_ranges
    return Pose(
        joint_world_matrices=world.joint_world_matrices(model)[0].copy(),
        vertices=[verts[a:b].copy() for a, b in ranges],
        normals=[normals[a:b].copy() for a, b in ranges],
    )
