"""The thesis's three applications, each checked for its defining property through the scene runner."""

from pathlib import Path

import numpy as np

from oslecs.runner import build
from oslecs.scene import read_scene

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
