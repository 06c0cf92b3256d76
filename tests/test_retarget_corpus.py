"""Every shared BVH onto every shared rigged character: the joint map, role by role, and the motion
judged by measures from joint positions alone (tests.motion, not oslecs.retarget_quality)."""

import functools
import warnings

import numpy as np
import pytest

from oslecs.jointmap import auto_map
from oslecs.retarget import retarget, sample_world, with_clip
from tests.motion import check_motion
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
#: The Platformer's wide hips fold a planted leg deeply where the other foot is far (a turn in
#: double support): its thigh then swings up to 95 degrees in a frame (131_01).
FLIP_DEG = {"gltf/quaternius/PlatformerCharacter.glb": 100.0}
#: Pairs the library rightly calls implausible, and what it names. 005_02 pirouettes (the pelvis
#: turns 10 degrees a frame on both feet): hips two legs wide cannot turn so on planted feet
#: unless the knees bend away from the source's.
WARNS = {("bvh/cmu_reallusion_cc/005_02.bvh", "gltf/quaternius/PlatformerCharacter.glb"): "right knee (LowerLeg.R)"}
FPS = 30.0


def expected_roles(path):
    return HUMANOID_ROLES if path == "humanoid" else SHARED_ROLES[path]


@functools.cache
def _model(path):
    return load_shared(path)


@functools.cache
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
    _, _, _, jm, _, _ = _retarget(src, dst)
    want_s, want_t = expected_roles(src), expected_roles(dst)
    pairs = jm.pairs
    for role, tname in want_t.items():
        if role in want_s:
            assert pairs[tname] == want_s[role], f"{role}: {tname} <- {pairs[tname]}, expected {want_s[role]}"


@pytest.mark.parametrize("dst", [t for t in TARGETS if t != "gltf/greenman/greenman.glb"])
@pytest.mark.parametrize("src", BVH)
def test_the_motion_is_plausible(src, dst):
    source, clip, target, _, result, warned = _retarget(src, dst)
    if (src, dst) in WARNS:  # the library says what is wrong, and only that
        assert len(warned) == 1 and WARNS[src, dst] in warned[0], warned
        return
    assert not warned, warned  # a retarget of these files must not call itself implausible
    check_motion(source, clip, target, result, expected_roles(src), expected_roles(dst), locomotion=src in LOCOMOTION,
                 knee_r=KNEE_R.get(dst, 0.95), flip_deg=FLIP_DEG.get(dst, 45.0))


@pytest.mark.parametrize("dst", ["gltf/mixamo/Michelle.glb", "gltf/mixamo/Soldier.glb"])
def test_fingers_of_the_same_name_follow_across_a_joint_the_target_lacks(dst):
    """Perception Neuron hands have a joint between the hand and each finger (``RightInHandIndex``)
    that Mixamo's lack: the fingers still pair by name, and curl as the source's (24 degrees at
    the middle knuckle; the Mixamo rest poses' are straight)."""
    source, clip, target, jm, result, _ = _retarget("bvh/perception_neuron/down_1Char00.bvh", dst)
    times = np.unique(result.times)[::10]
    ws = sample_world(source, clip, times)[:, :, :3, 3]
    wt = sample_world(with_clip(target, result), result.name, times)[:, :, :3, 3]

    def curl(w, sk, names):
        a, b, c = (w[:, sk.index(n)] for n in names)
        u, v = b - a, c - b
        cos = np.einsum("fi,fi->f", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    for side in ("Left", "Right"):
        for finger in ("Index", "Middle", "Ring", "Pinky"):
            names = [f"{side}Hand{finger}{k}" for k in (1, 2, 3)]
            # (the Soldier's third joints deform nothing: unmapped, they follow the second)
            assert [jm.pairs[f"mixamorig:{n}"] for n in names[:2]] == names[:2]
            s = curl(ws, source.skeleton, names)
            t = curl(wt, target.skeleton, [f"mixamorig:{n}" for n in names])
            assert s.min() > 10 and np.abs(t - s).max() < 2.0, (names, s.min(), t.min())


def test_the_corpus_needs_the_shared_files():
    asset("bvh/cmu_motionbuilder/walk.bvh")  # skips the module's intent when ../shared is absent
