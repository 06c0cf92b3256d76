"""The search behind :func:`oslecs.profile.humanoid_profile`: a rig's candidate joints, every
reading of it as hips, spine, chest, head and limbs scored as a whole, and the winner's sides,
axes and confidences (the method is in :mod:`oslecs.profile`)."""

from __future__ import annotations

import itertools

import numpy as np

from .body import ROLES, SIDES, Profile, _perp, _snap, _unit, body_frame, body_up
from .joint_names import normalize_name, role_strengths
from .model import Skeleton

_MAX_CHAIN = 9  # joints of a limb's path that can take a role (the rest are fingers and toes)
_KEEP = 4  # readings of each limb kept to be matched with the other side's


# -- the rig as the parser sees it -------------------------------------------------------------

class _Rig:
    def __init__(self, skeleton: Skeleton, pos: np.ndarray, eligible: np.ndarray):
        self.sk, self.pos = skeleton, pos
        n = skeleton.num_joints
        self.parents = [int(p) for p in skeleton.parents]
        self.children = [[] for _ in range(n)]
        for j, p in enumerate(self.parents):
            if p >= 0:
                self.children[p].append(j)
        self.info = [normalize_name(s) for s in skeleton.names]
        self.strength = [role_strengths(i) for i in self.info]
        self.cand = np.array([bool(eligible[j]) and not self.info[j].helper and not self.info[j].other_part
                              for j in range(n)], dtype=bool)
        self.desc = [[] for _ in range(n)]
        for j in range(n - 1, -1, -1):
            p = self.parents[j]
            if p >= 0:
                self.desc[p].extend([j] + self.desc[j])
        self.ncand = np.array([int(self.cand[j]) + int(self.cand[self.desc[j]].sum()) if self.desc[j] else
                               int(self.cand[j]) for j in range(n)])
        self.depth = np.zeros(n, int)
        for j, p in enumerate(self.parents):
            self.depth[j] = 0 if p < 0 else self.depth[p] + 1
        pts = pos[self.cand] if self.cand.any() else pos
        self.size = max(float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0, 1e-9)
        self.eps = 1e-3 * self.size
        self._paths, self._legs, self._arms = {}, {}, {}

    # names
    def name(self, j, role) -> float:
        return self.strength[j].get(role, 0.0) if j is not None else 0.0

    def against(self, j, role) -> float:
        """Penalty when ``j``'s name clearly says a role other than ``role``."""
        if j is None:
            return 0.0
        s = self.strength[j]
        other = max((v for r, v in s.items() if r != role), default=0.0)
        return 0.4 if other >= 0.9 and s.get(role, 0.0) < 0.5 else 0.0

    # paths
    def reach(self, origin, j) -> float:
        pts = self.pos[[j] + self.desc[j]]
        return float(np.linalg.norm(pts - self.pos[origin], axis=1).max())

    def path(self, root) -> list:
        """The limb's longest path from ``root``: at each joint, the child reaching farthest
        (children with a role-playing name or no name before helpers and other parts)."""
        if root not in self._paths:
            out, j = [root], root
            while self.children[j]:
                kids = [c for c in self.children[j] if self.ncand[c]] or self.children[j]
                j = max(kids, key=lambda c: (self.ncand[c] > 0 and not self.info[c].helper
                                             and not self.info[c].other_part, self.reach(root, c)))
                out.append(j)
            self._paths[root] = out
        return self._paths[root]

    def tip(self, j):
        """Where ``j``'s bone ends: its farthest-reaching child's position (None for a leaf)."""
        if not self.children[j]:
            return None
        c = max(self.children[j], key=lambda c: (self.ncand[c] > 0, self.reach(j, c)))
        p = self.pos[c]
        return p if np.linalg.norm(p - self.pos[j]) > self.eps else None

    def first_bone(self, path, a, b) -> float:
        """Penalty when the bone leaving ``a`` along the path does not point towards ``b``: a
        limb's long bone starts where the chain turns towards the next role (a pelvis or
        shoulder bone before it points elsewhere)."""
        i = path.index(a)
        if i + 1 >= len(path) or path[i + 1] == b:
            return 0.0
        d1, d2 = self.pos[path[i + 1]] - self.pos[a], self.pos[b] - self.pos[a]
        n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
        if n1 < self.eps or n2 < self.eps:
            return 0.0
        return float(1.0 - d1 @ d2 / (n1 * n2))

    def straight(self, path, a, b) -> float:
        """Largest distance of the path's joints between ``a`` and ``b`` from the segment a-b,
        relative to its length (0: the joints between lie on the bone)."""
        i, k = path.index(a), path.index(b)
        pa, pb = self.pos[a], self.pos[b]
        seg = pb - pa
        length = np.linalg.norm(seg)
        if k - i < 2 or length < self.eps:
            return 0.0
        mid = self.pos[path[i + 1:k]] - pa
        t = np.clip(mid @ seg / (length * length), 0.0, 1.0)
        return float(np.linalg.norm(mid - t[:, None] * seg, axis=1).max() / length)

    # limbs
    def leg(self, root, base):
        """The best few ``(score, roles, (upper, lower length))`` readings of a leg starting at
        ``root`` below ``base``, best first, or None."""
        key = (root, base)
        if key not in self._legs:
            self._legs[key] = self._limb(root, base, "leg")
        return self._legs[key]

    def arm(self, root, base):
        key = (root, base)
        if key not in self._arms:
            self._arms[key] = self._limb(root, base, "arm")
        return self._arms[key]

    def _limb(self, root, base, kind):
        path = self.path(root)
        c = [j for j in path if self.cand[j]][:_MAX_CHAIN]
        if len(c) == 1 and kind == "arm":  # a flipper: one joint (a hand, if its name says so)
            j = c[0]
            role = "hand" if self.name(j, "hand") >= 0.5 else "upper_arm"
            tip = self.tip(j)
            return [(self.name(j, role) - 1.0, {role: j}, (float(np.linalg.norm(tip - self.pos[j])) if tip is not None
                                                          else 0.0, 0.0))]
        if len(c) < 2:
            return None
        found = []
        for i0 in range(min(4, len(c) - 1)):
            for i1 in range(i0 + 1, min(i0 + 4, len(c))):
                ends = [None] + list(range(i1 + 1, min(i1 + 4, len(c))))
                for i2 in ends:
                    tails = [None] if i2 is None else [None] + list(range(i2 + 1, min(i2 + 3, len(c))))
                    for i3 in tails:
                        if kind == "leg":
                            res = self._leg_score(path, c, base, i0, i1, i2, i3)
                        else:
                            res = self._arm_score(path, c, base, i0, i1, i2, i3)
                        if res is not None:
                            found.append(res)
        found.sort(key=lambda r: -r[0])
        return found[:_KEEP] or None

    def _segment_terms(self, path, a, b, end_pos):
        """(upper length, lower length, penalty) of two consecutive long bones a-b, b-end."""
        pa, pb = self.pos[a], self.pos[b]
        l1 = float(np.linalg.norm(pb - pa))
        l2 = float(np.linalg.norm(end_pos - pb)) if end_pos is not None else 0.0
        pen = 3.0 * max(0.0, self.straight(path, a, b) - 0.1)
        if l1 < self.eps:
            return l1, l2, 10.0
        if l2 > self.eps:
            pen += 1.5 * max(0.0, abs(np.log(l2 / l1)) - np.log(1.6))
        else:
            pen += 0.2  # a lower bone of unknown length (a leaf): no evidence for it either
        return l1, l2, pen

    def _leg_score(self, path, c, base, i0, i1, i2, i3):
        u, lo = c[i0], c[i1]
        f = c[i2] if i2 is not None else None
        t = c[i3] if i3 is not None else None
        end = self.pos[f] if f is not None else self.tip(lo)
        thigh, shin, pen = self._segment_terms(path, u, lo, end)
        if f is not None:
            pen += 3.0 * max(0.0, self.straight(path, lo, f) - 0.1)
        s = (self.name(u, "upper_leg") + self.name(lo, "lower_leg") + self.name(f, "foot") + self.name(t, "toe")
             - self.against(u, "upper_leg") - self.against(lo, "lower_leg") - self.against(f, "foot")
             - self.against(t, "toe") - pen)
        s -= 0.1 * i0 + self.first_bone(path, u, lo)  # joints before the thigh play no role (a pelvis bone)
        leg_dir = (end if end is not None else self.pos[lo]) - self.pos[u]
        pre = self.pos[u] - self.pos[base]
        n = np.linalg.norm(leg_dir)
        if n > self.eps:
            s -= 1.0 * max(0.0, (pre @ leg_dir) / (n * (thigh + shin + 1e-12)) - 0.35)
        if f is None:
            s -= 0.8
        else:
            tf = self.pos[t] if t is not None else self.tip(f)
            if tf is not None and shin > self.eps:
                d1, d2 = self.pos[f] - self.pos[lo], tf - self.pos[f]
                cos = d1 @ d2 / max(np.linalg.norm(d1) * np.linalg.norm(d2), 1e-12)
                # A foot sits at an angle to the shin (a pointed one less so); a "foot" in line
                # with the shin is more likely the shin's own continuation.
                s += 0.2 if cos < np.cos(np.radians(40)) else (0.0 if cos < np.cos(np.radians(15)) else -0.3)
        if t is not None:
            toe = float(np.linalg.norm(self.pos[t] - self.pos[f]))
            if not 0.03 * shin < toe < 0.8 * shin:
                s -= 0.6
        elif f is not None and any(self.cand[d] for d in self.desc[f]):
            s -= 0.15
        roles = {"upper_leg": u, "lower_leg": lo}
        if f is not None:
            roles["foot"] = f
        if t is not None:
            roles["toe"] = t
        return s, roles, (thigh, shin)

    def _arm_score(self, path, c, base, i0, i1, i2, i3):
        if i3 is not None:
            return None
        u, fo = c[i0], c[i1]
        h = c[i2] if i2 is not None else None
        # The clavicle: of the joints before the upper arm, the one named so (else the last).
        clav = max(c[:i0], key=lambda j: (self.name(j, "clavicle"), c.index(j))) if i0 > 0 else None
        end = self.pos[h] if h is not None else self.tip(fo)
        upper, fore, pen = self._segment_terms(path, u, fo, end)
        if h is not None:
            pen += 3.0 * max(0.0, self.straight(path, fo, h) - 0.1)
        s = (self.name(u, "upper_arm") + self.name(fo, "forearm") + self.name(h, "hand") + self.name(clav, "clavicle")
             - self.against(u, "upper_arm") - self.against(fo, "forearm") - self.against(h, "hand")
             - self.against(clav, "clavicle") - pen)
        s -= 0.3 * max(0, i0 - 1) + self.first_bone(path, u, fo)
        if clav is not None:
            cl = float(np.linalg.norm(self.pos[u] - self.pos[clav]))
            if cl > 0.9 * upper:
                s -= 1.0
        if h is None:
            s -= 0.4
        elif len([k for k in self.children[h] if self.desc[k] or self.cand[k]]) >= 2:
            s += 0.25  # fingers branch from the hand
        roles = {"upper_arm": u, "forearm": fo}
        if h is not None:
            roles["hand"] = h
        if clav is not None:
            roles["clavicle"] = clav
        return s, roles, (upper, fore)

    def head(self, root, chest):
        """``(score, head, neck chain)`` of the branch from the chest that starts at ``root``."""
        path = self.path(root)
        c = [j for j in path if self.cand[j]][:_MAX_CHAIN]
        if not c:
            return -0.5, None, []
        named = [j for j in c if self.name(j, "head") >= 0.8]
        if named:
            head = named[0]
        else:
            branching = [j for j in c if len(self.children[j]) >= 2]
            head = branching[0] if branching else c[-1]
        neck = c[:c.index(head)]
        s = self.name(head, "head") - self.against(head, "head") + 0.2 * sum(self.name(j, "neck") for j in neck)
        return s, head, neck


def _pairs(items):
    return list(itertools.combinations(items, 2))


def _parse(rig: _Rig):
    """Best hypothesis ``(score, parts)`` over the whole tree, or None."""
    best = None
    branching = [j for j in range(len(rig.parents)) if rig.cand[j] and rig.ncand[j] >= 6]
    for b in branching:
        groups = [c for c in rig.children[b] if rig.ncand[c] >= 1]
        if len(groups) < 2:
            continue
        for s in groups:
            if rig.ncand[s] < 4:
                continue
            legs_opts = [c for c in groups if c != s]
            for c in groups:  # legs branching from a pelvis bone one joint lower
                if c != s:
                    sub = [k for k in rig.children[c] if rig.ncand[k] >= 1]
                    if len(sub) >= 2:
                        legs_opts += sub
            legs = []
            for l1, l2 in _pairs(legs_opts):
                if l1 in rig.desc[l2] or l2 in rig.desc[l1]:
                    continue
                la, lb = rig.leg(l1, b), rig.leg(l2, b)
                if la is None or lb is None:
                    continue
                # Both legs read together: alike legs beat the best reading of each alone.
                a, b2 = max(itertools.product(la, lb), key=lambda ab: ab[0][0] + ab[1][0] + _symmetry(*ab, 0.1, 2.0))
                legs.append((a[0] + b2[0] + _symmetry(a, b2, 0.1, 2.0), l1, l2, a, b2))
            if not legs:
                continue
            legs.sort(key=lambda x: -x[0])
            torso = _torso(rig, s, b)
            if torso is None:
                continue
            for lscore, _, _, a, b2 in legs[:3]:
                total = lscore + torso[0] + _posture(rig, b, torso, a, b2)
                if best is None or total > best[0] + 1e-9:
                    best = (total, {"branch": b, "spine_root": s, "legs": (a[1], b2[1]), "torso": torso})
    return best


def _symmetry(a, b, free, weight):
    """Left and right limbs alike: the same roles, bones of about the same lengths."""
    s = -0.4 * len(set(a[1]) ^ set(b[1]))
    for x, y in zip(a[2], b[2], strict=True):
        if x > 0 and y > 0:
            s -= weight * max(0.0, abs(np.log(x / y)) - free)
    return s


def _torso(rig: _Rig, s: int, hips: int):
    """Best ``(score, chest, arms, (head score, head, neck), spine path)`` in the branch ``s``."""
    best = None
    for c in [s] + rig.desc[s]:
        if not rig.cand[c]:
            continue
        kids = [k for k in rig.children[c] if rig.ncand[k] >= 1]
        if len(kids) < 2:
            continue
        for a1, a2 in _pairs(kids):
            xa, ya = rig.arm(a1, c), rig.arm(a2, c)
            if xa is None or ya is None:
                continue
            x, y = max(itertools.product(xa, ya), key=lambda xy: xy[0][0] + xy[1][0] + _symmetry(*xy, 0.15, 1.0))
            rest = [k for k in kids if k not in (a1, a2)]
            heads = [rig.head(k, c) for k in rest] or [(-0.6, None, [])]
            hd = max(heads, key=lambda h: h[0])
            score = x[0] + y[0] + _symmetry(x, y, 0.15, 1.0) + hd[0]
            score += 0.2 * (rig.name(c, "chest") - rig.against(c, "chest"))
            score -= 0.3 * max(0, len(rest) - 1)
            if best is None or score > best[0] + 1e-9:
                best = (score, c, (x[1], y[1]), hd)
    return best


def _posture(rig: _Rig, b, torso, a, b2) -> float:
    """Up-free plausibility of a standing figure: legs away from the head, not folded into it."""
    top = torso[3][1] if torso[3][1] is not None else torso[1]
    up = rig.pos[top] - rig.pos[b]
    n = np.linalg.norm(up)
    if n < rig.eps:
        return -3.0
    up /= n
    s = 0.0
    for leg in (a[1], b2[1]):
        end = leg.get("foot", leg["lower_leg"])
        d = rig.pos[end] - rig.pos[leg["upper_leg"]]
        nd = np.linalg.norm(d)
        if nd > rig.eps:
            s -= 3.0 * max(0.0, d @ up / nd + 0.3)
    return s


# -- finishing a hypothesis: hips, chest, IK feet, sides, axes ------------------------------------

def _pick_above(rig, j, role, stop=None, levels=2):
    """``j`` or an ancestor (at most ``levels`` up, not past ``stop``) that names ``role`` better."""
    best, best_s = j, rig.name(j, role) - rig.against(j, role)
    k, up = rig.parents[j], 1
    while k >= 0 and up <= levels and k != stop:
        if rig.cand[k]:
            s = rig.name(k, role) - rig.against(k, role) - 0.3 * up
            if s > best_s + 0.2:
                best, best_s = k, s
        k, up = rig.parents[k], up + 1
    return best


def _ik_foot(rig, leg, taken):
    """A deforming joint at the end of the lower leg's bone, or named foot on its side."""
    lo = leg["lower_leg"]
    tip = rig.tip(lo)
    shin = float(np.linalg.norm(tip - rig.pos[lo])) if tip is not None else None
    best, best_s = None, 0.0
    for j in range(len(rig.parents)):
        if not rig.cand[j] or j in taken or j in rig.desc[lo]:
            continue
        s = rig.name(j, "foot")
        if tip is not None and shin:
            d = float(np.linalg.norm(rig.pos[j] - tip)) / shin
            s += 1.0 if d < 0.1 else (0.3 if d < 0.3 else -1.0)
        if s > best_s:
            best, best_s = j, s
    return best


def _facing_evidence(rig, legs, arms, fwd):
    """Geometric evidence that ``fwd`` is the figure's forward: ``(toes, knees, all)``, the toe
    cues (each foot: how far its toe lies ahead of it, in leg lengths), the knee cues (how far
    each knee lies ahead of the line from hip to ankle) and the sum of every cue (toes ahead,
    knees bent forward, elbows bent back)."""
    p, toes, knees, ev = rig.pos, [], [], 0.0
    for leg in legs:
        u, lo = leg["upper_leg"], leg["lower_leg"]
        f = leg.get("foot")
        length = np.linalg.norm(p[lo] - p[u]) + (np.linalg.norm(p[f] - p[lo]) if f is not None else 0.0)
        if length < rig.eps or f is None:
            continue
        toe = leg.get("toe")
        tp = p[toe] if toe is not None else rig.tip(f)
        if tp is not None:
            toes.append(float((tp - p[f]) @ fwd / length))
            ev += toes[-1]
        line = _unit(p[f] - p[u])
        knee = (p[lo] - p[u]) - line * ((p[lo] - p[u]) @ line)
        knees.append(float(2.0 * (knee @ fwd) / length))
        ev += knees[-1]
    for arm in arms:
        u, fo, h = arm.get("upper_arm"), arm.get("forearm"), arm.get("hand")
        if u is None or fo is None or h is None:
            continue
        length = np.linalg.norm(p[fo] - p[u]) + np.linalg.norm(p[h] - p[fo])
        line = _unit(p[h] - p[u])
        elbow = (p[fo] - p[u]) - line * ((p[fo] - p[u]) @ line)
        ev -= 0.5 * (elbow @ fwd) / max(length, 1e-12)
    return toes, knees, float(ev)


def _name_side(rig, joints):
    votes = [rig.info[j].side for j in joints if rig.info[j].side]
    return (votes.count("left") - votes.count("right")) / max(len(votes), 1), len(votes)


def _finish(rig, parse, up_hint, reference, reference_clip) -> Profile:
    score, parts = parse
    b = parts["branch"]
    tscore, chest, arms, (_, head, neck) = parts["torso"]
    legs = [dict(x) for x in parts["legs"]]
    arms = [dict(x) for x in arms]
    notes, conf = {}, {}
    hips = _pick_above(rig, b, "hips")
    notes["hips"] = ("topology: where the legs and the spine branch" if hips == b else
                     "name, above where the legs and the spine branch")
    spine_path = []
    k = chest
    while k != hips and k >= 0:  # the hips may sit above where the legs branch (a named pelvis)
        spine_path.append(k)
        k = rig.parents[k]
    spine_path = spine_path[::-1]  # from the hips' child to the chest
    chest2 = _pick_above(rig, chest, "chest", stop=hips)
    if chest2 != chest:
        notes["chest"] = "name, below where the arms branch"
    else:
        notes["chest"] = "topology: where the arms branch"
    chest = chest2
    spine_chain = [j for j in spine_path[:spine_path.index(chest)] if rig.cand[j]] if chest in spine_path else []
    if not spine_chain:
        spine_chain = [j for j in spine_path[:spine_path.index(chest)] if not rig.info[j].other_part] \
            if chest in spine_path else []
    between = []
    if head is not None:
        k = rig.parents[head]
        while k >= 0 and k != chest:
            between.append(k)
            k = rig.parents[k]
    neck_chain = [j for j in between[::-1] if rig.cand[j]] or [j for j in between[::-1] if not rig.info[j].other_part]
    taken = {hips, chest} | set(spine_chain) | set(neck_chain) | ({head} if head is not None else set())
    for limb in legs + arms:
        taken |= set(limb.values())
    ik = []
    for i, leg in enumerate(legs):
        if "foot" not in leg:
            f = _ik_foot(rig, leg, taken)
            if f is not None:
                leg["foot"] = f
                taken.add(f)
                ik.append(i)
    roles = {"hips": hips, "chest": chest}
    if head is not None:
        roles["head"] = head
        notes["head"] = "topology: top of the neck chain" if rig.name(head, "head") < 0.8 else "name and topology"
    # Sides: which leg (and which arm) is left.
    tmp = dict(roles)
    for r, j in legs[0].items():
        tmp[f"left_{r}"] = j
    for r, j in legs[1].items():
        tmp[f"right_{r}"] = j
    up = _snap(body_up(rig.pos, tmp))
    # Sides from where the limbs start (hip and shoulder joints), not where they reach: a
    # walking or dancing pose may cross them.
    lat = _unit(_perp(rig.pos[legs[0]["upper_leg"]] - rig.pos[legs[1]["upper_leg"]], up))
    arm_lat = sum((_perp(rig.pos[arms[0][r]] - rig.pos[arms[1][r]], up) for r in ("clavicle", "upper_arm")
                   if r in arms[0] and r in arms[1]), np.zeros(3))
    if not arm_lat.any():  # flippers: the only joint each arm has
        arm_lat = _perp(rig.pos[next(iter(arms[0].values()))] - rig.pos[next(iter(arms[1].values()))], up)
    if arm_lat @ lat < 0:
        arms = arms[::-1]  # arms[0] on the side of legs[0]
    if not lat.any():
        lat = _unit(arm_lat)
    fwd0 = np.cross(lat, up)  # forward if legs[0] is the left leg
    toes, knees, geo = _facing_evidence(rig, legs, arms, fwd0)
    n0, c0 = _name_side(rig, list(legs[0].values()) + list(arms[0].values()))
    n1, c1 = _name_side(rig, list(legs[1].values()) + list(arms[1].values()))
    names_vote = (n0 - n1) / 2.0 if c0 and c1 else 0.0
    # Feet that both point the same clear way tell the facing better than names (a rig named
    # from the viewer's side); knees and elbows only where names say nothing.
    feet_agree = len(toes) == 2 and min(abs(t) for t in toes) >= 0.05 and toes[0] * toes[1] > 0
    # Two clearly bent knees on a figure that stands (both legs point down from the hips) tell
    # it too, unless a foot says otherwise.
    down = all((rig.pos[leg.get("foot", leg["lower_leg"])] - rig.pos[leg["upper_leg"]]) @ up
               < -0.2 * np.linalg.norm(rig.pos[leg.get("foot", leg["lower_leg"])] - rig.pos[leg["upper_leg"]])
               for leg in legs)
    feet_against = len(toes) == 2 and toes[0] * toes[1] > 0 and knees and toes[0] * knees[0] < 0
    knees_agree = (down and len(knees) == 2 and min(abs(k) for k in knees) >= 0.1 and knees[0] * knees[1] > 0
                   and not feet_against)
    if feet_agree:
        first_left, how = toes[0] > 0, "the pose (toes forward)"
    elif knees_agree:
        first_left, how = knees[0] > 0, "the pose (knees bent forward)"
    elif abs(names_vote) >= 0.5:
        first_left, how = names_vote > 0, "names"
    elif abs(geo) > 0.01:
        first_left, how = geo > 0, "the pose (toes forward, knees bent forward, elbows back)"
    else:
        conv = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.5 else np.array([0.0, -1.0, 0.0])
        first_left, how = bool(fwd0 @ conv >= 0), "the file's conventional facing"
    order = (0, 1) if first_left else (1, 0)
    for side, i in zip(SIDES, order, strict=True):
        for kind, limb in (("leg", legs[i]), ("arm", arms[i])):
            for r, j in limb.items():
                role = f"{side}_{r}"
                roles[role] = j
                why = f"topology: {kind} chain on the {side} (sides from {how})"
                said = rig.info[j].side
                if said and said != side:
                    why += f"; its name says {said}, the pose wins"
                if r == "foot" and i in ik:
                    why = f"the joint at the end of the {side} lower leg (an IK-target foot)"
                notes[role] = why
    for role, j in roles.items():
        base = role.split("_", 1)[1] if role.split("_", 1)[0] in SIDES else role
        strength = rig.name(j, base)
        if strength >= 0.3:
            c = 0.55 + 0.45 * strength
        elif rig.against(j, base):  # a name of another role: doubtful if some joint is named for this one
            c = 0.3 if any(rig.name(k, base) >= 0.8 for k in range(len(rig.parents)) if rig.cand[k]) else 0.5
        else:
            c = 0.55
        said = rig.info[j].side
        if role.split("_", 1)[0] in SIDES and said and said != role.split("_", 1)[0]:
            c = min(c, 0.45)
        conf[role] = round(float(c), 3)
    ik_sides = tuple(SIDES[order.index(i)] for i in ik)
    up, fwd, left = body_frame(rig.pos, roles, up_hint)
    _fill_by_name(rig, roles, notes, conf, {"spine": spine_chain, "neck": neck_chain})
    return Profile(roles, {"spine": tuple(spine_chain), "neck": tuple(neck_chain)}, up, fwd, left, rig.pos, reference,
                   reference_clip, notes, float(score), conf, ik_sides, rig.cand.copy())


def _fill_by_name(rig, roles, notes, conf, chains):
    """Roles the structure did not find, from clear names (the nearest such joint in the tree)."""
    taken = set(roles.values()) | set(chains["spine"]) | set(chains["neck"])
    for role in ROLES:
        if role in roles or role in ("spine", "neck"):
            continue
        side, base = (role.split("_", 1) if role.split("_", 1)[0] in SIDES else ("", role))
        cands = [j for j in range(len(rig.parents)) if rig.cand[j] and j not in taken
                 and rig.name(j, base) >= 0.8 and rig.info[j].side == side]
        if not cands:
            continue
        anchor = roles.get("hips", 0)
        best = min(cands, key=lambda j: (abs(rig.depth[j] - rig.depth[anchor]), j))
        roles[role] = best
        taken.add(best)
        notes[role] = "name: the structure has no such joint here"
        conf[role] = 0.5
