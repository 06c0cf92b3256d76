"""A humanoid body as roles: the :class:`Profile` of a skeleton, and the body frame (up, forward,
left) its roles give (found by :mod:`oslecs.profile`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .joint_names import ARM_ROLES, LEG_ROLES

SIDES = ("left", "right")
LIMB_ROLES = ARM_ROLES + LEG_ROLES
#: Every role a profile can hold, in display order (spine and neck are chains: spine_0, ...).
ROLES = ("hips", "spine", "chest", "neck", "head") + tuple(f"{s}_{r}" for s in SIDES for r in LIMB_ROLES)
_AXES = np.array([[0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1], [1, 0, 0], [-1, 0, 0]], dtype=np.float64)
_AXIS_NAMES = {"+Y": 0, "+Z": 1, "-Y": 2, "-Z": 3, "+X": 4, "-X": 5}
_SNAP_COS = np.cos(np.radians(30.0))


@dataclass(frozen=True, eq=False)
class Profile:
    """The humanoid roles found in one skeleton.

    Attributes
    ----------
    roles : dict of str to int
        ``"hips"``, ``"chest"``, ``"head"``, ``"left_hand"``, ... -> joint index.
    chains : dict of str to tuple of int
        ``"spine"`` (between hips and chest) and ``"neck"`` (between chest and head), bottom up.
    up, forward, left : (3,) float64
        Unit axes of the figure in the reference pose (snapped to a coordinate axis when within
        30 degrees of one).
    positions : (J, 3) float64
        Joint positions of the reference pose.
    reference : str
        ``"rest"`` or ``"clip NAME at 0 s"``; ``reference_clip`` is that clip's name or None.
    notes : dict of str to str
        Why each role got its joint.
    confidence : dict of str to float
        Per role, 0..1: names that agree with the structure give about 1, structure alone about
        0.55, a name alone (no structure found for it) 0.5, a name that says another role or
        side 0.3-0.45.
    ik_feet : tuple of str
        Sides whose foot does not hang from its lower leg (an IK-target foot).
    candidates : (J,) bool
        Joints that could play a role (deforming, not helpers).
    """

    roles: dict
    chains: dict
    up: np.ndarray
    forward: np.ndarray
    left: np.ndarray
    positions: np.ndarray
    reference: str = "rest"
    reference_clip: str | None = None
    notes: dict = field(default_factory=dict)
    score: float = 0.0
    confidence: dict = field(default_factory=dict)
    ik_feet: tuple = ()
    candidates: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return "hips" in self.roles

    @property
    def upright(self) -> bool | None:
        """A standing figure: from the feet the legs and from the hips the spine go the same way
        (within 50 degrees; a quadruped's spine is at right angles to its legs). None when the
        profile lacks the hips, the head (or chest) or the legs to tell."""
        r, p = self.roles, self.positions
        top = r.get("head", r.get("chest"))
        feet = _lower_joints(r)
        if "hips" not in r or top is None or not feet:
            return None
        spine, legs = p[top] - p[r["hips"]], p[r["hips"]] - np.mean(p[feet], axis=0)
        n = np.linalg.norm(spine) * np.linalg.norm(legs)
        return bool(n > 0 and spine @ legs / n > np.cos(np.radians(50)))

    def feet(self) -> list:
        """Indices of the foot and toe joints found (any side)."""
        return [self.roles[f"{s}_{r}"] for s in SIDES for r in ("foot", "toe") if f"{s}_{r}" in self.roles]

    def role_of(self, joint: int) -> str:
        """The role ``joint`` plays (``"spine_1"`` for a chain member), or ``""``."""
        for role, j in self.roles.items():
            if j == joint:
                return role
        for chain in ("spine", "neck"):
            if joint in self.chains.get(chain, ()):
                return f"{chain}_{self.chains[chain].index(joint)}"
        return ""

    def joints(self, roles) -> list:
        """Joint indices of ``roles`` in order; ``"spine"`` and ``"neck"`` expand to their chains.
        A role the profile lacks is left out."""
        out = []
        for r in roles:
            if r in ("spine", "neck"):
                out.extend(self.chains.get(r, ()))
            elif r in self.roles:
                out.append(self.roles[r])
        return out


def _perp(v, up):
    return v - up * (v @ up)


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v * 0.0


def _snap(v):
    v = _unit(v)
    k = int(np.argmax(_AXES @ v))
    return _AXES[k].copy() if _AXES[k] @ v > _SNAP_COS else v


def body_up(positions: np.ndarray, roles: dict) -> np.ndarray:
    """Up of the figure from its roles: feet to hips to chest to head (unsnapped)."""
    p = positions
    up = np.zeros(3)
    hips = roles.get("hips")
    top = roles.get("head", roles.get("chest", roles.get("neck")))
    if hips is not None and top is not None:
        up += _unit(p[top] - p[hips])
    feet = _lower_joints(roles)
    if hips is not None and feet:
        up += _unit(p[hips] - np.mean(p[feet], axis=0))
    return _unit(up)


def _lower_joints(roles) -> list:
    """Both feet, else both knees (lower legs), else whichever of them there are."""
    for r in ("foot", "lower_leg"):
        both = [roles[f"{s}_{r}"] for s in SIDES if f"{s}_{r}" in roles]
        if len(both) == 2:
            return both
    return [roles[f"{s}_{r}"] for s in SIDES for r in ("foot", "lower_leg") if f"{s}_{r}" in roles][:1]


def body_frame(positions: np.ndarray, roles: dict, up_hint: str | None = None) -> tuple:
    """``(up, forward, left)`` unit axes of a figure from its roles (``left`` and ``right``
    limbs named by the roles), snapped to coordinate axes within 30 degrees.

    Up: :func:`body_up`. Left: from the right to the left limbs (upper legs, upper arms,
    clavicles, hands, feet). Forward: ``left x up``. Without any sided pair the forward is the
    conventional one for the up axis (+Z for Y up, -Y for Z up).
    """
    p = np.asarray(positions, np.float64)
    up = body_up(p, roles)
    if not up.any():
        up = _AXES[_AXIS_NAMES.get(up_hint, 0)].copy()
    up = _snap(up)
    lat = np.zeros(3)
    for r in ("upper_leg", "upper_arm", "clavicle", "foot", "hand", "lower_leg", "forearm"):
        a, b = roles.get(f"left_{r}"), roles.get(f"right_{r}")
        if a is not None and b is not None:
            lat += _unit(_perp(p[a] - p[b], up))
    if np.linalg.norm(lat) < 1e-6:
        fwd = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.5 else np.array([0.0, -1.0, 0.0])
        fwd = _unit(_perp(fwd, up))
        if not fwd.any():
            fwd = _unit(_perp(np.array([1.0, 0, 0]), up))
    else:
        fwd = np.cross(_unit(lat), up)
    fwd = _snap(_perp(_snap(fwd), up))
    return up, fwd, np.cross(up, fwd)
