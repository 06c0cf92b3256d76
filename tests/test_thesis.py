"""The thesis's three applications, each checked for its defining property through the scene runner."""

from pathlib import Path

import numpy as np

from oslecs.runner import build
from oslecs.scene import read_scene
from tests.shared import ASSETS, asset

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def test_randomised_crowd_no_two_members_share_a_pose():
    run = build(read_scene(SCENES / "random_crowd.toml"))
    world = run.world
    for f in range(15):
        run.fire_actions(f / 30)
        world.step(1 / 30 if f else 0.0)
    model = run.groups[0].model
    n = world.count(model)
    assert n == 300
    place = world.table(model).columns["placement"][:n].astype(np.float64)
    mats = world.joint_world_matrices(model).astype(np.float64)
    # joint positions in each character's own frame (placement removed): the pose itself
    local = np.einsum("nij,nkjl->nkil", np.linalg.inv(place), mats)[:, :, :3, 3].reshape(n, -1)
    d = np.abs(local[:, None, :] - local[None, :, :]).max(axis=2)
    np.fill_diagonal(d, np.inf)
    assert d.min() > 1e-3, f"two characters share a pose (max joint difference {d.min():.2e} m)"
    # and the spread is real: the median nearest-neighbour difference is centimetres, not numerical noise
    assert np.median(d.min(axis=1)) > 0.01


def test_dancer_end_effectors_follow_the_source():
    from oslecs.retarget import quality

    asset("bvh/cmu_reallusion_cc/005_02.bvh")
    asset("md5/bob/Bob.md5mesh")
    scene = read_scene(SCENES / "dancer.toml", assets=ASSETS)
    source = scene.models["source"]
    for name in ("cesium", "bob"):
        target = scene.models[name]
        q = quality(source, "005_02", target, target.clips["dance"])
        assert q["frames"] > 500
        # arms and legs point where the dancer's point (legs within a few degrees: planted feet)
        assert q["limb_direction_deg"]["mean"] < 1.0 and q["limb_direction_deg"]["max"] < 15.0
        eff = q["effectors"]
        # feet move as the dancer's to a tenth of a leg; hands to 0.3 leg lengths (longer arms than
        # the dancer's relative to the legs: the limbs point the same way, the reach differs)
        assert max(eff["left_foot"]["motion_mean"], eff["right_foot"]["motion_mean"]) < 0.1
        assert max(eff["left_hand"]["motion_mean"], eff["right_hand"]["motion_mean"]) < 0.3
        feet = q["feet"]
        assert feet["sink"] < 0.05 and feet["stance_height"]["mean"] < 0.05  # on the ground, not under it
        assert max(feet["slide"].values()) < 0.02  # planted feet stay put
        assert q["max_step_deg"] <= 1.5 * q["source_max_step_deg"] + 2.0  # no flips

# The third application, the carried prop, is tests/test_attachments.py::test_carry_scene_keeps_the_chainsaw_at_the_hand.
