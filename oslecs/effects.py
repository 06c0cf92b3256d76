"""Function-controlled effects: parametrised numba functions of (time, parameters, pose) on joints.

An effect kind (:class:`EffectKind`) is a numba-compiled function plus named, documented
parameters. :meth:`oslecs.World.add_effect` attaches it to a set of characters of one model and
a set of joints, which makes an :class:`EffectGroup`: a small struct-of-arrays table (one row per
character: its entity, its table row, its parameter values). Every frame, the stages in
:mod:`systems.effects` run each group in one parallel kernel over its characters, never as a
Python call per character.

Stages
------
``"pre"`` effects run after ``blend_layers`` and change the local pose (rotation, translation,
scale) before forward kinematics. ``"post"`` effects run after ``local_to_model`` and change a
joint's world matrix; the stage then re-propagates to that joint's descendants only,
``M[d] = M[parent[d]] @ local(d)`` in increasing index order, not to the whole skeleton.

The effect function
-------------------
A kind's ``function`` is an ``@numba.njit`` function with exactly this signature::

    pre:  fn(time, phase, params, k, joint_data, translation, rotation, scale) -> None
    post: fn(time, phase, params, k, joint_data, world) -> None
    post, scope="chain": fn(time, phase, params, joint_data, joints, pose) -> None

A ``"chain"`` post-effect is called once per character for all its joints together (an IK
solve needs the hip, knee and ankle at once): ``joint_data`` is the whole ``(K, D)`` array,
``joints (K,) int32`` the skeleton indices and ``pose (J, 4, 4) float32`` the character's world
matrices; it may change the world matrices of its own joints, and the stage then recomputes
every other joint below them from its local pose. :mod:`oslecs.ik` holds the solvers the
built-in ``two_bone_ik`` and ``aim_chain`` kinds use.

``time`` : float64
    World time in seconds (:attr:`oslecs.World.time` as of this step).
``phase`` : float64
    The character's gait phase in ``[0, 1]``: layer 0's sample time divided by its clip's
    duration (0 without a clip or for a zero-length clip).
``params`` : (P,) float32
    This character's parameter row: the kind's :class:`Param` values in declaration order (a
    parameter of size n takes n slots), followed by ``random_per_joint`` uniform numbers in
    ``[0, 1)`` per joint of the group (slot ``P0 + random_per_joint * k + c``, ``P0`` = the sum of
    the parameter sizes), drawn once from the seed when the effect is attached.
``k`` : int
    Index of the joint within the group (0..K-1), not the skeleton index.
``joint_data`` : (D,) float32
    Row ``k`` of what the kind's ``joint_data`` callable computed when the effect was attached
    (e.g. an axis expressed in the joint's frame, a weight).
``translation (3,)``, ``rotation (4,)`` xyzw, ``scale (3,)`` : float32, modified in place
    The joint's local pose (``local = T @ R @ S``).
``world`` : (4, 4) float32, modified in place
    The joint's world matrix (placement included, column vectors); keep it affine.

The function must not allocate arrays (it runs for every character, joint and frame) and must
only write its own arguments. Helpers for the usual changes: :func:`rotate_local` (a rotation in
the joint's own frame, ``q <- q * r``) and :func:`rotate_world` (a rotation of a world matrix
about the joint's origin).

Writing one
-----------
>>> from numba import njit
>>> @njit
... def nod(time, phase, params, k, joint_data, translation, rotation, scale):
...     rotate_local(rotation, 1.0, 0.0, 0.0, params[0] * math.sin(6.28318 * time))
>>> kind = EffectKind("nod", "pre", nod, params=(Param("amplitude", 0.2, "radians", "nod angle"),))
>>> world.register_effect(kind)                                               # doctest: +SKIP
>>> world.add_effect(ids, "nod", joints=["Head"], amplitude=Uniform(0.1, 0.3))  # doctest: +SKIP

``examples/custom_effect.py`` is a complete, runnable example. The built-in library is
:data:`BUILTIN_EFFECTS` (:mod:`oslecs.effects_library`): ``lean``, ``sway``, ``limp``,
``look_at``, ``jitter``, ``proportions``, ``two_bone_ik``, ``aim_chain``.

Per-character values
--------------------
Each parameter is given to ``add_effect`` as a number, a per-character array ``(m,)`` (or
``(m, size)``; a ``(size,)`` vector is the same for everyone), or a distribution from
:mod:`oslecs.random` drawn with the effect's ``seed`` from stream ``"<kind>.<param>"`` and the
characters' ``keys``: same seed and keys, bit-identical values; a new key does not change the
others. Two groups of the same kind with the same seed and keys draw the same values: give them
different seeds.
"""

from __future__ import annotations

import inspect
import math
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from .errors import ApiError, did_you_mean
from .random import draw_value, uniform01

if TYPE_CHECKING:
    from .model import Model, Skeleton

__all__ = ["EFFECT_JIT", "EffectGroup", "EffectKind", "Option", "Param", "create_group",
           "find_joints", "local_axes", "resolve_joints", "rest_frames", "role_joints", "rotate_local", "rotate_world",
           "subtree"]

STAGES = ("pre", "post")
SCOPES = ("joint", "chain")
_ARITY = {("pre", "joint"): 8, ("post", "joint"): 6, ("post", "chain"): 6}
_SIGNATURE = {("pre", "joint"): "fn(time, phase, params, k, joint_data, translation, rotation, scale)",
              ("post", "joint"): "fn(time, phase, params, k, joint_data, world)",
              ("post", "chain"): "fn(time, phase, params, joint_data, joints, pose)"}

#: Options of the functions of the built-in kinds (no cache: each is compiled into its kind's own
#: stage kernels, systems.effects._kernels, which numba cannot cache).
EFFECT_JIT = dict(nogil=True, fastmath=True)


@dataclass(frozen=True)
class Param:
    """A per-character parameter of an effect kind: ``size`` float slots of the parameter row."""

    name: str
    default: object
    unit: str
    doc: str
    size: int = 1


@dataclass(frozen=True)
class Option:
    """A static option of an effect kind, passed to its ``joint_data`` callable when attached.

    The value given to ``add_effect`` is converted to a float array of the default's shape.
    """

    name: str
    default: object
    doc: str


def _all_joints(skeleton) -> list:
    return list(skeleton.names)


def _no_joint_data(skeleton, joints, options) -> np.ndarray:
    return np.zeros((len(joints), 1), np.float32)


@dataclass(frozen=True, eq=False)
class EffectKind:
    """What an effect is: a numba function, its parameters and how it chooses and prepares joints.

    Attributes
    ----------
    name : str
        The name used in ``World.add_effect(ids, name, ...)`` (and, later, scene files).
    stage : "pre" or "post"
    function : numba dispatcher
        ``@njit`` function with the signature of the stage (see the module docstring).
    params : tuple of Param
        Per-character parameters, in parameter-row order.
    joint_data : callable ``(skeleton, joints (K,) int array, options dict) -> (K, D) array``
        Per-joint constants, computed once when the effect is attached (default: ``(K, 1)`` zeros).
    default_joints : callable ``skeleton -> list of joint names``
        Joints when ``add_effect`` gets none and the kind has no ``default_roles`` (default:
        every joint); raise ApiError when none fit.
    default_roles : tuple of str
        Humanoid roles (:data:`oslecs.profile.ROLES`: ``"head"``, ``"spine"`` (the chain),
        ``"left_upper_leg"``, ...) whose joints the kind takes by default, found in the model's
        humanoid profile (:func:`oslecs.profile.model_profile`) whatever the joints are called.
    scope : "joint" or "chain"
        ``"chain"``: a post-effect called once per character with all its joints (see above).
    options : tuple of Option
        Static options (axes, ...) for ``joint_data``.
    random_per_joint : int
        Uniform numbers per joint drawn per character from the seed (appended to the row).
    doc : str
    """

    name: str
    stage: str
    function: object
    params: tuple = ()
    joint_data: Callable = _no_joint_data
    default_joints: Callable = _all_joints
    options: tuple = ()
    random_per_joint: int = 0
    doc: str = ""
    default_roles: tuple = ()
    scope: str = "joint"

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ApiError(f"EffectKind: name must be a non-empty string, got {self.name!r}")
        if self.stage not in STAGES:
            raise ApiError(f"EffectKind {self.name!r}: stage must be 'pre' or 'post', got {self.stage!r}")
        if self.scope not in SCOPES or (self.scope == "chain" and self.stage != "post"):
            raise ApiError(f"EffectKind {self.name!r}: scope must be 'joint', or 'chain' for a post effect, "
                           f"got {self.scope!r}")
        key = (self.stage, self.scope)
        py = getattr(self.function, "py_func", None)
        if py is None or not hasattr(self.function, "compile"):
            raise ApiError(f"EffectKind {self.name!r}: function must be a numba @njit function with the signature "
                           f"{_SIGNATURE[key]}")
        n = len(inspect.signature(py).parameters)
        if n != _ARITY[key]:
            raise ApiError(f"EffectKind {self.name!r}: a {self.stage} effect function takes {_ARITY[key]} "
                           f"arguments, {_SIGNATURE[key]}; {py.__name__} takes {n}")
        object.__setattr__(self, "default_roles", tuple(self.default_roles))
        object.__setattr__(self, "params", tuple(self.params))
        object.__setattr__(self, "options", tuple(self.options))
        names = [p.name for p in self.params] + [o.name for o in self.options]
        for p in self.params:
            if not isinstance(p, Param) or int(p.size) < 1:
                raise ApiError(f"EffectKind {self.name!r}: params must be Param(...) with size >= 1, got {p!r}")
        if any(not isinstance(o, Option) for o in self.options):
            raise ApiError(f"EffectKind {self.name!r}: options must be Option(...)")
        dup = {x for x in names if names.count(x) > 1}
        if dup:
            raise ApiError(f"EffectKind {self.name!r}: parameter/option names repeat: {', '.join(sorted(dup))}")
        if int(self.random_per_joint) < 0:
            raise ApiError(f"EffectKind {self.name!r}: random_per_joint must be >= 0")

    def param_slices(self) -> dict:
        """name -> slice of the parameter row."""
        out, start = {}, 0
        for p in self.params:
            out[p.name] = slice(start, start + int(p.size))
            start += int(p.size)
        return out

    def describe(self) -> str:
        """One line per parameter and option: name, default, unit, meaning."""
        lines = [f"{self.name} ({self.stage}): {self.doc}".rstrip(": ")]
        lines += [f"  {p.name} = {p.default!r} [{p.unit}]: {p.doc}" for p in self.params]
        lines += [f"  {o.name} = {o.default!r} (static option): {o.doc}" for o in self.options]
        return "\n".join(lines)


@dataclass(eq=False)
class EffectGroup:
    """One effect attached to ``m`` characters of one model: a struct-of-arrays table.

    Attributes
    ----------
    kind : EffectKind
    joints : (K,) int32, skeleton indices
    joint_data : (K, D) float32
    entities : (m,) int64, rows : (m,) int64 (kept in step with the table by the World)
    keys : (m,) int64, the keys the draws used
    params : (m, P) float32, named columns via :meth:`param`
    descendant_start : (K + 1,) int32, descendants : (E,) int32
        For post effects: joint ``k``'s descendants are ``descendants[descendant_start[k]:
        descendant_start[k + 1]]`` in increasing order (empty for pre effects). For chain-scope
        effects ``descendants`` lists, in increasing order, every joint below the group's joints
        that is not one of them (what the stage recomputes after the call).
    """

    kind: EffectKind
    joints: np.ndarray
    joint_data: np.ndarray
    entities: np.ndarray
    rows: np.ndarray
    keys: np.ndarray
    params: np.ndarray
    seed: int = 0
    options: dict = field(default_factory=dict)
    descendant_start: np.ndarray = None
    descendants: np.ndarray = None

    def keep(self, mask) -> None:
        """Keep only the characters where ``mask (m,) bool`` is true (``rows`` are set by the caller)."""
        mask = np.asarray(mask, dtype=bool)
        self.entities = self.entities[mask]
        self.rows = self.rows[mask]
        self.keys = self.keys[mask]
        self.params = np.ascontiguousarray(self.params[mask])

    def param(self, name: str) -> np.ndarray:
        """``(m,)`` or ``(m, size)`` view of one named parameter's column(s)."""
        sl = self.kind.param_slices().get(name)
        if sl is None:
            raise ApiError(_unknown(self.kind, name))
        return self.params[:, sl] if sl.stop - sl.start > 1 else self.params[:, sl.start]

    def __len__(self) -> int:
        return len(self.entities)


# -- attaching ---------------------------------------------------------------------------------

def _unknown(kind: EffectKind, name: str) -> str:
    known = [p.name for p in kind.params] + [o.name for o in kind.options]
    hint = did_you_mean(name, known)
    listing = ", ".join(f"{p.name} [{p.unit}]" for p in kind.params) or "(none)"
    opts = f"; options: {', '.join(o.name for o in kind.options)}" if kind.options else ""
    return f"effect {kind.name!r}: unknown parameter {name!r}{hint}; its parameters: {listing}{opts}"


def resolve_joints(skeleton: Skeleton, joints, kind_name: str = "effect") -> np.ndarray:
    """Skeleton indices ``(K,) int32`` of joint names or indices (a name alone is one joint)."""
    if isinstance(joints, (str, int, np.integer)):
        joints = [joints]
    out = []
    for j in joints:
        if isinstance(j, (str, int, np.integer)) and not isinstance(j, bool):
            out.append(skeleton.joint(j, f"effect {kind_name!r}"))
        else:
            raise ApiError(f"effect {kind_name!r}: joints must be names or indices, got {j!r}")
    if not out:
        raise ApiError(f"effect {kind_name!r}: no joints given")
    if len(set(out)) != len(out):
        raise ApiError(f"effect {kind_name!r}: a joint is listed twice")
    return np.asarray(out, np.int32)


def _option_value(opt: Option, value, kind_name: str) -> np.ndarray:
    default = np.asarray(opt.default, dtype=np.float64)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ApiError(f"effect {kind_name!r}: option {opt.name} must be numbers, got {value!r}") from None
    if arr.shape != default.shape or not np.all(np.isfinite(arr)):
        raise ApiError(f"effect {kind_name!r}: option {opt.name} must be finite numbers of shape {default.shape}, "
                       f"got {value!r}")
    return arr


def create_group(kind: EffectKind, model: Model, entities: np.ndarray, rows: np.ndarray, *, joints=None,
                 seed: int = 0, keys: ArrayLike | None = None, params: dict | None = None) -> EffectGroup:
    """Validate and build the effect group of ``kind`` on characters ``entities`` at ``rows``.

    Raises ApiError (naming the kind) for unknown parameters (with a suggestion), bad joints,
    wrong-length arrays, non-finite values, bad keys or a seed that is not an integer.
    """
    sk = model.skeleton
    entities = np.asarray(entities, np.int64).reshape(-1)
    rows = np.asarray(rows, np.int64).reshape(-1)
    m = len(entities)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ApiError(f"effect {kind.name!r}: seed must be an integer, got {seed!r}")
    if keys is None:
        keys = np.arange(m, dtype=np.int64)
    else:
        keys = np.asarray(keys)
        if keys.shape != (m,) or (m and keys.dtype.kind not in "iu"):
            raise ApiError(f"effect {kind.name!r}: keys must be {m} integers (one per character), "
                           f"got {keys.dtype} {keys.shape}")
        keys = keys.astype(np.int64)
    params = dict(params or {})
    known_params = {p.name: p for p in kind.params}
    known_options = {o.name: o for o in kind.options}
    for name in params:
        if name not in known_params and name not in known_options:
            raise ApiError(_unknown(kind, name))
    if joints is None:
        joints = role_joints(model, kind.default_roles, kind.name) if kind.default_roles else kind.default_joints(sk)
    idx = resolve_joints(sk, joints, kind.name)
    options = {o.name: _option_value(o, params.get(o.name, o.default), kind.name) for o in kind.options}
    row = [draw_value(params.get(p.name, p.default), seed, f"{kind.name}.{p.name}", keys, int(p.size))
           for p in kind.params]
    for p, v in zip(kind.params, row):
        with np.errstate(over="ignore"):
            v32 = np.asarray(v, np.float64).astype(np.float32)
        if not np.all(np.isfinite(v32)):
            raise ApiError(f"effect {kind.name!r}: {p.name} must be finite numbers a float32 holds (|x| < 3.4e38)")
    r = int(kind.random_per_joint)
    for k, j in enumerate(idx):
        for c in range(r):
            row.append(uniform01(seed, f"{kind.name}/random", keys, int(j) * r + c)[:, None])
    values = np.concatenate(row, axis=1) if row else np.zeros((m, 0))
    if values.shape[1] == 0:
        values = np.zeros((m, 1))  # numba wants no zero-width rows to index; unused
    data = np.asarray(kind.joint_data(sk, idx.copy(), options), dtype=np.float64)
    if data.ndim != 2 or data.shape[0] != len(idx) or not np.all(np.isfinite(data)):
        raise ApiError(f"effect {kind.name!r}: joint_data must return finite (K={len(idx)}, D) values, "
                       f"got shape {data.shape}")
    if data.shape[1] == 0:
        data = np.zeros((len(idx), 1))
    if kind.scope == "chain":
        below = sorted(set().union(*(map(int, sk.descendants(int(j))) for j in idx)) - {int(j) for j in idx})
        start = np.array([0, len(below)], np.int32)
        desc = np.asarray(below, np.int32)
    elif kind.stage == "post":
        lists = [sk.descendants(int(j)) for j in idx]
        start = np.zeros(len(idx) + 1, np.int32)
        start[1:] = np.cumsum([len(d) for d in lists])
        desc = np.concatenate(lists).astype(np.int32) if lists else np.zeros(0, np.int32)
    else:
        start, desc = np.zeros(len(idx) + 1, np.int32), np.zeros(0, np.int32)
    return EffectGroup(kind=kind, joints=idx, joint_data=np.ascontiguousarray(data, np.float32),
                       entities=entities.copy(), rows=rows.copy(), keys=keys,
                       params=np.ascontiguousarray(values, np.float32), seed=int(seed), options=options,
                       descendant_start=start, descendants=np.ascontiguousarray(desc))


# -- choosing joints ---------------------------------------------------------------------------

def role_joints(model: Model, roles, kind_name: str = "effect") -> list:
    """Joint indices of the humanoid ``roles`` that ``model``'s profile has (``"spine"`` and
    ``"neck"`` expand to their chains), in order; for a skeleton that is not a humanoid, the
    joints whose names clearly say those roles; ApiError when there are none."""
    from .profile import model_profile

    prof = model_profile(model)
    found = prof.joints(roles) if prof.ok else []
    if not found:  # not a humanoid: the joints whose names say those roles
        from .joint_names import normalize_name, role_strengths

        for role in roles:
            side, base = role.split("_", 1) if role.split("_", 1)[0] in ("left", "right") else ("", role)
            for j, name in enumerate(model.skeleton.names):
                info = normalize_name(name)
                if info.side == side and role_strengths(info).get(base, 0.0) >= 0.8 and j not in found:
                    found.append(j)
    if not found:
        raise ApiError(f"effect {kind_name!r}: no joint plays the {' or '.join(roles)} role in the humanoid profile "
                       f"of {getattr(model, 'name', 'this model')!r} (roles found: {', '.join(prof.roles) or 'none'}); "
                       f"pass joints=[...] explicitly")
    return found


def subtree(skeleton: Skeleton, name: str, include_root: bool = True) -> list:
    """Names of the joint ``name`` (when ``include_root``) and all its descendants, in index order.

    For per-body-part effects: ``joints=subtree(model.skeleton, "LeftUpLeg")``.
    """
    j = resolve_joints(skeleton, [name], "subtree")[0]
    idx = list(skeleton.descendants(int(j)))
    if include_root:
        idx = [int(j)] + idx
    return [skeleton.names[i] for i in idx]


def find_joints(skeleton: Skeleton, kind_name: str, words, *, side: str | None = None, first: bool = False) -> list:
    """Joint names containing any of ``words`` (case-insensitive), optionally on one ``side``.

    ``side="left"`` keeps names with a left marker (``Left``, ``L_``, ``_L``, ``.L``, ``LThigh``,
    ``lThigh``). Words are tried in order when ``first``: the first word with a match wins and
    only its first joint is returned. Raises ApiError naming the kind and what it looked for.
    """
    def on_side(name):
        if side is None:
            return True
        return bool(re.search(r"left", name, re.I) or re.search(r"(^|[^a-zA-Z])[lL]([^a-zA-Z]|$)", name)
                    or re.match(r"^[lL](?=[A-Z])", name))

    names = skeleton.names
    for word in (words if first else [None]):
        hits = [n for n in names if on_side(n) and any(w in n.lower() for w in ([word] if first else words))]
        if hits:
            return hits[:1] if first else hits
    where = f"{side} " if side else ""
    raise ApiError(f"effect {kind_name!r}: no {where}joint named like {', '.join(words)} (case-insensitive) in "
                   f"this skeleton; pass joints=[...] explicitly")


# -- helpers for effect functions ----------------------------------------------------------------

@njit(inline="always", **EFFECT_JIT)
def rotate_local(q, ax, ay, az, angle):
    """``q <- q * r``: rotate a local xyzw rotation by ``angle`` radians about the unit axis
    ``(ax, ay, az)`` expressed in the joint's own (rotated) frame."""
    h = 0.5 * angle
    sn = math.sin(h)
    bx, by, bz, bw = ax * sn, ay * sn, az * sn, math.cos(h)
    x, y, z, w = q[0], q[1], q[2], q[3]
    q[0] = w * bx + x * bw + y * bz - z * by
    q[1] = w * by - x * bz + y * bw + z * bx
    q[2] = w * bz + x * by - y * bx + z * bw
    q[3] = w * bw - x * bx - y * by - z * bz


@njit(inline="always", **EFFECT_JIT)
def rotate_world(m, ax, ay, az, angle):
    """``m[:3, :3] <- R @ m[:3, :3]``: rotate a world matrix about its own origin by ``angle``
    radians about the unit world axis ``(ax, ay, az)`` (the translation is kept)."""
    c, sn = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    r00, r01, r02 = t * ax * ax + c, t * ax * ay - sn * az, t * ax * az + sn * ay
    r10, r11, r12 = t * ax * ay + sn * az, t * ay * ay + c, t * ay * az - sn * ax
    r20, r21, r22 = t * ax * az - sn * ay, t * ay * az + sn * ax, t * az * az + c
    for col in range(3):
        x, y, z = m[0, col], m[1, col], m[2, col]
        m[0, col] = r00 * x + r01 * y + r02 * z
        m[1, col] = r10 * x + r11 * y + r12 * z
        m[2, col] = r20 * x + r21 * y + r22 * z


def rest_frames(skeleton: Skeleton) -> np.ndarray:
    """``(J, 3, 3)`` float64: each joint's rest frame in model space without its own scale,
    ``rest_world[j][:3, :3] @ diag(1 / rest_scale[j])`` (the frame :func:`rotate_local` turns in)."""
    s = skeleton.rest_scale.astype(np.float64)
    return skeleton.rest_world[:, :3, :3] / np.where(s == 0, 1.0, s)[:, None, :]


def local_axes(skeleton: Skeleton, joints: ArrayLike, axis: ArrayLike) -> np.ndarray:
    """``(K, 3)`` unit vectors: the model-space ``axis`` expressed in each joint's rest frame."""
    frames = rest_frames(skeleton)[np.asarray(joints)]
    a = np.linalg.solve(frames, np.broadcast_to(np.asarray(axis, np.float64), (len(frames), 3))[..., None])[..., 0]
    n = np.linalg.norm(a, axis=1, keepdims=True)
    if np.any(n == 0):
        raise ApiError("effect axis: must not be the zero vector")
    return a / n
