"""systems.local_to_model against numpy forward kinematics."""

import numpy as np

from oslecs import World
from oslecs.model import Model, Skeleton
from oslecs.procedural import bone_mesh
from oslecs.transforms import compose_trs
from systems.local_to_model import local_to_model
from tests.npref import forward_kinematics
from tests.synth import random_model, random_quats


def test_fk_matches_numpy_with_placement_and_scale():
    rng = np.random.default_rng(0)
    model = random_model(3, joints=12)
    n = 6
    placement = compose_trs(rng.normal(size=(n, 3)), random_quats(rng, n), rng.uniform(0.5, 2, (n, 3)))
    world = World()
    world.spawn(model, n, placement=placement)
    table = world.table(model)
    c = table.columns
    j = model.skeleton.num_joints
    c["local_translation"][:n] = rng.normal(size=(n, j, 3))
    c["local_rotation"][:n] = random_quats(rng, n * j).reshape(n, j, 4)
    c["local_scale"][:n] = rng.uniform(0.5, 2, size=(n, j, 3))
    local_to_model(table)
    for i in range(n):
        want = placement[i] @ forward_kinematics(model.skeleton.parents, c["local_translation"][i],
                                                 c["local_rotation"][i], c["local_scale"][i])
        np.testing.assert_allclose(c["world_matrices"][i], want, atol=1e-4, rtol=1e-5)


def test_single_joint_skeleton_and_several_roots():
    sk = Skeleton(["only"], [-1], [[1, 2, 3]], [[0, 0, 0, 1]], [[1, 1, 1]])
    model = Model("one", sk, bone_mesh(sk), {})
    world = World()
    world.spawn(model, 3)
    np.testing.assert_allclose(world.joint_world_matrices(model)[:, 0, :3, 3], [[1, 2, 3]] * 3)
    sk2 = Skeleton(["a", "b", "c"], [-1, -1, 1], [[1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 0, 0, 1]] * 3,
                   [[1, 1, 1]] * 3)
    model2 = Model("two", sk2, bone_mesh(sk2), {})
    world.spawn(model2, 1)
    np.testing.assert_allclose(world.joint_world_matrices(model2)[0, :, :3, 3], [[1, 0, 0], [0, 1, 0], [0, 1, 1]])
