"""Feet that grip the ground: :meth:`World.plant_feet` and :meth:`World.set_ground`.

:meth:`~FeetControl.plant_feet` gives characters a feet group (:class:`FeetGroup`, one per
table) that the frame's ``plant_feet`` stage (:mod:`systems.feet`) runs after forward
kinematics: planted feet are locked where they touched down, feet follow the ground's height
field, the hips drop so the lower foot reaches, and two-bone IK bends the legs to match.
:meth:`~FeetControl.set_ground` sets the ground (:class:`oslecs.ground.HeightField`, or None
for flat) that agents stand on and planted feet follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .errors import ApiError
from .ground import HeightField
from .ik import rest_bend

__all__ = ["FeetControl", "FeetGroup", "leg_chains"]

_STATE = (("lock", 4, np.float64, 0.0), ("weight", 0, np.float64, 0.0), ("state", 0, np.int8, 0),
          ("target", 5, np.float64, 0.0), ("prev", 3, np.float64, 0.0))


@dataclass
class FeetGroup:
    """A table's feet-planting characters, their legs and their per-leg state.

    Attributes
    ----------
    entities, rows : (m,) int64 (kept in step with the table by the World)
    legs : (L, 4) int32, per leg: upper leg, lower leg, foot (ankle), toe (-1: none)
    bend : (L, 3) float64, the knee's bend direction in the upper leg's rest frame (a straight leg)
    sole : (L, 2) float64, the ankle's and the toe's planted heights over the floor (model units,
        from the clips)
    length : (L,) float64, thigh + shin (model units)
    hips_below : (H,) int32, the hips and every joint below (lowered with the pelvis); empty: none
    below : (B,) int32, joints below the legs' joints that are not theirs (recomputed after the IK)
    settings : (m, 3) float64, per character: lock (0/1), tilt (0..1), pelvis (0/1)
    lock (m, L, 4), weight (m, L), state (m, L) int8, target (m, L, 5), prev (m, L, 3), last (m,),
    pelvis (m,) : the stage's state: the ankle's and the toe's lock points (x, z), the lock's
        weight, free / locked / releasing / stepping (:mod:`systems.feet`), the ankle's target (x, y, z)
        and where the ground's slope for the foot's tilt is taken (x, z),
        the last animated pivot (ankle or toe), the time of the last update (NaN before the
        first), the hips' offset
    """

    entities: np.ndarray
    rows: np.ndarray
    legs: np.ndarray
    bend: np.ndarray
    sole: np.ndarray
    length: np.ndarray
    hips_below: np.ndarray
    below: np.ndarray
    settings: np.ndarray
    lock: np.ndarray = None
    weight: np.ndarray = None
    state: np.ndarray = None
    target: np.ndarray = None
    prev: np.ndarray = None
    last: np.ndarray = None
    pelvis: np.ndarray = None
    members_all: np.ndarray = None

    def __post_init__(self):
        m, n_legs = len(self.entities), len(self.legs)
        for name, width, dtype, fill in _STATE:
            if getattr(self, name) is None:
                setattr(self, name, np.full((m, n_legs, width) if width else (m, n_legs), fill, dtype))
        if self.last is None:
            self.last = np.full(m, np.nan)
        if self.pelvis is None:
            self.pelvis = np.zeros(m)
        self.members_all = np.arange(m, dtype=np.int64)

    def _arrays(self) -> tuple:
        return ("entities", "rows", "settings", "last", "pelvis") + tuple(s[0] for s in _STATE)

    def keep(self, mask) -> None:
        """Keep only the characters where ``mask (m,) bool`` is true (``rows`` are set by the caller)."""
        mask = np.asarray(mask, bool)
        for name in self._arrays():
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[mask]))
        self.members_all = np.arange(len(self.entities), dtype=np.int64)

    def extend(self, other: FeetGroup) -> None:
        """Add ``other``'s characters (same legs) to this group."""
        for name in self._arrays():
            setattr(self, name, np.ascontiguousarray(np.concatenate([getattr(self, name), getattr(other, name)])))
        self.members_all = np.arange(len(self.entities), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.entities)


def leg_chains(model, legs=None, profile=None) -> np.ndarray:
    """``(L, 4) int32``: (upper, lower, foot, toe or -1) of each leg; ``legs``: a list of 3 or 4
    joint names each (default: the left and right legs of the model's humanoid profile,
    ``profile`` if it is already made)."""
    sk = model.skeleton
    if legs is None:
        from .profile import model_profile

        roles = (profile if profile is not None else model_profile(model)).roles
        out = []
        for side in ("left", "right"):
            need = [f"{side}_{r}" for r in ("upper_leg", "lower_leg", "foot")]
            missing = [r for r in need if r not in roles]
            if missing:
                raise ApiError(f"plant_feet: model {model.name!r}: no {', '.join(missing)} found in its skeleton; "
                               "give legs=[[upper, lower, foot(, toe)], ...] by joint name")
            out.append([roles[r] for r in need] + [roles.get(f"{side}_toe", -1)])
        return np.asarray(out, np.int32)
    out = []
    for k, leg in enumerate(legs):
        names = [leg] if isinstance(leg, str) else list(leg)
        if len(names) not in (3, 4):
            raise ApiError(f"plant_feet: legs[{k}]: expected 3 or 4 joint names (upper, lower, foot, toe), "
                           f"got {names!r}")
        idx = []
        for name in names:
            idx.append(int(sk.joint(name, f"plant_feet: legs[{k}]")))
        u, m, e = idx[:3]
        if m not in sk.descendants(u).tolist():
            raise ApiError(f"plant_feet: legs[{k}]: {names[1]!r} is not below {names[0]!r}")
        out.append(idx + [-1] * (4 - len(idx)))
    if not out:
        raise ApiError("plant_feet: legs: expected at least one leg")
    return np.asarray(out, np.int32)


def _leg_data(model, legs, up, forward) -> tuple:
    """``(bend (L, 3), sole (L, 2), length (L,))`` of a model's legs; heights along ``up``, the
    model-space direction its placement turns to world +y; a leg straight at rest bends its knee
    towards ``forward``."""
    from .table import sample_world

    sk = model.skeleton
    up = np.asarray(up, np.float64)
    fwd = np.asarray(forward, np.float64)
    rest = sk.rest_world[:, :3, 3]
    bend, sole, length = np.zeros((len(legs), 3)), np.zeros((len(legs), 2)), np.zeros(len(legs))
    lows = [[] for _ in legs]
    for clip in model.clips.values():
        times = np.linspace(0.0, clip.duration, max(2, min(120, int(clip.duration * 30) + 1)))
        m = sample_world(model, clip.name, times)[:, :, :3, 3] @ up
        for k, (_, _, e, t) in enumerate(legs):
            lows[k].append([np.percentile(m[:, e], 5), np.percentile(m[:, e if t < 0 else t], 5)])
    for k, (u, m, e, t) in enumerate(legs):
        length[k] = np.linalg.norm(rest[m] - rest[u]) + np.linalg.norm(rest[e] - rest[m])
        if lows[k]:
            sole[k] = np.median(np.asarray(lows[k]), axis=0)
        else:
            sole[k] = rest[e] @ up, rest[e if t < 0 else t] @ up
        b = rest_bend(sk, u, m, e)
        if b is None:
            b = fwd  # a straight leg at rest: knees bend forward
        local = np.linalg.solve(sk.rest_world[u, :3, :3], b)
        bend[k] = local / max(np.linalg.norm(local), 1e-12)
    return bend, sole, length


class FeetControl:
    """The World's feet and ground methods (a mixin of :class:`oslecs.World`)."""

    @property
    def ground(self) -> HeightField | None:
        """The ground (:class:`oslecs.ground.HeightField`), or None: flat at y = 0."""
        return self._ground

    def set_ground(self, ground: HeightField | None) -> None:
        """Make ``ground`` (a :class:`oslecs.ground.HeightField`, or None: flat at y = 0) the
        world's ground from the next :meth:`step` on: agents stand on it and planted feet
        (:meth:`plant_feet`) follow it. Characters that are not agents keep their placements."""
        if ground is not None and not isinstance(ground, HeightField):
            raise ApiError(f"set_ground: expected an oslecs.ground.HeightField or None, got {type(ground).__name__}")
        self._ground = None if ground is None or ground.is_flat() and ground.heights[0, 0] == 0.0 else ground
        for table in self._table_list:
            table.ground = self._ground
        if self._agents is not None:
            self._agents.ground = self._ground

    def plant_feet(self, ids: ArrayLike, *, lock: bool = True, tilt: float = 1.0, pelvis: bool = True,
                   legs=None) -> None:
        """Plant the feet of characters ``ids`` (all of one model) from the next :meth:`step` on
        (the ``plant_feet`` stage, :mod:`systems.feet`).

        Parameters
        ----------
        lock : hold a foot where it touched down until it lifts (no foot sliding)
        tilt : 0..1, how far a planted foot turns from level towards the ground's slope
        pelvis : lower the hips so that the lower foot reaches the ground
        legs : joint names per leg, ``[[upper, lower, foot(, toe)], ...]``; default: the model's
            humanoid left and right legs (an ApiError names what is missing)

        Calling it again for characters that have planted feet sets their options anew.
        """
        ids, table, rows = self._one_model(ids, "plant_feet")
        if table is None:
            raise ApiError("plant_feet: ids must be one or more characters of one model")
        try:
            tilt = float(tilt)
        except (TypeError, ValueError):
            tilt = float("nan")
        if not 0.0 <= tilt <= 1.0:
            raise ApiError(f"plant_feet: tilt: expected a number from 0 to 1, got {tilt!r}")
        from .profile import model_profile

        old = table.feet
        prof = model_profile(table.model) if legs is None or old is None else None  # (made once: 20-40 ms)
        chains = leg_chains(table.model, legs, prof)
        settings = np.tile([float(bool(lock)), tilt, float(bool(pelvis))], (len(ids), 1))
        if old is not None:
            if not np.array_equal(old.legs, chains):
                raise ApiError("plant_feet: these characters' model plants other legs already; one set of legs per "
                               "model")
            have = np.isin(ids, old.entities)
            at = {int(e): k for k, e in enumerate(old.entities)}
            for k in np.flatnonzero(have):
                old.settings[at[int(ids[k])]] = settings[k]
            if not have.all():
                old.extend(FeetGroup(ids[~have].astype(np.int64), rows[~have].astype(np.int64), chains, old.bend,
                                     old.sole, old.length, old.hips_below, old.below, settings[~have]))
            return
        sk = table.model.skeleton
        # heights are measured as the stage sees them: along what the placement turns up
        row = np.asarray(table.columns["placement"][rows[0], 1, :3], np.float64)
        up = row / np.linalg.norm(row) if np.linalg.norm(row) > 1e-12 else np.array([0.0, 1.0, 0.0])
        bend, sole, length = _leg_data(table.model, chains, up, prof.forward)
        hips = prof.roles.get("hips")
        hips_below = (np.zeros(0, np.int32) if hips is None else
                      np.concatenate([[hips], sk.descendants(hips)]).astype(np.int32))
        own = set(chains[:, :3].reshape(-1).tolist())
        below = np.asarray(sorted({int(d) for j in own for d in sk.descendants(j)} - own), np.int32)
        table.feet = FeetGroup(ids.astype(np.int64), rows.astype(np.int64), chains, bend, sole, length, hips_below,
                               below, settings)

    def stop_planting_feet(self, ids: ArrayLike) -> None:
        """Stop planting the feet of ``ids`` (their legs play as animated from the next step)."""
        ids = self._check_ids(ids)
        for table in self._table_list:
            g = table.feet
            if g is not None:
                g.keep(~np.isin(g.entities, ids))
                if not len(g):
                    table.feet = None

    def _update_feet(self, slot) -> None:
        """After a despawn: the feet group of table ``slot`` keeps its live characters' rows."""
        g = self._table_list[slot].feet
        if g is not None:
            g.keep(self._entities.alive(g.entities))
            g.rows = self._entities.row[g.entities].astype(np.int64)
