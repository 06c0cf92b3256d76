"""systems.blending against a numpy weighted blend."""

import numpy as np

from oslecs import World
from systems.blending import blend_layers
from tests.synth import random_model, random_quats


def blended_table(model, n, layers, rng, weights):
    world = World(layers=layers)
    ids = world.spawn(model, n, clip="c0")
    for layer in range(layers):
        world.set_layer(ids, layer, clip="c0", weight=weights[:, layer])
    table = world.table(model)
    c = table.columns
    j = model.skeleton.num_joints
    c["layer_translation"][:n] = rng.normal(size=(n, layers, j, 3))
    c["layer_rotation"][:n] = random_quats(rng, n * layers * j).reshape(n, layers, j, 4)
    c["layer_scale"][:n] = rng.uniform(0.5, 2, size=(n, layers, j, 3))
    blend_layers(table)
    return table


def numpy_blend(lt, lr, ls, w, rest):
    total = w.sum()
    if total < 1e-6:
        return rest
    wn = w / total
    t = np.einsum("l,ljd->jd", wn, lt)
    s = np.einsum("l,ljd->jd", wn, ls)
    first = np.flatnonzero(w > 0)[0]
    sign = np.where(np.einsum("ljd,jd->lj", lr, lr[first]) < 0, -1.0, 1.0)
    q = np.einsum("l,lj,ljd->jd", wn, sign, lr)
    return t, q / np.linalg.norm(q, axis=1, keepdims=True), s


def test_weighted_blend_matches_numpy():
    rng = np.random.default_rng(0)
    model = random_model(1, joints=6)
    n, layers = 20, 3
    weights = rng.uniform(0, 2, size=(n, layers))
    weights[0] = [0, 0, 0]
    weights[1] = [0, 1, 0]
    weights[2] = [5, 5, 0]
    table = blended_table(model, n, layers, rng, weights)
    c = table.columns
    sk = model.skeleton
    rest = (sk.rest_translation, sk.rest_rotation, sk.rest_scale)
    for i in range(n):
        lt, lr, ls = (c[k][i].astype(float) for k in ("layer_translation", "layer_rotation", "layer_scale"))
        et, eq, es = numpy_blend(lt, lr, ls, weights[i].astype(np.float32).astype(float), rest)
        np.testing.assert_allclose(c["local_translation"][i], et, atol=1e-5)
        np.testing.assert_allclose(c["local_scale"][i], es, atol=1e-5)
        np.testing.assert_allclose(c["local_rotation"][i], eq, atol=1e-5)


def test_zero_weights_fall_back_to_rest_and_single_layer_is_copied():
    rng = np.random.default_rng(1)
    model = random_model(2, joints=5)
    weights = np.array([[0.0, 0.0], [0.0, 0.7]])
    table = blended_table(model, 2, 2, rng, weights)
    c = table.columns
    sk = model.skeleton
    np.testing.assert_array_equal(c["local_translation"][0], sk.rest_translation)
    np.testing.assert_array_equal(c["local_rotation"][0], sk.rest_rotation)
    np.testing.assert_array_equal(c["local_translation"][1], c["layer_translation"][1, 1])
    np.testing.assert_allclose(c["local_rotation"][1], c["layer_rotation"][1, 1], atol=1e-7)


def test_blend_layers_with_masks_are_normalised_per_joint():
    from oslecs import JointMask

    rng = np.random.default_rng(2)
    model = random_model(6, joints=7)
    sk = model.skeleton
    n, layers = 5, 3
    weights = rng.uniform(0.2, 1.5, size=(n, layers))
    masks = [JointMask(sk, rng.uniform(0, 1, sk.num_joints)) for _ in range(layers)]
    masks[1] = JointMask(sk, np.r_[np.zeros(3), np.ones(4)])
    world = World(layers=layers)
    ids = world.spawn(model, n, clip="c0")
    for layer in range(layers):
        world.set_layer(ids, layer, clip="c0", weight=weights[:, layer], mask=masks[layer])
    table = world.table(model)
    c = table.columns
    j = sk.num_joints
    c["layer_translation"][:n] = rng.normal(size=(n, layers, j, 3))
    c["layer_rotation"][:n] = random_quats(rng, n * layers * j).reshape(n, layers, j, 4)
    c["layer_scale"][:n] = rng.uniform(0.5, 2, size=(n, layers, j, 3))
    blend_layers(table)
    rest = (sk.rest_translation, sk.rest_rotation, sk.rest_scale)
    for i in range(n):
        for jj in range(j):
            w = np.array([weights[i, k].astype(np.float32) * masks[k].weights[jj] for k in range(layers)], float)
            lt, lr, ls = (c[k][i][:, jj:jj + 1].astype(float) for k in
                          ("layer_translation", "layer_rotation", "layer_scale"))
            et, eq, es = numpy_blend(lt, lr, ls, w, rest)
            np.testing.assert_allclose(c["local_translation"][i, jj], et[0], atol=1e-5)
            np.testing.assert_allclose(c["local_scale"][i, jj], es[0], atol=1e-5)
            np.testing.assert_allclose(c["local_rotation"][i, jj], eq[0], atol=1e-5)
