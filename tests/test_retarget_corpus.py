"""Every shared BVH onto every shared rigged character: the joint map, role by role, and the motion
judged by measures written here from joint positions alone (not by oslecs.retarget_quality)."""

import functools
import warnings

import numpy as np
import pytest

import oslecs
from oslecs.jointmap import auto_map
from oslecs.retarget import retarget, sample_world, with_clip
from tests.shared import asset
from tests.test_profile import SHARED_ROLES, load_shared

BVH = [p for p in SHARED_ROLES if p.startswith("bvh/")]
TARGETS = [p for p in SHARED_ROLES if not p.startswith("bvh/")] + ["humanoid"]
HUMANOID_ROLES = dict(
    hips="Hips", chest="Spine2", head="Head",
    **{f"{side}_{role}": f"{s}{w}" for side, s in (("left", "Left"), ("right", "Right"))
       for role, w in (("clavicle", "Shoulder"), ("upper_arm", "Arm"), ("forearm", "ForeArm"), ("hand", "Hand"),
                       ("upper_leg", "UpLeg"), ("lower_leg", "Leg"), ("foot", "Foot"), ("toe", "ToeBase"))})
#: Clips of walking or running (upright in every frame, travelling where they face).
LOCOMOTION = {"bvh/cmu_motionbuilder/walk.bvh", "bvh/cmu_reallusion_cc/002_01.bvh", "bvh/cmu_reallusion_cc/002_03.bvh",
              "bvh/bandai_namco/dataset-1_walk_normal_001.bvh", "bvh/pymo/AV_8Walk_Meredith_HVHA_Rep1.bvh"}
#: Knees of legs this far from human proportions bend away from the source's where the planted
#: feet must be held while the pelvis turns: the Platformer's hip joints are two of its legs
#: apart, the Knight's 0.6 (a person's: 0.16-0.25). Both fall short of 0.95 on 005_02's pirouette.
KNEE_R = {"gltf/quaternius/PlatformerCharacter.glb": 0.85, "gltf/quaternius/KnightCharacter.glb": 0.9}
#: Pairs the library rightly calls implausible, and what it names. 005_02 pirouettes (the pelvis
#: turns 10 degrees a frame on both feet): hips two legs wide cannot turn so on planted feet
#: unless the knees bend away from the source's.
WARNS = {("bvh/cmu_reallusion_cc/005_02.bvh", "gltf/quaternius/PlatformerCharacter.glb"): "right knee (LowerLeg.R)"}
FPS = 30.0


def expected_roles(path):
    return HUMANOID_ROLES if path == "humanoid" else SHARED_ROLES[path]


@functools.lru_cache(maxsize=None)
def _model(path):
    return load_shared(path)


@functools.lru_cache(maxsize=None)
def _retarget(src, dst):
    source, target = _model(src), _model(dst)
    clip = next(iter(source.clips))
    jm = auto_map(source, target, source_clip=clip)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        result = retarget(source, clip, target, jm, fps=FPS)
    return source, clip, target, jm, result, [str(w.message) for w in seen]


@pytest.mark.parametrize("dst", TARGETS)
@pytest.mark.parametrize("src", BVH)
def test_every_role_maps_onto_the_same_role(src, dst):
    source, _, target, jm, _, _ = _retarget(src, dst)
    want_s, want_t = expected_roles(src), expected_roles(dst)
    pairs = jm.pairs
    for role, tname in want_t.items():
        if role in want_s:
            assert pairs[tname] == want_s[role], f"{role}: {tname} <- {pairs[tname]}, expected {want_s[role]}"


# -- the measures, from joint positions --------------------------------------------------------

def _positions(model, clip_name, times):
    return sample_world(model, clip_name, times)[:, :, :3, 3]


def _up(model, roles):
    """Up of a model from its rest pose: hips minus the mean of the feet, snapped to an axis."""
    p = model.skeleton.rest_world[:, :3, 3]
    if model.metadata.get("format") == "bvh" and not _standing(p, roles, model):
        return None
    v = p[model.skeleton.index(roles["hips"])] - np.mean([p[model.skeleton.index(roles[f"{s}_foot"])]
                                                          for s in ("left", "right")], axis=0)
    axes = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1.0]])
    return axes[np.argmax(axes @ v)]


def _standing(p, roles, model):
    sk = model.skeleton
    hips, head = p[sk.index(roles["hips"])], p[sk.index(roles["head"])]
    feet = np.mean([p[sk.index(roles[f"{s}_foot"])] for s in ("left", "right")], axis=0)
    a, b = head - hips, hips - feet
    return a @ b / (np.linalg.norm(a) * np.linalg.norm(b)) > 0.8


def _leg(p, roles, sk, side):
    j = [sk.index(roles[f"{side}_{r}"]) for r in ("upper_leg", "lower_leg", "foot")]
    return np.linalg.norm(p[..., j[1], :] - p[..., j[0], :], axis=-1) + np.linalg.norm(p[..., j[2], :] - p[..., j[1], :],
                                                                                      axis=-1)


def _bend(p, sk, roles, side, a, b, c):
    j = [sk.index(roles[f"{side}_{r}"]) for r in (a, b, c)]
    u, v = p[:, j[1]] - p[:, j[0]], p[:, j[2]] - p[:, j[1]]
    cos = np.einsum("fi,fi->f", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def _planted(p, toe, up, leg, times):
    """Frames where a foot is clearly planted: its ankle or its toe (``toe``: positions or None)
    within 3% of a leg of that joint's low level (its 5th percentile height), the ankle slower
    than 0.3 leg lengths per second (stricter than the library's detector on both counts)."""
    def low(q):
        h = q @ up
        return h < np.percentile(h, 5) + 0.03 * leg

    flat = p - np.outer(p @ up, up)
    slow = np.linalg.norm(np.gradient(flat, times, axis=0), axis=1) < 0.3 * leg
    return slow & (low(p) | (low(toe) if toe is not None else False))


def _runs(mask):
    m = np.concatenate([[False], mask, [False]]).astype(int)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


@pytest.mark.parametrize("dst", [t for t in TARGETS if t != "gltf/greenman/greenman.glb"])
@pytest.mark.parametrize("src", BVH)
def test_the_motion_is_plausible(src, dst):
    source, clip, target, _, result, warned = _retarget(src, dst)
    if (src, dst) in WARNS:  # the library says what is wrong, and only that
        assert len(warned) == 1 and WARNS[src, dst] in warned[0], warned
        return
    assert not warned, warned  # a retarget of these files must not call itself implausible
    rs, rt = expected_roles(src), expected_roles(dst)
    ss, ts = source.skeleton, target.skeleton
    times = np.unique(result.times).astype(np.float64)
    times = times[times <= result.duration + 1e-6]
    ps, pt = _positions(source, clip, times), _positions(with_clip(target, result), result.name, times)
    up_t = _up(target, rt)
    rest_t = ts.rest_world[:, :3, 3]
    leg_t = float(np.mean([_leg(rest_t, rt, ts, s) for s in ("left", "right")]))
    # knees and elbows bend with the source's
    for a, b, c in (("upper_leg", "lower_leg", "foot"), ("upper_arm", "forearm", "hand")):
        for side in ("left", "right"):
            if all(f"{side}_{r}" in rt and f"{side}_{r}" in rs for r in (a, b, c)):
                bs, bt = _bend(ps, ss, rs, side, a, b, c), _bend(pt, ts, rt, side, a, b, c)
                if np.ptp(bs) > 10:
                    r = np.corrcoef(bs, bt)[0, 1]
                    assert r >= (KNEE_R.get(dst, 0.95) if b == "lower_leg" else 0.95), (side, b, r)
    # feet: on the ground while planted, never far under it, not sliding
    soles = sorted({ts.index(rt[f"{s}_{r}"]) for s in ("left", "right") for r in ("foot", "toe")
                    if f"{s}_{r}" in rt})
    ground = (rest_t[soles] @ up_t).min()
    low = (pt[:, soles] @ up_t).min(axis=1) - ground
    assert low.min() > -0.10 * leg_t, f"a foot goes {-low.min() / leg_t:.3f} leg lengths under the ground"
    up_s = _up(source, rs)
    leg_s = np.mean(_leg(ps, rs, ss, "left"))
    if up_s is None:  # a rest pose that is no figure (Reallusion, Bandai Namco): the first frame's up
        v = ps[0, ss.index(rs["hips"])] - ps[0, ss.index(rs["left_foot"])]
        axes = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1.0]])
        up_s = axes[np.argmax(axes @ v)]
    stance = np.zeros(len(times), bool)
    for side in ("left", "right"):
        toe = ps[:, ss.index(rs[f"{side}_toe"])] if f"{side}_toe" in rs else None
        planted = _planted(ps[:, ss.index(rs[f"{side}_foot"])], toe, up_s, leg_s, times)
        stance |= planted
        foot = pt[:, ts.index(rt[f"{side}_foot"])]
        flat = foot - np.outer(foot @ up_t, up_t)
        for a, b in _runs(planted):
            if times[b - 1] - times[a] >= 0.1:  # its inner frames: the end ones straddle a lift
                slide = np.ptp(flat[a + 1:b - 1], axis=0).max() / leg_t
                assert slide <= 0.02, f"the {side} foot slides {slide:.3f} leg lengths over frames {a}-{b}"
    if stance.any():
        assert np.median(np.abs(low[stance])) <= 0.05 * leg_t, np.median(np.abs(low[stance])) / leg_t
    if src not in LOCOMOTION:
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


def test_the_corpus_needs_the_shared_files():
    asset("bvh/cmu_motionbuilder/walk.bvh")  # skips the module's intent when ../shared is absent
