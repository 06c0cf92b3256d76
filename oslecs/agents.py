"""Agents: characters that walk somewhere. Goals, static obstacles, the agents table and the World's
agent methods (:class:`AgentControl`).

An agent is a character (an entity of some model's table) with a row in the world's one agents
table (:func:`systems.columns.agent_column_specs`): position and velocity on the ground plane
``(x, z)``, heading, radius, preferred and maximum speed, goal. Every frame, before the model
tables run (:data:`systems.schedule.AGENT_FRAME`):

1. ``steer_agents``: preferred velocities toward the goals (:mod:`systems.steering`);
2. ``avoid``: ORCA over all agents of all models and the obstacles (:mod:`systems.avoidance`);
3. ``move_agents``: positions advance, kept off obstacles; headings turn toward the velocity;
4. ``drive_characters``: each character's placement and gait layers (:mod:`systems.gait`).

>>> ids = world.spawn(model, 100, placement=places)                                # doctest: +SKIP
>>> world.add_agents(ids, radius=0.3, speed=1.3, gait=oslecs.locomotion.gait(model))  # doctest: +SKIP
>>> world.set_goals(ids, Point((10, 0)))                                          # doctest: +SKIP
>>> world.step(1 / 30); world.agent_state()["position"]                           # doctest: +SKIP
"""

from __future__ import annotations

import math
import time as _time
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from systems.avoidance import Avoidance
from systems.columns import Columns, agent_column_specs
from systems.steering import EACH, EXITS, PATH, WANDER, WAYPOINTS

from .errors import ApiError
from .limits import MAX_MAGNITUDE, spec_bytes

_MIN_CAPACITY = 16


def _points(value, what: str, *, at_least: int = 1) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ApiError(f"{what}: expected a list of (x, z) points, got {value!r}") from None
    if p.ndim == 1 and p.shape == (2,):
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 2:
        raise ApiError(f"{what}: expected (x, z) points, got an array of shape {p.shape}")
    if len(p) < at_least:
        raise ApiError(f"{what}: expected at least {at_least} point{'s' * (at_least > 1)}, got {len(p)}")
    if not np.all(np.isfinite(p)) or np.any(np.abs(p) > MAX_MAGNITUDE):
        raise ApiError(f"{what}: points must be finite numbers of metres, got {p.tolist()}")
    return p


def _positive(value, what):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value) or value <= 0 or value > MAX_MAGNITUDE:
        raise ApiError(f"{what}: expected a positive number, got {value!r}")
    return float(value)


# -- goals ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Point:
    """Walk to ``at`` (x, z) and stop within ``reach`` metres of it; ``at`` may also hold one
    point per agent given the goal (an (n, 2) array, in the order of the ids)."""

    at: tuple
    reach: float = 0.5

    def encode(self):
        p = _points(self.at, "Point.at")
        return (WAYPOINTS if len(p) == 1 else EACH), p, (self.reach, 0.0, 0.0)


@dataclass(frozen=True)
class Waypoints:
    """Walk through ``points`` in order (each passed within ``reach``); ``loop``: start again."""

    points: tuple
    loop: bool = False
    reach: float = 0.8

    def encode(self):
        return WAYPOINTS, _points(self.points, "Waypoints.points"), (self.reach, 0.0, float(bool(self.loop)))


@dataclass(frozen=True)
class Path:
    """Follow the polyline ``points`` (at least two), aiming ``lookahead`` metres ahead on it; each
    agent keeps its own lane, a seeded offset within ``width`` metres across; stop at its end."""

    points: tuple
    width: float = 0.0
    lookahead: float = 1.5
    reach: float = 0.8

    def encode(self):
        return PATH, _points(self.points, "Path.points", at_least=2), (self.reach, self.lookahead, 0.0)


@dataclass(frozen=True)
class Wander:
    """Walk from one random point to the next in the box ``area = (x0, z0, x1, z1)``."""

    area: tuple
    reach: float = 0.6

    def encode(self):
        a = np.asarray(self.area, dtype=np.float64).reshape(-1)
        if a.shape != (4,) or not np.all(np.isfinite(a)) or a[2] <= a[0] or a[3] <= a[1]:
            raise ApiError(f"Wander.area: expected (x0, z0, x1, z1) with x0 < x1 and z0 < z1, got {self.area!r}")
        return WANDER, a.reshape(2, 2), (self.reach, 0.0, 0.0)


@dataclass(frozen=True)
class Exits:
    """Walk to the nearest of ``exits`` (x, z); past it, on to the matching point of ``then`` (one
    per exit) when given, and stop there."""

    exits: tuple
    then: tuple | None = None
    reach: float = 0.6

    def encode(self):
        e = _points(self.exits, "Exits.exits")
        if self.then is None:
            return EXITS, e, (self.reach, 0.0, 0.0)
        t = _points(self.then, "Exits.then")
        if len(t) != len(e):
            raise ApiError(f"Exits.then: expected one point per exit ({len(e)}), got {len(t)}")
        return EXITS, np.concatenate([e, t]), (self.reach, 0.0, 1.0)


GOALS = (Point, Waypoints, Path, Wander, Exits)


# -- obstacles -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Circle:
    """A round obstacle (a pillar, a tree) of ``radius`` metres at ``center`` (x, z)."""

    center: tuple
    radius: float

    def pieces(self) -> np.ndarray:
        c = _points(self.center, "Circle.center")[0]
        return np.array([[c[0], c[1], c[0], c[1], _positive(self.radius, "Circle.radius")]])

    def contains(self, p: np.ndarray, margin: np.ndarray) -> np.ndarray:
        c = np.asarray(self.center, np.float64)
        return np.linalg.norm(p - c, axis=1) < self.radius + margin


@dataclass(frozen=True)
class Polygon:
    """A closed polygon (any shape, not self-intersecting) given by its corners (x, z)."""

    points: tuple

    def corners(self) -> np.ndarray:
        return _points(self.points, "Polygon.points", at_least=3)

    def pieces(self) -> np.ndarray:
        p = self.corners()
        q = np.roll(p, -1, axis=0)
        return np.concatenate([p, q, np.zeros((len(p), 1))], axis=1)

    def contains(self, p: np.ndarray, margin: np.ndarray) -> np.ndarray:
        """Inside, or within ``margin`` of an edge."""
        inside = _inside(p, self.corners())
        d = _distance_to_pieces(p, self.pieces())
        return inside | (d < margin)


@dataclass(frozen=True)
class Rectangle:
    """A box of ``size`` (width along x, depth along z) centred at ``center``, turned ``angle``
    degrees about +y."""

    center: tuple
    size: tuple
    angle: float = 0.0

    def polygon(self) -> Polygon:
        c = _points(self.center, "Rectangle.center")[0]
        s = np.asarray(self.size, np.float64)
        if s.shape != (2,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ApiError(f"Rectangle.size: expected two positive numbers, got {self.size!r}")
        a = math.radians(float(self.angle))
        ex = np.array([math.cos(a), -math.sin(a)]) * s[0] / 2  # +x turned about +y: (cos, -sin) in (x, z)
        ez = np.array([math.sin(a), math.cos(a)]) * s[1] / 2
        return Polygon(tuple(map(tuple, [c - ex - ez, c + ex - ez, c + ex + ez, c - ex + ez])))

    def pieces(self) -> np.ndarray:
        return self.polygon().pieces()

    def contains(self, p, margin):
        return self.polygon().contains(p, margin)


@dataclass(frozen=True)
class Wall:
    """A wall along the polyline ``points`` (x, z), at least two; ``thickness`` metres thick."""

    points: tuple
    thickness: float = 0.0

    def pieces(self) -> np.ndarray:
        p = _points(self.points, "Wall.points", at_least=2)
        t = float(self.thickness)
        if not math.isfinite(t) or t < 0:
            raise ApiError(f"Wall.thickness: expected a thickness in metres >= 0, got {self.thickness!r}")
        return np.concatenate([p[:-1], p[1:], np.full((len(p) - 1, 1), t / 2)], axis=1)

    def contains(self, p, margin):
        return _distance_to_pieces(p, self.pieces()) < margin


OBSTACLES = (Circle, Polygon, Rectangle, Wall)


def first_obstacle(obstacles, p: np.ndarray, margin: np.ndarray) -> np.ndarray:
    """``(n,) int``: for each point ``(n, 2)``, the index of the first of ``obstacles`` it is in (or
    within its ``margin`` of), else -1."""
    out = np.full(len(p), -1, np.int64)
    for k, o in enumerate(obstacles):
        hit = (out < 0) & o.contains(p, margin)
        out[hit] = k
    return out


def _inside(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test of ``p (n, 2)``."""
    x, z = p[:, 0:1], p[:, 1:2]
    ax, az = poly[:, 0], poly[:, 1]
    bx, bz = np.roll(ax, -1), np.roll(az, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = ((az > z) != (bz > z)) & (x < (bx - ax) * (z - az) / (bz - az) + ax)
    return (np.count_nonzero(cross, axis=1) % 2) == 1


def _distance_to_pieces(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest piece's surface (negative inside a round one)."""
    if len(seg) == 0:
        return np.full(len(p), np.inf)
    a, b, r = seg[None, :, :2], seg[None, :, 2:4], seg[None, :, 4]
    e = b - a
    ll = np.sum(e * e, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(ll > 0, np.sum((p[:, None] - a) * e, axis=2) / ll, 0.0)
    t = np.clip(t, 0, 1)
    c = a + t[..., None] * e
    return np.min(np.linalg.norm(p[:, None] - c, axis=2) - r, axis=1)


# -- the agents table ----------------------------------------------------------------------------

@dataclass
class AvoidanceSettings:
    """ORCA's parameters (RVO2's names): neighbours within ``neighbour_distance`` metres, at most
    ``max_neighbours`` of them, collisions avoided ``horizon`` seconds ahead with agents and
    ``obstacle_horizon`` seconds ahead with obstacles."""

    neighbour_distance: float = 3.0
    max_neighbours: int = 10
    horizon: float = 2.0
    obstacle_horizon: float = 1.0


@dataclass
class GoalBank:
    kind: list = field(default_factory=list)
    start: list = field(default_factory=list)
    count: list = field(default_factory=list)
    param: list = field(default_factory=list)
    points: list = field(default_factory=list)
    size: int = 0  # points so far
    arrays: tuple | None = None

    def add(self, kind, points, param, seed) -> int:
        self.kind.append(kind)
        self.start.append(self.size)
        self.count.append(len(points) if kind != EXITS or param[2] == 0 else len(points) // 2)
        self.param.append((*param, float(seed)))
        self.points.append(points)
        self.size += len(points)
        self.arrays = None
        return len(self.kind) - 1

    def compiled(self):
        if self.arrays is None:
            pts = np.concatenate(self.points) if self.points else np.zeros((1, 2))
            self.arrays = (np.asarray(self.kind, np.int8), np.asarray(self.start, np.int32),
                           np.asarray(self.count, np.int32), np.asarray(self.param, np.float64).reshape(-1, 4),
                           np.ascontiguousarray(pts, np.float64))
            if not self.kind:
                self.arrays = (np.zeros(1, np.int8), np.zeros(1, np.int32), np.zeros(1, np.int32),
                               np.zeros((1, 4)), pts)
        return self.arrays


class Agents:
    """The world's agents: ``columns[name][:count]`` (:func:`systems.columns.agent_column_specs`),
    the goal bank, the obstacle pieces ``segments (S, 5)`` (ax, az, bx, bz, radius) and the
    avoidance settings."""

    def __init__(self, budget=None):
        self.budget = budget
        self.count = 0
        self.capacity = 0
        self.columns = Columns()
        self.goals = GoalBank()
        self.obstacles: list = []
        self.segments = np.zeros((0, 5))
        self.settings = AvoidanceSettings()
        self.scratch = Avoidance()
        self.ground = None  # the world's ground (oslecs.ground.HeightField); None: flat
        self.row_of = np.zeros(0, np.int64)  # entity id -> agent row (-1: none)
        self.version = 0  # changes whenever rows are added or removed
        self._drive_groups = None  # (version, world version, [(slot, agent rows, table rows)])
        self.reserve(_MIN_CAPACITY)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.columns.values())

    def reserve(self, capacity: int) -> None:
        if capacity <= self.capacity:
            return
        specs = agent_column_specs()
        if self.budget is not None:
            self.budget.check(capacity * spec_bytes(specs), f"{capacity:,} agents")
        new = Columns()
        for name, (shape, dtype, fill) in specs.items():
            arr = new[name] = np.zeros((capacity,) + shape, dtype)
            if fill != 0:
                arr[:] = fill
            if name in self.columns:
                arr[: self.count] = self.columns[name][: self.count]
        self.columns, self.capacity = new, capacity

    def rows_of(self, ids: np.ndarray) -> np.ndarray:
        rows = np.full(len(ids), -1, np.int64)
        ok = ids < len(self.row_of)
        rows[ok] = self.row_of[ids[ok]]
        return rows

    def set_obstacles(self, obstacles) -> None:
        for o in obstacles:
            if not isinstance(o, OBSTACLES):
                raise ApiError("obstacles: expected oslecs.agents Circle, Polygon, Rectangle or Wall, "
                               f"got {type(o).__name__}")
        pieces = [o.pieces() for o in obstacles]
        self.obstacles = list(obstacles)
        self.segments = np.ascontiguousarray(np.concatenate(pieces) if pieces else np.zeros((0, 5)), np.float64)

    def inside_obstacles(self, p: np.ndarray, margin: np.ndarray) -> np.ndarray:
        """``(n,) int``: the index of an obstacle each point is in (or within ``margin`` of), else -1."""
        return first_obstacle(self.obstacles, p, margin)


class AgentControl:
    """The World's agent methods (a mixin of :class:`oslecs.World`)."""

    @property
    def agents(self) -> Agents:
        if self._agents is None:
            self._agents = Agents(self.memory)
            self._agents.ground = self._ground
        return self._agents

    def add_agents(self, ids: ArrayLike, *, radius: ArrayLike = 0.3, speed: ArrayLike = 1.3,
                   max_speed: ArrayLike | None = None, max_accel: ArrayLike = 3.0, turn_rate: ArrayLike = 270.0,
                   gait=None, heading: ArrayLike | None = None) -> None:
        """Make characters agents: from the next :meth:`step` on, their placements follow their
        agents (position on the ground, heading) and, with a ``gait``
        (:func:`oslecs.locomotion.gait`), their locomotion layers follow their speed.

        Parameters (a number, or one per id)
        ----------
        radius : metres; speed : preferred speed, m/s; max_speed : m/s (default 1.5 x speed, at
        least speed + 0.5); max_accel : m/s^2 toward the preferred velocity; turn_rate : degrees per
        second. heading : the direction each faces now, degrees about +y (0: +z); default: the
        direction its model's forward axis (the gait's, else +z) points in its placement.

        The agent starts where the character's placement is (its x and z; its y is kept as the
        height over the ground). Agents spawned inside an obstacle are refused; overlapping agents
        are pushed apart by the avoidance over the next frames.
        """
        ids = self._check_ids(ids)
        if len(ids) == 0:
            return
        ag = self.agents
        if np.any(ag.rows_of(ids) >= 0):
            raise ApiError(f"add_agents: entity {int(ids[ag.rows_of(ids) >= 0][0])} is an agent already")
        n = len(ids)
        r = self._numbers(ids, radius, "radius", "a radius in metres")
        s = self._numbers(ids, speed, "speed", "a speed in m/s")
        for what, v in (("radius", r), ("speed", s)):
            if np.any(v <= 0) or np.any(v > 1e3):
                raise ApiError(f"{what}: expected positive numbers (at most 1000), got {np.unique(v)[:5].tolist()}")
        ms = np.maximum(1.5 * s, s + 0.5) if max_speed is None else self._numbers(ids, max_speed, "max_speed", "m/s")
        if np.any(ms < s):
            raise ApiError("max_speed: must be at least the preferred speed of each agent")
        acc = self._numbers(ids, max_accel, "max_accel", "m/s^2")
        turn = self._numbers(ids, turn_rate, "turn_rate", "degrees per second")
        if np.any(acc <= 0) or np.any(turn <= 0):
            raise ApiError("max_accel, turn_rate: expected positive numbers")
        place = np.empty((n, 4, 4))
        models = []
        slots = self._entities.slot[ids]
        for slot in np.unique(slots):
            table = self._table_list[int(slot)]
            sel = slots == slot
            place[sel] = table.columns["placement"][self._entities.row[ids[sel]]]
            models.append((table, sel))
        pos = place[:, [0, 2], 3]
        inside = ag.inside_obstacles(pos, r)
        if np.any(inside >= 0):
            k = int(np.argmax(inside >= 0))
            raise ApiError(f"add_agents: {int(np.sum(inside >= 0))} agent(s) start inside or within their radius of "
                           f"an obstacle (the first: entity {int(ids[k])} at {np.round(pos[k], 3).tolist()}, "
                           f"obstacle {int(inside[k])})")
        linear = place[:, :3, :3]
        if heading is None:
            fwd = np.tile([0.0, 0.0, 1.0], (n, 1)) if gait is None else np.tile(gait.forward, (n, 1))
            f = np.einsum("nij,nj->ni", linear, fwd)
            h = np.arctan2(f[:, 0], f[:, 2])
            h = np.where(np.hypot(f[:, 0], f[:, 2]) > 1e-9, h, 0.0)
        else:
            h = np.radians(self._numbers(ids, heading, "heading", "degrees"))
        c, sn = np.cos(-h), np.sin(-h)
        rot = np.zeros((n, 3, 3))
        rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, sn, 1.0, -sn, c
        base = rot @ linear  # R_y(-h) L: the linear part at heading 0
        if gait is not None:
            for table, _ in models:
                gait.check(table.model)
        start = ag.count
        ag.reserve(max(start + n, 2 * ag.capacity))
        stop = start + n
        cols = ag.columns
        for name, (_, dtype, fill) in agent_column_specs().items():
            cols[name][start:stop] = fill
        cols["agent_entity"][start:stop] = ids
        cols["agent_position"][start:stop] = pos
        cols["agent_heading"][start:stop] = h
        cols["agent_radius"][start:stop] = r
        cols["agent_speed"][start:stop] = s
        cols["agent_max_speed"][start:stop] = ms
        cols["agent_max_accel"][start:stop] = acc
        cols["agent_turn_rate"][start:stop] = np.radians(turn)
        cols["agent_key"][start:stop] = ids
        cols["agent_base"][start:stop] = base
        cols["agent_height"][start:stop] = place[:, 1, 3] - (0.0 if ag.ground is None else
                                                              ag.ground.height(pos[:, 0], pos[:, 1]))
        cols["agent_target"][start:stop] = pos
        ag.count = stop
        if len(ag.row_of) < self._entities.next_id:
            grown = np.full(max(self._entities.next_id, 2 * len(ag.row_of)), -1, np.int64)
            grown[: len(ag.row_of)] = ag.row_of
            ag.row_of = grown
        ag.row_of[ids] = np.arange(start, stop)
        ag.version += 1
        if gait is not None:
            for table, sel in models:
                gait.attach(self, ids[sel])

    def set_goals(self, ids: ArrayLike, goal, *, seed: int = 0) -> None:
        """Give agents a goal: :class:`Point`, :class:`Waypoints`, :class:`Path`, :class:`Wander`
        or :class:`Exits` (None: stand still). ``seed`` draws the lanes on a path (and the wander
        targets); draws depend on each agent's entity id, not on who else got the goal.

        A goal inside an obstacle is refused (ApiError)."""
        ids = self._check_ids(ids)
        ag = self.agents
        rows = ag.rows_of(ids)
        if np.any(rows < 0):
            raise ApiError(f"set_goals: entity {int(ids[rows < 0][0])} is not an agent (World.add_agents first)")
        cols = ag.columns
        if goal is None:
            cols["agent_goal"][rows] = -1
            return
        if not isinstance(goal, GOALS):
            raise ApiError(f"set_goals: expected Point, Waypoints, Path, Wander or Exits from oslecs.agents, "
                           f"got {type(goal).__name__}")
        kind, points, param = goal.encode()
        _positive(param[0], f"{type(goal).__name__}.reach")
        if kind == PATH:
            _positive(param[1], "Path.lookahead")
            if np.all(np.linalg.norm(np.diff(points, axis=0), axis=1) == 0):
                raise ApiError("Path.points: the path has no length (every point the same)")
        hit = ag.inside_obstacles(points, np.zeros(len(points))) if kind != WANDER else np.full(len(points), -1)
        if np.any(hit >= 0):  # (a wander area may hold obstacles: its targets are not checked)
            k = int(np.argmax(hit >= 0))
            raise ApiError(f"set_goals: {type(goal).__name__} point {np.round(points[k], 3).tolist()} is inside "
                           f"obstacle {int(hit[k])}")
        if kind == EACH and len(points) != len(ids):
            raise ApiError(f"Point.at: {len(points)} points for {len(ids)} agents; give one point, or one per agent")
        g = ag.goals.add(kind, points, param, int(seed))
        cols["agent_goal"][rows] = g
        cols["agent_cursor"][rows] = np.arange(len(ids)) if kind == EACH else 0
        cols["agent_arrived"][rows] = 0
        if kind == PATH and getattr(goal, "width", 0.0):
            from .random import uniform01

            width = float(goal.width)
            if not math.isfinite(width) or width < 0:
                raise ApiError(f"Path.width: expected a width in metres >= 0, got {goal.width!r}")
            cols["agent_lateral"][rows] = (uniform01(int(seed), "path.lane", ids) - 0.5) * width
        else:
            cols["agent_lateral"][rows] = 0.0

    def set_obstacles(self, obstacles) -> None:
        """The static obstacles agents walk around (:class:`Circle`, :class:`Polygon`,
        :class:`Rectangle`, :class:`Wall`), replacing any before."""
        self.agents.set_obstacles(list(obstacles))

    def set_avoidance(self, **settings) -> None:
        """Change ORCA's parameters (:class:`AvoidanceSettings`: neighbour_distance, max_neighbours,
        horizon, obstacle_horizon)."""
        s = self.agents.settings
        for key, value in settings.items():
            if not hasattr(s, key):
                raise ApiError(f"set_avoidance: unknown setting {key!r}; known: {', '.join(vars(s))}")
            if key == "max_neighbours":
                if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= 64:
                    raise ApiError(f"max_neighbours: expected a whole number from 1 to 64, got {value!r}")
                value = int(value)
            else:
                value = _positive(value, key)
            setattr(s, key, value)

    def agent_state(self, ids: ArrayLike | None = None) -> dict:
        """Agents' state as arrays (copies), in agent order or in the order of ``ids``: ``entity``,
        ``position (n, 2)`` (x, z), ``velocity (n, 2)``, ``heading`` (radians, 0 faces +z),
        ``radius``, ``speed`` (preferred), ``max_speed``, ``goal`` (-1: none), ``arrived`` (bool),
        ``target (n, 2)`` (the point steered for)."""
        ag = self.agents
        rows = np.arange(ag.count) if ids is None else ag.rows_of(self._check_ids(ids))
        if np.any(rows < 0):
            raise ApiError("agent_state: some of the ids are not agents")
        c = ag.columns
        return {"entity": c["agent_entity"][rows].copy(), "position": c["agent_position"][rows].copy(),
                "velocity": c["agent_velocity"][rows].copy(), "heading": c["agent_heading"][rows].copy(),
                "radius": c["agent_radius"][rows].copy(), "speed": c["agent_speed"][rows].copy(),
                "max_speed": c["agent_max_speed"][rows].copy(), "goal": c["agent_goal"][rows].copy(),
                "arrived": c["agent_arrived"][rows].astype(bool), "target": c["agent_target"][rows].copy()}

    # -- the agents' part of the frame ------------------------------------------------------------
    def _remove_agents(self, ids: np.ndarray) -> None:
        """Drop the agents of ``ids`` (characters being despawned), compacting the rows."""
        ag = self._agents
        if ag is None or ag.count == 0:
            return
        rows = ag.rows_of(ids)
        rows = np.sort(rows[rows >= 0])
        if not len(rows):
            return
        keep = np.ones(ag.count, bool)
        keep[rows] = False
        order = np.flatnonzero(keep)
        for arr in ag.columns.values():
            arr[: len(order)] = arr[order]
        ag.row_of[ids[ids < len(ag.row_of)]] = -1
        ag.count = len(order)
        ag.row_of[ag.columns["agent_entity"][: ag.count]] = np.arange(ag.count)
        ag.version += 1

    def _drive_groups(self):
        """``[(table, agent rows, table rows)]`` of the agents, by model (cached while no row moves)."""
        ag = self._agents
        key = (ag.version, self._structure)
        if ag._drive_groups is None or ag._drive_groups[0] != key:
            ent = ag.columns["agent_entity"][: ag.count]
            slots = self._entities.slot[ent]
            groups = []
            for slot in np.unique(slots):
                sel = np.flatnonzero(slots == slot)
                groups.append((self._table_list[int(slot)], sel.astype(np.int64),
                               self._entities.row[ent[sel]].astype(np.int64)))
            ag._drive_groups = (key, groups)
        return ag._drive_groups[1]

    def _step_agents(self, dt: float, timings: dict | None) -> None:
        from systems.schedule import AGENT_FRAME

        ag = self._agents
        if ag is None or ag.count == 0:
            return
        ag.groups = self._drive_groups()
        for stage in AGENT_FRAME:
            if timings is None:
                stage.run(ag, dt)
            else:
                start = _time.perf_counter()
                stage.run(ag, dt)
                timings[stage.name] = timings.get(stage.name, 0.0) + (_time.perf_counter() - start)


def warn_root_motion(model_name: str, clip: str, speed: float) -> None:
    warnings.warn(f"{model_name!r}: clip {clip!r} moves its root {speed:.2f} m/s; driven by an agent the character "
                  "would move twice: use oslecs.locomotion.in_place(model) for agents", stacklevel=3)
