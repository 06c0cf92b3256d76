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
   flat feet (each one's lower foot at rest; the source's feet while planted when its rest pose
   is no figure), so a source foot standing flat gives
   a target foot standing flat, whatever the feet look like (and a foot posed pointed in a
   running rest pose stands flat too). Joints without mapped descendants (hands, head, toes)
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
   lengths (thigh plus shin, pose-independent); the horizontal part (about the origin) by the
   stride of the target's own legs: the scale that keeps its feet still where the source's are
   planted, fitted over the contacts (legs of other proportions sweep a foot by another distance
   for the same angles), the leg ratio for motion in place. Heights: the source's floor is the plane through its planted ankles
   (levelled: mocap floors tilt a little, :func:`oslecs.footplant.floor_heights`), and heights
   above it are scaled onto the target's ground (its lowest foot joint at rest) so that planted
   ankles stand where the target's stand at rest; a clip with no planted frame is lifted or
   lowered so that its lowest foot point touches the ground.
   ``ground=False`` only scales.
7. **Planted feet** (``plant_feet=True``): contacts of the source's feet (ankle low and slow,
   :mod:`oslecs.footplant`) are locked on the target with the ``two_bone_ik`` post-effect
   (:mod:`oslecs.ik`; bend plane from the knee, no hyper-extension, soft near full reach),
   blended in and out over 0.1 s, at the target's rest ankle height on a flat ground (a source
   floor that drifts or steps is flattened). A clip made in place (hips that do not travel,
   planted feet that slide back as on a treadmill) is read relative to its moving ground
   (:func:`oslecs.footplant.ground_velocity`). First the hips move so that each planted foot is
   as far from its hip as the leg, posed as the source's, reaches (the target's own legs decide
   where its hips are while it stands, and its knees bend as the source's), then lower where a
   leg still could not reach its locked foot; both smoothly. A foot that is not planted but
   whose ankle would go more than :data:`SWING_SLACK` below a standing ankle's height is raised
   to it, by swinging the leg about the hip (the knee keeps its bend) where that can. The result
   is baked. Then any foot whose toe or
   heel would go below the ground turns about its ankle until it does not (a rigid foot copying
   a foot that bends at the toes).
8. **Checks** (``check=True``): :func:`oslecs.retarget_quality.quality` measures what a viewer
   sees; implausible results (a buried or folded body, a figure facing away, feet under the
   ground or sliding, knees that do not follow) raise a :class:`RetargetWarning` naming the
   joints, or an :class:`~oslecs.ApiError` with ``strict=True``.

The result is built with :meth:`Clip.from_tracks` (LINEAR rotation tracks for every mapped
joint, translation tracks for the hips and any IK-target foot), so it blends, masks and takes
effects like any clip.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from .errors import ApiError
from .jointmap import JointMap, auto_map
from .model import ROTATION, TRANSLATION, Clip, Model, SkinnedMesh
from .profile import SIDES, body_frame
from .transforms import matrix_to_quat, quat_to_matrix


#: A swinging foot's ankle may dip this far (leg lengths) below a standing ankle's height before
#: it is raised (raising it bends the knee away from the source's).
SWING_SLACK = 0.03


#: The most a foot turns about its ankle to keep its toe or heel above the ground (degrees): a
#: long foot pointed as steeply as a source's on tiptoe needs much of this; one that needs more
#: turns this far (its ankle is too low to be saved by turning it).
MAX_FOOT_TURN_DEG = 60.0


class RetargetWarning(UserWarning):
    """A retargeted clip looks implausible (see :func:`oslecs.retarget_quality.problems`)."""


def _posable(model: Model) -> Model:
    """``model`` with a one-vertex mesh: posing it skips skinning (joint matrices are the same)."""
    mesh = SkinnedMesh(positions=np.zeros((1, 3)), normals=np.array([[0.0, 1.0, 0.0]]),
                       influence_joints=np.zeros((1, 1)), influence_weights=np.ones((1, 1)),
                       palette_joints=np.zeros(1), palette_inverse_bind=np.eye(4)[None])
    return dataclasses.replace(model, mesh=mesh, metadata={})


def sample_world(model: Model, clip: str, times) -> np.ndarray:
    """``(F, J, 4, 4) float64`` world matrices of ``model`` playing ``clip`` at each time (seconds)."""
    from .world import World

    times = np.asarray(times, dtype=np.float64).reshape(-1)
    world = World(layers=1)
    posable = _posable(model)
    world.spawn(posable, len(times), clip=clip, time=times, speed=0.0, mode="once")
    return world.joint_world_matrices(posable).astype(np.float64)


def _rotations(m: np.ndarray) -> np.ndarray:
    """Nearest rotation matrices ``(..., 3, 3)`` of the linear parts of ``m`` ``(..., 4, 4)``."""
    u, _, vt = np.linalg.svd(m[..., :3, :3])
    r = u @ vt
    bad = np.linalg.det(r) < 0
    if np.any(bad):
        u[bad, :, 2] *= -1
        r = u @ vt
    return r


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix turning direction ``a`` onto ``b`` about ``a x b`` (3, 3)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k * ((1 - c) / (s * s))


def _axis_rotation(axis, angle) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` radians about the unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _fit(vt: list, vs: list, how: str) -> np.ndarray:
    """Rotation turning the target directions ``vt`` onto the source directions ``vs``."""
    ut = [v / np.linalg.norm(v) for v in vt]
    us = [v / np.linalg.norm(v) for v in vs]
    if len(ut) == 1 or how == "average":
        a, b = np.sum(ut, axis=0), np.sum(us, axis=0)
        if np.linalg.norm(a) < 1e-6 or np.linalg.norm(b) < 1e-6:
            return np.eye(3)
        return _between(a, b)
    h = sum(np.outer(b, a) for a, b in zip(ut, us))  # sum of us ut^T
    u, sv, vh = np.linalg.svd(h)
    if sv[1] < 1e-6:  # collinear directions: the single-direction rule
        return _between(np.sum(ut, axis=0), np.sum(us, axis=0))
    d = np.sign(np.linalg.det(u @ vh))
    return u @ np.diag([1.0, 1.0, d]) @ vh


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
    times = times[(times >= 0) & (times <= clip.duration + 1e-9)]
    return times if len(times) else np.zeros(1)


def _continuous(q: np.ndarray) -> np.ndarray:
    dots = np.einsum("fi,fi->f", q[1:], q[:-1])
    sign = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * sign[:, None]


def _prepare_map(source: Model, clip_name: str, target: Model, joint_map) -> JointMap:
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


def axes_rotation(jm: JointMap, source_positions, target_positions) -> np.ndarray:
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


def leg_length(positions, roles) -> float | None:
    """Mean over sides of thigh + shin length (upper leg to lower leg to foot), or None."""
    lengths = []
    for side in SIDES:
        names = [f"{side}_{r}" for r in ("upper_leg", "lower_leg", "foot")]
        if all(n in roles for n in names):
            p = [positions[roles[n]] for n in names]
            lengths.append(np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[1]))
    return float(np.mean(lengths)) if lengths else None


def bone_end(skeleton, positions, joint, skip=None):
    """Where ``joint``'s bone ends: its farthest-reaching child's position, or None for a leaf.
    ``skip (J,) bool`` marks joints that are not bones (mesh nodes: their origin is anywhere)."""
    best, far = None, 0.0
    for c in skeleton.children(joint):
        if skip is not None and skip[c]:
            continue
        sub = np.concatenate([[c], skeleton.descendants(int(c))]).astype(int)
        if skip is not None:
            sub = sub[~skip[sub]]
        d = float(np.linalg.norm(positions[sub] - positions[joint], axis=1).max())
        if d > far:
            best, far = positions[c], d
    return best


def retarget(source: Model, clip_name: str, target: Model, joint_map=None, *, name: str | None = None,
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
        Lock the target's feet while the source's are planted (two-bone IK, baked).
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
    jm = _prepare_map(source, clip_name, target, joint_map)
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
    result = job.clip(label, spread, float(times[-1]) if fps is None else clip.duration)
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


class _Job:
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
        for r, h in zip(rs[keep], v[keep] / n[keep, None]):
            d = a @ r @ self.rs_ref[f_s].T @ a.T
            yaw = _axis_rotation(up, float(np.arctan2(np.cross(rest_heading, h) @ up, rest_heading @ h)))
            total += d.T @ yaw
        u, _, vt = np.linalg.svd(total)
        return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt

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
                       for (_, roles, contact), h in zip(legs, heights)]

        pos, locks = make_locks()
        if self.fit_stance(pos, [roles for _, roles, _ in legs], locks):
            pos, locks = make_locks()
        self.lower_hips(pos, [roles for _, roles, _ in legs], locks)
        model = _posable(self.target)
        clip = self.clip("_unplanted", False, float(self.times[-1]))
        model = dataclasses.replace(model, clips={clip.name: clip})
        world = World(layers=1)
        ids = world.spawn(model, len(self.times), clip=clip.name, time=self.times, speed=0.0, mode="once")
        _, pos = self.fk()
        floor = self.ground + self.rest_ankle()
        slack = SWING_SLACK * (leg_length(self.pt0, tp.roles) or 0.0)
        _, axes = self.headings()
        for (side, (u, lo, f), contact), (targets, weights) in zip(legs, locks):
            # A free (swinging) foot whose ankle would go clearly below a standing ankle's height
            # is raised to it; a planted one goes to its lock; in between, a blend of the two.
            free = pos[:, f].copy()
            low = free @ up < floor - slack
            if low.any():  # swing the whole leg up about the hip (the knee keeps its bend) ...
                turned, ok = _lift_about(free[low], pos[low, u], axes[low], up, floor)
                raised = free[low] + np.outer(floor - free[low] @ up, up)  # ... else lift the foot
                free[low] = np.where(ok[:, None], turned, raised)
            w = np.clip(weights, 0.0, 1.0)
            goal = free + w[:, None] * (targets - free)
            world.add_effect(ids, "two_bone_ik", joints=[u, lo, f], target=goal, weight=np.maximum(w, low),
                             bend=tp.forward)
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
        for (u, lo, f), (targets, weights) in zip(legs, locks):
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
        for (u, lo, f), (targets, weights) in zip(legs, locks):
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

    def world_rotation(self, j, frame):
        """``(3, 3)`` world rotation of target joint ``j`` at ``frame`` from the local rotations."""
        r = np.eye(3)
        while j >= 0:
            r = self.local[frame, j] @ r
            j = self.tsk.parents[j]
        return r

    # -- the clip ------------------------------------------------------------------------------
    def clip(self, label, spread, duration):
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


def _turn_to_height(v, height, axis, up, way=None):
    """Per row, the angle (radians; 0 where impossible) turning the offset ``v (N, 3)`` about
    ``axis`` (one, or one per row) until its component along ``up`` is ``height (N,)``: the first
    such angle turning the way ``way (N,)`` says (+1 or -1: a foot turns the way its toe rises,
    whatever its pose, so the turn never swaps sides from one frame to the next), by default the
    way the height first moves towards its goal."""
    axis = np.broadcast_to(axis, v.shape)
    w = v - np.einsum("ij,ij->i", v, axis)[:, None] * axis
    c, sn = w @ up, np.cross(axis, w) @ up  # its height turned by t: c cos t + sn sin t
    want = height / np.maximum(np.hypot(c, sn), 1e-12)
    ok = np.abs(want) <= 1.0
    phi = np.arctan2(sn, c)
    d = np.arccos(np.clip(want, -1.0, 1.0))
    if way is None:
        way = np.where((height > c) == (sn >= 0), 1.0, -1.0)
    two_pi = 2 * np.pi
    first = np.minimum((way * (phi + d)) % two_pi, (way * (phi - d)) % two_pi)
    return np.where(ok, way * first, 0.0)


def _lift_about(points, pivots, axis, up, floor):
    """``(turned (N, 3), ok (N,))``: ``points`` turned about ``axis`` through ``pivots`` up to the
    height ``floor``, where that is possible."""
    v = points - pivots
    axes = np.broadcast_to(axis, v.shape)
    turn = _turn_to_height(v, floor - pivots @ up, axes, up)
    out = np.array([pivots[i] + _axis_rotation(axes[i], t) @ v[i] for i, t in enumerate(turn)]).reshape(v.shape)
    return out, turn != 0.0


class _Feet:
    """A stand-in profile with one foot, for :func:`sole_joints`."""

    def __init__(self, foot):
        self._foot = foot

    def feet(self):
        return [self._foot]


def sole_joints(skeleton, profile, skip=None) -> list:
    """Foot and toe joints of ``profile`` and every joint below them, but ``skip`` (mesh nodes)."""
    out = set()
    for j in profile.feet():
        out.add(j)
        out.update(int(d) for d in skeleton.descendants(j))
    return sorted(j for j in out if skip is None or not skip[j])


def _directions(tsk, src, j, pt0, ps, a, eps_t, eps_s, virtual=()):
    """Target and source bone directions from joint ``j`` to its nearest mapped descendants (and
    to the ``virtual`` children: joints that end its bone without hanging from it)."""
    vt, vs = [], []
    k = src[j]
    frontier = [int(c) for c in tsk.children(j)] + [int(c) for c in virtual]
    while frontier:
        d = frontier.pop()
        if src[d] < 0:
            frontier.extend(int(c) for c in tsk.children(d))
            continue
        t_vec = pt0[d] - pt0[j]
        s_vec = a @ (ps[src[d]] - ps[k])
        if np.linalg.norm(t_vec) < eps_t or np.linalg.norm(s_vec) < eps_s:
            frontier.extend(int(c) for c in tsk.children(d))  # zero-length bone: look further down
            continue
        vt.append(t_vec)
        vs.append(s_vec)
    return vt, vs


def _spread(tsk, src, local):
    """Share the rotation of a mapped joint with the unmapped joints of the chain above it.

    For a mapped joint ``B`` whose ancestors up to the nearest mapped joint ``P`` are unmapped
    single-child joints ``u_1..u_n``, the chain's rotation relative to ``P``,
    ``T = L_1 ... L_n local_B``, is kept; its change from rest ``D = T T0^-1`` is cut into
    ``n + 1`` equal parts ``d`` (same axis, angle / (n + 1)) and joint ``u_i`` turns by ``d^i``
    (so ``B`` ends where the unspread chain put its rotation, and the bend is even).
    """
    for b in range(tsk.num_joints):
        if src[b] < 0:
            continue
        chain = []
        p = tsk.parents[b]
        while p >= 0 and src[p] < 0 and len(tsk.children(p)) == 1:
            chain.append(p)
            p = tsk.parents[p]
        if not chain or p < 0 or src[p] < 0:
            continue
        joints = chain[::-1] + [b]
        rest = [quat_to_matrix(tsk.rest_rotation[j].astype(np.float64)) for j in joints]
        total = local[:, joints[0]].copy()
        for j in joints[1:]:
            total = total @ local[:, j]
        rest_total = np.eye(3)
        for r in rest:
            rest_total = rest_total @ r
        q = matrix_to_quat(total @ rest_total.T)
        angle = 2 * np.arccos(np.clip(q[:, 3], -1, 1))
        axis = q[:, :3] / np.maximum(np.linalg.norm(q[:, :3], axis=1, keepdims=True), 1e-12)
        n = len(joints)
        prev = np.broadcast_to(np.eye(3), total.shape)
        prefix = np.eye(3)
        for i, j in enumerate(joints[:-1]):
            prefix = prefix @ rest[i]
            f = (i + 1) / n
            part = np.concatenate([axis * np.sin(angle * f / 2)[:, None], np.cos(angle * f / 2)[:, None]], axis=1)
            g = quat_to_matrix(part) @ prefix
            local[:, j] = np.swapaxes(prev, -1, -2) @ g
            prev = g
        local[:, b] = np.swapaxes(prev, -1, -2) @ total


def _fk(tsk, local, trans):
    """``(lin (F, J, 3, 3), pos (F, J, 3))``: world linear parts and origins of a posed target
    (rest translations, except the tracks in ``trans`` (joint -> (F, 3)), rest scales)."""
    nf = local.shape[0]
    t = np.broadcast_to(tsk.rest_translation.astype(np.float64), (nf,) + tsk.rest_translation.shape).copy()
    for j, v in trans.items():
        t[:, j] = v
    s = tsk.rest_scale.astype(np.float64)
    lin = np.empty((nf, tsk.num_joints, 3, 3))
    pos = np.empty((nf, tsk.num_joints, 3))
    for j, p in enumerate(tsk.parents):
        m = local[:, j] * s[j][None, None, :]
        if p < 0:
            lin[:, j], pos[:, j] = m, t[:, j]
        else:
            lin[:, j] = lin[:, p] @ m
            pos[:, j] = pos[:, p] + np.einsum("fab,fb->fa", lin[:, p], t[:, j])
    return lin, pos


def _hips_local(tsk, local, trans, hips, world_pos):
    """The hips' local translation that puts them at ``world_pos (F, 3)``."""
    p = tsk.parents[hips]
    if p < 0:
        return np.asarray(world_pos, np.float64)
    lin, pos = _fk(tsk, local, {j: v for j, v in trans.items() if j != hips})
    return np.einsum("fab,fb->fa", np.linalg.inv(lin[:, p]), world_pos - pos[:, p])


def with_clip(model: Model, clip: Clip) -> Model:
    """``model`` with ``clip`` added (replacing a clip of the same name)."""
    if not isinstance(model, Model) or not isinstance(clip, Clip):
        raise ApiError("with_clip: expected an oslecs Model and a Clip")
    if clip.num_joints != model.skeleton.num_joints:
        raise ApiError(f"with_clip: clip {clip.name!r} has {clip.num_joints} joints, model {model.name!r} "
                       f"{model.skeleton.num_joints}")
    clips = dict(model.clips)
    clips[clip.name] = clip
    return dataclasses.replace(model, clips=clips)


def __getattr__(name):
    # quality() and format_quality() moved to oslecs.retarget_quality; kept importable from here.
    if name in ("quality", "format_quality", "problems"):
        from . import retarget_quality

        return getattr(retarget_quality, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
