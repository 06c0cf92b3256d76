"""How good a retarget looks: posture, facing, feet and limbs of the result against the source.

:func:`quality` measures what a viewer sees, from joint positions over the clip (and the
skinned mesh on a few frames); :func:`problems` turns the measures into sentences naming the
joints, for the warnings of :func:`oslecs.retarget.retarget`, the command line and the scene
runner. Lengths are in leg lengths (thigh plus shin) of each figure, so a source in centimetres
and a target in metres compare.
"""

from __future__ import annotations

import numpy as np

from .body import SIDES
from .footplant import contact_runs, foot_contacts, ground_velocity
from .jointmap import JointMap, axes_rotation, prepare_map, reference_pose
from .model import Clip, Model, with_clip
from .retarget_math import _rotations, leg_length, sole_joints
from .rig import mesh_nodes
from .table import sample_world

#: Limits beyond which :func:`problems` reports (leg lengths, degrees, ratios).
LIMITS = {
    "head_above_hips": 1.0 / 3.0,   # the source's head this high above its hips: an upright frame
    "fold": 0.5,                    # the target's head drops this share of its standing height more than the source's
    "torso_deg": 35.0,              # mean angle between the torsos (hips to head)
    "facing_deg": 45.0,             # mean angle between the facings
    "stance_height": 0.1,           # the lower foot this far from the ground in stance frames (leg lengths)
    "sink": 0.1,                    # any foot this far below the ground
    "slide": 0.05,                  # a planted foot moving this far during a contact
    "mesh_low": 0.6, "mesh_high": 1.25,  # skinned height over rest height
    "flexion_r": 0.8,               # correlation of knee / elbow bend with the source's
    "limb_deg": 25.0,               # mean angle between a limb bone and the source's
}
_MESH_FRAMES = 24  # frames skinned to measure the mesh's height


def _angle(u, v):
    cos = np.einsum("fi,fi->f", u, v) / np.maximum(np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _bend(p, a, b, c):
    """Flexion at ``b`` in degrees (0: straight) of the chain a-b-c over frames."""
    return _angle(p[:, b] - p[:, a], p[:, c] - p[:, b])


def _facing(p, roles, up):
    """Per-frame forward ``(F, 3)`` from the hip (else shoulder) joints and up, or None."""
    for r in ("upper_leg", "upper_arm", "clavicle"):
        a, b = roles.get(f"left_{r}"), roles.get(f"right_{r}")
        if a is not None and b is not None:
            lat = p[:, a] - p[:, b]
            lat = lat - np.outer(lat @ up, up)
            return np.cross(lat, up)
    return None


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


def quality(source: Model, clip_name: str, target: Model, retargeted: Clip, joint_map: JointMap | None = None) -> dict:
    """Measure a retarget over the retargeted clip's key times (see the keys below).

    Returns a dict; lengths in leg lengths of the figure measured, angles in degrees:

    - ``posture``: ``head_above_hips`` {``min`` (over the source's upright frames),
      ``source_min``, ``rest``} (height of the head above the hips along up), ``fold`` (the
      most the target's head drops towards its hips beyond the source's, each as a share of its
      standing height), ``torso_deg`` {``mean``, ``max``} (hips-to-head direction against the
      source's), ``walk_frames`` (frames where the source's head is a third of a leg above its
      hips);
    - ``facing_deg`` {``mean``, ``max``}: the target's facing (from its hips) against the
      source's; ``travel_deg``: the target's mean facing against the source's direction of
      travel (None when the source travels less than a leg);
    - ``feet``: ``stance_frames``, ``stance_height`` {``mean``, ``max``} (the lower foot's
      distance from the ground in frames where a source foot is planted), ``sink`` (the lowest
      any foot joint goes below the ground), ``slide`` {side: the most a foot moves horizontally
      during one of the source's contacts; for a clip made in place, relative to the ground
      moving as the planted feet do};
    - ``flexion``: per ``left_knee`` ... ``right_elbow`` ``{"r": correlation with the source,
      "source_range": degrees}``;
    - ``limb_direction_deg`` {``mean``, ``max``, ``worst``}: upper arm, forearm, thigh and shin
      directions against the source's; ``mesh_height`` {``min``, ``max``, ``standing_min``,
      ``standing_max``, ``standing_frames``}: the skinned mesh's height over its rest height, on
      up to 24 frames, also over those where the source stands;
    - ``effectors``, ``mean_error``, ``max_error``, ``motion_mean_error``, ``motion_max_error``:
      hands and feet relative to the hips, in leg lengths (with and without the mean offset);
    - ``max_step_deg`` / ``source_max_step_deg``: largest frame-to-frame change of a mapped
      joint's local rotation (a flip shows as a jump); ``frames``, ``leg_length``, ``scale``,
      ``names`` (the role joints' names, for messages); ``upright`` {``source``, ``target``}:
      whether each figure stands (:attr:`oslecs.profile.Profile.upright`; None: cannot tell).
    """
    jm = joint_map if joint_map is not None else prepare_map(source, clip_name, target, None)
    tsk, ssk = target.skeleton, source.skeleton
    pairs = jm.role_pairs()
    troles = {r: tj for r, (tj, _) in pairs.items()}
    sroles = {r: sj for r, (_, sj) in pairs.items()}
    times = np.unique(np.asarray(retargeted.times, np.float64))
    times = times[(times >= 0) & (times <= retargeted.duration * (1 + 1e-6) + 1e-6)]  # key times are float32
    if not len(times):
        times = np.zeros(1)
    ws = sample_world(source, clip_name, times)
    wt = sample_world(with_clip(target, retargeted), retargeted.name, times)
    ref = reference_pose(source, jm)
    pt0 = tsk.rest_world[:, :3, 3]
    a = axes_rotation(jm, ref[:, :3, 3], pt0)
    ps = ws[:, :, :3, 3] @ a.T
    pt = wt[:, :, :3, 3]
    tprof = jm.target_profile
    up = tprof.up
    lt = leg_length(pt0, troles) or leg_length(pt0, tprof.roles)
    ls = leg_length(ref[:, :3, 3], sroles) or leg_length(ref[:, :3, 3], jm.source_profile.roles)
    out = {"frames": len(times), "leg_length": lt, "scale": (lt / ls) if lt and ls else None,
           "names": {r: tsk.names[j] for r, j in troles.items()},
           "upright": {"source": jm.source_profile.upright, "target": tprof.upright}}
    if not lt or not ls:
        return out
    # Posture.
    if "hips" in pairs and "head" in pairs:
        ht, hs = troles["hips"], sroles["hips"]
        hd_t, hd_s = troles["head"], sroles["head"]
        above_t = (pt[:, hd_t] - pt[:, ht]) @ up / lt
        above_s = (ps[:, hd_s] - ps[:, hs]) @ up / ls
        ref_s = ref[:, :3, 3] @ a.T
        rest_t = float((pt0[hd_t] - pt0[ht]) @ up / lt)
        rest_s = float((ref_s[hd_s] - ref_s[hs]) @ up / ls)
        walk = above_s > LIMITS["head_above_hips"]
        torso = _angle(pt[:, hd_t] - pt[:, ht], ps[:, hd_s] - ps[:, hs])
        # How much more the target's head drops towards its hips than the source's, each
        # relative to its own standing pose (a rig whose head joint sits low is not folded).
        fold = (above_s / rest_s - above_t / rest_t) if rest_t > 0 and rest_s > 0 else np.zeros(len(times))
        out["posture"] = {"head_above_hips": {"min": float(above_t[walk].min()) if walk.any() else None,
                                              "source_min": float(above_s.min()), "rest": rest_t},
                          "fold": float(fold.max()),
                          "torso_deg": {"mean": float(torso.mean()), "max": float(torso.max())},
                          "walk_frames": int(walk.sum())}
    ft, fs = _facing(pt, troles, up), _facing(ps, sroles, up)
    if ft is not None and fs is not None:
        ang = _angle(ft, fs)
        out["facing_deg"] = {"mean": float(ang.mean()), "max": float(ang.max())}
        if "hips" in sroles:
            travel = ps[-1, sroles["hips"]] - ps[0, sroles["hips"]]
            travel = travel - up * (travel @ up)
            mean_f = ft.mean(axis=0)
            out["travel_deg"] = float(_angle(mean_f[None], travel[None])[0]) if np.linalg.norm(travel) > ls else None
    # Feet.
    soles = sole_joints(tsk, tprof, mesh_nodes(target))
    ground = min(float(pt0[j] @ up) for j in soles) if soles else None
    if ground is not None:
        low = (pt[:, soles] @ up).min(axis=1) - ground
        stance = np.zeros(len(times), bool)
        slide = {}
        sides = [s for s in SIDES if f"{s}_foot" in sroles]
        vg = ground_velocity([ps[:, sroles[f"{s}_foot"]] for s in sides], up, ls, times)
        contacts = {s: foot_contacts(ps[:, sroles[f"{s}_foot"]], up, ls, times, ground=vg,
                                     toe=ps[:, sroles[f"{s}_toe"]] if f"{s}_toe" in sroles else None)
                    for s in sides}
        flat = {s: pt[:, troles[f"{s}_foot"]] - np.outer(pt[:, troles[f"{s}_foot"]] @ up, up) for s in sides}
        if np.any(vg):  # made in place: slides are measured against the target's moving ground
            vel = [np.gradient(flat[s], times, axis=0)[contacts[s]] for s in sides]
            vt = np.median(np.concatenate(vel), axis=0) if vel else np.zeros(3)
            flat = {s: f - np.outer(times - times[0], vt) for s, f in flat.items()}
        for side in sides:
            c = contacts[side]
            stance |= c
            moves = [float(np.ptp(flat[side][a_:b_], axis=0).max()) / lt for a_, b_ in contact_runs(c)]
            slide[side] = max(moves) if moves else 0.0
        feet = {"stance_frames": int(stance.sum()), "sink": float(max(0.0, -low.min()) / lt), "slide": slide}
        if stance.any():
            feet["stance_height"] = {"mean": float(np.abs(low[stance]).mean() / lt),
                                     "max": float(np.abs(low[stance]).max() / lt)}
        out["feet"] = feet
    # Knees and elbows.
    flex = {}
    for side in SIDES:
        for name, (r1, r2, r3) in (("knee", ("upper_leg", "lower_leg", "foot")),
                                   ("elbow", ("upper_arm", "forearm", "hand"))):
            rs = [f"{side}_{r}" for r in (r1, r2, r3)]
            if all(r in troles for r in rs):
                bt = _bend(pt, *(troles[r] for r in rs))
                bs = _bend(ps, *(sroles[r] for r in rs))
                r = float(np.corrcoef(bt, bs)[0, 1]) if np.std(bt) > 1e-6 and np.std(bs) > 1e-6 else None
                flex[f"{side}_{name}"] = {"r": r, "source_range": float(np.ptp(bs)), "joint": tsk.names[troles[rs[1]]]}
    out["flexion"] = flex
    # Limb directions.
    bones = []
    for side in SIDES:
        for r1, r2 in (("upper_arm", "forearm"), ("forearm", "hand"), ("upper_leg", "lower_leg"),
                       ("lower_leg", "foot")):
            a_, b_ = f"{side}_{r1}", f"{side}_{r2}"
            if a_ in troles and b_ in troles:
                ang = _angle(pt[:, troles[b_]] - pt[:, troles[a_]], ps[:, sroles[b_]] - ps[:, sroles[a_]])
                bones.append((float(ang.mean()), float(ang.max()), a_))
    if bones:
        worst = max(bones)
        out["limb_direction_deg"] = {"mean": float(np.mean([b[0] for b in bones])),
                                     "max": float(max(b[1] for b in bones)), "worst": worst[2],
                                     "worst_mean": worst[0]}
    # Hands and feet relative to the hips (the older effector measure).
    if "hips" in pairs:
        errs = []
        out["effectors"] = {}
        for role in ("left_hand", "right_hand", "left_foot", "right_foot"):
            if role not in troles:
                continue
            rs_ = (ps[:, sroles[role]] - ps[:, sroles["hips"]]) / ls
            rt_ = (pt[:, troles[role]] - pt[:, troles["hips"]]) / lt
            e = np.linalg.norm(rs_ - rt_, axis=1)
            m = np.linalg.norm((rs_ - rs_.mean(axis=0)) - (rt_ - rt_.mean(axis=0)), axis=1)
            out["effectors"][role] = {"mean": float(e.mean()), "max": float(e.max()),
                                      "motion_mean": float(m.mean()), "motion_max": float(m.max())}
            errs.append((e, m))
        if errs:
            allerr = np.concatenate([e for e, _ in errs])
            motion = np.concatenate([m for _, m in errs])
            out["mean_error"], out["max_error"] = float(allerr.mean()), float(allerr.max())
            out["motion_mean_error"], out["motion_max_error"] = float(motion.mean()), float(motion.max())
    out["mesh_height"] = _mesh_height(target, retargeted, times, up, ps, ref[:, :3, 3] @ a.T)
    mapped_t = np.flatnonzero(jm.source_of >= 0)
    out["max_step_deg"] = _max_step_deg(_local_rotations(tsk, wt), mapped_t)
    out["source_max_step_deg"] = _max_step_deg(_local_rotations(ssk, ws), np.unique(jm.source_of[mapped_t]))
    return out


def _mesh_height(target, clip, times, up, source, source_ref):
    """``{"min", "max", "standing_min", "standing_max", "standing_frames"}``: skinned height along
    ``up`` over the rest mesh's, on a few frames, and over those where the source stands (its
    skeleton at least 85% as tall as in its reference pose: a source that crouches or lies down
    makes the target shorter too)."""
    from .evaluate import evaluate
    from .world import World

    if target.mesh.num_vertices < 3:
        return None
    rest = np.concatenate(evaluate(target).vertices) @ up
    rest_h = float(np.ptp(rest))
    if rest_h <= 0:
        return None
    pick = np.unique(np.linspace(0, len(times) - 1, min(_MESH_FRAMES, len(times))).round().astype(int))
    world = World(layers=1)
    model = with_clip(target, clip)
    world.spawn(model, len(pick), clip=clip.name, time=times[pick], speed=0.0, mode="once")
    h = np.ptp(world.vertices(model) @ up, axis=1) / rest_h
    hs = np.ptp(source[pick] @ up, axis=1) / max(float(np.ptp(source_ref @ up)), 1e-12)
    standing = hs >= 0.85
    out = {"min": float(h.min()), "max": float(h.max()), "standing_frames": int(standing.sum())}
    if standing.any():
        out["standing_min"], out["standing_max"] = float(h[standing].min()), float(h[standing].max())
    return out


def problems(q: dict, grounded: bool = True) -> list:
    """What looks wrong in a :func:`quality` result, one sentence each, naming the joints
    (``grounded=False``: the clip was not put on the ground, its height is not judged)."""
    out = []
    names = q.get("names", {})

    def nm(role):
        return f"{role.replace('_', ' ')} ({names[role]})" if role in names else role.replace("_", " ")

    up = q.get("upright", {})
    if None not in (up.get("source"), up.get("target")) and up["source"] != up["target"]:  # a quadruped, a biped
        what = ("the clip stands it up like the source" if up.get("source")
                else "the clip puts it in the source's posture")
        out.append(f"the {'target' if up.get('source') else 'source'} is no standing figure (its spine is at right "
                   f"angles to its legs, as a quadruped's) but the {'source' if up.get('source') else 'target'} is: "
                   f"{what}")

    post = q.get("posture")
    if post:
        if post["fold"] > LIMITS["fold"]:
            out.append(f"the {nm('head')} drops towards the {nm('hips')} by {post['fold']:.0%} of its standing height "
                       f"more than the source's does (the body is folded or lying down)")
        if post["torso_deg"]["mean"] > LIMITS["torso_deg"]:
            out.append(f"the torso ({nm('hips')} to {nm('head')}) points {post['torso_deg']['mean']:.0f} degrees away "
                       f"from the source's on average")
    fac = q.get("facing_deg")
    if fac and fac["mean"] > LIMITS["facing_deg"]:
        pair = next((r for r in ("upper_leg", "upper_arm", "clavicle")  # the joints _facing read it from
                     if f"left_{r}" in names and f"right_{r}" in names), "upper_leg")
        out.append(f"the body (from {nm(f'left_{pair}')} and {nm(f'right_{pair}')}) faces {fac['mean']:.0f} "
                   f"degrees away from the source's facing")
    feet = q.get("feet") if grounded else None
    if feet:
        if feet["sink"] > LIMITS["sink"]:
            out.append(f"the feet ({nm('left_foot')}, {nm('right_foot')}) go {feet['sink']:.2f} leg lengths below "
                       f"the ground")
        sh = feet.get("stance_height")
        if sh and sh["mean"] > LIMITS["stance_height"]:
            out.append(f"while the source's feet are planted the lower foot is {sh['mean']:.2f} leg lengths off the "
                       f"ground on average")
        for side, s in feet["slide"].items():
            if s > LIMITS["slide"]:
                out.append(f"the {nm(f'{side}_foot')} slides {s:.2f} leg lengths while planted")
    mh = q.get("mesh_height")
    if mh and "standing_min" in mh and (mh["standing_min"] < LIMITS["mesh_low"]
                                        or mh["standing_max"] > LIMITS["mesh_high"]):
        out.append(f"while the source stands, the skinned mesh's height goes from {mh['standing_min']:.0%} to "
                   f"{mh['standing_max']:.0%} of its rest height (buried, folded or stretched)")
    for key, f in q.get("flexion", {}).items():
        if f["r"] is not None and f["source_range"] > 15.0 and f["r"] < LIMITS["flexion_r"]:
            out.append(f"the {key.replace('_', ' ')} ({f['joint']}) does not bend with the source's "
                       f"(correlation {f['r']:.2f})")
    limb = q.get("limb_direction_deg")
    if limb and limb["worst_mean"] > LIMITS["limb_deg"]:
        out.append(f"the {nm(limb['worst'])} points {limb['worst_mean']:.0f} degrees away from the source's on "
                   f"average")
    return out


def format_quality(q: dict, with_problems: bool = True) -> str:
    """A few lines for printing: posture, facing, feet, limbs, then any problems (unless
    ``with_problems`` is False: a caller that reports them itself)."""
    lines = []
    post = q.get("posture")
    if post:
        low = post["head_above_hips"]["min"]
        lines.append(f"  posture: torso within {post['torso_deg']['mean']:.1f} deg of the source's (max "
                     f"{post['torso_deg']['max']:.1f}); head above hips by at least "
                     + (f"{low:.2f}" if low is not None else "-") + " leg lengths in upright frames")
    fac = q.get("facing_deg")
    if fac:
        travel = q.get("travel_deg")
        lines.append(f"  facing: within {fac['mean']:.1f} deg of the source's (max {fac['max']:.1f})"
                     + (f"; {travel:.1f} deg from the direction of travel" if travel is not None else ""))
    feet = q.get("feet")
    if feet:
        sh = feet.get("stance_height")
        slide = ", ".join(f"{k} {v:.3f}" for k, v in feet["slide"].items())
        lines.append(f"  feet: {feet['stance_frames']} stance frames, lower foot "
                     + (f"{sh['mean']:.3f} (max {sh['max']:.3f})" if sh else "-")
                     + f" leg lengths from the ground; sink {feet['sink']:.3f}; slide while planted {slide or '-'}")
    flex = q.get("flexion")
    if flex:
        lines.append("  bending with the source: " + ", ".join(
            f"{k.replace('_', ' ')} r={v['r']:.3f}" if v["r"] is not None else f"{k.replace('_', ' ')} -"
            for k, v in flex.items()))
    limb = q.get("limb_direction_deg")
    if limb:
        lines.append(f"  limb directions within {limb['mean']:.1f} deg of the source's (max {limb['max']:.1f})")
    mh = q.get("mesh_height")
    if mh:
        lines.append(f"  skinned height {mh['min']:.0%}-{mh['max']:.0%} of rest")
    if "max_step_deg" in q:
        lines.append(f"  largest rotation step {q['max_step_deg']:.1f} deg (source {q['source_max_step_deg']:.1f}); "
                     f"{q['frames']} frames")
    if with_problems:
        lines += [f"  PROBLEM: {p}" for p in problems(q)] or ["  no problems found"]
    return "\n".join(lines)
