"""systems._simd: the vector intrinsics the skinning kernel is built of, each against what its
docstring says it does."""

import numpy as np
import pytest


def test_single_character_intrinsics_do_as_documented():
    from numba import njit

    from systems._simd import WIDTH, blend_rows, deinterleave3, interleave3, transpose16

    @njit
    def run(src, start, dst, at, kind):
        if kind == 0:
            transpose16(src, start, dst, at)
        elif kind == 1:
            interleave3(src, start, dst, at)
        else:
            deinterleave3(src, start, dst, at)

    rng = np.random.default_rng(3)
    src = rng.normal(size=300).astype(np.float32)
    for kind, start, at in ((0, 7, 3), (1, 5, 2), (2, 9, 4)):
        dst = np.full(300, np.nan, np.float32)
        run(src, start, dst, at, kind)
        if kind == 0:
            want = src[start:start + 256].reshape(16, 16).T.reshape(-1)
        elif kind == 1:
            want = src[start:start + 48].reshape(3, 16).T.reshape(-1)
        else:
            want = src[start:start + 48].reshape(16, 3).T.reshape(-1)
        np.testing.assert_array_equal(dst[at:at + want.size], want)
        assert np.isnan(dst[:at]).all() and np.isnan(dst[at + want.size:]).all()

    @njit
    def blend(pal, joints, weights, v, k, dst, at):
        blend_rows(pal, joints, weights, v, k, dst, at)

    pal = rng.normal(size=(9, WIDTH)).astype(np.float32)
    joints = rng.integers(0, 9, size=(3, 7)).astype(np.int32)
    weights = rng.uniform(0.1, 1, size=(3, 7)).astype(np.float32)
    for k in range(8):
        w = weights.copy()
        w[:, k:] = 0.0  # past k: weight 0, as compact_influences pads (four are read for k <= 4)
        dst = np.full(40, np.nan, np.float32)
        blend(pal.reshape(-1), joints, w, 2, k, dst, 5)
        want = np.zeros(WIDTH, np.float32)
        for i in range(k):  # one rounding per step (a fused multiply-add)
            want = (np.float64(w[2, i]) * pal[joints[2, i]] + want).astype(np.float32)
        np.testing.assert_array_equal(dst[5:21], want)
        assert np.isnan(dst[:5]).all() and np.isnan(dst[21:]).all()


@pytest.mark.parametrize("rows", [3, 4])
def test_affine_product16_is_the_product_rounded_as_documented(rows):
    """Each element is ``fma(m2, b2, fma(m1, b1, m0 * b0))`` (``+ m3`` in the last column), each
    step rounded once to float32; then four zeros; nothing else written."""
    from numba import njit

    from systems._simd import affine_product16

    @njit
    def run(model, i, j, ib, p, dst, at):
        affine_product16(model, i, j, ib, p, dst, at)

    rng = np.random.default_rng(5)
    model = rng.normal(size=(3, 4, 4, 4)).astype(np.float32)
    ib = rng.normal(size=(5, rows, 4)).astype(np.float32)
    dst = np.full(40, np.nan, np.float32)
    run(model, 2, 1, ib, 3, dst, 7)
    m, b = model[2, 1].astype(np.float64), ib[3].astype(np.float64)
    f32 = np.float32
    want = np.zeros(16, np.float32)
    for r in range(3):
        for c in range(4):
            x = f32(m[r, 0] * b[0, c])
            x = f32(m[r, 1] * b[1, c] + np.float64(x))  # a fused multiply-add: one rounding
            x = f32(m[r, 2] * b[2, c] + np.float64(x))
            want[4 * r + c] = f32(np.float64(x) + m[r, 3]) if c == 3 else x
    np.testing.assert_array_equal(dst[7:23], want)
    assert np.isnan(dst[:7]).all() and np.isnan(dst[23:]).all()


@pytest.mark.parametrize("lanes", [16, 11])
@pytest.mark.parametrize("nontemporal", [False, True])
def test_transpose_stream_writes_each_row_as_documented(nontemporal, lanes):
    from numba import njit

    from systems._simd import WIDTH, address, store_fence, transpose_stream

    @njit
    def flush(dst, offsets, lanes, carry, base, end):  # the caller's part: a stream's last s floats
        for b in range(lanes):
            s = (base + offsets[b]) % WIDTH
            for e in range(s):
                dst[offsets[b] + end - s + e] = carry[WIDTH * WIDTH + WIDTH * b + WIDTH - s + e]

    @njit
    def write(tiles, dst, offsets, lanes, carry, nt):
        for t in range(tiles.shape[0]):  # two streams: the first column, then the other two
            transpose_stream(tiles[t], 0, dst, offsets, lanes, WIDTH * t, t < 2, carry, WIDTH * WIDTH, nt)
            if t == 0:
                flush(dst, offsets, lanes, carry, address(dst) >> 2, WIDTH)
        store_fence()
        return address(dst)

    rng = np.random.default_rng(3)
    tiles = rng.normal(size=(3, WIDTH * WIDTH)).astype(np.float32)  # tiles[t, 16 * i + b]
    length = 3 * WIDTH + 5  # each row: three columns, then 5 floats the caller writes
    raw = np.full(WIDTH * length + 40, np.nan, np.float32)
    dst = raw[3: 3 + WIDTH * length]  # rows start at every misalignment
    offsets = (rng.permutation(WIDTH) * length).astype(np.int64)
    if lanes == WIDTH:  # repeated offsets with identical columns are allowed
        offsets[-2:] = offsets[-3]
        tiles.reshape(3, WIDTH, WIDTH)[:, :, -2:] = tiles.reshape(3, WIDTH, WIDTH)[:, :, -3:-2]
    carry = np.zeros(2 * WIDTH * WIDTH, np.float32)
    flush(dst, offsets, lanes, carry, write(tiles, dst, offsets, lanes, carry, nontemporal) >> 2, 3 * WIDTH)
    columns = tiles.reshape(3, WIDTH, WIDTH).transpose(2, 0, 1).reshape(WIDTH, 3 * WIDTH)  # [b, element]
    written = np.zeros(raw.size, bool)
    for b in range(lanes):
        np.testing.assert_array_equal(dst[offsets[b]: offsets[b] + 3 * WIDTH], columns[b])
        written[3 + offsets[b]: 3 + offsets[b] + 3 * WIDTH] = True
    assert np.isnan(raw[~written]).all()  # nothing outside the stored rows' columns


@pytest.mark.parametrize("mark, attributes", [("prefer_wide_vectors", ['"prefer-vector-width"="512"']),
                                              ("align_stack", ['"stackrealign"', "alignstack(64)"])])
def test_attribute_intrinsics_mark_the_function_they_are_called_in(mark, attributes):
    from numba import njit

    from systems import _simd

    marker = getattr(_simd, mark)

    @njit
    def scale(a):
        marker()
        for i in range(a.shape[0]):
            a[i] *= 2.0

    @njit
    def plain(a):
        for i in range(a.shape[0]):
            a[i] *= 2.0

    a = np.ones(40, np.float32)
    scale(a)
    plain(a)
    np.testing.assert_array_equal(a, 4.0)
    marked, unmarked = scale.inspect_llvm(scale.signatures[0]), plain.inspect_llvm(plain.signatures[0])
    for attribute in attributes:
        assert attribute in marked and attribute not in unmarked
