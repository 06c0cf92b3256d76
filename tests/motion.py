"""Measures of a retargeted motion written from joint positions alone (not oslecs.retarget_quality),
and the check every retarget test applies with them: knees and elbows bend with the source's,
feet on the ground and still while the source's are planted, and for walks and runs an upright
figure facing where it goes with its skinned mesh as tall as standing."""

import numpy as np

import oslecs
from oslecs.retarget import sample_world, with_clip

AXES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1.0]])


def positions(model, clip_name, times):
    return sample_world(model, clip_name, times)[:, :, :3, 3]


def up_of(model, roles):
    """Up of a model from its rest pose: hips minus the mean of the feet, snapped to an axis."""
    p = model.skeleton.rest_world[:, :3, 3]
    if model.metadata.get("format") == "bvh" and not standing(p, roles, model):
        return None
    v = p[model.skeleton.index(roles["hips"])] - np.mean([p[model.skeleton.index(roles[f"{s}_foot"])]
                                                          for s in ("left", "right")], axis=0)
    return AXES[np.argmax(AXES @ v)]


def standing(p, roles, model):
    sk = model.skeleton
    hips, head = p[sk.index(roles["hips"])], p[sk.index(roles["head"])]
    feet = np.mean([p[sk.index(roles[f"{s}_foot"])] for s in ("left", "right")], axis=0)
    a, b = head - hips, hips - feet
    return a @ b / (np.linalg.norm(a) * np.linalg.norm(b)) > 0.8


def leg(p, roles, sk, side):
    j = [sk.index(roles[f"{side}_{r}"]) for r in ("upper_leg", "lower_leg", "foot")]
    thigh = np.linalg.norm(p[..., j[1], :] - p[..., j[0], :], axis=-1)
    return thigh + np.linalg.norm(p[..., j[2], :] - p[..., j[1], :], axis=-1)


def bend(p, sk, roles, side, a, b, c):
    j = [sk.index(roles[f"{side}_{r}"]) for r in (a, b, c)]
    u, v = p[:, j[1]] - p[:, j[0]], p[:, j[2]] - p[:, j[1]]
    cos = np.einsum("fi,fi->f", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def planted(p, toe, up, leg, times):
    """Frames where a foot is clearly planted: its ankle or its toe (``toe``: positions or None)
    within 3% of a leg of that joint's low level (its 5th percentile height), the ankle slower
    than 0.3 leg lengths per second (stricter than the library's detector on both counts)."""
    def low(q):
        h = q @ up
        return h < np.percentile(h, 5) + 0.03 * leg

    flat = p - np.outer(p @ up, up)
    slow = np.linalg.norm(np.gradient(flat, times, axis=0), axis=1) < 0.3 * leg
    return slow & (low(p) | (low(toe) if toe is not None else False))


def runs(mask):
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def world_steps(model, clip_name, times) -> np.ndarray:
    """``(F-1, J)`` degrees: how far each joint's world rotation turns from one frame to the next."""
    w = sample_world(model, clip_name, times)[:, :, :3, :3].astype(np.float64)
    w = w / np.linalg.norm(w, axis=-2, keepdims=True)  # without scale
    d = np.einsum("fjab,fjcb->fjac", w[1:], w[:-1])
    return np.degrees(np.arccos(np.clip((np.trace(d, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))


def check_motion(source, clip, target, result, rs, rt, *, locomotion: bool, knee_r: float = 0.95,
                 flip_deg: float = 45.0):
    """Assert that ``result`` (``target``'s retarget of ``source``'s ``clip``) is plausible;
    ``rs``, ``rt``: the joint name of each role in the source and the target. ``flip_deg``: how
    much faster than its source joint a role joint may turn in one frame (a flip shows as more)."""
    ss, ts = source.skeleton, target.skeleton
    times = np.unique(result.times).astype(np.float64)
    times = times[times <= result.duration + 1e-6]
    ps, pt = positions(source, clip, times), positions(with_clip(target, result), result.name, times)
    up_t = up_of(target, rt)
    rest_t = ts.rest_world[:, :3, 3]
    leg_t = float(np.mean([leg(rest_t, rt, ts, s) for s in ("left", "right")]))
    # knees and elbows bend with the source's
    for a, b, c in (("upper_leg", "lower_leg", "foot"), ("upper_arm", "forearm", "hand")):
        for side in ("left", "right"):
            if all(f"{side}_{r}" in rt and f"{side}_{r}" in rs for r in (a, b, c)):
                bs, bt = bend(ps, ss, rs, side, a, b, c), bend(pt, ts, rt, side, a, b, c)
                if np.ptp(bs) > 10:
                    r = np.corrcoef(bs, bt)[0, 1]
                    assert r >= (knee_r if b == "lower_leg" else 0.95), (side, b, r)
    # no flips: each role joint turns from frame to frame about as its source joint does
    step_t, step_s = world_steps(with_clip(target, result), result.name, times), world_steps(source, clip, times)
    for role in sorted(rt.keys() & rs.keys()):
        jt, js = ts.index(rt[role]), ss.index(rs[role])
        excess = float((step_t[:, jt] - step_s[:, js]).max()) if len(step_t) else 0.0
        assert excess <= flip_deg, f"{role} ({rt[role]}) turns {excess:.0f} degrees more than the source's in a frame"
    # feet: on the ground while planted, never far under it, not sliding
    soles = sorted({ts.index(rt[f"{s}_{r}"]) for s in ("left", "right") for r in ("foot", "toe")
                    if f"{s}_{r}" in rt})
    ground = (rest_t[soles] @ up_t).min()
    low = (pt[:, soles] @ up_t).min(axis=1) - ground
    assert low.min() > -0.10 * leg_t, f"a foot goes {-low.min() / leg_t:.3f} leg lengths under the ground"
    up_s = up_of(source, rs)
    leg_s = np.mean(leg(ps, rs, ss, "left"))
    if up_s is None:  # a rest pose that is no figure (Reallusion, Bandai Namco): the first frame's up
        v = ps[0, ss.index(rs["hips"])] - ps[0, ss.index(rs["left_foot"])]
        up_s = AXES[np.argmax(AXES @ v)]
    stance = np.zeros(len(times), bool)
    for side in ("left", "right"):
        toe = ps[:, ss.index(rs[f"{side}_toe"])] if f"{side}_toe" in rs else None
        contact = planted(ps[:, ss.index(rs[f"{side}_foot"])], toe, up_s, leg_s, times)
        stance |= contact
        foot = pt[:, ts.index(rt[f"{side}_foot"])]
        flat = foot - np.outer(foot @ up_t, up_t)
        for a, b in runs(contact):
            if times[b - 1] - times[a] >= 0.1:  # its inner frames: the end ones straddle a lift
                slide = np.ptp(flat[a + 1:b - 1], axis=0).max() / leg_t
                assert slide <= 0.02, f"the {side} foot slides {slide:.3f} leg lengths over frames {a}-{b}"
    if stance.any():
        assert np.median(np.abs(low[stance])) <= 0.05 * leg_t, np.median(np.abs(low[stance])) / leg_t
    if not locomotion:
        return
    # upright, facing where it goes, the mesh as tall as standing
    hips, head = ts.index(rt["hips"]), ts.index(rt["head"])
    above = (pt[:, head] - pt[:, hips]) @ up_t
    assert above.min() > leg_t / 3, f"the head comes within {above.min() / leg_t:.2f} leg lengths of the hips"
    # where it goes: the hips' move over a second around each frame (a path may curve)
    lat = pt[:, ts.index(rt["left_upper_leg"])] - pt[:, ts.index(rt["right_upper_leg"])]
    facing = np.cross(lat, up_t)
    k = int(np.searchsorted(times, times[0] + 0.5))
    travel = pt[2 * k:, hips] - pt[:-2 * k, hips]
    travel -= np.outer(travel @ up_t, up_t)
    facing = facing[k:k + len(travel)]
    going = np.linalg.norm(travel, axis=1) > 0.3 * leg_t
    if going.sum() > k:
        cos = np.einsum("fi,fi->f", facing, travel)[going] / (
            np.linalg.norm(facing[going], axis=1) * np.linalg.norm(travel[going], axis=1))
        off = np.degrees(np.arccos(np.median(np.clip(cos, -1, 1))))
        assert off < 30, f"faces {off:.0f} degrees from where it goes (median over its steps)"
    world = oslecs.World(layers=1)
    model = with_clip(target, result)
    pick = np.linspace(0, times[-1], 6)
    world.spawn(model, len(pick), clip=result.name, time=pick, speed=0.0, mode="once")
    rest_mesh = np.concatenate(oslecs.evaluate(target).vertices) @ up_t
    height = np.ptp(world.vertices(model) @ up_t, axis=1) / np.ptp(rest_mesh)
    assert height.min() >= 0.6 and height.max() <= 1.2, height
