"""Locomotion fitted to the motion: what each clip's feet do over the ground, clips made in place,
and the gait an agent's character plays (:mod:`systems.gait`).

:func:`clip_motion` measures a clip on its own skeleton: the root's travel (root motion), the
speed of the ground under planted feet (a clip made in place moves them backwards, as on a
treadmill: :func:`oslecs.footplant.ground_velocity`), and from both the speed and direction the
character walks at playback rate 1, and its stride (the distance of one cycle).
:func:`in_place` removes the root's steady travel from every clip that has it, so an agent's
position is the only thing that moves the character. :func:`gait` picks a model's idle and moving
cycles (by name, or as given) and measures them.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import numpy as np

from .errors import ApiError
from .footplant import ground_velocity
from .model import CUBICSPLINE, TRANSLATION, Model
from .table import sample_world

#: A clip whose character covers less than this many leg lengths per second stands (an idle).
STANDING = 0.15
#: Slowest and fastest playback rates of a moving cycle before it blends toward idle or stops
#: speeding up.
MIN_RATE, MAX_RATE = 0.5, 1.6
_NAMES = {
    "idle": re.compile(r"idle|stand|breath|rest|wait|survey", re.I),
    "walk": re.compile(r"walk", re.I),
    "run": re.compile(r"run|jog|sprint", re.I),
}


@dataclass(frozen=True)
class ClipMotion:
    """What a clip does over the ground (model units; ``direction`` in model space)."""

    clip: str
    duration: float
    speed: float  # ground speed at playback rate 1
    stride: float  # distance of one cycle (speed x duration)
    direction: np.ndarray  # (3,) unit, the way the character walks (zero when it stands)
    root_speed: float  # how much of the speed is the root's own travel (root motion)
    leg_length: float
    up: np.ndarray


def _feet_and_root(model: Model):
    from .profile import model_profile

    prof = model_profile(model)
    feet = prof.feet()
    root = prof.roles.get("hips")
    up = np.asarray(prof.up, np.float64)
    rest = model.skeleton.rest_world[:, :3, 3]
    if not feet:  # not a biped: the lowest joints without children (paws, hooves)
        parents = model.skeleton.parents
        leaves = np.setdiff1d(np.arange(model.skeleton.num_joints), parents[parents >= 0])
        h = rest[leaves] @ up
        feet = leaves[h <= h.min() + 0.1 * max(np.ptp(rest @ up), 1e-9)].tolist()
    if root is None:
        root = 0
    leg = float(max((rest[root] - rest[feet].mean(axis=0)) @ up, 1e-6))
    return feet, root, up, leg


def clip_motion(model: Model, clip: str) -> ClipMotion:
    """Measure ``clip`` of ``model`` (sampled at 60 Hz over one cycle)."""
    if clip not in model.clips:
        raise ApiError(f"model {model.name!r} has no clip {clip!r}; its clips: {', '.join(model.clips)}")
    c = model.clips[clip]
    feet, root, up, leg = _feet_and_root(model)
    duration = float(c.duration)
    if duration <= 0:
        return ClipMotion(clip, duration, 0.0, 0.0, np.zeros(3), 0.0, leg, up)
    times = np.linspace(0.0, duration, max(int(duration * 60) + 1, 8))
    pos = sample_world(model, clip, times)[:, :, :3, 3]
    flat = np.eye(3) - np.outer(up, up)
    root_v = (pos[-1, root] - pos[0, root]) @ flat / duration
    ground = ground_velocity([pos[:, f] for f in feet], up, leg, times)
    travel = root_v - ground @ flat
    speed = float(np.linalg.norm(travel))
    if speed < STANDING * leg:
        return ClipMotion(clip, duration, 0.0, 0.0, np.zeros(3), float(np.linalg.norm(root_v)), leg, up)
    return ClipMotion(clip, duration, speed, speed * duration, travel / speed,
                      float(np.linalg.norm(root_v)), leg, up)


def in_place(model: Model) -> Model:
    """``model`` with the root's steady horizontal travel taken out of every clip that travels
    (the travel's mean velocity, removed from the root joint's translation keys in its parent's
    frame); clips made in place are kept as they are."""
    feet, root, up, leg = _feet_and_root(model)
    sk = model.skeleton
    chain = [root]
    while sk.parents[chain[-1]] >= 0:
        chain.append(int(sk.parents[chain[-1]]))
    clips = dict(model.clips)
    flat = np.eye(3) - np.outer(up, up)
    for name, c in model.clips.items():
        if c.duration <= 0:
            continue
        m = sample_world(model, name, [0.0, c.duration])
        v = (m[1, root, :3, 3] - m[0, root, :3, 3]) @ flat / c.duration
        if np.linalg.norm(v) < STANDING * leg:
            continue
        joint = next((j for j in chain if c.track_key_start[j, TRANSLATION] >= 0
                      and c.track_key_count[j, TRANSLATION] > 1), None)
        if joint is None:
            continue
        parent = int(sk.parents[joint])
        lin = m[0, parent, :3, :3] if parent >= 0 else np.eye(3)
        v_local = np.linalg.solve(lin, v)  # the travel in the joint's parent frame
        k0, n = int(c.track_key_start[joint, TRANSLATION]), int(c.track_key_count[joint, TRANSLATION])
        r0 = int(c.track_value_start[joint, TRANSLATION])
        t = c.times[k0: k0 + n].astype(np.float64)
        values = c.values.copy()
        if c.track_interp[joint, TRANSLATION] == CUBICSPLINE:
            values[r0 + 1: r0 + 3 * n: 3, :3] -= (t[:, None] * v_local).astype(np.float32)
            values[r0: r0 + 3 * n: 3, :3] -= v_local.astype(np.float32)  # tangents are velocities
            values[r0 + 2: r0 + 3 * n: 3, :3] -= v_local.astype(np.float32)
        else:
            values[r0: r0 + n, :3] -= (t[:, None] * v_local).astype(np.float32)
        clips[name] = dataclasses.replace(c, values=values)
    return dataclasses.replace(model, clips=clips)


@dataclass(frozen=True, eq=False)
class Gait:
    """A model's idle clip (or None) and moving cycles, slowest first, with their measured ground
    speeds (model units per second at rate 1) and durations; ``forward`` the model-space way the
    character walks. :meth:`attach` puts them on layers 0 (idle) and 1.. (the cycles, phase-synced)."""

    model: Model
    idle: str | None
    cycles: tuple
    cycle_speeds: tuple
    cycle_durations: tuple
    forward: np.ndarray
    min_rate: float = MIN_RATE
    max_rate: float = MAX_RATE

    @property
    def idle_layer(self) -> int:
        return 0 if self.idle is not None else -1

    @property
    def layers(self) -> np.ndarray:
        first = 1 if self.idle is not None else 0
        return np.arange(first, first + len(self.cycles), dtype=np.int32)

    @property
    def speeds(self) -> np.ndarray:
        return np.asarray(self.cycle_speeds, np.float64)

    @property
    def durations(self) -> np.ndarray:
        return np.asarray(self.cycle_durations, np.float64)

    def check(self, model: Model) -> None:
        if model is not self.model:
            raise ApiError(f"add_agents: the gait was made for model {self.model.name!r}, not {model.name!r}")

    def attach(self, world, ids) -> None:
        """Set the gait's layers on the characters ``ids`` (their other layers from there on are kept)."""
        table = world.table(self.model)
        old = getattr(table, "gait", None)
        if old is not None and old is not self:
            raise ApiError(f"add_agents: the characters of {self.model.name!r} already play another gait")
        if self.idle is not None:
            world.set_layer(ids, 0, clip=self.idle, weight=0.0, mode="loop", sync=None)
        for k, (name, layer) in enumerate(zip(self.cycles, self.layers, strict=True)):
            world.set_layer(ids, int(layer), clip=name, weight=1.0 if k == 0 else 0.0, mode="loop", sync=0,
                            time=0.0 if k else None)
        table.gait = self


def gait(model: Model, *, idle: str | None = ..., cycles=None, speeds=None) -> Gait:
    """The gait of ``model``: ``idle`` (default: a clip named like idle/stand/breath, None: none)
    and ``cycles`` (default: clips named like walk, then run/jog), measured with
    :func:`clip_motion` unless ``speeds`` (one per cycle, model units per second) are given.

    Raises ApiError when no moving cycle is found, when a cycle does not move its feet over the
    ground (in the clip's own measure) and no speed is given, or when the cycles' speeds do not
    increase."""
    names = list(model.clips)
    if idle is ...:
        idle = next((n for n in names if _NAMES["idle"].search(n)), None)
    elif idle is not None and idle not in model.clips:
        raise ApiError(f"gait: model {model.name!r} has no clip {idle!r}; its clips: {', '.join(names)}")
    if cycles is None:
        cycles = [n for n in names if _NAMES["walk"].search(n)][:1] + \
                 [n for n in names if _NAMES["run"].search(n) and not _NAMES["walk"].search(n)][:1]
        if not cycles:
            raise ApiError(f"gait: model {model.name!r} has no clip named like walk or run (its clips: "
                           f"{', '.join(names) or 'none'}); name the cycles (locomotion clips)")
    cycles = list(cycles)
    for n in cycles:
        if n not in model.clips:
            raise ApiError(f"gait: model {model.name!r} has no clip {n!r}; its clips: {', '.join(names)}")
    motions = [clip_motion(model, n) for n in cycles]
    if speeds is None:
        for m in motions:
            if m.speed <= 0:
                raise ApiError(f"gait: clip {m.clip!r} of {model.name!r} does not move its feet over the ground "
                               "(measured); give its speed (locomotion speeds)")
        speeds = [m.speed for m in motions]
    else:
        speeds = [float(s) for s in speeds]
        if len(speeds) != len(cycles) or not all(np.isfinite(s) and s > 0 for s in speeds):
            raise ApiError(f"gait: expected one positive speed per cycle ({len(cycles)}), got {speeds}")
    order = np.argsort(speeds, kind="stable")
    cycles = [cycles[k] for k in order]
    speeds = [speeds[k] for k in order]
    motions = [motions[k] for k in order]
    if any(b <= a for a, b in zip(speeds, speeds[1:])):
        raise ApiError(f"gait: the cycles' speeds must differ ({dict(zip(cycles, speeds))})")
    forward = next((m.direction for m in motions if m.speed > 0), None)
    if forward is None:
        from .profile import model_profile

        forward = np.asarray(model_profile(model).forward, np.float64)
    return Gait(model, idle, tuple(cycles), tuple(speeds), tuple(float(model.clips[c].duration) for c in cycles),
                np.asarray(forward, np.float64))
