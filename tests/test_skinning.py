"""systems.skinning against numpy linear blend skinning, any influence count."""

import numpy as np
import pytest

from oslecs import World
from systems.columns import ALIGN, aligned_zeros
from systems.local_to_model import local_to_model
from systems.skinning import LANES, RUN, SINGLE_MAX, skin_meshes, visit_order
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
        pos, nrm = skin(model.mesh, c["model_matrices"][i].astype(float))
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
