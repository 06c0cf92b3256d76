"""Joint maps for retargeting: each target joint to a source joint (or none), found automatically.

:func:`auto_map` finds the humanoid profile of each skeleton (:mod:`oslecs.profile`: names,
topology and rest geometry weighed together), pairs the joints that play the same role, pairs
the spine and neck chains ends first, then pairs the remaining deforming joints whose
normalised names are equal (fingers, for instance) where their parents are paired, then applies
the user's overrides. Joints that deform nothing (armature and mesh nodes, IK targets and
poles) stay in the map, unmapped.

Every pair has a confidence in [0, 1] (:attr:`JointMap.confidence`): the lower of the two
roles' confidences, 0.8-0.9 for a name match, 1 for an override. :meth:`JointMap.describe`
marks pairs below :data:`DOUBTFUL` with ``?``.

A map given or changed by the user decides the roles: the profiles a JointMap carries are
re-derived from its pairs (:func:`consistent_profiles`), so the body frame that retargeting
aligns (up, facing, sides) comes from the joints the user paired, not from a profile that
disagrees with them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

# the names a joint map is made of stay importable from here, as before (SIDES, NameInfo, humanoid_profile)
from .body import ROLES, SIDES, Profile, body_frame  # noqa: F401
from .errors import ApiError
from .joint_names import NameInfo, name_roles, normalize_name  # noqa: F401
from .model import Model, Skeleton
from .profile import humanoid_profile, model_profile  # noqa: F401
from .table import sample_world

#: Pairs with a confidence below this are flagged as doubtful.
DOUBTFUL = 0.6


def _label(names, j):
    return names[j] if names.count(names[j]) == 1 else f"{names[j]}@{j}"


@dataclass(frozen=True, eq=False)
class JointMap:
    """Target joint -> source joint (or none), with the reason and a confidence for each choice.

    Attributes
    ----------
    source_names, target_names : tuple of str
    source_of : (J_target,) int64
        Source joint index of each target joint, -1 when unmapped.
    reasons : tuple of str, length J_target
    source_profile, target_profile : Profile
        Consistent with the pairs (see the module doc).
    confidence : (J_target,) float64
        0..1 per pair (0 where unmapped).
    """

    source_names: tuple
    target_names: tuple
    source_of: np.ndarray
    reasons: tuple
    source_profile: Profile
    target_profile: Profile
    confidence: np.ndarray = None

    def __post_init__(self):
        if self.confidence is None:
            object.__setattr__(self, "confidence", np.where(np.asarray(self.source_of) >= 0, 0.5, 0.0))

    @property
    def pairs(self) -> dict:
        """``{target joint: source joint or None}`` (``name@index`` where a name repeats)."""
        t, s = list(self.target_names), list(self.source_names)
        return {_label(t, j): (_label(s, int(k)) if k >= 0 else None) for j, k in enumerate(self.source_of)}

    @property
    def unmapped_target(self) -> tuple:
        t = list(self.target_names)
        return tuple(_label(t, j) for j in np.flatnonzero(self.source_of < 0))

    @property
    def unmapped_source(self) -> tuple:
        s = list(self.source_names)
        used = {int(k) for k in self.source_of if k >= 0}
        return tuple(_label(s, j) for j in range(len(s)) if j not in used)

    @property
    def doubtful(self) -> tuple:
        """Target joints whose pair has a confidence below :data:`DOUBTFUL`."""
        t = list(self.target_names)
        return tuple(_label(t, j) for j in np.flatnonzero((self.source_of >= 0) & (self.confidence < DOUBTFUL)))

    def role_of(self, target_joint: int) -> str:
        return self.target_profile.role_of(int(target_joint))

    def role_pairs(self) -> dict:
        """``{role: (target joint, source joint)}`` for the roles both profiles hold and the map pairs."""
        sp, tp = self.source_profile, self.target_profile
        return {r: (tj, sp.roles[r]) for r, tj in tp.roles.items()
                if r in sp.roles and self.source_of[tj] == sp.roles[r]}

    def with_overrides(self, overrides: dict, source: Skeleton, target: Skeleton) -> JointMap:
        """A copy with ``{target joint: source joint or None}`` pairs replaced; the profiles are
        re-derived from the new pairs (:func:`consistent_profiles`)."""
        if not overrides:
            return self
        if not isinstance(overrides, dict):
            raise ApiError(f"overrides: expected a dict of target joint -> source joint or None, got "
                           f"{type(overrides).__name__}")
        src = self.source_of.copy()
        conf = self.confidence.copy()
        reasons = list(self.reasons)
        for t, s in overrides.items():
            j = target.joint(t, "overrides (target joint)")
            src[j] = -1 if s is None else source.joint(s, f"overrides[{t!r}] (source joint)")
            reasons[j] = "override" if s is not None else "override: left unmapped"
            conf[j] = 1.0 if s is not None else 0.0
        sp, tp = consistent_profiles(self.source_profile, self.target_profile, src)
        return JointMap(self.source_names, self.target_names, src, tuple(reasons), sp, tp, conf)

    def describe(self) -> str:
        """A readable table: target joint, source joint, role, confidence, why; then what was left
        unmapped and which pairs are doubtful (``?``)."""
        t, s = list(self.target_names), list(self.source_names)
        rows = []
        for j, k in enumerate(self.source_of):
            c = f"{self.confidence[j]:.2f}{'?' if self.confidence[j] < DOUBTFUL else ' '}" if k >= 0 else "-"
            rows.append((_label(t, j), _label(s, int(k)) if k >= 0 else "-", self.role_of(j), c, self.reasons[j]))
        w = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(("target", "source", "role", "conf"))]
        head = ("target", "source", "role", "conf")
        lines = ["  ".join(f"{h:<{w[i]}}" for i, h in enumerate(head)) + "  why", "-" * (sum(w) + 14)]
        lines += ["  ".join(f"{r[i]:<{w[i]}}" for i in range(4)) + f"  {r[4]}" for r in rows]
        mapped = int((self.source_of >= 0).sum())
        lines.append(f"{mapped} of {len(t)} target joints mapped; source reference pose: "
                     f"{self.source_profile.reference}")
        lines.append("doubtful pairs (confidence below %.1f): %s" % (DOUBTFUL, ", ".join(self.doubtful) or "none"))
        lines.append("unmapped target joints (keep their rest rotation): "
                     + (", ".join(self.unmapped_target) or "none"))
        lines.append("unused source joints: " + (", ".join(self.unmapped_source) or "none"))
        return "\n".join(lines)


def consistent_profiles(sp: Profile, tp: Profile, source_of) -> tuple:
    """``(source profile, target profile)`` whose roles agree with the pairs ``source_of``.

    A target joint paired with the source joint of a role plays that role; a source joint paired
    with a target joint of a role the source profile lacks plays it too; a role whose joint is
    now paired with a joint of another role is dropped. Both body frames are recomputed from the
    roles, so that they describe the same joints.
    """
    src = np.asarray(source_of)
    by_source = {}
    for tj, sj in enumerate(src):
        if sj >= 0:
            by_source.setdefault(int(sj), []).append(tj)
    troles, sroles = dict(tp.roles), dict(sp.roles)
    for role, sj in sp.roles.items():
        tjs = by_source.get(sj)
        if tjs:
            troles[role] = tp.roles[role] if tp.roles.get(role) in tjs else tjs[0]
        elif role in troles and src[troles[role]] >= 0:
            del troles[role]  # its joint now follows a source joint of another role
    for role, tj in list(troles.items()):
        sj = int(src[tj])
        if sj >= 0 and role not in sroles and sj not in sroles.values():
            sroles[role] = sj
    for roles in (troles, sroles):
        seen = {}
        for role in list(roles):
            j = roles[role]
            if j in seen and seen[j] != role:
                del roles[role]  # one joint, two roles: keep the first (ROLES order)
            else:
                seen[j] = role

    def remake(p, roles):
        if roles == p.roles:
            return p
        up, fwd, left = body_frame(p.positions, roles) if "hips" in roles else (p.up, p.forward, p.left)
        notes = {r: (p.notes.get(r, "") if p.roles.get(r) == j else "from the joint map") for r, j in roles.items()}
        conf = {r: (p.confidence.get(r, 0.5) if p.roles.get(r) == j else 1.0) for r, j in roles.items()}
        # an IK-target foot stays one while the map keeps its foot and lower leg
        ik = tuple(s for s in p.ik_feet if all(roles.get(f"{s}_{r}", -1) == p.roles.get(f"{s}_{r}")
                                                for r in ("foot", "lower_leg")))
        return dataclasses.replace(p, roles=roles, up=up, forward=fwd, left=left, notes=notes, confidence=conf,
                                   ik_feet=ik)

    return remake(sp, sroles), remake(tp, troles)


def _chain_pairs(tchain, schain):
    """(target, source) pairs for chains of different lengths: ends first, the rest spread."""
    m, n = len(tchain), len(schain)
    if not m or not n:
        return []
    if m <= n:
        idx = [0] if m == 1 else [round(i * (n - 1) / (m - 1)) for i in range(m)]
        return [(tchain[i], schain[k]) for i, k in enumerate(idx)]
    idx = [0] if n == 1 else [round(k * (m - 1) / (n - 1)) for k in range(n)]
    return [(tchain[i], schain[k]) for k, i in enumerate(idx)]


def _deforming(obj) -> np.ndarray:
    if isinstance(obj, Model):
        from .rig import deforming

        return deforming(obj)
    return np.ones(obj.num_joints, bool)


def _hand_siblings(tsk, tp, role, eps):
    """Unassigned joints beside the target's ``role`` joint (same parent, same place): the other
    palm bones of a hand without one hand joint."""
    j = tp.roles[role]
    p = tsk.parents[j]
    if p < 0 or tp.candidates is None:
        return []
    pos = tp.positions
    taken = set(tp.roles.values())
    return [int(k) for k in tsk.children(p) if k != j and k not in taken and tp.candidates[k]
            and np.linalg.norm(pos[k] - pos[j]) <= eps]


def _mapped_above(parents, j, mapped, default=None):
    """The nearest ancestor of joint ``j`` for which ``mapped`` holds, else ``default``."""
    q = parents[j]
    while q >= 0:
        if mapped(q):
            return q
        q = parents[q]
    return default


def auto_map(source: Model | Skeleton, target: Model | Skeleton, overrides: dict | None = None, *,
             source_clip: str | None = None) -> JointMap:
    """Map every joint of ``target`` to a joint of ``source`` or to none (see the module doc).

    ``source`` and ``target`` are Models (preferred: their skin weights, up axis and clips help)
    or Skeletons. ``overrides`` is ``{target joint: source joint or None}`` (names,
    ``name@index`` or indices), applied last. ``source_clip`` names the clip whose first frame
    serves as the source's reference pose when its rest pose is not a standing figure.
    """
    ssk = source.skeleton if isinstance(source, Model) else source
    tsk = target.skeleton if isinstance(target, Model) else target
    if not isinstance(ssk, Skeleton) or not isinstance(tsk, Skeleton):
        raise ApiError("auto_map: source and target must be oslecs Models or Skeletons")
    sp = model_profile(source, source_clip)
    tp = model_profile(target)
    tdef = _deforming(target)
    nt = tsk.num_joints
    src = np.full(nt, -1, np.int64)
    conf = np.zeros(nt)
    reasons = ["no source joint plays this role or has this name" if tdef[j] else
               "deforms nothing (no skin weight on it or below): left as it is" for j in range(nt)]
    used = set()
    if sp.ok and tp.ok:
        size = float(np.ptp(tp.positions, axis=0).max()) if nt else 0.0
        for role in ROLES:
            if role in ("spine", "neck"):
                continue
            if role in tp.roles and role in sp.roles:
                tj, sj = tp.roles[role], sp.roles[role]
                if src[tj] >= 0 or sj in used:
                    continue
                src[tj] = sj
                used.add(sj)
                conf[tj] = min(sp.confidence.get(role, 0.5), tp.confidence.get(role, 0.5))
                agree = role in name_roles(tsk.names[tj]) and role in name_roles(ssk.names[sj])
                reasons[tj] = f"role {role} (source: {sp.notes.get(role, '')}{'; names agree' if agree else ''})"
                if role.endswith("_hand"):
                    for k in _hand_siblings(tsk, tp, role, 1e-3 * size):
                        src[k], conf[k] = sj, conf[tj]
                        reasons[k] = f"beside the {role.replace('_', ' ')} joint (another palm bone)"
            elif role in tp.roles:
                reasons[tp.roles[role]] = f"role {role}: the source has none"
        for chain in ("spine", "neck"):
            tc, sc = tp.chains[chain], sp.chains[chain]
            for tj, sj in _chain_pairs(tc, sc):
                if src[tj] < 0 and sj not in used:
                    src[tj] = sj
                    used.add(sj)
                    conf[tj] = 0.75
                    reasons[tj] = (f"{chain} chain: target joint {tc.index(tj) + 1} of {len(tc)} <- source "
                                   f"{sc.index(sj) + 1} of {len(sc)}")
            for tj in tc:
                if src[tj] < 0:
                    reasons[tj] = (f"{chain} chain is longer in the target ({len(tc)} joints) than in the source "
                                   f"({len(sc)})")
    # Equal normalised names for the rest (deforming target joints only), where the parents agree.
    by_key = {}
    for j, name in enumerate(ssk.names):
        by_key.setdefault(normalize_name(name).key, []).append(j)
    for tj, name in enumerate(tsk.names):
        if src[tj] >= 0 or not tdef[tj]:
            continue
        cands = [j for j in by_key.get(normalize_name(name).key, []) if j not in used]
        if not cands:
            continue
        above = _mapped_above(tsk.parents, tj, lambda q: src[q] >= 0)
        want = -1 if above is None else src[above]
        # the nearest mapped joints above agree: a joint either side may lie between (the
        # metacarpals of a Perception Neuron hand, a twist bone) and keeps its rest
        good = [j for j in cands if _mapped_above(ssk.parents, j, lambda q: q in used, default=-1) == want]
        if not good and (sp.ok and tp.ok):
            continue  # a name match whose parent disagrees with the mapped structure loses
        sj = (good or cands)[0]
        src[tj] = sj
        used.add(sj)
        conf[tj] = 0.9 if ssk.names[sj] == name else 0.8
        reasons[tj] = "same name"
    sp2, tp2 = consistent_profiles(sp, tp, src)
    jm = JointMap(ssk.names, tsk.names, src, tuple(reasons), sp2, tp2, conf)
    return jm.with_overrides(overrides, ssk, tsk)


def prepare_map(source: Model, clip_name: str, target: Model, joint_map: JointMap | dict | None) -> JointMap:
    """The map a retarget of ``source``'s ``clip_name`` onto ``target`` uses: ``joint_map`` checked
    (a JointMap of these skeletons), completed (a dict of explicit pairs; every other joint
    unmapped, the roles read from the pairs) or found (None: :func:`auto_map`)."""
    if joint_map is None:
        return auto_map(source, target, source_clip=clip_name)
    if isinstance(joint_map, JointMap):
        if joint_map.target_names != target.skeleton.names or joint_map.source_names != source.skeleton.names:
            raise ApiError("joint_map was made for other skeletons (its joint names differ)")
        return joint_map
    if isinstance(joint_map, dict):
        # Explicit pairs only; the roles (and so the body frames) follow from them.
        base = auto_map(source, target, source_clip=clip_name)
        cleared = {t: None for t in base.pairs}
        cleared.update(joint_map)
        return base.with_overrides(cleared, source.skeleton, target.skeleton)
    raise ApiError(f"joint_map: expected a JointMap, a dict of target -> source joint names or None, "
                   f"got {type(joint_map).__name__}")


def reference_pose(source: Model, jm: JointMap) -> np.ndarray:
    """``(J, 4, 4)`` world matrices of the source's reference pose (rest, or a clip's first frame)."""
    sp = jm.source_profile
    return sample_world(source, sp.reference_clip, [0.0])[0] if sp.reference_clip else source.skeleton.rest_world


def axes_rotation(jm: JointMap, source_positions: np.ndarray, target_positions: np.ndarray) -> np.ndarray:
    """``A (3, 3)``: turns the source's body frame onto the target's, both from the roles the map
    pairs (identity when it pairs no hips)."""
    pairs = jm.role_pairs()
    if "hips" in pairs:
        ft = body_frame(target_positions, {r: tj for r, (tj, _) in pairs.items()})
        fs = body_frame(source_positions, {r: sj for r, (_, sj) in pairs.items()})
    elif jm.source_profile.ok and jm.target_profile.ok:
        ft = (jm.target_profile.up, jm.target_profile.forward, jm.target_profile.left)
        fs = (jm.source_profile.up, jm.source_profile.forward, jm.source_profile.left)
    else:
        return np.eye(3)
    mt = np.stack([ft[2], ft[0], ft[1]], axis=1)  # columns left, up, forward
    ms = np.stack([fs[2], fs[0], fs[1]], axis=1)
    return mt @ ms.T
