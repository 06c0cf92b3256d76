"""Speed options of the skinning stage: the per-row skin_enabled flag, influence compaction, and
block layout (a character's result does not depend on its row or on the crowd around it)."""

import numpy as np
import pytest

from oslecs import World
from systems.skinning import LANES, compact_influences, skin_meshes
from tests.npref import skin
from tests.synth import random_model


def _crowd(model, n, seed=0):
    world = World()
    world.spawn(model, n, clip="c0", time=np.random.default_rng(seed).uniform(0, 2, n))
    return world, world.table(model)


def test_skin_enabled_skips_rows_and_keeps_their_last_mesh():
    model = random_model(2, joints=9, vertices=50, influences=4)
    world, table = _crowd(model, 2 * LANES + 3)
    n = table.count
    world.step(0.1)
    first = world.vertices(model).copy()
    enabled = table.columns["skin_enabled"]
    assert enabled.dtype == np.int8 and np.all(enabled[:n] == 1)
    off = np.array([0, 5, LANES, n - 1])
    enabled[off] = 0
    world.step(0.1)
    now = world.vertices(model)
    np.testing.assert_array_equal(now[off], first[off])  # not skinned this frame
    on = np.setdiff1d(np.arange(n), off)
    assert not np.allclose(now[on], first[on])
    # switched back on, the frame is exactly what an always-enabled world computes
    enabled[off] = 1
    world.step(0.1)
    ref_world, _ = _crowd(model, n)
    for _ in range(3):
        ref_world.step(0.1)
    np.testing.assert_array_equal(world.vertices(model), ref_world.vertices(model))
    np.testing.assert_array_equal(world.normals(model), ref_world.normals(model))


def test_all_rows_disabled_writes_nothing():
    model = random_model(3, joints=5, vertices=20, influences=2)
    world, table = _crowd(model, 4)
    before = world.vertices(model).copy()
    table.columns["skin_enabled"][:4] = 0
    world.step(0.3)
    np.testing.assert_array_equal(world.vertices(model), before)


@pytest.mark.parametrize("n", [1, LANES - 1, LANES, LANES + 1, 3 * LANES + 5])
def test_result_does_not_depend_on_the_row(n):
    model = random_model(4, joints=8, vertices=37, influences=4)
    _, table = _crowd(model, n, seed=n)
    c = table.columns
    for i in range(n):
        alone = World()
        alone.spawn(model, 1)
        t1 = alone.table(model)
        t1.columns["model_matrices"][0] = c["model_matrices"][i]
        skin_meshes(t1)
        np.testing.assert_array_equal(t1.columns["vertices"][0], c["vertices"][i])
        np.testing.assert_array_equal(t1.columns["normals"][0], c["normals"][i])


def test_compact_influences_moves_nonzero_weights_first():
    joints = np.array([[3, 1, 2], [0, 4, 5], [7, 7, 7], [1, 2, 3]], np.int32)
    weights = np.array([[0.0, 0.5, 0.5], [0.2, 0.0, 0.8], [0.0, 0.0, 0.0], [0.1, 0.2, 0.7]], np.float32)
    count, cj, cw = compact_influences(joints, weights)
    assert cj.shape == (4, 4) and cw.shape == (4, 4)
    np.testing.assert_array_equal(count, [2, 2, 0, 3])
    np.testing.assert_array_equal(cj[:, :3], [[1, 2, 0], [0, 5, 0], [0, 0, 0], [1, 2, 3]])
    np.testing.assert_allclose(cw[:, :3], [[0.5, 0.5, 0], [0.2, 0.8, 0], [0, 0, 0], [0.1, 0.2, 0.7]])


@pytest.mark.parametrize("influences", [1, 2, 3, 5, 8])
def test_every_influence_count_and_zero_weight_vertices(influences):
    rng = np.random.default_rng(influences)
    model = random_model(10 + influences, joints=11, vertices=70, influences=influences)
    mesh = model.mesh
    w = mesh.influence_weights.copy()
    w[3] = 0.0  # a vertex with no influence: position and normal 0, as before
    w[4, 1:] = 0.0
    object.__setattr__(mesh, "influence_weights", w)
    _, table = _crowd(model, LANES + 2)
    c = table.columns
    n = table.count
    c["local_rotation"][:n] = rng.normal(size=(n, 11, 4)).astype(np.float32)
    c["local_rotation"][:n] /= np.linalg.norm(c["local_rotation"][:n], axis=2, keepdims=True)
    from systems.local_to_model import local_to_model

    local_to_model(table)
    skin_meshes(table)
    for i in (0, n - 1):
        pos, nrm = skin(mesh, c["model_matrices"][i].astype(float))
        np.testing.assert_allclose(c["vertices"][i], pos, atol=1e-4, rtol=1e-5)
        np.testing.assert_allclose(c["normals"][i], nrm, atol=1e-4)
    np.testing.assert_array_equal(c["vertices"][:n, 3], 0.0)


def test_transpose_store_writes_each_column_to_its_offset():
    from numba import njit

    from systems._simd import WIDTH, transpose_store

    @njit
    def call(src, start, dst, offsets, at):
        transpose_store(src, start, dst, offsets, at)

    rng = np.random.default_rng(0)
    src = rng.normal(size=WIDTH * WIDTH + 7).astype(np.float32)
    dst = np.full((WIDTH + 2, 3 * WIDTH), np.nan, np.float32)
    offsets = (rng.permutation(WIDTH + 2)[:WIDTH] * dst.shape[1]).astype(np.int64)
    tile = src[5: 5 + WIDTH * WIDTH].reshape(WIDTH, WIDTH)  # tile[i, b] (a view)
    # lanes past the last character of a partial block repeat its offset and its values
    offsets[-2:] = offsets[-3]
    tile[:, -2:] = tile[:, -3:-2]
    call(src, 5, dst, offsets, 11)
    flat = dst.reshape(-1)
    for b in range(WIDTH):
        np.testing.assert_array_equal(flat[offsets[b] + 11: offsets[b] + 11 + WIDTH], tile[:, b])
    assert np.isnan(dst).sum() == dst.size - (WIDTH - 2) * WIDTH  # nothing else written


@pytest.mark.parametrize("vertices", [1, 15, 16, 17, 48, 53])
@pytest.mark.parametrize("n", [1, LANES - 1, LANES + 1, 2 * LANES])
def test_every_row_matches_numpy_at_block_and_run_edges(n, vertices):
    rng = np.random.default_rng(7 * n + vertices)
    model = random_model(n + vertices, joints=7, vertices=vertices, influences=3)
    _, table = _crowd(model, n, seed=n)
    c = table.columns
    c["local_rotation"][:n] = rng.normal(size=(n, 7, 4)).astype(np.float32)
    c["local_rotation"][:n] /= np.linalg.norm(c["local_rotation"][:n], axis=2, keepdims=True)
    from systems.local_to_model import local_to_model

    local_to_model(table)
    c["vertices"][:] = np.nan
    skip = rng.random(n) < 0.3  # a subset of rows: their blocks are made of scattered rows
    c["skin_enabled"][:n] = ~skip
    skin_meshes(table)
    for i in range(n):
        if skip[i]:
            assert np.isnan(c["vertices"][i]).all()
            continue
        pos, nrm = skin(model.mesh, c["model_matrices"][i].astype(float))
        np.testing.assert_allclose(c["vertices"][i], pos, atol=1e-4, rtol=1e-5)
        np.testing.assert_allclose(c["normals"][i], nrm, atol=1e-4)
