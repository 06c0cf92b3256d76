"""systems.skinning against numpy linear blend skinning (any influence count), and its speed options:
the per-row skin_enabled flag, influence compaction, blocks, runs and streams (a character's result
does not depend on its row, on the crowd around it, or on the CPU's vector extensions)."""

import numpy as np
import pytest

from oslecs import World
from systems.columns import ALIGN, aligned_zeros
from systems.local_to_model import local_to_model
from systems.skinning import LANES, RUN, SINGLE_MAX, compact_influences, skin_meshes, visit_order
from tests.npref import skin
from tests.synth import random_model, random_quats


def _posed(model, n, seed):
    """A table of ``n`` characters of ``model`` in random local poses, their joint matrices made."""
    rng = np.random.default_rng(seed)
    world = World()
    world.spawn(model, n)
    table = world.table(model)
    c = table.columns
    j = model.skeleton.num_joints
    c["local_translation"][:n] = rng.normal(size=(n, j, 3))
    c["local_rotation"][:n] = random_quats(rng, n * j).reshape(n, j, 4)
    local_to_model(table)
    return table, c


@pytest.mark.parametrize("influences", [1, 4, 8])
def test_skinning_matches_numpy(influences):
    model = random_model(influences, joints=8, vertices=60, influences=influences)
    n = 4
    table, c = _posed(model, n, influences)
    skin_meshes(table)
    for i in range(n):
        pos, nrm = skin(model.mesh, c["world_matrices"][i].astype(float))
        np.testing.assert_allclose(c["vertices"][i], pos, atol=1e-4, rtol=1e-5)
        np.testing.assert_allclose(c["normals"][i], nrm, atol=1e-4)


def test_rest_pose_reproduces_bind_positions():
    model = random_model(5, joints=6, vertices=30, influences=3)
    world = World()
    world.spawn(model, 2)
    np.testing.assert_allclose(world.vertices(model)[1], model.mesh.positions, atol=1e-4)


@pytest.mark.parametrize("shape, dtype", [((3, 5), np.float32), (7, np.int64), ((2, 3, 4), np.int8),
                                          ((0, 4), np.float32)])
def test_aligned_zeros(shape, dtype):
    a = aligned_zeros(shape, dtype)
    assert a.shape == ((shape,) if isinstance(shape, int) else shape) and a.dtype == dtype
    assert a.flags.c_contiguous and a.flags.writeable
    assert a.size == 0 or a.ctypes.data % ALIGN == 0  # an empty view has no data to align
    assert not a.any()
    a[...] = 1  # the whole view is usable memory
    assert a.all()


def test_skinning_scratch_is_aligned_and_its_alignment_changes_nothing():
    """The scratch's rows start on cache lines (a scratch 16 bytes past one made the stage 1.25-1.6x
    slower on a Zen 3 host); the kernel's results must not depend on it."""
    model = random_model(11, joints=9, vertices=200, influences=4)
    n = 2 * LANES + SINGLE_MAX  # two blocks and single characters
    table, c = _posed(model, n, 5)
    rt = table.runtime
    scratch = rt.skin_scratch()
    assert scratch.ctypes.data % ALIGN == 0 and scratch.strides[0] % ALIGN == 0
    skin_meshes(table)
    expected = c["vertices"][:n].copy(), c["normals"][:n].copy()
    raw = np.zeros(scratch.size + 16, np.float32)
    k = (16 - raw.ctypes.data) % ALIGN // 4  # 16 bytes past a line
    rt._skin_scratch = raw[k: k + scratch.size].reshape(scratch.shape)
    c["vertices"][:n] = np.nan
    c["normals"][:n] = np.nan
    skin_meshes(table)
    np.testing.assert_array_equal(c["vertices"][:n], expected[0])
    np.testing.assert_array_equal(c["normals"][:n], expected[1])


def test_visit_order_sorts_each_run_by_influence_count():
    rng = np.random.default_rng(3)
    count = rng.integers(0, 9, size=3 * RUN + 5).astype(np.int32)
    visit = visit_order(count)
    assert visit.dtype == np.int32 and sorted(visit) == list(range(count.shape[0]))
    for start in range(0, count.shape[0], RUN):
        part = visit[start: start + RUN]
        assert set(part) == set(range(start, min(start + RUN, count.shape[0])))  # a run stays a run
        assert np.all(np.diff(count[part]) >= 0)
        ties = count[part][1:] == count[part][:-1]
        assert np.all(np.diff(part)[ties] > 0)  # stable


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


@pytest.mark.parametrize("n", [1, 3, LANES - 1, LANES, LANES + 1, LANES + 3, 3 * LANES + 5])
def test_result_does_not_depend_on_the_row(monkeypatch, n):
    """Bit for bit the same as the character alone, whether that is skinned in a block or singly
    (as a crowd's last few characters are)."""
    import systems.skinning as sk

    model = random_model(4, joints=8, vertices=37, influences=4)
    _, table = _crowd(model, n, seed=n)
    c = table.columns
    for i in range(n):
        alone = World()
        alone.spawn(model, 1)
        t1 = alone.table(model)
        t1.columns["world_matrices"][0] = c["world_matrices"][i]
        ways = {}
        for way in ("single", "block"):
            with monkeypatch.context() as m:
                if way == "block":  # one character alone is skinned singly unless told otherwise
                    m.setattr(sk, "SINGLE_MAX_ALONE", 0)
                skin_meshes(t1)
            ways[way] = t1.columns["vertices"][0].copy(), t1.columns["normals"][0].copy()
        for way in ways.values():
            np.testing.assert_array_equal(way[0], c["vertices"][i])
            np.testing.assert_array_equal(way[1], c["normals"][i])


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
        pos, nrm = skin(mesh, c["world_matrices"][i].astype(float))
        np.testing.assert_allclose(c["vertices"][i], pos, atol=1e-4, rtol=1e-5)
        np.testing.assert_allclose(c["normals"][i], nrm, atol=1e-4)
    np.testing.assert_array_equal(c["vertices"][:n, 3], 0.0)


@pytest.mark.parametrize("vertices", [1, 15, 16, 17, 48, 53, 203])
@pytest.mark.parametrize("n", [1, 3, LANES - 1, LANES + 1, LANES + 3, 2 * LANES, 2 * LANES + 9])
def test_every_row_matches_numpy_at_block_and_run_edges(monkeypatch, n, vertices):
    """Blocks, and the last few characters skinned singly (for 2 * LANES + 9: all nine)."""
    import systems.skinning as sk

    if n == 2 * LANES + 9:
        monkeypatch.setattr(sk, "SINGLE_MAX", 9)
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
        pos, nrm = skin(model.mesh, c["world_matrices"][i].astype(float))
        np.testing.assert_allclose(c["vertices"][i], pos, atol=1e-4, rtol=1e-5)
        np.testing.assert_allclose(c["normals"][i], nrm, atol=1e-4)


@pytest.mark.parametrize("stream", [False, True])
@pytest.mark.parametrize("n", [1, LANES + 2, 3 * LANES + 7])
def test_result_does_not_depend_on_how_the_work_is_split(monkeypatch, n, stream):
    """The kernel's work is split between chunks at any run of any block or single character: one
    to seven chunks (splits inside blocks and inside the single characters) give bit for bit the
    same result, the one numpy gives, with and without streaming stores."""
    import systems.skinning as sk
    from systems.columns import aligned_zeros

    monkeypatch.setattr(sk, "STREAM_ABOVE", 0 if stream else -1)
    model = random_model(n, joints=7, vertices=203, influences=3)  # 13 runs, the last a short one
    _, table = _crowd(model, n, seed=n)
    rt = table.runtime
    rt._skin_scratch = aligned_zeros(sk.scratch_shape(rt.num_palette, 7), np.float32)  # a row per chunk
    c = table.columns
    results = []
    for chunks in range(1, 8):
        monkeypatch.setattr(sk, "get_num_threads", lambda chunks=chunks: chunks)
        c["vertices"][:] = np.nan
        c["normals"][:] = np.nan
        skin_meshes(table)
        results.append((c["vertices"][:n].copy(), c["normals"][:n].copy()))
    for v, nrm in results[1:]:
        np.testing.assert_array_equal(v, results[0][0])
        np.testing.assert_array_equal(nrm, results[0][1])
    for i in range(n):
        pos, normals = skin(model.mesh, c["world_matrices"][i].astype(float))
        np.testing.assert_allclose(results[0][0][i], pos, atol=1e-4, rtol=1e-5)
        np.testing.assert_allclose(results[0][1][i], normals, atol=1e-4)


@pytest.mark.parametrize("tail", [5, 2])  # the last few in a block / singly
@pytest.mark.parametrize("vertices", [16, 53, 203])
def test_streaming_stores_give_the_same_result(monkeypatch, vertices, tail):
    import systems.skinning as sk

    model = random_model(3, joints=9, vertices=vertices, influences=4)
    world, table = _crowd(model, 2 * LANES + tail)
    world.step(0.1)
    results = []
    for above in (-1, 0):  # never / always non-temporal
        monkeypatch.setattr(sk, "STREAM_ABOVE", above)
        table.columns["vertices"][:] = np.nan
        table.columns["normals"][:] = np.nan
        skin_meshes(table)
        results.append((table.columns["vertices"].copy(), table.columns["normals"].copy()))
    n = table.count
    assert not np.isnan(results[0][0][:n]).any()
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    pos, nrm = skin(model.mesh, table.columns["world_matrices"][n - 1].astype(float))
    np.testing.assert_allclose(results[1][0][n - 1], pos, atol=1e-4, rtol=1e-5)
    np.testing.assert_allclose(results[1][1][n - 1], nrm, atol=1e-4)


def skin_fixture():
    """The skinning kernel on fixed random input: 21 characters, 53 vertices, 4 influences."""
    from oslecs.runtime import ModelRuntime
    from systems.skinning import _skin
    from systems.update_rate import ALL_ROWS

    model = random_model(5, joints=9, vertices=53, influences=4)
    rt = ModelRuntime(model)
    rng = np.random.default_rng(1)
    n, j = 21, model.skeleton.num_joints
    mm = np.tile(np.eye(4, dtype=np.float32), (n, j, 1, 1))
    mm[:, :, :3, :] += rng.normal(scale=0.2, size=(n, j, 3, 4)).astype(np.float32)
    out = np.zeros((2, n * 3 * rt.num_vertices), np.float32)
    _skin(mm, ALL_ROWS, 5, 2, rt.palette_joints, rt.palette_inverse_bind, rt.bind_positions, rt.bind_normals,
          rt.skin_count, rt.skin_visit, rt.skin_joints, rt.skin_weights, rt.skin_scratch(), out[0], out[1], True,
          3 * rt.num_vertices, 0)
    return out


# What switching a vector extension off also switches off (LLVM's implications): the older code
# each CPU here can run, compiled in a subprocess.
_NEWER_THAN = {"avx512f": ("avx512", "avx10", "amx-avx512", "evex512"),
               "avx2": ("avx2", "avx512", "avx10", "amx-avx512", "evex512", "avxvnni", "avxifma", "avxneconvert",
                        "sha512", "sm4")}


@pytest.mark.parametrize("newest", ["avx512f", "avx2"])
def test_code_for_older_cpus_gives_the_same_result(tmp_path, newest):
    """The kernel compiled with AVX-512 switched off (AVX2 code: the transposes and the
    non-temporal lines built from other shuffles), or with AVX2 switched off (no non-temporal
    stores), in a subprocess with its own numba cache, gives the same result."""
    import os
    import subprocess
    import sys

    from llvmlite import binding

    features = binding.get_host_cpu_features().flatten().split(",")
    if "+" + newest not in features:
        pytest.skip(f"this CPU has no {newest}")
    off = ",".join("-" + f[1:] if f[1:].startswith(_NEWER_THAN[newest]) else f for f in features)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=root, NUMBA_CPU_FEATURES=off)
    out = tmp_path / "other.npy"
    script = f"import numpy as np; from tests.test_skinning import skin_fixture; np.save({str(out)!r}, skin_fixture())"
    subprocess.run([sys.executable, "-c", script], env=env, cwd=root, check=True, timeout=600)
    here = skin_fixture()
    assert np.abs(here).max() > 0
    # not bit for bit: with fastmath the reciprocal square root of the normals is computed
    # differently with 512-bit and 256-bit vectors (2.4e-7 seen)
    np.testing.assert_allclose(np.load(out), here, rtol=0, atol=2e-6)
