"""Joint maps for retargeting: each target joint to a source joint (or none), found automatically.

:func:`auto_map` first finds a humanoid *profile* in each skeleton from its topology and rest
pose (:func:`humanoid_profile`), then pairs the joints that play the same role, then pairs the
remaining joints whose normalised names are equal, then applies the user's overrides.

The profile, from the hierarchy and joint positions only (names are hints):

- **up** is the axis along which two branches of one joint go down (the legs) and one goes up
  (the spine); every signed axis is tried, so a Z-up skeleton is recognised whatever the file
  says. If the rest pose is not a standing figure in any axis (the Reallusion CC_Base BVH files,
  whose rest offsets are in bone-local axes), a model's first clip frame is used instead.
- **hips** is that joint: where the two legs and the spine branch (the legs may also branch one
  joint below, as CC_Base_Hip -> CC_Base_Pelvis -> thighs).
- **legs** follow the child reaching lowest; the foot is the first joint near the ground, the
  toe the next one, the knee and the upper leg the distinct joints before the foot.
- **spine** follows the child reaching highest up to the **chest**, the first joint with two
  more branches (the arms); the **neck** chain goes on to the **head** (the first branching
  joint, else the last joint that is not an end marker).
- **arms** follow the child with most descendants; the hand is the first joint with two or more
  real children (fingers), the forearm and upper arm the distinct joints before it, the
  clavicle the joint before the upper arm, if any.
- **sides**: the forward direction comes from the feet (ankle to toe), else from side names;
  left is ``up x forward``, and a branch is left or right by where it lies in the rest pose.
  A side name that contradicts the rest pose loses (Bob's ``.L`` joints are on his right).

Helper joints (names with twist, roll, share bone, helper, IK, pole, end ...) are skipped when a
role has a real joint. Names are normalised (:func:`normalize_name`): namespaces and prefixes
such as ``mixamorig:``, ``CC_Base_``, ``Bip01``, ``Armature``, ``RL_``, ``Skeleton_`` removed,
case and separators ignored, side markers (L / R / Left / Right / .L / _l / l_ / lhand) split off.
A role the topology cannot find (the robot's feet hang from its root, not from its legs) is
filled by a joint whose name says that role and side.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from .errors import ApiError
from .model import Model, Skeleton

SIDES = ("left", "right")
LIMB_ROLES = ("clavicle", "upper_arm", "forearm", "hand", "upper_leg", "lower_leg", "foot", "toe")
#: Every role a profile can hold, in display order (spine and neck are chains: spine_0, ...).
ROLES = ("hips", "spine", "chest", "neck", "head") + tuple(f"{s}_{r}" for s in SIDES for r in LIMB_ROLES)

_NAMESPACE = re.compile(r"^.*[:|]")
_PREFIX = re.compile(r"^(mixamorig\d*|cc_base|rl|bip0*1|armature|skeleton|def|orig|valvebiped)(?=[_\s.\-]|$|[A-Z])[_\s.\-]*",
                     re.IGNORECASE)
_TOKENS = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")
_FILLER = {"joint", "jnt", "bone", "bn", "j"}
_HELPER = {"twist", "roll", "share", "helper", "adjust", "ik", "pole", "target", "end", "site", "nub", "ctrl",
           "control", "mch", "socket", "prop", "null", "dummy", "tip", "top"}
_UNSIDED = {
    "hips": {"hips", "hip", "pelvis", "root"},
    "spine": {"spine", "lowerback", "back", "abdomen", "waist", "torso", "chest", "upperchest", "belly"},
    "chest": {"chest", "upperchest", "spine", "torso", "thorax"},
    "neck": {"neck", "lowerneck", "upperneck"},
    "head": {"head", "skull"},
}
_SIDED = {
    "clavicle": {"clavicle", "collar", "shoulder", "collarbone"},
    "upper_arm": {"upperarm", "arm", "shoulder", "humerus", "uparm"},
    "forearm": {"forearm", "lowerarm", "elbow", "loarm"},
    "hand": {"hand", "wrist", "palm"},
    "upper_leg": {"upleg", "upperleg", "thigh", "hip", "femur"},
    "lower_leg": {"leg", "lowerleg", "knee", "shin", "calf", "loleg"},
    "foot": {"foot", "ankle"},
    "toe": {"toe", "toes", "toebase", "ball"},
}
_BODY_WORDS = set().union(*_SIDED.values(), {"thumb", "finger", "fingers", "index", "middle", "ring", "pinky",
                                             "hipjoint", "eye", "ear"})
_AXES = np.array([[0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1], [1, 0, 0], [-1, 0, 0]], dtype=np.float64)
_AXIS_NAMES = {"+Y": 0, "+Z": 1, "-Y": 2, "-Z": 3, "+X": 4, "-X": 5}


@dataclass(frozen=True)
class NameInfo:
    """A joint name, normalised: ``side`` ("left", "right" or ""), ``core`` (the rest, lower case,
    digits kept), ``word`` (the core without digits and filler words), ``helper``."""

    side: str
    core: str
    word: str
    helper: bool

    @property
    def key(self) -> str:
        return f"{self.side}:{self.core}"


def normalize_name(name: str) -> NameInfo:
    """Split ``name`` into side, core and helper flag (see the module doc)."""
    s = _NAMESPACE.sub("", str(name))
    for _ in range(3):
        s2 = _PREFIX.sub("", s)
        if s2 == s or not s2:
            break
        s = s2
    tokens = _TOKENS.findall(re.sub(r"[_\s.\-]+", " ", s))
    side, rest = "", []
    for tok in tokens:
        low = tok.lower()
        if not side and low in ("l", "left"):
            side = "left"
            continue
        if not side and low in ("r", "right"):
            side = "right"
            continue
        if not side:
            for word, sd in (("left", "left"), ("right", "right"), ("l", "left"), ("r", "right")):
                if low.startswith(word) and low[len(word):] in _BODY_WORDS:
                    side, low = sd, low[len(word):]
                    break
        rest.append(low)
    core = "".join(rest)
    words = [t for t in rest if not t.isdigit() and t not in _FILLER]
    helper = any(t in _HELPER for t in words) or core.endswith("endsite")
    return NameInfo(side, core, "".join(w for w in words if w not in _HELPER), helper)


def name_roles(name: str) -> set:
    """Roles the name alone suggests (``"left_hand"``, ``"hips"``, ...); empty for helpers."""
    info = normalize_name(name)
    if info.helper or not info.word:
        return set()
    if info.side:
        return {f"{info.side}_{r}" for r, words in _SIDED.items() if info.word in words}
    return {r for r, words in _UNSIDED.items() if info.word in words}


# -- the humanoid profile ---------------------------------------------------------------------------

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
        about 25 degrees of one).
    positions : (J, 3) float64
        Joint positions of the reference pose.
    reference : str
        ``"rest"`` or ``"clip NAME at 0 s"``.
    notes : dict of str to str
        Why each role got its joint.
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

    @property
    def ok(self) -> bool:
        return "hips" in self.roles

    def feet(self) -> list:
        """Indices of the foot and toe joints found (any side)."""
        return [self.roles[f"{s}_{r}"] for s in SIDES for r in ("foot", "toe") if f"{s}_{r}" in self.roles]


class _Tree:
    def __init__(self, skeleton: Skeleton, pos: np.ndarray):
        self.sk, self.pos = skeleton, pos
        n = skeleton.num_joints
        self.children = [[] for _ in range(n)]
        for j, p in enumerate(skeleton.parents):
            if p >= 0:
                self.children[p].append(j)
        self.info = [normalize_name(s) for s in skeleton.names]
        self.count = np.zeros(n, int)
        for j in range(n - 1, -1, -1):
            self.count[j] = 1 + sum(self.count[c] for c in self.children[j])

    def subtree(self, j):
        return np.concatenate([[j], self.sk.descendants(j)]).astype(int)

    def real_children(self, j):
        """Children that are not helpers (a "helper" with a big subtree, CC's NeckTwist01, counts)."""
        return [c for c in self.children[j] if not self.info[c].helper or self.count[c] >= 4]

    def chain(self, start, key):
        """From ``start``, repeatedly the (real, if any) child maximising ``key``."""
        out = [start]
        j = start
        while self.children[j]:
            kids = self.real_children(j) or self.children[j]
            j = max(kids, key=key)
            out.append(j)
        return out


def _snap(v):
    v = v / max(np.linalg.norm(v), 1e-12)
    k = int(np.argmax(_AXES @ v))
    return _AXES[k].copy() if _AXES[k] @ v > 0.9 else v


def _hips_candidates(tree: _Tree, up: np.ndarray):
    """``(score, hips, leg_roots, spine_child)`` for every joint that could be the hips."""
    h = tree.pos @ up
    extent = max(float(h.max() - h.min()), 1e-9)
    lows = np.array([h[tree.subtree(j)].min() for j in range(len(h))])
    highs = np.array([h[tree.subtree(j)].max() for j in range(len(h))])
    out = []
    for j in range(len(h)):
        kids = tree.children[j]
        if len(kids) < 2:
            continue
        spine = max(kids, key=lambda c: (highs[c], tree.count[c]))
        rise = highs[spine] - h[j]
        down = [c for c in kids if c != spine and h[j] - lows[c] > 0.08 * extent]
        if len(down) == 1:  # the legs may branch a little lower (a pelvis bone)
            k = down[0]
            while np.linalg.norm(tree.pos[k] - tree.pos[j]) < 0.1 * extent:
                d2 = [c for c in tree.children[k] if h[j] - lows[c] > 0.08 * extent]
                if len(d2) != 1:
                    down = d2
                    break
                k = d2[0]
        if len(down) < 2:
            continue
        legs = sorted(down, key=lambda c: lows[c])[:2]
        drop = h[j] - max(lows[legs[0]], lows[legs[1]])
        if abs(lows[legs[0]] - lows[legs[1]]) > 0.3 * drop or highs[spine] < h.max() - 0.15 * extent:
            continue  # legs of very different lengths, or a "spine" that is not the top of the figure
        score = min(drop, rise) / extent
        if score > 0.08:
            out.append((score, j, legs, spine))
    return out


def _distinct_before(tree, chain, i, eps):
    """Index in ``chain`` of the nearest joint before ``chain[i]`` at a distinct position (real
    joints preferred), or None."""
    fallback = None
    for k in range(i - 1, -1, -1):
        if np.linalg.norm(tree.pos[chain[k]] - tree.pos[chain[i]]) > eps:
            if not tree.info[chain[k]].helper:
                return k
            fallback = k if fallback is None else fallback
    return fallback


def _arm_roles(tree, root, chest, eps):
    chain = tree.chain(root, key=lambda c: (tree.count[c], -int(tree.info[c].helper)))
    hand_i = None
    for i, j in enumerate(chain):
        real = tree.real_children(j)
        if len(real) >= 2:
            hand_i = i
            if i + 1 < len(chain) and np.linalg.norm(tree.pos[chain[i + 1]] - tree.pos[j]) > eps:
                nxt = tree.pos[chain[i + 1]]
                same = [c for c in real if np.linalg.norm(tree.pos[c] - nxt) < eps]
                if len(same) >= 2:
                    hand_i = i + 1  # palm bones that all start at the wrist: the branching joint is the forearm
            break
    if hand_i is None:
        real = [i for i, j in enumerate(chain) if not tree.info[j].helper]
        hand_i = real[-1] if real else len(chain) - 1
    roles = {"hand": chain[hand_i]}
    f = _distinct_before(tree, chain, hand_i, eps)
    if f is not None:
        roles["forearm"] = chain[f]
        u = _distinct_before(tree, chain, f, eps)
        if u is not None:
            roles["upper_arm"] = chain[u]
            before = [chain[k] for k in range(u) if not tree.info[chain[k]].helper]
            if before:
                roles["clavicle"] = before[-1]
    return roles


def _leg_roles(tree, root, hips, up, ground, eps):
    h = tree.pos @ up
    lows = {j: h[tree.subtree(j)].min() for j in tree.subtree(root)}
    chain = tree.chain(root, key=lambda c: (-lows[c], -int(tree.info[c].helper), tree.count[c]))
    limit = ground + 0.25 * (h[hips] - ground)
    foot_i = next((i for i, j in enumerate(chain) if h[j] <= limit and not tree.info[j].helper and i > 0), None)
    roles = {}
    real = [i for i, j in enumerate(chain) if not tree.info[j].helper
            and np.linalg.norm(tree.pos[j] - tree.pos[hips]) > eps]
    if foot_i is not None:
        roles["foot"] = chain[foot_i]
        toe = next((chain[i] for i in range(foot_i + 1, len(chain)) if not tree.info[chain[i]].helper
                    and np.linalg.norm(tree.pos[chain[i]] - tree.pos[chain[foot_i]]) > eps), None)
        if toe is not None:
            roles["toe"] = toe
        k = _distinct_before(tree, chain, foot_i, eps)
        if k is not None:
            roles["lower_leg"] = chain[k]
            u = _distinct_before(tree, chain, k, eps)
            if u is not None:
                roles["upper_leg"] = chain[u]
    elif real:
        roles["upper_leg"] = chain[real[0]]
        if len(real) > 1:
            roles["lower_leg"] = chain[real[1]]
    return roles


def humanoid_profile(skeleton: Skeleton, positions=None, up_hint: str | None = None, *,
                     reference: str = "rest", reference_clip: str | None = None) -> Profile:
    """Find the humanoid roles of ``skeleton`` in the pose ``positions`` ((J, 3), rest by default).

    Returns a :class:`Profile`; ``profile.ok`` is False when no hips were found (not a biped, or
    a pose that is not a standing figure).
    """
    pos = np.asarray(skeleton.rest_world[:, :3, 3] if positions is None else positions, dtype=np.float64)
    tree = _Tree(skeleton, pos)
    order = list(range(6))
    if up_hint in _AXIS_NAMES:
        order.remove(_AXIS_NAMES[up_hint])
        order.insert(0, _AXIS_NAMES[up_hint])
    best = None
    size = np.ptp(pos, axis=0) if len(pos) else np.zeros(3)
    for k in order:
        if abs(_AXES[k]) @ size < 0.4 * size.max():
            continue  # a standing figure is about as tall as it is wide, at least
        for cand in _hips_candidates(tree, _AXES[k]):
            if best is None or cand[0] > best[0][0] + 1e-9:
                best = (cand, _AXES[k])
        if best is not None and k == order[0] and up_hint in _AXIS_NAMES:
            break  # the stated up axis gives a standing figure: keep it
    if best is None:
        return Profile({}, {"spine": (), "neck": ()}, _AXES[order[0]].copy(), np.array([0.0, 0, 1]),
                       np.array([1.0, 0, 0]), pos, reference, reference_clip,
                       {"hips": "no joint where two legs go down and a spine goes up"})
    (score, hips, legs, spine_child), up = best
    h = pos @ up
    extent = float(h.max() - h.min())
    eps = 0.01 * extent
    ground = float(h.min())
    roles = {"hips": hips}
    notes = {"hips": "topology: where the two legs and the spine branch"}
    # Spine up to the chest: the first joint with two more real branches besides the one going up.
    highs = {j: h[tree.subtree(j)].max() for j in tree.subtree(spine_child)}
    spine_path = tree.chain(spine_child, key=lambda c: (highs[c], tree.count[c]))
    chest_i = next((i for i, j in enumerate(spine_path) if len(tree.real_children(j)) >= 3), None)
    arms, neck_chain = [], []
    if chest_i is not None:
        chest = spine_path[chest_i]
        roles["chest"] = chest
        notes["chest"] = "topology: the spine joint where the arms branch"
        kids = tree.real_children(chest)
        up_child = max(kids, key=lambda c: (highs[c], tree.count[c]))
        arms = sorted((c for c in kids if c != up_child), key=lambda c: -tree.count[c])[:2]
        neck_path = tree.chain(up_child, key=lambda c: (highs[c], tree.count[c]))
        head_i = next((i for i, j in enumerate(neck_path) if len(tree.real_children(j)) >= 2), None)
        if head_i is None:
            real = [i for i, j in enumerate(neck_path) if not tree.info[j].helper]
            head_i = real[-1] if real else None
        if head_i is not None:
            named = [i for i in range(head_i + 1) if "head" in name_roles(skeleton.names[neck_path[i]])
                     and np.linalg.norm(pos[neck_path[i]] - pos[neck_path[head_i]]) <= eps]
            head_i = named[-1] if named else head_i
            roles["head"] = neck_path[head_i]
            notes["head"] = "topology: top of the neck chain"
            neck_chain = [j for j in neck_path[:head_i] if not tree.info[j].helper] or list(neck_path[:head_i])
        spine_chain = [j for j in spine_path[:chest_i] if not tree.info[j].helper] or list(spine_path[:chest_i])
    else:
        spine_chain = [j for j in spine_path if not tree.info[j].helper]
    limbs = {}
    for root in legs:
        limbs[root] = ("leg", _leg_roles(tree, root, hips, up, ground, eps))
    for root in arms:
        limbs[root] = ("arm", _arm_roles(tree, root, roles["chest"], eps))
    # Facing: ankle to toe; else from side names.
    dirs = []
    for kind, r in limbs.values():
        if "foot" in r and "toe" in r:
            d = pos[r["toe"]] - pos[r["foot"]]
            d = d - up * (d @ up)
            if np.linalg.norm(d) > eps:
                dirs.append(d / np.linalg.norm(d))
    fwd = np.sum(dirs, axis=0) if dirs else np.zeros(3)
    how = "feet"
    if len(dirs) == 2 and dirs[0] @ dirs[1] < np.cos(np.radians(35)):
        fwd = np.zeros(3)  # the feet point different ways (a dance pose): not a reliable facing
    if np.linalg.norm(fwd) < 0.5:
        fwd, how = np.zeros(3), "names"
        for root, (kind, r) in limbs.items():
            sd = next((tree.info[j].side for j in [root, *r.values()] if tree.info[j].side), "")
            if sd:
                d = pos[root] - pos[hips]
                fwd += np.cross(d - up * (d @ up), up) * (1 if sd == "left" else -1)
        if np.linalg.norm(fwd) < eps:
            fwd, how = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.5 else np.array([0.0, -1.0, 0.0]), "default"
    forward = _snap(fwd - up * (fwd @ up))
    left = np.cross(up, forward)
    for kind in ("leg", "arm"):
        pair = [(root, r) for root, (k, r) in limbs.items() if k == kind]
        if len(pair) != 2:
            continue
        base = pos[hips] if kind == "leg" else pos[roles["chest"]]

        def lateral(item, base=base):
            root, r = item
            pts = [pos[j] for j in r.values()] or [pos[root]]
            return float((np.mean(pts, axis=0) - base) @ left)

        a, b = sorted(pair, key=lateral, reverse=True)  # a is on the left
        names = [next((tree.info[j].side for j in [root, *r.values()] if tree.info[j].side), "") for root, r in (a, b)]
        geometric = abs(lateral(a) - lateral(b)) > eps and (how == "feet" or sorted(names) != ["left", "right"])
        if not geometric and names == ["right", "left"]:
            a, b = b, a
        for (root, r), sd in ((a, "left"), (b, "right")):
            named = next((tree.info[j].side for j in [root, *r.values()] if tree.info[j].side), "")
            for role, j in r.items():
                roles[f"{sd}_{role}"] = j
                why = f"topology: {kind} chain on the {sd} ({'rest pose' if geometric else 'names'}, facing from {how})"
                if named and named != sd:
                    why += f"; its name says {named}, the pose wins"
                notes[f"{sd}_{role}"] = why
    chains = {"spine": tuple(spine_chain), "neck": tuple(neck_chain)}
    _fill_by_name(tree, roles, notes, chains)
    return Profile(roles, chains, up, forward, left, pos, reference, reference_clip, notes, score)


def _fill_by_name(tree, roles, notes, chains):
    """Roles the topology did not find, from names (the nearest such joint in the tree)."""
    taken = set(roles.values()) | set(chains["spine"]) | set(chains["neck"])
    depth = np.zeros(len(tree.pos), int)
    for j, p in enumerate(tree.sk.parents):
        depth[j] = 0 if p < 0 else depth[p] + 1

    def tree_distance(a, b):
        d = 0
        while a != b:
            if depth[a] >= depth[b]:
                a = tree.sk.parents[a]
            else:
                b = tree.sk.parents[b]
            d += 1
            if a < 0 or b < 0:
                return 10 ** 6
        return d

    for role in ROLES:
        if role in roles or role in ("spine", "neck"):
            continue
        cands = [j for j, name in enumerate(tree.sk.names) if j not in taken and role in name_roles(name)]
        if not cands:
            continue
        side = role.split("_")[0] if role.split("_")[0] in SIDES else ""
        anchors = [roles[r] for r in roles if side and r.startswith(side)] or [roles.get("hips", 0)]
        best = min(cands, key=lambda j: (min(tree_distance(j, a) for a in anchors), j))
        roles[role] = best
        taken.add(best)
        notes[role] = "name: the topology has no such joint here"


# -- joint maps -------------------------------------------------------------------------------------

def _label(names, j):
    return names[j] if names.count(names[j]) == 1 else f"{names[j]}@{j}"


def resolve_joint(skeleton: Skeleton, name, what: str) -> int:
    """Index of a joint given as a name, ``"name@index"`` or an int; ApiError if unknown."""
    n = skeleton.num_joints
    if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
        if 0 <= name < n:
            return int(name)
        raise ApiError(f"{what}: joint index {name} is outside the skeleton (0..{n - 1})")
    s = str(name)
    m = re.fullmatch(r"(.*)@(\d+)", s)
    if m and int(m.group(2)) < n and skeleton.names[int(m.group(2))] == m.group(1):
        return int(m.group(2))
    if s in skeleton.names:
        return skeleton.names.index(s)
    shown = ", ".join(skeleton.names[:12]) + (", ..." if n > 12 else "")
    raise ApiError(f"{what}: no joint named {s!r}; the joints are: {shown}")


@dataclass(frozen=True, eq=False)
class JointMap:
    """Target joint -> source joint (or none), with the reason for each choice.

    Attributes
    ----------
    source_names, target_names : tuple of str
    source_of : (J_target,) int64
        Source joint index of each target joint, -1 when unmapped.
    reasons : tuple of str, length J_target
    source_profile, target_profile : Profile
    """

    source_names: tuple
    target_names: tuple
    source_of: np.ndarray
    reasons: tuple
    source_profile: Profile
    target_profile: Profile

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

    def role_of(self, target_joint: int) -> str:
        for role, j in self.target_profile.roles.items():
            if j == target_joint:
                return role
        for chain in ("spine", "neck"):
            if target_joint in self.target_profile.chains[chain]:
                return f"{chain}_{self.target_profile.chains[chain].index(target_joint)}"
        return ""

    def with_overrides(self, overrides, source: Skeleton, target: Skeleton) -> JointMap:
        """A copy with ``{target joint: source joint or None}`` pairs replaced."""
        if not overrides:
            return self
        if not isinstance(overrides, dict):
            raise ApiError(f"overrides: expected a dict of target joint -> source joint or None, got "
                           f"{type(overrides).__name__}")
        src = self.source_of.copy()
        reasons = list(self.reasons)
        for t, s in overrides.items():
            j = resolve_joint(target, t, "overrides (target joint)")
            src[j] = -1 if s is None else resolve_joint(source, s, f"overrides[{t!r}] (source joint)")
            reasons[j] = "override" if s is not None else "override: left unmapped"
        return JointMap(self.source_names, self.target_names, src, tuple(reasons), self.source_profile,
                        self.target_profile)

    def describe(self) -> str:
        """A readable table: target joint, source joint, role, why; then what was left unmapped."""
        t, s = list(self.target_names), list(self.source_names)
        rows = [(_label(t, j), _label(s, int(k)) if k >= 0 else "-", self.role_of(j), self.reasons[j])
                for j, k in enumerate(self.source_of)]
        w0 = max([len("target")] + [len(r[0]) for r in rows])
        w1 = max([len("source")] + [len(r[1]) for r in rows])
        w2 = max([len("role")] + [len(r[2]) for r in rows])
        lines = [f"{'target':<{w0}}  {'source':<{w1}}  {'role':<{w2}}  why", "-" * (w0 + w1 + w2 + 12)]
        lines += [f"{a:<{w0}}  {b:<{w1}}  {c:<{w2}}  {d}" for a, b, c, d in rows]
        mapped = int((self.source_of >= 0).sum())
        lines.append(f"{mapped} of {len(t)} target joints mapped; source reference pose: "
                     f"{self.source_profile.reference}")
        lines.append("unmapped target joints (keep their rest rotation): " + (", ".join(self.unmapped_target) or "none"))
        lines.append("unused source joints: " + (", ".join(self.unmapped_source) or "none"))
        return "\n".join(lines)


def model_profile(obj, clip: str | None = None) -> Profile:
    """The profile of a Model (rest pose, else ``clip``'s first frame, else its first clip's) or a Skeleton."""
    if isinstance(obj, Skeleton):
        return humanoid_profile(obj)
    if not isinstance(obj, Model):
        raise ApiError(f"expected an oslecs.Model or Skeleton, got {type(obj).__name__}")
    # The rest pose unless it is not a standing figure (CC_Base BVH offsets are bone-local).
    prof = humanoid_profile(obj.skeleton, up_hint=obj.up_axis)
    if prof.ok or not obj.clips:
        return prof
    name = clip if clip is not None else next(iter(obj.clips))
    from .evaluate import evaluate

    pos = evaluate(obj, name, 0.0).joint_world_positions.astype(np.float64)
    alt = humanoid_profile(obj.skeleton, pos, up_hint=obj.up_axis, reference=f"clip {name!r} at 0 s",
                           reference_clip=name)
    return alt if alt.ok else prof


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


def auto_map(source, target, overrides=None, *, source_clip: str | None = None) -> JointMap:
    """Map every joint of ``target`` to a joint of ``source`` or to none (see the module doc).

    ``source`` and ``target`` are Models (preferred: their up axis and clips help) or Skeletons.
    ``overrides`` is ``{target joint: source joint or None}`` (names, ``name@index`` or indices),
    applied last. ``source_clip`` names the clip whose first frame serves as the source's
    reference pose when its rest pose is not a standing figure.
    """
    ssk = source.skeleton if isinstance(source, Model) else source
    tsk = target.skeleton if isinstance(target, Model) else target
    if not isinstance(ssk, Skeleton) or not isinstance(tsk, Skeleton):
        raise ApiError("auto_map: source and target must be oslecs Models or Skeletons")
    sp = model_profile(source, source_clip)
    tp = model_profile(target)
    src = np.full(tsk.num_joints, -1, np.int64)
    reasons = ["no source joint plays this role or has this name"] * tsk.num_joints
    used = set()
    if sp.ok and tp.ok:
        for role in ROLES:
            if role in ("spine", "neck"):
                continue
            if role in tp.roles and role in sp.roles:
                tj, sj = tp.roles[role], sp.roles[role]
                if src[tj] < 0 and sj not in used:
                    src[tj] = sj
                    used.add(sj)
                    agree = role in name_roles(tsk.names[tj]) and role in name_roles(ssk.names[sj])
                    reasons[tj] = f"role {role} ({sp.notes.get(role, '')}{'; names agree' if agree else ''})"
            elif role in tp.roles:
                reasons[tp.roles[role]] = f"role {role}: the source has none"
        for chain in ("spine", "neck"):
            pairs = _chain_pairs(tp.chains[chain], sp.chains[chain])
            for tj, sj in pairs:
                if src[tj] < 0 and sj not in used:
                    src[tj] = sj
                    used.add(sj)
                    reasons[tj] = (f"{chain} chain: target joint {tp.chains[chain].index(tj) + 1} of "
                                   f"{len(tp.chains[chain])} <- source {sp.chains[chain].index(sj) + 1} of "
                                   f"{len(sp.chains[chain])}")
            for tj in tp.chains[chain]:
                if src[tj] < 0:
                    reasons[tj] = (f"{chain} chain is longer in the target ({len(tp.chains[chain])} joints) "
                                   f"than in the source ({len(sp.chains[chain])})")
    # Equal normalised names for the rest, where the parents agree (or are both unmapped).
    sinfo = [normalize_name(n) for n in ssk.names]
    by_key = {}
    for j, inf in enumerate(sinfo):
        by_key.setdefault(inf.key, []).append(j)
    for tj, name in enumerate(tsk.names):
        if src[tj] >= 0:
            continue
        cands = [j for j in by_key.get(normalize_name(name).key, []) if j not in used]
        if not cands:
            continue
        tp_ = tsk.parents[tj]
        want = src[tp_] if tp_ >= 0 else -1
        good = [j for j in cands if ssk.parents[j] == want]
        if not good and (sp.ok and tp.ok):
            continue  # a name match whose parent disagrees with the mapped topology loses
        sj = (good or cands)[0]
        src[tj] = sj
        used.add(sj)
        reasons[tj] = "same name"
    jm = JointMap(ssk.names, tsk.names, src, tuple(reasons), sp, tp)
    return jm.with_overrides(overrides, ssk, tsk)
