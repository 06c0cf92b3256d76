"""Retargeting: a clip of one skeleton turned into an ordinary clip of another, and its quality.

Method (world space; every vector and rotation below is in the target's axes):

1. The source is sampled at its own key times (or at ``fps``) through :class:`~oslecs.World`.
   Its *reference pose* is its rest pose, or the clip's first frame when the rest pose is not a
   standing figure (see :mod:`oslecs.jointmap`).
2. A fixed rotation ``A`` turns the source's figure axes (left, up, forward: found from the
   reference pose, so a Z-up MD5 or a BVH in any axes works) onto the target's.
3. For a mapped target joint ``j`` with source joint ``k``:
   ``W_t(t) = D_s(t) C_j R_t0``, where ``D_s(t) = R_s(t) R_s0^-1`` is the source joint's
   world rotation relative to its reference pose (conjugated by ``A``), ``R_t0`` the target
   joint's rest world rotation, and ``C_j`` the bind-pose compensation: the rotation about
   ``v_t x v_s`` by the angle between them that turns the target's rest bone direction ``v_t``
   onto the source's reference bone direction ``v_s``. A bone's direction points from the joint
   to its nearest mapped descendant (skipping zero-length bones). The result: every mapped
   bone of the target points where the source's bone points, whatever the rest poses (T-pose
   against A-pose), bone axes or up axes.
4. **Several mapped children** (hips: spine and two legs; chest: neck and arms): ``C_j`` is the
   rotation that best turns all the target's child directions onto the source's (least squares,
   ``children="fit"``, the default) or the rotation between their average directions
   (``children="average"``). **No mapped child** (hands, head, toes): ``C_j`` of the nearest
   mapped ancestor, so the joint keeps its rest relation to the bone above.
5. **Unmapped target joints** keep their rest local rotation and follow their parent.
   **Chains of different length** (3 source spine joints onto 1 or onto 5) are paired by
   :func:`oslecs.jointmap.auto_map` ends first, the rest spread evenly; with the world-space
   method a target joint gets the whole world rotation of its source joint, so a single target
   spine joint mapped to the lowest of 3 source joints carries that joint's rotation and the
   chest (mapped to the chest) carries the sum of all three; surplus target joints keep their
   rest pose, or with ``spread=True`` share the rotation between the mapped joints above and
   below them evenly (slerp fractions along the chain).
6. Local rotations are ``inverse(parent world) x world``. Only the hips get a translation track:
   the source hips' world position, scaled by ``s = target hip height / source hip height``
   (each above its lowest foot or toe joint in the reference pose), horizontal part about the
   origin, height above the ground: the source's ground is the lowest its feet reach in the
   clip, the target's its lowest foot joint at rest; then the whole clip is lifted or lowered
   so that the target's feet reach exactly its ground (``ground=False``: no grounding, the
   position is only scaled). Other joints keep the target's bone lengths.

The result is built with :meth:`Clip.from_tracks` (LINEAR rotation tracks for every mapped
joint, a translation track for the hips), so it blends, masks and takes effects like any clip.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .errors import ApiError
from .jointmap import JointMap, auto_map
from .model import ROTATION, TRANSLATION, Clip, Model
from .transforms import matrix_to_quat, quat_to_matrix


def sample_world(model: Model, clip: str, times) -> np.ndarray:
    """``(F, J, 4, 4) float64`` world matrices of ``model`` playing ``clip`` at each time (seconds)."""
    from .world import World

    times = np.asarray(times, dtype=np.float64).reshape(-1)
    world = World(layers=1)
    world.spawn(model, len(times), clip=clip, time=times, speed=0.0, mode="once")
    return world.joint_world_matrices(model).astype(np.float64)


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


def _frame(profile) -> np.ndarray:
    return np.stack([profile.left, profile.up, profile.forward], axis=1)


def _foot_joints(skeleton, profile) -> list:
    feet = profile.feet()
    out = set(feet)
    for j in feet:
        out.update(int(d) for d in skeleton.descendants(j))
    return sorted(out)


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
        # Explicit pairs only: the profiles still come from the topology (hips, feet, axes).
        base = auto_map(source, target, source_clip=clip_name)
        cleared = {t: None for t in base.pairs}
        cleared.update(joint_map)
        return base.with_overrides(cleared, source.skeleton, target.skeleton)
    raise ApiError(f"joint_map: expected a JointMap, a dict of target -> source joint names or None, "
                   f"got {type(joint_map).__name__}")


def retarget(source: Model, clip_name: str, target: Model, joint_map=None, *, name: str | None = None,
             fps: float | None = None, children: str = "fit", spread: bool = False,
             ground: bool = True) -> Clip:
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
        Share rotations along unmapped target chains between mapped joints.
    ground : bool
        Put the result on the target's ground (see the module doc).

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
    sp, tp = jm.source_profile, jm.target_profile
    if not (jm.source_of >= 0).any():
        raise ApiError(f"retarget: no joint of {target.name!r} is mapped to a joint of {source.name!r}")
    ssk, tsk = source.skeleton, target.skeleton
    times = _key_times(clip, fps)
    ws = sample_world(source, clip_name, times)
    ref = sample_world(source, sp.reference_clip, [0.0])[0] if sp.reference_clip else ssk.rest_world
    rs_ref = _rotations(ref)
    ps_ref = ref[:, :3, 3]
    a = _frame(tp) @ _frame(sp).T if sp.ok and tp.ok else np.eye(3)
    rs = _rotations(ws)  # (F, Js, 3, 3)
    rest = tsk.rest_world
    rt0 = _rotations(rest)
    pt0 = rest[:, :3, 3]
    rest_local = quat_to_matrix(tsk.rest_rotation.astype(np.float64))
    src = jm.source_of
    nt, nf = tsk.num_joints, len(times)
    scale_t = max(float(np.ptp(pt0, axis=0).max()), 1e-9)
    scale_s = max(float(np.ptp(ps_ref, axis=0).max()), 1e-9)

    # Bind-pose compensation per mapped target joint (parents first).
    comp = [np.eye(3)] * nt
    for j in range(nt):
        p = tsk.parents[j]
        inherited = np.eye(3)
        q = p
        while q >= 0:
            if src[q] >= 0:
                inherited = comp[q]
                break
            q = tsk.parents[q]
        if src[j] < 0:
            comp[j] = inherited
            continue
        vt, vs = _directions(tsk, src, j, pt0, ps_ref, a, 1e-4 * scale_t, 1e-4 * scale_s)
        comp[j] = _fit(vt, vs, children) if vt else inherited

    # World rotations, then local ones.
    wt = np.empty((nf, nt, 3, 3))
    local = np.empty((nf, nt, 3, 3))
    for j in range(nt):
        p = tsk.parents[j]
        k = src[j]
        if k >= 0:
            d = a @ rs[:, k] @ rs_ref[k].T @ a.T
            wt[:, j] = d @ comp[j] @ rt0[j]
            local[:, j] = wt[:, j] if p < 0 else np.swapaxes(wt[:, p], -1, -2) @ wt[:, j]
        else:
            local[:, j] = rest_local[j]
            wt[:, j] = rest_local[j] if p < 0 else wt[:, p] @ rest_local[j]
    if spread:
        _spread(tsk, src, local)

    # Root motion.
    hips_t = tp.roles.get("hips")
    hips_s = int(src[hips_t]) if hips_t is not None and src[hips_t] >= 0 else sp.roles.get("hips")
    tracks = {}
    trans = None
    if hips_t is not None and hips_s is not None:
        up = tp.up
        ph = ws[:, hips_s, :3, 3] @ a.T  # (F, 3) in target axes
        feet_s = _foot_joints(ssk, sp) or list(range(ssk.num_joints))
        feet_t = _foot_joints(tsk, tp) or list(range(nt))
        hs = float((ps_ref[hips_s] @ a.T) @ up - (ps_ref[feet_s] @ a.T @ up).min())
        ht = float(pt0[hips_t] @ up - (pt0[feet_t] @ up).min())
        s = ht / hs if hs > 1e-9 and ht > 1e-9 else 1.0
        if ground:
            g_s = float((ws[:, feet_s, :3, 3] @ a.T @ up).min())
            g_t = float((pt0[feet_t] @ up).min())
            height = ph @ up
            pos = s * (ph - height[:, None] * up) + (g_t + s * (height - g_s))[:, None] * up
        else:
            pos = s * ph
        trans = _hips_local(tsk, local, hips_t, pos)
        if ground:
            wp = _fk_positions(tsk, local, trans, hips_t)
            low = float((wp[:, feet_t] @ up).min())
            pos = pos + (g_t - low) * up
            trans = _hips_local(tsk, local, hips_t, pos)
        tracks[(hips_t, TRANSLATION)] = (times, trans, "LINEAR")
    for j in range(nt):
        if src[j] >= 0 or (spread and not np.allclose(local[:, j], rest_local[j], atol=1e-7)):
            q = _continuous(matrix_to_quat(local[:, j]))
            tracks[(j, ROTATION)] = (times, q, "LINEAR")
    if not tracks:
        raise ApiError("retarget: nothing to animate")
    label = name if name is not None else f"{clip_name}@{target.name}"
    return Clip.from_tracks(label, nt, tracks, duration=float(times[-1]) if fps is None else clip.duration,
                            frame_count=nf)


def _directions(tsk, src, j, pt0, ps, a, eps_t, eps_s):
    """Target and source bone directions from joint ``j`` to its nearest mapped descendants."""
    vt, vs = [], []
    k = src[j]
    frontier = [int(c) for c in tsk.children(j)]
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


def _fk_positions(tsk, local, trans, hips):
    """``(F, J, 3)`` joint world positions of a posed target (rest translations and scales)."""
    nf = local.shape[0]
    t = np.broadcast_to(tsk.rest_translation.astype(np.float64), (nf,) + tsk.rest_translation.shape).copy()
    if trans is not None:
        t[:, hips] = trans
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
    return pos


def _parent_world(tsk, local, joint):
    """``(F, 3, 3)`` linear part and ``(F, 3)`` origin of ``joint``'s parent (rest translations)."""
    nf = local.shape[0]
    lin = np.broadcast_to(np.eye(3), (nf, 3, 3)).copy()
    org = np.zeros((nf, 3))
    chain = []
    p = tsk.parents[joint]
    while p >= 0:
        chain.append(p)
        p = tsk.parents[p]
    for q in reversed(chain):
        org = org + np.einsum("fab,b->fa", lin, tsk.rest_translation[q].astype(np.float64))
        lin = lin @ (local[:, q] * tsk.rest_scale[q].astype(np.float64)[None, None, :])
    return lin, org


def _hips_local(tsk, local, hips, world_pos):
    lin, org = _parent_world(tsk, local, hips)
    return np.einsum("fab,fb->fa", np.linalg.inv(lin), world_pos - org)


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


# -- quality ----------------------------------------------------------------------------------------

def _local_rotations(sk, world):
    r = _rotations(world)
    out = np.empty_like(r)
    for j, p in enumerate(sk.parents):
        out[:, j] = r[:, j] if p < 0 else np.swapaxes(r[:, p], -1, -2) @ r[:, j]
    return out


def _max_step_deg(local, joints):
    if local.shape[0] < 2 or not len(joints):
        return 0.0
    rel = np.swapaxes(local[:-1, joints], -1, -2) @ local[1:, joints]
    cos = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    return float(np.degrees(np.arccos(cos)).max())


def _leg_length(profile):
    lengths = []
    for side in ("left", "right"):
        names = [f"{side}_{r}" for r in ("upper_leg", "lower_leg", "foot")]
        if all(n in profile.roles for n in names):
            p = [profile.positions[profile.roles[n]] for n in names]
            lengths.append(np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[1]))
    return float(np.mean(lengths)) if lengths else None


def quality(source: Model, clip_name: str, target: Model, retargeted: Clip, joint_map: JointMap | None = None) -> dict:
    """Measure a retarget: how well the target follows the source (see the keys below).

    Returns a dict:

    - ``effectors``: per end effector (``left_hand``, ``right_hand``, ``left_foot``,
      ``right_foot``) ``{"mean": ..., "max": ...}``: distance between the source's and the
      target's positions relative to the hips, each divided by its own leg length (so 0.1 is a
      tenth of a leg), over the retargeted clip's key times;
      ``motion_mean`` / ``motion_max`` compare the trajectories with their time averages
      removed (the motion, without the constant offset that different proportions give);
    - ``mean_error``, ``max_error``, ``motion_mean_error``, ``motion_max_error``: over all
      effectors;
    - ``min_foot_height``: lowest foot/toe joint height over the clip above the target's
      ground (its lowest foot joint at rest), in target units; ``sink``: how far below the
      ground that is, divided by the target's leg length (0 when above);
    - ``max_step_deg`` / ``source_max_step_deg``: the largest frame-to-frame change of any
      mapped joint's local rotation, target and source (a flip shows as a jump);
    - ``limb_direction_deg``: ``{"mean", "max"}`` angle between the source's and the target's
      upper arm, forearm, thigh and shin directions (joint to next joint) over the clip;
    - ``frames``, ``leg_length`` (target units), ``scale``.
    """
    jm = joint_map if joint_map is not None else _prepare_map(source, clip_name, target, None)
    sp, tp = jm.source_profile, jm.target_profile
    times = _key_times(retargeted, None)
    ws = sample_world(source, clip_name, times)
    wt = sample_world(with_clip(target, retargeted), retargeted.name, times)
    a = _frame(tp) @ _frame(sp).T if sp.ok and tp.ok else np.eye(3)
    ls, lt = _leg_length(sp), _leg_length(tp)
    out = {"effectors": {}, "frames": len(times), "leg_length": lt}
    hs, ht = sp.roles.get("hips"), tp.roles.get("hips")
    errs = []
    if ls and lt and hs is not None and ht is not None:
        for role in ("left_hand", "right_hand", "left_foot", "right_foot"):
            if role not in tp.roles or role not in sp.roles:
                continue
            rs_ = (ws[:, sp.roles[role], :3, 3] - ws[:, hs, :3, 3]) @ a.T / ls
            rt_ = (wt[:, tp.roles[role], :3, 3] - wt[:, ht, :3, 3]) / lt
            e = np.linalg.norm(rs_ - rt_, axis=1)
            m = np.linalg.norm((rs_ - rs_.mean(axis=0)) - (rt_ - rt_.mean(axis=0)), axis=1)
            out["effectors"][role] = {"mean": float(e.mean()), "max": float(e.max()),
                                      "motion_mean": float(m.mean()), "motion_max": float(m.max())}
            errs.append((e, m))
        out["scale"] = lt / ls
    if errs:
        allerr = np.concatenate([e for e, _ in errs])
        motion = np.concatenate([m for _, m in errs])
        out["mean_error"], out["max_error"] = float(allerr.mean()), float(allerr.max())
        out["motion_mean_error"], out["motion_max_error"] = float(motion.mean()), float(motion.max())
    bones = []
    for side in ("left", "right"):
        for a_, b_ in (("upper_arm", "forearm"), ("forearm", "hand"), ("upper_leg", "lower_leg"), ("lower_leg", "foot")):
            ra, rb = f"{side}_{a_}", f"{side}_{b_}"
            if all(r in tp.roles and r in sp.roles for r in (ra, rb)):
                vs_ = (ws[:, sp.roles[rb], :3, 3] - ws[:, sp.roles[ra], :3, 3]) @ a.T
                vt_ = wt[:, tp.roles[rb], :3, 3] - wt[:, tp.roles[ra], :3, 3]
                cos = np.einsum("fi,fi->f", vs_, vt_) / np.maximum(
                    np.linalg.norm(vs_, axis=1) * np.linalg.norm(vt_, axis=1), 1e-12)
                bones.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    if bones:
        bones = np.concatenate(bones)
        out["limb_direction_deg"] = {"mean": float(bones.mean()), "max": float(bones.max())}
    feet = _foot_joints(target.skeleton, tp)
    if feet:
        up = tp.up
        ground = float((target.skeleton.rest_world[feet, :3, 3] @ up).min())
        low = float((wt[:, feet, :3, 3] @ up).min()) - ground
        out["min_foot_height"] = low
        out["sink"] = max(0.0, -low) / lt if lt else None
    mapped_t = np.flatnonzero(jm.source_of >= 0)
    mapped_s = np.unique(jm.source_of[mapped_t])
    out["max_step_deg"] = _max_step_deg(_local_rotations(target.skeleton, wt), mapped_t)
    out["source_max_step_deg"] = _max_step_deg(_local_rotations(source.skeleton, ws), mapped_s)
    return out


def format_quality(q: dict) -> str:
    """One line per effector and a summary line, for printing."""
    lines = [f"  {role:<11s} mean {v['mean']:.3f}  max {v['max']:.3f}   motion mean {v['motion_mean']:.3f}  max "
             f"{v['motion_max']:.3f}  (leg lengths)" for role, v in q["effectors"].items()]
    parts = []
    if "mean_error" in q:
        parts.append(f"effector error mean {q['mean_error']:.3f} max {q['max_error']:.3f}")
    if "limb_direction_deg" in q:
        parts.append(f"limb directions within {q['limb_direction_deg']['mean']:.1f} deg (max "
                     f"{q['limb_direction_deg']['max']:.1f})")
    if "min_foot_height" in q:
        parts.append(f"lowest foot {q['min_foot_height']:+.4g} above ground")
    parts.append(f"largest rotation step {q['max_step_deg']:.1f} deg (source {q['source_max_step_deg']:.1f})")
    lines.append("  " + "; ".join(parts) + f"; {q['frames']} frames")
    return "\n".join(lines)
