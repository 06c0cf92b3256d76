"""A user-defined effect, registered by name: breathing (a slow scale pulse of the chest).

Run from the repository root: ``.venv/bin/python examples/custom_effect.py``. It uses the shared
CesiumMan.glb when ``../shared/assets`` is there, else oslecs's procedural humanoid. A scene file
can use it too: ``[scene] effects = ["../examples/custom_effect.py"]`` loads every EffectKind
listed in this module's ``EFFECT_KINDS``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from numba import njit

import oslecs
from oslecs.effects import EffectKind, Param, find_joints
from oslecs.random import Normal, Uniform


@njit
def breathe(time, phase, params, k, joint_data, translation, rotation, scale):
    """Pre-effect function: the signature of every ``"pre"`` kind (see :mod:`oslecs.effects`).

    params = (depth [fraction], rate [breaths per minute], offset [radians]); joint_data[0] is
    the joint's share of the depth.
    """
    f = 1.0 + params[0] * joint_data[0] * math.sin(2.0 * math.pi * params[1] / 60.0 * time + params[2])
    scale[0] = scale[0] * f
    scale[1] = scale[1] * f
    scale[2] = scale[2] * f


def chest_joints(skeleton):
    """Default joints: the chest (or torso) joints of the skeleton."""
    return find_joints(skeleton, "breathe", ("chest", "torso", "spine2"))[-1:]


def full_share(skeleton, joints, options):
    return np.ones((len(joints), 1))


BREATHE = EffectKind(
    "breathe", "pre", breathe,
    params=(Param("depth", 0.03, "fraction", "peak relative growth of the chest"),
            Param("rate", 14.0, "breaths per minute", "breathing rate"),
            Param("offset", 0.0, "radians", "phase of the breathing at time 0")),
    joint_data=full_share, default_joints=chest_joints,
    doc="Breathing: the chest's local scale is multiplied by 1 + depth sin(2 pi rate / 60 time + offset).")


#: What a scene file's ``[scene] effects = [...]`` takes from this module.
EFFECT_KINDS = [BREATHE]


def main() -> int:
    path = Path(__file__).resolve().parents[1].parent / "shared" / "assets" / "gltf" / "khronos" / "CesiumMan.glb"
    model = oslecs.load(path) if path.is_file() else oslecs.humanoid()
    clip = next(iter(model.clips))
    n = 1000
    world = oslecs.World()
    ids = world.spawn(model, n, clip=clip, time=np.linspace(0, 1, n))
    world.register_effect(BREATHE)
    group = world.add_effect(ids, "breathe", seed=42, depth=Normal(0.03, 0.01, clip=(0.0, 0.06)),
                             rate=Uniform(10, 20), offset=Uniform(0, 2 * math.pi))
    world.add_effect(ids, "lean", seed=43, angle=Uniform(0, 15))  # a built-in one beside it
    for _ in range(30):
        world.step(1 / 30)
    chest = int(group.joints[0])
    s = world.table(model).columns["local_scale"][:n, chest, 0]
    print(f"{model.name}: {n} characters breathing at joint {model.skeleton.names[chest]!r}; "
          f"chest scale after 1 s: min {s.min():.4f}, max {s.max():.4f}")
    print(BREATHE.describe())
    return 0


if __name__ == "__main__":
    sys.exit(main())
