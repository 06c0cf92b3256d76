"""Retargeting: a clip of one skeleton turned into an ordinary clip of another.

Method (world space; every vector and rotation below is in the target's axes):

1. The source is sampled at its own key times (or at ``fps``) through :class:`~oslecs.World`.
   Its *reference pose* is its rest pose, or the clip's first frame when the rest pose is not a
   standing figure (see :mod:`oslecs.profile`).
2. **Body frames.** Up, forward and left of each figure come from the joints the map pairs for
   the hips, chest, head and the left and right limbs (:func:`oslecs.profile.body_frame`), in
   the source's reference pose and the target's rest pose; a fixed rotation ``A`` turns the
   source's onto the target's. A map the user gives thus decides up, facing and sides.
3. For a mapped target joint ``j`` with source joint ``k``: ``W_t(t) = D_s(t) C_j R_t0``, where
   ``D_s(t) = R_s(t) R_s0^-1`` is the source joint's world rotation relative to its reference
   pose (conjugated by ``A``), ``R_t0`` the target joint's rest world rotation, and ``C_j`` the
   bind-pose compensation: the rotation that turns the target's rest bone directions onto the
   source's reference ones (to its nearest mapped descendants, zero-length bones skipped; least
   squares over several children with ``children="fit"``, or their average with
   ``"average"``). Feet keep their own shape: the foot bone (to the toe, else to the foot's end)
   is aligned to the source's after re-pitching it by the difference between the two figures'
   flat feet (each one's lower foot at rest), so a source foot standing flat gives a target
   foot standing flat, whatever the feet look like (and a foot posed pointed in a running rest
   pose stands flat too). When the source's reference pose is a clip frame (its foot may be on
   its toe or rolled there), the foot's compensation instead stands it as at rest, sole pitch
   and roll, in the frames where the source's stands flat (planted, ankle and toe low), turned
   to the source foot's heading. Joints without mapped descendants (hands, head, toes)
   align their own bones (to their farthest-reaching child) where both skeletons have one, else
   keep the compensation of the joint above. Every mapped bone thus points where the
   source's does, whatever the rest poses (T, A or a running pose), bone axes or up axes.
4. **Unmapped target joints** keep their rest local rotation and follow their parent. Chains of
   different length are paired by :func:`oslecs.jointmap.auto_map` ends first; with
   ``spread=True`` unmapped joints of a chain share the rotation of the mapped joints around.
5. **IK-target feet** (a foot joint that does not hang from its lower leg, Quaternius-style) get
   the world transform a foot has at the end of its leg: the place the foot has, at rest, in
   the lower leg's frame, and their own mapped rotation (a translation track on the foot).
6. **Root motion.** Only the hips get a translation track, set so that the target's leg base
   (the middle of its hip joints) follows the source's. Heights are scaled by the ratio of leg
   lengths (thigh plus shin, pose-independent), above the source's floor (the plane through its
   planted ankles, levelled: mocap floors tilt a little, :func:`oslecs.footplant.floor_heights`)
   onto the target's ground (its lowest foot joint at rest), so that planted ankles stand where
   the target's stand at rest; a clip with no planted frame is lifted or lowered so that its
   lowest foot point touches the ground (``ground=False`` only scales). The horizontal part is
   scaled by the stride of the target's own legs (fitted over the contacts; the leg ratio for
   motion in place), and replaced while feet are planted (7).
7. **Planted feet** (``plant_feet=True``, :mod:`oslecs.retarget_feet`): contacts of the
   source's feet (the ankle or the toe low, the ankle slow: :mod:`oslecs.footplant`; a clip made
   in place is read relative to its moving ground). The hips move horizontally, from frame to
   frame, by the opposite of a planted foot's move relative to them (the mean over both feet in
   double support; between contacts as the scaled source's, blended over the contacts' ramps):
   the target walks on its own legs and its planted feet stay where they are. Each planted foot
   is then locked with the ``two_bone_ik`` post-effect (:mod:`oslecs.ik`; bend plane from the
   knee, no hyper-extension, soft near full reach), blended in and out over 0.1 s, at the
   target's rest ankle height plus the source's heel lift on a flat ground; before that the hips
   move so that each planted foot is as far from its hip as the leg, posed as the source's,
   reaches, then lower where a leg still could not reach its locked foot; both smoothly. A foot
   that is not planted but whose ankle would go more than ``SWING_SLACK`` below a standing
   ankle's height is raised to it, by swinging the leg about the hip (the knee keeps its bend)
   where that can. The result is baked. Then any foot whose toe or heel would go below the
   ground turns about its own lateral axis, the way that lifts it, by up to
   ``MAX_FOOT_TURN_DEG`` (a rigid foot copying a foot that bends at the toes).
8. **Checks** (``check=True``): :func:`oslecs.retarget_quality.quality` measures what a viewer
   sees; implausible results (a buried or folded body, a figure facing away, feet under the
   ground or sliding, knees that do not follow) raise a :class:`RetargetWarning` naming the
   joints, or an :class:`~oslecs.ApiError` with ``strict=True``.

The result is built with :meth:`Clip.from_tracks` (LINEAR rotation tracks for every mapped
joint, translation tracks for the hips and any IK-target foot), so it blends, masks and takes
effects like any clip.
"""

from __future__ import annotations

import warnings

import numpy as np

from .body import SIDES, body_frame
from .errors import ApiError
from .jointmap import JointMap, auto_map, axes_rotation, prepare_map, reference_pose  # noqa: F401  (the map's API)
from .model import ROTATION, TRANSLATION, Clip, Model, with_clip  # noqa: F401  (with_clip: the usual next step)
from .retarget_feet import FeetMixin
from .retarget_math import _continuous, _directions, _fit, _fk, _hips_local, _rotations, _spread, bone_end, leg_length
from .table import sample_world
from .transforms import matrix_to_quat, quat_to_matrix


class RetargetWarning(UserWarning):
    """A retargeted clip looks implausible (see :func:`oslecs.retarget_quality.problems`)."""


def _key_times(clip: Clip, fps) -> np.ndarray:
    if fps is not None:
        if not np.isfinite(fps) or fps <= 0:
            raise ApiError(f"fps: expected a positive number, got {fps!r}")
        n = int(np.floor(clip.duration * fps + 1e-6)) + 1
        times = np.arange(n) / float(fps)
        if clip.duration - times[-1] > 1e-6:
            times = np.append(times, clip.duration)
        return times
    times = np.unique(np.asarray(clip.times, dtype=np.float64))
    times = times[(times >= 0) & (times <= clip.duration * (1 + 1e-6) + 1e-6)]  # key times may be float32
    return times if len(times) else np.zeros(1)


def retarget(source: Model, clip_name: str, target: Model, joint_map: JointMap | dict | None = None, *,
             name: str | None = None,
             fps: float | None = None, children: str = "fit", spread: bool = False, ground: bool = True,
             plant_feet: bool = True, check: bool = True, strict: bool = False) -> Clip:
    """Retarget ``source``'s clip ``clip_name`` onto ``target``'s skeleton (method: module doc).

    Parameters
    ----------
    joint_map : JointMap, dict or None
        None: :func:`~oslecs.jointmap.auto_map`. A dict ``{target joint: source joint or None}``
        lists every pair (joints it leaves out are unmapped).
    name : str, optional
        The new clip's name (default ``"<clip>@<target model>"``).
    fps : float, optional
        Sample rate; default: the source clip's own key times.
    children : "fit" or "average"
        How a joint with several mapped children gets its compensation.
    spread : bool
        Share rotations along unmapped target chains.
    ground : bool
        Put the result on the target's ground (see the module doc).
    plant_feet : bool
        Lock the target's feet while the source's are planted (two-bone IK, baked). Planting
        needs the ground: with ``ground=False`` nothing is planted.
    check, strict : bool
        Measure the result (:func:`oslecs.retarget_quality.quality`) and warn
        (:class:`RetargetWarning`), or raise ApiError with ``strict``, naming what is implausible.

    Returns a :class:`Clip` of the target skeleton; add it with :func:`with_clip`.
    """
    if not isinstance(source, Model) or not isinstance(target, Model):
        raise ApiError("retarget: source and target must be oslecs Models")
    clip = source.clip(clip_name) if clip_name in source.clips else None
    if clip is None:
        raise ApiError(f"retarget: model {source.name!r} has no clip {clip_name!r}; its clips: "
                       f"{', '.join(source.clips) or '(none)'}")
    if children not in ("fit", "average"):
        raise ApiError(f"children: expected 'fit' or 'average', got {children!r}")
    jm = prepare_map(source, clip_name, target, joint_map)
    if not (jm.source_of >= 0).any():
        raise ApiError(f"retarget: no joint of {target.name!r} is mapped to a joint of {source.name!r}")
    times = _key_times(clip, fps)
    job = _Job(source, clip_name, target, jm, times, children)
    job.rotations()
    if spread:
        _spread(job.tsk, job.src, job.local)
    job.root_motion(ground)
    if plant_feet:
        job.plant_feet()
    if ground:
        job.clamp_feet()
    label = name if name is not None else f"{clip_name}@{target.name}"
    result = job.clip(label, max(float(clip.duration), float(times[-1])))
    if check or strict:
        from .retarget_quality import problems, quality

        found = problems(quality(source, clip_name, target, result, jm), grounded=ground)
        if found:
            text = (f"retargeting {source.name}:{clip_name} onto {target.name} looks implausible: "
                    + "; ".join(found))
            if strict:
                raise ApiError(text)
            warnings.warn(text, RetargetWarning, stacklevel=2)
    return result


class _Job(FeetMixin):
    """The arrays of one retarget: source samples, target rotations and translations per frame."""

    def __init__(self, source, clip_name, target, jm, times, children):
        self.source, self.target, self.jm, self.times, self.children = source, target, jm, times, children
        self.ssk, self.tsk = source.skeleton, target.skeleton
        self.sp, self.tp = jm.source_profile, jm.target_profile
        self.src = jm.source_of
        self.ws = sample_world(source, clip_name, times)
        ref = reference_pose(source, jm)
        self.rs_ref = _rotations(ref)
        self.ps_ref = ref[:, :3, 3]
        rest = self.tsk.rest_world
        self.rt0 = _rotations(rest)
        self.pt0 = rest[:, :3, 3]
        self.a = axes_rotation(jm, self.ps_ref, self.pt0)
        self.up = body_frame(self.pt0, {r: tj for r, (tj, _) in jm.role_pairs().items()})[0] \
            if "hips" in jm.role_pairs() else self.tp.up
        self.rest_local = quat_to_matrix(self.tsk.rest_rotation.astype(np.float64))
        from .rig import mesh_nodes

        self.t_mesh, self.s_mesh = mesh_nodes(target), mesh_nodes(source)
        self.local = None
        self.trans = {}  # joint -> (F, 3) local translation track

    # -- rotations ----------------------------------------------------------------------------
    def rotations(self):
        tsk, src, a = self.tsk, self.src, self.a
        nt, nf = tsk.num_joints, len(self.times)
        scale_t = max(float(np.ptp(self.pt0, axis=0).max()), 1e-9)
        scale_s = max(float(np.ptp(self.ps_ref, axis=0).max()), 1e-9)
        feet = {self.tp.roles.get(f"{s}_foot") for s in SIDES} - {None}
        foot_comp = self.foot_compensation()
        # An IK-target foot counts as the child of its lower leg: that is the bone it ends.
        virtual = {self.tp.roles[f"{sd}_lower_leg"]: (self.tp.roles[f"{sd}_foot"],) for sd in self.tp.ik_feet}
        comp = [np.eye(3)] * nt
        for j in range(nt):
            inherited = np.eye(3)
            q = tsk.parents[j]
            while q >= 0:
                if src[q] >= 0:
                    inherited = comp[q]
                    break
                q = tsk.parents[q]
            if src[j] < 0:
                comp[j] = inherited
                continue
            if j in feet and j in foot_comp:
                comp[j] = foot_comp[j]
                continue
            vt, vs = _directions(tsk, src, j, self.pt0, self.ps_ref, a, 1e-4 * scale_t, 1e-4 * scale_s,
                                 virtual.get(j, ()))
            if not vt:  # an end joint (hand, head, toe): its own bone, where both skeletons show it
                et, es = bone_end(tsk, self.pt0, j, self.t_mesh), bone_end(self.ssk, self.ps_ref, src[j], self.s_mesh)
                if et is not None and es is not None:
                    bt, bs = et - self.pt0[j], a @ (es - self.ps_ref[src[j]])
                    if np.linalg.norm(bt) > 1e-4 * scale_t and np.linalg.norm(bs) > 1e-4 * scale_s:
                        vt, vs = [bt], [bs]
            comp[j] = _fit(vt, vs, self.children) if vt else inherited
        rs = _rotations(self.ws)
        wt = np.empty((nf, nt, 3, 3))
        local = np.empty((nf, nt, 3, 3))
        hips = self.tp.roles.get("hips")
        for j in range(nt):
            p = tsk.parents[j]
            k = src[j]
            if k >= 0:
                d = a @ rs[:, k] @ self.rs_ref[k].T @ a.T
                if j == hips:
                    d = self.damp_roll(d)
                wt[:, j] = d @ comp[j] @ self.rt0[j]
                local[:, j] = wt[:, j] if p < 0 else np.swapaxes(wt[:, p], -1, -2) @ wt[:, j]
            else:
                local[:, j] = self.rest_local[j]
                wt[:, j] = self.rest_local[j] if p < 0 else wt[:, p] @ self.rest_local[j]
        self.wt, self.local = wt, local
        for side in self.tp.ik_feet:  # an unmapped IK-target foot turns with its lower leg
            f, lo = self.tp.roles[f"{side}_foot"], self.tp.roles[f"{side}_lower_leg"]
            if src[f] < 0 and src[lo] >= 0:
                wf = wt[:, lo] @ self.rt0[lo].T @ self.rt0[f]
                p = tsk.parents[f]
                local[:, f] = wf if p < 0 else np.swapaxes(wt[:, p], -1, -2) @ wf

    def damp_roll(self, d):
        """The hips' rotations ``d (F, 3, 3)`` with their sideways tilt scaled so that the hip
        joints rise and fall like the source's, in leg lengths: a pelvis relatively wider than
        the source's tilts less (a cartoon's hips half a leg wide would otherwise lift a foot
        off the ground at every step); a narrower one as the source's."""
        widths = []
        for prof, pos in ((self.tp, self.pt0), (self.sp, self.ps_ref)):
            lg = leg_length(pos, prof.roles)
            hl, hr = prof.roles.get("left_upper_leg"), prof.roles.get("right_upper_leg")
            if not lg or hl is None or hr is None:
                return d
            widths.append(np.linalg.norm(pos[hl] - pos[hr]) / lg)
        k = widths[1] / widths[0] if widths[0] > 0 else 1.0
        if k >= 1.0:
            return d
        up = self.up
        left = np.cross(up, self.tp.forward)
        lat = d @ left  # (F, 3): where the pelvis' lateral axis turns
        elev = np.arcsin(np.clip(lat @ up, -1.0, 1.0))
        axis = np.cross(lat, up)
        n = np.linalg.norm(axis, axis=1, keepdims=True)
        axis = np.where(n > 1e-9, axis / np.maximum(n, 1e-12), 0.0)
        angle = -(1.0 - k) * elev  # about lat x up: turns the lateral axis back towards level
        c, sn = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
        kx = np.zeros((len(d), 3, 3))
        kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
        kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = axis[:, 2], -axis[:, 1], axis[:, 0]
        q = np.eye(3) + sn * kx + (1 - c) * kx @ kx
        return q @ d

    # -- translations --------------------------------------------------------------------------
    def fk(self):
        """``(lin (F, J, 3, 3), pos (F, J, 3))`` of the target with the current tracks."""
        return _fk(self.tsk, self.local, self.trans)

    def ik_feet(self):
        """Translation tracks putting each IK-target foot at the end of its lower leg."""
        for side in self.tp.ik_feet:
            f, lo = self.tp.roles[f"{side}_foot"], self.tp.roles[f"{side}_lower_leg"]
            self.trans.pop(f, None)
            lin, pos = self.fk()
            rest = self.tsk.rest_world
            offset = np.linalg.solve(rest[lo], rest[f][:, 3])[:3]  # the foot's place in the shin's frame
            want = pos[:, lo] + np.einsum("fab,b->fa", lin[:, lo], offset)
            p = self.tsk.parents[f]
            if p < 0:
                self.trans[f] = want
            else:
                self.trans[f] = np.einsum("fab,fb->fa", np.linalg.inv(lin[:, p]), want - pos[:, p])

    def root_motion(self, ground):
        """The hips' track: the source's leg base (the middle of its hip joints), scaled by leg
        lengths, put on the target's ground (module doc, 6)."""
        tp, sp, src, a, up = self.tp, self.sp, self.src, self.a, self.up
        hips_t = tp.roles.get("hips")
        hips_s = int(src[hips_t]) if hips_t is not None and src[hips_t] >= 0 else None
        soles = self.sole_joints()
        self.ground = float((self.pt0[soles] @ up).min())
        self.scale = 1.0
        if hips_t is None or hips_s is None:
            self.ik_feet()
            return
        lt = leg_length(self.pt0, tp.roles)
        ls = leg_length(self.ps_ref, sp.roles)
        if lt and ls:
            s = lt / ls
        else:  # no legs: the ratio of hip heights above the lowest joint
            ht = float(self.pt0[hips_t] @ up - (self.pt0 @ up).min())
            hs = float((self.ps_ref[hips_s] @ a.T) @ up - (self.ps_ref @ a.T @ up).min())
            s = ht / hs if hs > 1e-9 and ht > 1e-9 else 1.0
        self.scale = s
        # The leg base carries the motion: a hips joint may sit higher above the hip joints in one
        # figure than in the other (CMU's hips are 12% of a leg above them, Mixamo's 6%).
        base_t = [tp.roles.get(f"{side}_upper_leg") for side in SIDES]
        if None in base_t or any(src[j] < 0 for j in base_t):
            base_t = [hips_t]
        base_s = [int(src[j]) for j in base_t]
        pb = self.ws[:, base_s][..., :3, 3].mean(axis=1) @ a.T
        height = pb @ up
        contacts = self.contacts() if ground else {}
        self.stride = self.stride_scale(pb, base_t, contacts, s)
        flat = self.stride * (pb - height[:, None] * up)
        if contacts:
            # The source's planted ankles, above its (levelled) floor, stand where the target's
            # stand at rest.
            from .footplant import floor_heights

            planted = np.concatenate([self.ws[c, sp.roles[f"{side}_foot"], :3, 3] @ a.T
                                      for side, c in self.heel_down().items()])
            self.floor = lambda at: floor_heights(planted, up, at, ls or 1.0)
            want = flat + (self.ground + self.rest_ankle() + s * (height - self.floor(pb)))[:, None] * up
        elif ground:
            feet_s = sp.feet() or list(range(self.ssk.num_joints))
            g_s = float((self.ws[:, feet_s][..., :3, 3] @ a.T @ up).min())
            want = flat + (self.ground + s * (height - g_s))[:, None] * up
        else:
            want = s * pb
        self.trans[hips_t] = self.tsk.rest_translation[hips_t].astype(np.float64)[None].repeat(len(self.times), 0)
        _, wp = self.fk()
        pos = want - (wp[:, base_t].mean(axis=1) - wp[:, hips_t])
        self.trans[hips_t] = _hips_local(self.tsk, self.local, self.trans, hips_t, pos)
        self.ik_feet()
        if ground and not contacts:  # nothing planted: the lowest point of the clip on the ground
            _, wp = self.fk()
            pos = pos + (self.ground - float((wp[:, soles] @ up).min())) * up
            self.trans[hips_t] = _hips_local(self.tsk, self.local, self.trans, hips_t, pos)
            self.ik_feet()

    def stride_scale(self, pb, base_t, contacts, s) -> float:
        """The scale of the horizontal root motion that keeps the target's planted feet still,
        posed as the source's: its legs, of other proportions, sweep a foot by another distance
        for the same angles (least squares over the source's contacts; the leg-length ratio
        ``s`` for motion in place, and within a factor 2 of it)."""
        if not contacts or len(self.times) < 3:
            return s
        up = self.up
        self.trans[self.tp.roles["hips"]] = np.zeros((len(self.times), 3))
        self.ik_feet()
        _, wp = self.fk()
        self.trans.clear()
        base = wp[:, base_t].mean(axis=1)
        def flat(v):
            return v - np.outer(v @ up, up)

        vb = flat(np.gradient(pb, self.times, axis=0))
        num = den = 0.0
        for side, c in contacts.items():
            f = self.tp.roles.get(f"{side}_foot")
            if f is None:
                continue
            vr = flat(np.gradient(wp[:, f] - base, self.times, axis=0))
            num -= float(np.einsum("fi,fi->", vb[c], vr[c]))
            den += float(np.einsum("fi,fi->", vb[c], vb[c]))
        if den <= 0:
            return s
        travel = np.sqrt(den / max(sum(int(c.sum()) for c in contacts.values()), 1))
        ls = leg_length(self.ps_ref, self.sp.roles) or 1.0
        if travel < 0.2 * ls:  # the root hardly moves while feet are planted: in place
            return s
        return float(np.clip(num / den, 0.5 * s, 2.0 * s))

    def world_rotation(self, j, frame):
        """``(3, 3)`` world rotation of target joint ``j`` at ``frame`` from the local rotations."""
        r = np.eye(3)
        while j >= 0:
            r = self.local[frame, j] @ r
            j = self.tsk.parents[j]
        return r

    # -- the clip ------------------------------------------------------------------------------
    def clip(self, label, duration):
        tracks = {}
        for j, t in self.trans.items():
            tracks[(j, TRANSLATION)] = (self.times, t, "LINEAR")
        for j in range(self.tsk.num_joints):
            if self.src[j] >= 0 or j in self.trans or not np.allclose(self.local[:, j], self.rest_local[j], atol=1e-7):
                q = _continuous(matrix_to_quat(self.local[:, j]))
                tracks[(j, ROTATION)] = (self.times, q, "LINEAR")
        if not tracks:
            raise ApiError("retarget: nothing to animate")
        return Clip.from_tracks(label, self.tsk.num_joints, tracks, duration=duration, frame_count=len(self.times))


def __getattr__(name):
    # quality() and format_quality() moved to oslecs.retarget_quality; kept importable from here.
    if name in ("quality", "format_quality", "problems"):
        from . import retarget_quality

        return getattr(retarget_quality, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
