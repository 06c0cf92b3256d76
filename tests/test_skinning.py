"""systems.skinning against numpy linear blend skinning, any influence count."""

import numpy as np
import pytest

from oslecs import World
from systems.local_to_model import local_to_model
from systems.skinning import skin_meshes
from tests.npref import skin
from tests.synth import random_model, random_quats


@pytest.mark.parametrize("influences", [1, 4, 8])
def test_skinning_matches_numpy(influences):
    rng = np.random.default_rng(influences)
    model = random_model(influences, joints=8, vertices=60, influences=influences)
    n = 4
    world = World()
    world.spawn(model, n)
    table = world.table(model)
    c = table.columns
    j = model.skeleton.num_joints
    c["local_translation"][:n] = rng.normal(size=(n, j, 3))
    c["local_rotation"][:n] = random_quats(rng, n * j).reshape(n, j, 4)
    local_to_model(table)
    skin_meshes(table)
    for i in range(n):
        pos, nrm = skin(model.mesh, c["model_matrices"][i].astype(float))
        np.testing.assert_allclose(c["vertices"][i], pos, atol=1e-4, rtol=1e-5)
        np.testing.assert_allclose(c["normals"][i], nrm, atol=1e-4)


def test_rest_pose_reproduces_bind_positions():
    model = random_model(5, joints=6, vertices=30, influences=3)
    world = World()
    world.spawn(model, 2)
    np.testing.assert_allclose(world.vertices(model)[1], model.mesh.positions, atol=1e-4)
