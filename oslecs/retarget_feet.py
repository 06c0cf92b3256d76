"""The retarget's feet: their shape and contacts, the hips carried by planted feet, the feet
locked by two-bone IK, and toes and heels kept above the ground (steps 3, 6 and 7 of
:mod:`oslecs.retarget`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from .body import SIDES
from .retarget_math import (
    _axis_rotation,
    _Feet,
    _hips_local,
    _lift_about,
    _rotations,
    _turn_to_height,
    bone_end,
    leg_length,
    sole_joints,
)
from .table import skeleton_only

#: A swinging foot's ankle may dip this far (leg lengths) below a standing ankle's height before
#: it is raised (raising it bends the knee away from the source's).
SWING_SLACK = 0.03


#: The most a foot turns about its ankle to keep its toe or heel above the ground (degrees): a
#: long foot pointed as steeply as a source's on tiptoe needs much of this; one that needs more
#: turns this far (its ankle is too low to be saved by turning it).
MAX_FOOT_TURN_DEG = 60.0


class FeetMixin:
    """The foot stages of :class:`oslecs.retarget._Job` (its arrays: ``tp``, ``sp``, ``src``,
    ``ws``, ``pt0``, ``ps_ref``, ``a``, ``up``, ``local``, ``trans``, ``times``)."""

    def foot_vector(self, side, target: bool):
        """Foot bone (ankle to toe, else to the foot's end) in the target's rest pose or the
        source's reference pose (in target axes), or None."""
        prof, sk, pos, skip = ((self.tp, self.tsk, self.pt0, self.t_mesh) if target else
                               (self.sp, self.ssk, self.ps_ref, self.s_mesh))
        f = prof.roles.get(f"{side}_foot")
        if f is None:
            return None
        toe = prof.roles.get(f"{side}_toe")
        end = pos[toe] if toe is not None else bone_end(sk, pos, f, skip)
        if end is None:
            return None
        v = end - pos[f]
        return v if target else self.a @ v

    def foot_compensation(self) -> dict:
        """Compensation of each mapped foot that keeps the target's own foot shape: when the
        source's foot stands flat, the target's stands as flat as at rest. Flat is the pitch of
        each figure's lower foot at rest (the source's feet while planted if its rest pose is no
        figure); the bone is aligned to the source's after re-pitching it by the difference."""
        out = {}
        up = self.up

        def pitch(v):
            return float(np.arcsin(np.clip(v @ up / max(np.linalg.norm(v), 1e-12), -1.0, 1.0)))

        def flat_pitch(target):
            """The target's lower foot at rest; the source's lower foot at rest too, or, when
            its reference pose is a clip's frame (a rest pose that is no figure), its feet while
            planted (the median over its contacts)."""
            prof, pos = (self.tp, self.pt0) if target else (self.sp, self.ps_ref @ self.a.T)
            if not target and self.sp.reference_clip and self.contacts():
                pitches = []
                for side, c in self.heel_down().items():
                    f, toe = prof.roles[f"{side}_foot"], prof.roles.get(f"{side}_toe")
                    kids = [int(k) for k in self.ssk.children(f) if not self.s_mesh[k]]
                    end = toe if toe is not None else (kids[0] if kids else None)
                    if end is not None:
                        v = (self.ws[c, end, :3, 3] - self.ws[c, f, :3, 3]) @ self.a.T
                        pitches.append(np.arcsin(np.clip(v @ up / np.maximum(np.linalg.norm(v, axis=1), 1e-12),
                                                         -1.0, 1.0)))
                if pitches:
                    return float(np.median(np.concatenate(pitches)))
            best = None
            for side in SIDES:
                v, f = self.foot_vector(side, target), prof.roles.get(f"{side}_foot")
                if v is not None and (best is None or pos[f] @ up < best[0]):
                    best = (pos[f] @ up, pitch(v))
            return None if best is None else best[1]

        pt, ps = flat_pitch(True), flat_pitch(False)
        if pt is None or ps is None:
            return out
        # First turn about up to the source foot's heading, then pitch about the ankle's hinge:
        # a minimal rotation between two steep feet of different headings would roll the sole.
        def heading(v):
            flat = v - up * (v @ up)
            n = np.linalg.norm(flat)
            return flat / n if n > 0.3 * np.linalg.norm(v) else None  # a steep foot's heading is noise

        fwd = self.tp.forward - up * (self.tp.forward @ up)
        fwd = fwd / max(np.linalg.norm(fwd), 1e-12)
        for side in SIDES:
            ft = self.tp.roles.get(f"{side}_foot")
            vt, vs = self.foot_vector(side, True), self.foot_vector(side, False)
            if ft is None or self.src[ft] < 0 or vt is None or vs is None:
                continue
            if self.sp.reference_clip:
                flat = self.flat_foot_compensation(side, fwd if heading(vt) is None else heading(vt))
                if flat is not None:
                    out[ft] = flat
                    continue
            ht, hs = heading(vt), heading(vs)
            ht = fwd if ht is None else ht
            hs = ht if hs is None else hs
            yaw = _axis_rotation(up, float(np.arctan2(np.cross(ht, hs) @ up, ht @ hs)))
            lateral = np.cross(up, hs)
            lateral = lateral / max(np.linalg.norm(lateral), 1e-12)
            want = pitch(vs) + (pt - ps)
            out[ft] = _axis_rotation(lateral, pitch(vt) - want) @ yaw
        return out

    def flat_foot_compensation(self, side, rest_heading):
        """The compensation of a foot that makes the target's stand as at rest (its sole's own
        pitch and roll) in the frames where the source's stands flat, turned to the source
        foot's heading there: the mean over the planted frames with the ankle and toe low. For
        a source whose rest pose is no figure: its reference frame may show the foot on its toe
        or rolled, which a bone direction alone cannot undo. None without such frames."""
        from .footplant import low_frames

        f_s = self.sp.roles[f"{side}_foot"]
        flat = self.heel_down().get(side)
        if flat is None or rest_heading is None:
            return None
        toe = self.sp.roles.get(f"{side}_toe")
        kids = [int(k) for k in self.ssk.children(f_s) if not self.s_mesh[k]]
        end = toe if toe is not None else (kids[0] if kids else None)
        if end is None:
            return None
        ls = leg_length(self.ps_ref, self.sp.roles) or 1.0
        toe_pos = self.ws[:, end, :3, 3] @ self.a.T
        frames = np.flatnonzero(flat & low_frames(toe_pos, self.up, ls))
        if len(frames) < 3:
            return None
        up, a = self.up, self.a
        rs = _rotations(self.ws[frames, f_s])
        v = toe_pos[frames] - self.ws[frames, f_s, :3, 3] @ a.T
        v -= np.outer(v @ up, up)
        n = np.linalg.norm(v, axis=1)
        keep = n > 1e-9 * ls
        if keep.sum() < 3:
            return None
        total = np.zeros((3, 3))
        for r, h in zip(rs[keep], v[keep] / n[keep, None], strict=True):
            d = a @ r @ self.rs_ref[f_s].T @ a.T
            yaw = _axis_rotation(up, float(np.arctan2(np.cross(rest_heading, h) @ up, rest_heading @ h)))
            total += d.T @ yaw
        u, _, vt = np.linalg.svd(total)
        return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt

    def sole_joints(self) -> list:
        """Target joints whose lowest point is the foot's: foot and toe joints and the bones and
        end markers below them (not mesh nodes)."""
        return sole_joints(self.tsk, self.tp, self.t_mesh) or list(range(self.tsk.num_joints))

    def contacts(self) -> dict:
        """``{side: (F,) bool}``: frames where the source's foot on that side is planted."""
        if not hasattr(self, "_contacts"):
            from .footplant import foot_contacts, ground_velocity, low_frames

            self._contacts, self._heel_down = {}, {}
            ls = leg_length(self.ps_ref, self.sp.roles)
            feet = {side: self.ws[:, self.sp.roles[f"{side}_foot"], :3, 3] @ self.a.T for side in SIDES
                    if f"{side}_foot" in self.sp.roles}
            if not ls or len(self.times) < 3:
                feet = {}
            self.source_ground = ground_velocity(list(feet.values()), self.up, ls or 1.0, self.times)
            for side, p in feet.items():
                toe = self.sp.roles.get(f"{side}_toe")
                toe = None if toe is None else self.ws[:, toe, :3, 3] @ self.a.T
                c = foot_contacts(p, self.up, ls, self.times, toe=toe, ground=self.source_ground)
                if c.any():
                    self._contacts[side] = c
                    flat = c & low_frames(p, self.up, ls)
                    self._heel_down[side] = flat if flat.any() else c
        return self._contacts

    def heel_down(self) -> dict:
        """``{side: (F,) bool}``: the contacts' frames where the ankle, not only the toe, is low
        (a foot standing flat: what the floor and the flat foot are measured from)."""
        self.contacts()
        return self._heel_down

    def target_ground(self, pos) -> np.ndarray | None:
        """Velocity of the ground under the target (None when the source's is still): that of
        its planted feet, posed as the source's, in a clip made in place."""
        if not np.any(getattr(self, "source_ground", 0.0)):
            return None
        up = self.up
        vs = []
        for side, c in self.contacts().items():
            p = pos[:, self.tp.roles[f"{side}_foot"]]
            v = np.gradient(p - np.outer(p @ up, up), self.times, axis=0)
            vs.append(v[c])
        return np.median(np.concatenate(vs), axis=0) if vs else None

    def rest_ankle(self) -> float:
        """Height of the target's lower ankle above its ground at rest (a standing foot's)."""
        feet = [self.tp.roles[f"{s}_foot"] for s in SIDES if f"{s}_foot" in self.tp.roles]
        return min(float(self.pt0[f] @ self.up) for f in feet) - self.ground if feet else 0.0

    # -- planted feet --------------------------------------------------------------------------
    def plant_feet(self):
        """Lock the target's feet while the source's are planted (module doc, 7)."""
        from .footplant import lock_targets
        from .world import World

        tp, src = self.tp, self.src
        contacts = self.contacts()
        legs = []
        for side, contact in contacts.items():
            roles = [tp.roles.get(f"{side}_{r}") for r in ("upper_leg", "lower_leg", "foot")]
            if None not in roles and all(src[j] >= 0 for j in roles):
                legs.append((side, roles, contact))
        if not legs or tp.roles.get("hips") not in self.trans or not hasattr(self, "floor"):
            return
        up = self.up
        heights = []
        for side, _, _ in legs:
            sa = self.ws[:, self.sp.roles[f"{side}_foot"], :3, 3] @ self.a.T
            lift = np.maximum(sa @ up - self.floor(sa), 0.0) * self.scale  # the heel rises as the source's
            heights.append(self.ground + self.rest_ankle() + lift)

        if not np.any(self.source_ground):
            self.foot_driven_root([(roles, contact) for _, roles, contact in legs])

        def make_locks():
            _, p = self.fk()
            ground = self.target_ground(p)
            return p, [lock_targets(p[:, roles[2]], contact, up, self.times, h, ground=ground)
                       for (_, roles, contact), h in zip(legs, heights, strict=True)]

        pos, locks = make_locks()
        if self.fit_stance(pos, [roles for _, roles, _ in legs], locks):
            pos, locks = make_locks()
        self.lower_hips(pos, [roles for _, roles, _ in legs], locks)
        model = skeleton_only(self.target)
        clip = self.clip("_unplanted", float(self.times[-1]))
        model = dataclasses.replace(model, clips={clip.name: clip})
        world = World(layers=1)
        ids = world.spawn(model, len(self.times), clip=clip.name, time=self.times, speed=0.0, mode="once")
        _, pos = self.fk()
        floor = self.ground + self.rest_ankle()
        slack = SWING_SLACK * (leg_length(self.pt0, tp.roles) or 0.0)
        _, axes = self.headings()
        for (_, (u, lo, f), _), (targets, weights) in zip(legs, locks, strict=True):
            # A free (swinging) foot whose ankle would go clearly below a standing ankle's height
            # is raised to it; a planted one goes to its lock; in between, a blend of the two.
            free = pos[:, f].copy()
            low = free @ up < floor - slack
            if low.any():  # swing the whole leg up about the hip (the knee keeps its bend) ...
                turned, ok = _lift_about(free[low], pos[low, u], axes[low], up, floor)
                raised = free[low] + np.outer(floor - free[low] @ up, up)  # ... else lift the foot
                free[low] = np.where(ok[:, None], turned, raised)
            w = np.clip(weights, 0.0, 1.0)
            goal = free + w[:, None] * (targets - free)  # the blend is in the goal: the solve goes all the way
            world.add_effect(ids, "two_bone_ik", joints=[u, lo, f], target=goal,
                             weight=((w > 0) | low).astype(np.float64), bend=tp.forward)
        world.step(0.0)
        r = _rotations(world.joint_world_matrices(model).astype(np.float64))
        for _, (u, lo, f), _ in legs:
            for j in (u, lo, f):
                p = self.tsk.parents[j]
                self.local[:, j] = r[:, j] if p < 0 else np.swapaxes(r[:, p], -1, -2) @ r[:, j]
        self.ik_feet()

    def foot_driven_root(self, legs):
        """Move the hips horizontally so that, while a foot is planted, it stays where it is:
        from frame to frame the hips move by the opposite of the planted foot's move relative
        to them (the mean over both feet in double support); between contacts as the scaled
        source's hips, blended over the contacts' ramps. The target's own legs, of other
        proportions than the source's, thus carry it (module doc, 7)."""
        from .footplant import contact_weights

        hips, up = self.tp.roles["hips"], self.up
        _, p = self.fk()

        def flat(v):
            return v - np.outer(v @ up, up)

        step_src = np.diff(flat(p[:, hips]), axis=0)
        num, wsum = np.zeros_like(step_src), np.zeros(len(step_src))
        for (_, _, f), contact in legs:
            w = contact_weights(contact, self.times)
            w = 0.5 * (w[1:] + w[:-1])
            num -= w[:, None] * np.diff(flat(p[:, f] - p[:, hips]), axis=0)
            wsum += w
        step = np.where(wsum[:, None] >= 1.0, num / np.maximum(wsum, 1.0)[:, None],
                        num + (1.0 - np.minimum(wsum, 1.0))[:, None] * step_src)
        moved = p[:, hips].copy()
        moved[1:] += np.cumsum(step - step_src, axis=0)
        self.trans[hips] = _hips_local(self.tsk, self.local, self.trans, hips, moved)
        self.ik_feet()

    def fit_stance(self, pos, legs, locks) -> bool:
        """Move the hips so that each planted foot is as far from its hip as the leg, posed as
        the source's, reaches: the IK then only turns the leg, and the knees bend as the
        source's. The target's own legs thus decide where its hips are while it stands (legs of
        other proportions reach the ground elsewhere for the same angles). Per frame a least
        squares fit over the planted legs (regularised: the smallest such move), interpolated
        between contacts and smoothed over the blend time. Returns whether the hips moved."""
        from .footplant import BLEND_S

        nf = len(self.times)
        m, r = np.zeros((nf, 3, 3)), np.zeros((nf, 3))
        weight = np.zeros(nf)
        for (u, _, f), (targets, weights) in zip(legs, locks, strict=True):
            w = np.where(weights > 0.5, weights, 0.0)
            reach = np.linalg.norm(pos[:, f] - pos[:, u], axis=1)  # as the source's angles pose it
            d = pos[:, u] - targets
            dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
            n = d / dist[:, None]
            m += w[:, None, None] * np.einsum("fi,fj->fij", n, n)
            r += (w * (reach - dist))[:, None] * n
            weight += w
        have = weight > 0
        if not have.any():
            return False
        lt = leg_length(self.pt0, self.tp.roles) or 1.0
        shift = np.zeros((nf, 3))
        reg = 0.05 * np.eye(3)
        shift[have] = np.linalg.solve(m[have] + reg, r[have][..., None])[..., 0]
        shift = np.clip(shift, -0.25 * lt, 0.25 * lt)
        idx = np.arange(nf)
        shift = np.stack([np.interp(idx, idx[have], shift[have, k]) for k in range(3)], axis=1)
        half = max(1, int(round(BLEND_S / max(np.median(np.diff(self.times)), 1e-9))))
        kernel = np.ones(2 * half + 1) / (2 * half + 1)
        shift = np.stack([np.convolve(np.pad(shift[:, k], half, mode="edge"), kernel, mode="valid") for k in range(3)],
                         axis=1)
        hips = self.tp.roles["hips"]
        _, wp = self.fk()
        self.trans[hips] = _hips_local(self.tsk, self.local, self.trans, hips, wp[:, hips] + shift)
        self.ik_feet()
        return True

    def lower_hips(self, pos, legs, locks):
        """Lower the hips where a planted foot would be out of its leg's reach (a figure with
        shorter legs than the stride asks for), smoothly over :data:`oslecs.footplant.BLEND_S`."""
        from .footplant import BLEND_S

        up = self.up
        drop = np.zeros(len(self.times))
        for (u, lo, f), (targets, weights) in zip(legs, locks, strict=True):
            full = np.linalg.norm(self.pt0[lo] - self.pt0[u]) + np.linalg.norm(self.pt0[f] - self.pt0[lo])
            reach = np.maximum(0.995 * full, np.linalg.norm(pos[:, f] - pos[:, u], axis=1))  # as straight as posed
            d = targets - pos[:, u]
            dv = d @ up
            dh2 = np.maximum(np.einsum("fi,fi->f", d, d) - dv * dv, 0.0)
            need = np.where(dh2 < reach * reach, -np.sqrt(np.maximum(reach * reach - dh2, 0.0)) - dv, -dv)
            need = np.where(np.einsum("fi,fi->f", d, d) > reach * reach, need, 0.0)
            drop = np.maximum(drop, np.clip(need, 0.0, None) * np.clip(weights, 0.0, 1.0))
        if not drop.any():
            return
        # A moving maximum, then a moving mean, over the blend time: no step in the hips' height.
        half = max(1, int(round(BLEND_S / max(np.median(np.diff(self.times)), 1e-9))))
        pad = np.pad(drop, half, mode="edge")
        drop = np.max(np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1), axis=1)
        drop = np.convolve(np.pad(drop, half, mode="edge"), np.ones(2 * half + 1) / (2 * half + 1), mode="valid")
        hips = self.tp.roles["hips"]
        _, wp = self.fk()
        self.trans[hips] = _hips_local(self.tsk, self.local, self.trans, hips, wp[:, hips] - drop[:, None] * up)
        self.ik_feet()

    def headings(self):
        """``(heading (F, 3), lateral (F, 3))``: the body's level forward in each frame (the
        hips' forward) and the axis a foot or leg pitches about (up x heading), unit."""
        up = self.up
        lin, _ = self.fk()
        hips = self.tp.roles.get("hips")
        heading = np.tile(self.tp.forward, (len(self.times), 1)) if hips is None else \
            np.einsum("fab,b->fa", lin[:, hips] @ self.rt0[hips].T, self.tp.forward)
        heading = heading - np.outer(heading @ up, up)
        n = np.linalg.norm(heading, axis=1, keepdims=True)
        heading = np.where(n > 1e-9, heading / np.maximum(n, 1e-12), self.tp.forward)
        lateral = np.cross(up, heading)
        return heading, lateral / np.maximum(np.linalg.norm(lateral, axis=1, keepdims=True), 1e-12)

    def clamp_feet(self):
        """Turn each foot about its ankle where its toe or heel would go below the ground (a
        rigid foot pointed like a source foot that bends at the toes): about the foot's own
        lateral axis, the toe going forwards as it rises and a heel backwards (a foot pointing
        straight down turns about the body's lateral axis)."""
        if not hasattr(self, "ground"):
            return
        up = self.up
        lt = leg_length(self.pt0, self.tp.roles) or 1.0
        changed = False
        _, body_lateral = self.headings()
        lateral = np.cross(up, self.tp.forward)
        lateral /= max(np.linalg.norm(lateral), 1e-12)
        every = np.arange(len(self.times))
        for side in SIDES:
            f = self.tp.roles.get(f"{side}_foot")
            if f is None or self.src[f] < 0:
                continue
            below = [j for j in sole_joints(self.tsk, _Feet(f), self.t_mesh) if j != f]
            if not below:
                continue
            for _ in range(2):  # the toe, then the heel the first turn may have lowered
                lin, pos = self.fk()
                # the foot's own lateral axis, level (the body's where the foot is rolled on its side)
                axes = np.einsum("fab,b->fa", lin[:, f] @ self.rt0[f].T, lateral)
                axes /= np.maximum(np.linalg.norm(axes, axis=1, keepdims=True), 1e-12)
                axes -= np.outer(axes @ up, up)
                n = np.linalg.norm(axes, axis=1, keepdims=True)
                axes = np.where(n > 0.3, axes / np.maximum(n, 1e-12), body_lateral)
                h = pos[:, below] @ up
                lowest = np.asarray(below)[h.argmin(axis=1)]
                need = self.ground - h[every, h.argmin(axis=1)]
                frames = np.flatnonzero(need > 0.002 * lt)
                if not len(frames):
                    break
                # A joint in front of the ankle at rest (a toe) rises as the foot's nose turns up: a
                # negative turn about up x forward; one behind (a heel) as the nose turns down.
                ahead = (self.pt0[lowest] - self.pt0[f]) @ self.tp.forward >= 0
                v = pos[every, lowest] - pos[:, f]
                turn = np.zeros(len(self.times))
                turn[frames] = _turn_to_height(v[frames], self.ground - pos[frames, f] @ up, axes[frames], up,
                                               np.where(ahead[frames], -1.0, 1.0))
                turn = np.clip(turn, -np.radians(MAX_FOOT_TURN_DEG), np.radians(MAX_FOOT_TURN_DEG))
                turn = self._ease(turn)
                for fr in np.flatnonzero(turn):
                    p = self.tsk.parents[f]
                    world = _axis_rotation(axes[fr], turn[fr]) @ self.world_rotation(f, fr)
                    self.local[fr, f] = world if p < 0 else self.world_rotation(p, fr).T @ world
                    changed = True
        if changed:
            self.ik_feet()

    def _ease(self, x):
        """``x (F,)`` eased in and out over the blend time: a moving extreme (of each sign), then a
        moving mean, so a correction never steps from one frame to the next."""
        from .footplant import BLEND_S

        half = max(1, int(round(0.5 * BLEND_S / max(float(np.median(np.diff(self.times))), 1e-9))))
        win = 2 * half + 1

        def slide(v, op):
            return op(np.lib.stride_tricks.sliding_window_view(np.pad(v, half, mode="edge"), win), axis=1)

        pos, neg = slide(np.maximum(x, 0.0), np.max), slide(np.minimum(x, 0.0), np.min)
        mean = np.ones(win) / win
        return (np.convolve(np.pad(pos, half, mode="edge"), mean, mode="valid")
                + np.convolve(np.pad(neg, half, mode="edge"), mean, mode="valid"))
