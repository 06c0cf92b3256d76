"""Vector code for the kernels that numba cannot express, written with llvmlite.

numba has no vector types, and LLVM does not turn a strided copy loop into shuffles: copying
the skinning kernel's staged outputs (lane = character) out to each character's row with scalar
loads and stores took twice as long as computing them. :func:`transpose_stream` loads 16 rows of
16 floats, transposes them (with AVX-512: four rounds of perfect-shuffle interleaves, 64
``vpermt2ps``; elsewhere as four 8 x 8 blocks of shuffles AVX2 has as single instructions; LLVM
lowers the generic vector code to whatever the CPU has) and writes the 16 columns as parts of 16
output rows, with whole-cache-line non-temporal stores on x86 CPUs with AVX2 where the caller
asks for them (stores that do not first read the line they overwrite: for outputs far larger
than the caches, written and not read by the frame). Also here: :func:`store_fence` (after
non-temporal stores), :func:`address` (an array's address, for alignment), :func:`store_line`
(the benchmark's non-temporal fill), :func:`prefer_wide_vectors` (512-bit vectors for the
function it is called in) and :func:`align_stack` (a 64-byte aligned stack frame for it); the
skinning arithmetic as straight-line vector code, :func:`skin_lanes` (one vertex of a block of 16
characters) and :func:`emit_lanes` (16 vertices of one character, from their blended matrices);
for skinning one character with lane = vertex, :func:`blend_rows` (a vertex's blended matrix as
one vector), :func:`transpose16`, :func:`interleave3` and :func:`deinterleave3` (x y z points to
and from rows of 16), and :func:`fma` (one rounding, whatever LLVM would contract).

A note for whoever edits this file: numba's on-disk cache of a kernel is keyed to the kernel's
own source file, not to the helpers it inlines. After changing this module (or ``_quat.py``),
touch the kernels' files or clear ``__pycache__`` before measuring or testing.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

WIDTH = 16

_F32XW = ir.VectorType(ir.FloatType(), WIDTH)
_I64 = ir.IntType(64)
_MASK = ir.VectorType(ir.IntType(32), WIDTH)
# interleave of the low halves (a0 b0 a1 b1 ...) and of the high halves of two vectors
_LOW = ir.Constant(_MASK, [x for i in range(WIDTH // 2) for x in (i, WIDTH + i)])
_HIGH = ir.Constant(_MASK, [x for i in range(WIDTH // 2, WIDTH) for x in (i, WIDTH + i)])
_ROUNDS = WIDTH.bit_length() - 1  # log2(WIDTH) perfect shuffles transpose a WIDTH x WIDTH matrix
_IOTA = ir.Constant(_MASK, list(range(WIDTH)))
_NT = 1  # !nontemporal metadata operand


def _is_c(a, dtype, ndim):
    return isinstance(a, types.Array) and a.dtype == dtype and a.ndim == ndim and a.layout == "C"


def _is_float32_c(a):
    return isinstance(a, types.Array) and a.dtype == types.float32 and a.layout == "C"


def _data(context, builder, ty, value):
    return context.make_array(ty)(context, builder, value).data


def _vector_at(builder, ptr, at, vt=_F32XW):
    """A pointer to the vector of type ``vt`` (16 floats by default) at ``ptr + at``."""
    return builder.bitcast(builder.gep(ptr, [at]), vt.as_pointer())


def _splat(builder, x, vt):
    """``x`` (a scalar of ``vt``'s element type) in every lane of a vector of type ``vt``."""
    v = builder.insert_element(ir.Constant(vt, ir.Undefined), x, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(v, ir.Constant(vt, ir.Undefined),
                                  ir.Constant(ir.VectorType(ir.IntType(32), vt.count), [0] * vt.count))


def _vector_fma(builder, vt):
    """``llvm.fma`` on vectors of type ``vt`` (float32)."""
    return cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt] * 3), f"llvm.fma.v{vt.count}f32")


def _transpose(context, builder, sptr, start):
    """The 16 columns of the 16 x 16 matrix at ``sptr + start`` (rows of 16), as vectors.

    With AVX-512: four rounds of perfect shuffles of whole rows (64 ``vpermt2ps``). Elsewhere the
    matrix is four 8 x 8 blocks, each transposed with the shuffles AVX2 has in one instruction
    (see :func:`_transpose8`); the perfect shuffles of 16-float vectors cost several instructions
    each there (a 16 x 16 transpose took about 500 cycles on a Zen 3 core, with the outputs in L1).
    """
    if _has_avx512(context):
        rows = []
        for i in range(WIDTH):
            rows.append(builder.load(_vector_at(builder, sptr, builder.add(start, ir.Constant(_I64, WIDTH * i))),
                                     align=4))
        half = WIDTH // 2
        for _ in range(_ROUNDS):
            rows = [builder.shuffle_vector(rows[i], rows[i + half], mask) for i in range(half)
                    for mask in (_LOW, _HIGH)]
        return rows
    h = WIDTH // 2
    halves = [[builder.load(_vector_at(builder, sptr, builder.add(start, ir.Constant(_I64, WIDTH * i + h * c)), _F32X8),
                             align=4)
               for c in range(2)] for i in range(WIDTH)]  # halves[i][c]: row i, columns 8 c .. 8 c + 7
    top = [_transpose8(builder, [halves[i][c] for i in range(h)]) for c in range(2)]  # rows 0-7
    bottom = [_transpose8(builder, [halves[h + i][c] for i in range(h)]) for c in range(2)]  # rows 8-15
    concat = ir.Constant(_MASK, list(range(WIDTH)))
    return [builder.shuffle_vector(top[j // h][j % h], bottom[j // h][j % h], concat) for j in range(WIDTH)]


_F32X8 = ir.VectorType(ir.FloatType(), 8)
_MASK8 = ir.VectorType(ir.IntType(32), 8)
# the in-lane interleaves (unpcklps, unpckhps), in-lane pairs (shufps) and the halves (vperm2f128)
_UNPACK = [ir.Constant(_MASK8, m) for m in ([0, 8, 1, 9, 4, 12, 5, 13], [2, 10, 3, 11, 6, 14, 7, 15])]
_PAIRS = [ir.Constant(_MASK8, m) for m in ([0, 1, 8, 9, 4, 5, 12, 13], [2, 3, 10, 11, 6, 7, 14, 15])]
_HALVES = [ir.Constant(_MASK8, m) for m in ([0, 1, 2, 3, 8, 9, 10, 11], [4, 5, 6, 7, 12, 13, 14, 15])]


def _transpose8(builder, x):
    """The 8 columns of the 8 x 8 matrix whose rows are the 8-float vectors ``x``: 24 shuffles, each
    one AVX2 instruction (unpck*ps, shufps, vperm2f128)."""
    # t[2 i + k]: the low (k = 0) or high interleave of rows 2 i and 2 i + 1
    t = [builder.shuffle_vector(x[2 * i], x[2 * i + 1], m) for i in range(4) for m in _UNPACK]
    u = {}
    for g in range(2):  # rows 0-3, rows 4-7
        for k in range(2):  # from the low / high interleaves
            a, b = t[4 * g + k], t[4 * g + 2 + k]
            for m in range(2):
                u[g, 2 * k + m] = builder.shuffle_vector(a, b, _PAIRS[m])  # columns 2 k + m and 4 + 2 k + m
    cols = [None] * 8
    for c in range(4):
        cols[c], cols[c + 4] = (builder.shuffle_vector(u[0, c], u[1, c], m) for m in _HALVES)
    return cols


def _lane_pointer(builder, dptr, optr, b, at):
    offset = builder.load(builder.gep(optr, [ir.Constant(_I64, b)]))
    return builder.gep(dptr, [builder.add(offset, at)])


def _features(context) -> dict:
    """numba's target features for the code being generated, name -> enabled (last one wins)."""
    features = getattr(context.codegen(), "_tm_features", "") or ""
    flags = {}
    for f in features.split(","):
        if len(f) > 1 and f[0] in "+-":
            flags[f[1:]] = f[0] == "+"
    return flags


def _has_avx512(context) -> bool:
    """Whether the code being generated may use AVX-512F."""
    return _features(context).get("avx512f", False)


def _has_streams(context) -> bool:
    """Whether the code being generated stores whole lines non-temporally where asked: x86 CPUs
    with AVX2 (or AVX-512); elsewhere every store is an ordinary one."""
    return _features(context).get("avx2", False)


def _lane(builder, b, lanes):
    """``if b < lanes:`` (columns past ``lanes`` are not stored)."""
    return builder.if_then(builder.icmp_signed("<", ir.Constant(_I64, b), lanes), likely=True)


def _stream_lines(builder, cols, kept, dptr, optr, at, first, lanes, avx512):
    """The non-temporal part of :func:`transpose_stream`: one aligned line per row, see there.

    A row's line is the last ``s`` elements of its previous column and the first ``16 - s`` of
    this one: with AVX-512 one two-source permute (``vpermt2ps``) with indices ``16 - s + i``.
    AVX2 has no two-source permute of 16 floats: the four 8-float halves of the two columns are
    each rotated by ``r = s % 8`` (``vpermps``), and each half of the line is a blend of two of
    them, which two chosen by ``s >= 8``. (Storing the two columns side by side on the stack and
    loading the line back from between them made the stage 1.6x slower: loads that straddle two
    stores wait for them. Measured before the kernel's frame was aligned, :func:`align_stack`.)
    """
    i32 = ir.IntType(32)
    if avx512:
        permute = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_F32XW, [_F32XW, _MASK, _F32XW]),
                                                 "llvm.x86.avx512.vpermi2var.ps.512")
    else:
        permute8 = cgutils.get_or_insert_function(builder.module, ir.FunctionType(_F32X8, [_F32X8, _MASK8]),
                                                  "llvm.x86.avx2.permps")
        iota8 = ir.Constant(_MASK8, list(range(8)))
    masked_store = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(ir.VoidType(), [_F32XW, ir.PointerType(), i32, ir.VectorType(ir.IntType(1), WIDTH)]),
        "llvm.masked.store.v16f32.p0")
    nontemporal = builder.module.add_metadata([ir.Constant(i32, _NT)])
    lines, offsets, shifts = [], [], []
    for b in range(WIDTH):
        addr = builder.ptrtoint(_lane_pointer(builder, dptr, optr, b, at), _I64)
        s = builder.and_(builder.lshr(addr, ir.Constant(_I64, 2)), ir.Constant(_I64, WIDTH - 1))
        lines.append(builder.inttoptr(builder.and_(addr, ir.Constant(_I64, -64)), ir.PointerType()))
        offsets.append(s)
        shifts.append(_splat(builder, builder.trunc(s, i32), _MASK))

    def line_of(b, previous):
        """Lane i: element i - s of column b (i >= s), else element 16 - s + i of ``previous``."""
        if avx512:
            take = builder.sub(ir.Constant(_MASK, [WIDTH + i for i in range(WIDTH)]), shifts[b])
            return builder.call(permute, [previous, take, cols[b]])
        # the 32 floats previous ++ column as four blocks of 8; line[j] = block (2 - q + h), element
        # i - r for j = 8 h + i, s = 8 q + r, i >= r; else block (1 - q + h), element i - r + 8
        r = builder.trunc(builder.and_(offsets[b], ir.Constant(_I64, 7)), i32)
        r8 = _splat(builder, r, _MASK8)
        index = builder.and_(builder.sub(iota8, r8), ir.Constant(_MASK8, [7] * 8))
        rotated = [builder.call(permute8, [builder.shuffle_vector(v, v, ir.Constant(_MASK8, list(range(8 * k, 8 * k + 8)))),
                                           index]) for v in (previous, cols[b]) for k in range(2)]
        q = builder.icmp_unsigned(">=", offsets[b], ir.Constant(_I64, 8))
        x, y, z = (builder.select(q, rotated[k], rotated[k + 1]) for k in range(3))
        own = builder.icmp_signed(">=", iota8, r8)
        return builder.shuffle_vector(builder.select(own, y, x), builder.select(own, z, y), _IOTA)

    with builder.if_else(first) as (head, later):
        with head:  # the column's first 16 - s elements, in the line that holds element at
            for b in range(WIDTH):
                with _lane(builder, b, lanes):
                    line = line_of(b, cols[b])
                    mask = builder.icmp_unsigned(">=", _IOTA, shifts[b])
                    builder.call(masked_store, [line, lines[b], ir.Constant(i32, 4), mask])
        with later:
            for b in range(WIDTH):
                with _lane(builder, b, lanes):
                    line = line_of(b, builder.load(kept[b], align=4))
                    st = builder.store(line, builder.bitcast(lines[b], _F32XW.as_pointer()), align=64)
                    st.set_metadata("nontemporal", nontemporal)


@intrinsic
def transpose_stream(typingctx, src, start, dst, offsets, lanes, at, first, carry, carry_at, nontemporal):
    """Transpose the 16 x 16 matrix ``src[start:start + 256]`` (16 rows of 16) and write its
    column ``b`` for ``b < lanes`` as elements ``at .. at + 15`` of the output row that starts at
    ``dst.flat[offsets[b]]`` (the other columns are kept in ``carry`` only).

    A stream is a run of calls at ``at, at + 16, ...`` (``at`` a multiple of 16), ``first`` true
    for its first call; ``carry[carry_at + 16 * b:][:16]`` keeps column ``b`` for the next call.
    On x86 with AVX2 and ``nontemporal`` each call stores, per row, the one 64-byte-aligned line that
    ends ``s`` elements before the column (``s`` the row start's misalignment in floats): the
    previous column's last ``s`` elements and this one's first ``16 - s``, non-temporally (the
    line is not read first and evicts nothing: for outputs larger than the caches); a stream's
    first call stores only its own ``16 - s`` elements (a masked ordinary store, leaving what is
    before ``at`` alone). So after a stream's last call its last ``s`` elements are only in
    ``carry`` (``carry[carry_at + 16 * b + 16 - s:][:s]``) and the caller writes them. Otherwise
    (no AVX2, or ``nontemporal`` false) the columns are stored as they are (unaligned,
    ordinary stores) and that write by the caller repeats values already there.

    Rows must not overlap (repeated offsets with identical columns are allowed, but storing one
    line many times is slow: pass ``lanes`` instead). Non-temporal
    stores are weakly ordered: call :func:`store_fence` before another thread reads ``dst``.
    """
    if not (_is_float32_c(src) and _is_float32_c(dst) and _is_float32_c(carry) and isinstance(offsets, types.Array)
            and offsets.dtype == types.int64):
        return None
    sig = types.void(src, types.int64, dst, offsets, types.int64, types.int64, types.boolean, carry, types.int64,
                     types.boolean)

    def codegen(context, builder, signature, args):
        src_v, start_v, dst_v, off_v, lanes_v, at_v, first_v, carry_v, carry_at_v, nt_v = args
        a = signature.args
        cols = _transpose(context, builder, _data(context, builder, a[0], src_v), start_v)
        dptr, optr = _data(context, builder, a[2], dst_v), _data(context, builder, a[3], off_v)
        cptr = _data(context, builder, a[7], carry_v)
        kept = []
        for b in range(WIDTH):
            kept.append(_vector_at(builder, cptr, builder.add(carry_at_v, ir.Constant(_I64, WIDTH * b))))

        def plain():  # the column as it is: unaligned ordinary stores
            for b in range(WIDTH):
                with _lane(builder, b, lanes_v):
                    p = _lane_pointer(builder, dptr, optr, b, at_v)
                    builder.store(cols[b], builder.bitcast(p, _F32XW.as_pointer()), align=4)

        if not _has_streams(context):
            plain()
        else:
            with builder.if_else(nt_v) as (streaming, cached):
                with streaming:
                    _stream_lines(builder, cols, kept, dptr, optr, at_v, first_v, lanes_v, _has_avx512(context))
                with cached:
                    plain()
        for b in range(WIDTH):
            builder.store(cols[b], kept[b], align=4)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def store_fence(typingctx):
    """A full memory fence: every earlier store, non-temporal ones included, is visible after it."""
    def codegen(context, builder, signature, args):
        if _has_streams(context):  # x86: sfence orders non-temporal stores
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse.sfence")
            builder.call(fn, [])
        builder.fence("seq_cst")
        return context.get_dummy_value()

    return types.void(), codegen


@intrinsic
def address(typingctx, arr):
    """The address of ``arr``'s first element, as an int64."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        return builder.ptrtoint(_data(context, builder, signature.args[0], args[0]), _I64)

    return types.int64(arr), codegen


@intrinsic
def store_line(typingctx, dst, at, value):
    """``dst.flat[at:at + 16] = value``: one non-temporal 64-byte store on x86 CPUs with AVX2
    (``dst.flat[at]`` must then be 64-byte aligned), an ordinary vector store elsewhere. For the
    benchmark's write-bandwidth ceiling."""
    if not _is_float32_c(dst):
        return None

    def codegen(context, builder, signature, args):
        dst_v, at_v, value_v = args
        p = builder.gep(_data(context, builder, signature.args[0], dst_v), [at_v])
        line = _splat(builder, value_v, _F32XW)
        if _has_streams(context):
            st = builder.store(line, builder.bitcast(p, _F32XW.as_pointer()), align=64)
            st.set_metadata("nontemporal", builder.module.add_metadata([ir.Constant(ir.IntType(32), _NT)]))
        else:
            builder.store(line, builder.bitcast(p, _F32XW.as_pointer()), align=4)
        return context.get_dummy_value()

    return types.void(dst, types.int64, types.float32), codegen


@intrinsic
def prefer_wide_vectors(typingctx):
    """Ask LLVM to vectorise the function this is called in with 512-bit vectors where the CPU
    has them (``"prefer-vector-width"="512"``; by default LLVM prefers 256-bit vectors on Intel
    CPUs with AVX-512, so a 16-lane loop became two AVX2-width halves). Emits no code; has no
    effect on CPUs without AVX-512. Call it in the body of a ``prange`` loop: numba compiles that
    body as a function of its own."""
    def codegen(context, builder, signature, args):
        try:  # llvmlite checks function attributes against a fixed list: add the string attribute as such
            set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        except Exception:  # noqa: BLE001 (a different llvmlite: keep its default vector width)
            pass
        return context.get_dummy_value()

    return types.void(), codegen


@intrinsic
def align_stack(typingctx):
    """Make the function this is called in realign its stack frame to 64 bytes in its prologue
    (LLVM ``"stackrealign"`` and ``alignstack(64)``). Emits no code where it is called; call it in
    the body of a ``prange`` loop, as :func:`prefer_wide_vectors`.

    Why: a kernel whose vector registers do not all fit spills some of them to its stack frame
    with unaligned 32-byte stores and reloads them soon after. The frame is only as aligned as
    the stack pointer the caller passed (16 bytes by the ABI), so depending on the depth of the
    Python call that started the kernel, those slots straddled cache lines for the thread that
    runs the first chunks, and the reloads waited for the stores: the skinning stage was up to
    1.7x slower at some call depths (benchmarks/RESULTS.md, "Why the constants").
    """
    def codegen(context, builder, signature, args):
        try:  # as in prefer_wide_vectors: llvmlite checks attributes against a fixed list
            set.add(builder.function.attributes, '"stackrealign"')
            builder.function.attributes.alignstack = 64
        except Exception:  # noqa: BLE001, S110 (a different llvmlite: keep the frame as the ABI gives it)
            pass
        return context.get_dummy_value()

    return types.void(), codegen


@intrinsic
def transpose16(typingctx, src, start, dst, dst_at):
    """``dst[dst_at + 16 * j + i] = src[start + 16 * i + j]`` for ``i, j < 16``: the 16 x 16 matrix
    at ``src[start:]`` (rows of 16) transposed into ``dst[dst_at:]`` (float32 arrays that must not
    overlap there)."""
    if not (_is_float32_c(src) and _is_float32_c(dst)):
        return None

    def codegen(context, builder, signature, args):
        src_v, start_v, dst_v, at_v = args
        cols = _transpose(context, builder, _data(context, builder, signature.args[0], src_v), start_v)
        dptr = _data(context, builder, signature.args[2], dst_v)
        for j, col in enumerate(cols):
            builder.store(col, _vector_at(builder, dptr, builder.add(at_v, ir.Constant(_I64, WIDTH * j))), align=4)
        return context.get_dummy_value()

    return types.void(src, types.int64, dst, types.int64), codegen


# Interleaving three vectors x, y, z of 16 into 48 floats x0 y0 z0 x1 ...: output element f is
# element f // 3 of vector f % 3; in the 64-element concatenation (x, y | z, z) that is
# f // 3 + 16 * (f % 3) (z taken from the second half: 32 + f // 3).
_XYZ = [f // 3 + (0, WIDTH, 2 * WIDTH)[f % 3] for f in range(3 * WIDTH)]
_XYZ_PARTS = [ir.Constant(_MASK, _XYZ[WIDTH * k: WIDTH * (k + 1)]) for k in range(3)]
_CAT = ir.Constant(ir.VectorType(ir.IntType(32), 2 * WIDTH), list(range(2 * WIDTH)))
# and the inverse: element h of vector c is element 3 h + c of the 48 floats (three vectors a, b,
# d: a two-source shuffle of (a, b) for the elements below 32, then one of that with d)
_FROM_AB = [[3 * h + c if 3 * h + c < 2 * WIDTH else 0 for h in range(WIDTH)] for c in range(3)]
_FROM_D = [[h if 3 * h + c < 2 * WIDTH else WIDTH + 3 * h + c - 2 * WIDTH for h in range(WIDTH)] for c in range(3)]


@intrinsic
def interleave3(typingctx, src, start, dst, at):
    """``dst[at + 3 * h + c] = src[start + 16 * c + h]`` for ``h < 16, c < 3``: three rows of 16
    (x, y, z) stored as 16 points x y z (48 floats, unaligned ordinary stores)."""
    if not (_is_float32_c(src) and _is_float32_c(dst)):
        return None

    def codegen(context, builder, signature, args):
        src_v, start_v, dst_v, at_v = args
        sptr = _data(context, builder, signature.args[0], src_v)
        x, y, z = (builder.load(_vector_at(builder, sptr, builder.add(start_v, ir.Constant(_I64, WIDTH * c))),
                                align=4) for c in range(3))
        xy = builder.shuffle_vector(x, y, _CAT)
        zz = builder.shuffle_vector(z, z, _CAT)
        dptr = _data(context, builder, signature.args[2], dst_v)
        for k in range(3):
            part = builder.shuffle_vector(xy, zz, _XYZ_PARTS[k])
            builder.store(part, _vector_at(builder, dptr, builder.add(at_v, ir.Constant(_I64, WIDTH * k))), align=4)
        return context.get_dummy_value()

    return types.void(src, types.int64, dst, types.int64), codegen


@intrinsic
def deinterleave3(typingctx, src, at, dst, dst_at):
    """``dst[dst_at + 16 * c + h] = src.flat[at + 3 * h + c]`` for ``h < 16, c < 3``: 16 points x y z
    (48 floats of a float32 array of any shape, C order) as three rows of 16."""
    if not (isinstance(src, types.Array) and src.dtype == types.float32 and src.layout == "C"
            and _is_float32_c(dst)):
        return None

    def codegen(context, builder, signature, args):
        src_v, at_v, dst_v, dst_at_v = args
        sptr = _data(context, builder, signature.args[0], src_v)
        a, b, d = (builder.load(_vector_at(builder, sptr, builder.add(at_v, ir.Constant(_I64, WIDTH * k))), align=4)
                   for k in range(3))
        dptr = _data(context, builder, signature.args[2], dst_v)
        for c in range(3):
            ab = builder.shuffle_vector(a, b, ir.Constant(_MASK, _FROM_AB[c]))
            row = builder.shuffle_vector(ab, d, ir.Constant(_MASK, _FROM_D[c]))
            builder.store(row, _vector_at(builder, dptr, builder.add(dst_at_v, ir.Constant(_I64, WIDTH * c))), align=4)
        return context.get_dummy_value()

    return types.void(src, types.int64, dst, types.int64), codegen


@intrinsic
def blend_rows(typingctx, src, joints, weights, v, k, dst, dst_at):
    """``dst[dst_at:dst_at + 16] = sum over i < k of weights[v, i] * src[16 * joints[v, i]:][:16]``,
    in that order, the first a product and each further one a fused multiply-add of 16 floats
    (as :func:`skin_lanes` sums them): vertex ``v``'s blended matrix
    when ``src`` holds one character's matrices as rows of 16. For ``k <= 4`` exactly four
    influences are read, without a loop: ``joints`` must have at least four columns, those past
    ``k`` weight 0 and a valid row (as :func:`systems.skinning.compact_influences` pads them)."""
    if not (_is_float32_c(src) and _is_float32_c(dst) and _is_c(joints, types.int32, 2)
            and _is_c(weights, types.float32, 2)):
        return None

    def codegen(context, builder, signature, args):
        src_v, j_v, w_v, v_v, k_v, dst_v, at_v = args
        a = signature.args
        sptr = _data(context, builder, a[0], src_v)
        jarr = context.make_array(a[1])(context, builder, j_v)
        wptr = _data(context, builder, a[2], w_v)
        width = cgutils.unpack_tuple(builder, jarr.shape, 2)[1]
        base = builder.mul(v_v, width)
        fma = _vector_fma(builder, _F32XW)
        acc = cgutils.alloca_once_value(builder, ir.Constant(_F32XW, [0.0] * WIDTH))

        def step(i, first=False):
            j = builder.sext(builder.load(builder.gep(jarr.data, [i])), _I64)
            w = builder.load(builder.gep(wptr, [i]))
            wv = _splat(builder, w, _F32XW)
            row = builder.load(_vector_at(builder, sptr, builder.mul(j, ir.Constant(_I64, WIDTH))), align=4)
            builder.store(builder.fmul(wv, row) if first else builder.call(fma, [wv, row, builder.load(acc)]), acc)

        with builder.if_else(builder.icmp_signed("<=", k_v, ir.Constant(_I64, 4)), likely=True) as (few, many):
            with few:  # four steps, those past k adding 0
                for t in range(4):
                    step(builder.add(base, ir.Constant(_I64, t)), t == 0)
            with many:
                step(base, True)
                with cgutils.for_range(builder, builder.sub(k_v, ir.Constant(_I64, 1))) as loop:
                    step(builder.add(builder.add(base, ir.Constant(_I64, 1)), loop.index))
        dptr = _data(context, builder, a[5], dst_v)
        builder.store(builder.load(acc), _vector_at(builder, dptr, at_v), align=4)
        return context.get_dummy_value()

    return types.void(src, joints, weights, types.int64, types.int64, dst, types.int64), codegen


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (float32; ``llvm.fma``, vectorised like any arithmetic). The
    skinning kernels spell their sums with it so that every way of computing a vertex (a block's
    lane, a single character's) rounds identically, whatever LLVM would contract by itself."""
    if not all(isinstance(x, types.Float) and x.bitwidth == 32 for x in (a, b, c)):
        return None

    def codegen(context, builder, signature, args):
        f = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.FloatType(), [ir.FloatType()] * 3),
                                           "llvm.fma.f32")
        return builder.call(f, list(args))

    return types.float32(types.float32, types.float32, types.float32), codegen


_F32X4 = ir.VectorType(ir.FloatType(), 4)


@intrinsic
def affine_product16(typingctx, model, i, j, inverse_bind, p, dst, at):
    """``dst[at + 4 r + c]`` = element ``(r, c)`` of the affine product ``model[i, j] @
    inverse_bind[p]`` (``model (n, J, 4, 4)``, ``inverse_bind (P, R, 4)`` with R = 3 or 4 rows of
    which the first three are read), for ``r < 3, c < 4``, and ``dst[at + 12: at + 16] = 0``:
    a skinning matrix as one vector of 16 (:func:`blend_rows`'s rows). Each row is computed four
    columns at a time, ``((m0 * b0 + m1 b1) + m2 b2)`` by fused multiply-adds (the ``b`` rows of
    ``inverse_bind[p]``) and ``+ m3`` in the last column (an exact product's translation part),
    without fast-math flags: the same floats however the caller was compiled."""
    if not (_is_c(model, types.float32, 4) and _is_c(inverse_bind, types.float32, 3) and _is_float32_c(dst)):
        return None

    def codegen(context, builder, signature, args):
        m_v, i_v, j_v, b_v, p_v, dst_v, at_v = args
        a = signature.args
        marr = context.make_array(a[0])(context, builder, m_v)
        joints = cgutils.unpack_tuple(builder, marr.shape, 4)[1]
        mptr = marr.data
        barr = context.make_array(a[3])(context, builder, b_v)
        bptr = barr.data
        dptr = _data(context, builder, a[5], dst_v)
        fma4 = _vector_fma(builder, _F32X4)
        m0 = builder.mul(builder.add(builder.mul(i_v, joints), j_v), ir.Constant(_I64, 16))
        b0 = builder.mul(p_v, builder.mul(cgutils.unpack_tuple(builder, barr.shape, 3)[1], ir.Constant(_I64, 4)))
        rows = [builder.load(_vector_at(builder, bptr, builder.add(b0, ir.Constant(_I64, 4 * k)), _F32X4), align=4)
                for k in range(3)]
        mask4 = ir.VectorType(ir.IntType(32), 4)
        for r in range(3):
            m = builder.load(_vector_at(builder, mptr, builder.add(m0, ir.Constant(_I64, 4 * r)), _F32X4), align=4)
            s = [builder.shuffle_vector(m, m, ir.Constant(mask4, [k] * 4)) for k in range(4)]
            v = builder.call(fma4, [s[2], rows[2], builder.call(fma4, [s[1], rows[1], builder.fmul(s[0], rows[0])])])
            t = builder.fadd(v, s[3])
            out = builder.shuffle_vector(v, t, ir.Constant(mask4, [0, 1, 2, 7]))
            builder.store(out, _vector_at(builder, dptr, builder.add(at_v, ir.Constant(_I64, 4 * r)), _F32X4), align=4)
        builder.store(ir.Constant(_F32X4, [0.0] * 4),
                      _vector_at(builder, dptr, builder.add(at_v, ir.Constant(_I64, 12)), _F32X4), align=4)
        return context.get_dummy_value()

    return types.void(model, types.int64, types.int64, inverse_bind, types.int64, dst, types.int64), codegen


# -- the skinning kernel's arithmetic, 16 lanes at a time -----------------------------------------
# numba's loops over the 16 lanes of a block carried, per vertex, runtime checks that the output
# and the palette rows do not overlap, and the row addresses: about 130 scalar instructions before
# two 8-lane iterations on AVX2. These intrinsics are the same arithmetic as straight-line vector
# code, in chunks of one register (8 floats with AVX2, 16 with AVX-512).

_FAST = ("fast",)


def _chunk(context) -> int:
    """Floats per vector register of the code being generated (8 without AVX-512)."""
    return WIDTH if _has_avx512(context) else WIDTH // 2


def _emit_ir(builder, m, p, q, vt):
    """Positions and unit normals of the points ``p`` and directions ``q`` (three vectors each)
    through the blended 3x4 matrices ``m`` (twelve vectors, row-major): six vectors x, y, z, nx,
    ny, nz. Every sum is a fused multiply-add, in the order of the scalar code it replaced; a zero
    normal stays zero."""
    fma = _vector_fma(builder, vt)
    sqrt = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt]), f"llvm.sqrt.v{vt.count}f32")

    def f(a, b, c):
        return builder.call(fma, [a, b, c], fastmath=_FAST)

    out = [f(m[4 * r + 2], p[2], f(m[4 * r + 1], p[1], f(m[4 * r], p[0], m[4 * r + 3]))) for r in range(3)]
    n = [f(m[4 * r + 2], q[2], f(m[4 * r + 1], q[1], builder.fmul(m[4 * r], q[0]))) for r in range(3)]
    length2 = f(n[2], n[2], f(n[1], n[1], builder.fmul(n[0], n[0])))
    zero = ir.Constant(vt, [0.0] * vt.count)
    inv = builder.fdiv(ir.Constant(vt, [1.0] * vt.count), builder.call(sqrt, [length2], fastmath=_FAST))
    inv = builder.select(builder.fcmp_ordered(">", length2, zero), inv, zero)
    return out + [builder.fmul(c, inv) for c in n]


def _store_lanes(builder, values, optr, o, o_normals, at):
    """``values`` (x, y, z, nx, ny, nz) at ``out[o + c * 16 + at]`` and ``out[o_normals + c * 16 + at]``."""
    for c, v in enumerate(values):
        base = o if c < 3 else o_normals
        i = builder.add(base, ir.Constant(_I64, WIDTH * (c % 3) + at))
        builder.store(v, _vector_at(builder, optr, i, v.type), align=4)


@intrinsic
def skin_lanes(typingctx, pal, count, joints, weights, v, px, py, pz, qx, qy, qz, out, o, o_normals):
    """Vertex ``v`` (bind position ``px, py, pz``, normal ``qx, qy, qz``) of the 16 characters of a
    block: ``out[o + 16 c + b]`` is coordinate c of character b's position, ``out[o_normals + 16 c
    + b]`` of its unit normal. ``pal (P, 12 * 16)`` holds the block's skinning matrices,
    ``pal[p, 16 e + b]`` element e of character b's 3x4 matrix p; the vertex's blended matrix is
    ``w0 * pal[j0]``, then ``fma(w_i, pal[j_i], .)`` for its other ``count`` influences
    (``joints, weights (V, K)``), all zero for none."""
    f32 = types.float32
    if not (_is_c(pal, f32, 2) and _is_c(joints, types.int32, 2) and _is_c(weights, f32, 2)
            and _is_c(out, f32, 1)):
        return None
    sig = types.void(pal, types.int64, joints, weights, types.int64, f32, f32, f32, f32, f32, f32, out,
                     types.int64, types.int64)

    def codegen(context, builder, signature, args):
        pal_v, k_v, j_v, w_v, v_v, px_v, py_v, pz_v, qx_v, qy_v, qz_v, out_v, o_v, on_v = args
        a = signature.args
        parr = context.make_array(a[0])(context, builder, pal_v)
        row = cgutils.unpack_tuple(builder, parr.shape, 2)[1]
        jarr = context.make_array(a[2])(context, builder, j_v)
        width = cgutils.unpack_tuple(builder, jarr.shape, 2)[1]
        wptr = _data(context, builder, a[3], w_v)
        optr = _data(context, builder, a[11], out_v)
        size = _chunk(context)
        vt = ir.VectorType(ir.FloatType(), size)
        base = builder.mul(v_v, width)
        p = [_splat(builder, x, vt) for x in (px_v, py_v, pz_v)]
        q = [_splat(builder, x, vt) for x in (qx_v, qy_v, qz_v)]
        accs = [cgutils.alloca_once(builder, vt) for _ in range(12)]
        fma = _vector_fma(builder, vt)

        def influence(i, first, at):
            j = builder.sext(builder.load(builder.gep(jarr.data, [builder.add(base, i)])), _I64)
            w = _splat(builder, builder.load(builder.gep(wptr, [builder.add(base, i)])), vt)
            start = builder.add(builder.mul(j, row), ir.Constant(_I64, at))
            for e in range(12):
                x = builder.load(_vector_at(builder, parr.data, builder.add(start, ir.Constant(_I64, WIDTH * e)), vt),
                                 align=4)
                acc = builder.fmul(w, x) if first else builder.call(fma, [w, x, builder.load(accs[e])],
                                                                    fastmath=_FAST)
                builder.store(acc, accs[e])

        def lanes(at):  # the blended matrices of lanes at .. at + size - 1, through to their outputs
            m = [builder.load(acc) for acc in accs]
            _store_lanes(builder, _emit_ir(builder, m, p, q, vt), optr, o_v, on_v, at)

        # one to four influences: straight-line code for each count (a loop's exit, taken after a
        # varying number of influences, was mispredicted: 1.4x slower for Fox's one or two;
        # measured before the kernel's frame was aligned, align_stack)
        end = builder.append_basic_block("skin_lanes.end")
        other = builder.append_basic_block("skin_lanes.other")
        switch = builder.switch(k_v, other)
        for k in range(1, 5):
            block = builder.append_basic_block(f"skin_lanes.k{k}")
            switch.add_case(ir.Constant(_I64, k), block)
            builder.position_at_end(block)
            for at in range(0, WIDTH, size):
                for i in range(k):
                    influence(ir.Constant(_I64, i), i == 0, at)
                lanes(at)
            builder.branch(end)
        builder.position_at_end(other)  # none, or more than four
        for at in range(0, WIDTH, size):
            with builder.if_else(builder.icmp_signed(">", k_v, ir.Constant(_I64, 0))) as (some, none):
                with some:
                    influence(ir.Constant(_I64, 0), True, at)
                    with cgutils.for_range(builder, builder.sub(k_v, ir.Constant(_I64, 1))) as loop:
                        influence(builder.add(loop.index, ir.Constant(_I64, 1)), False, at)
                with none:
                    for e in range(12):
                        builder.store(ir.Constant(vt, [0.0] * size), accs[e])
            lanes(at)
        builder.branch(end)
        builder.position_at_end(end)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def emit_lanes(typingctx, src, m_at, p_at, out, o, o_normals):
    """:func:`skin_lanes`'s output step for 16 vertices of one character (lane = vertex): the
    blended matrices are ``src[m_at + 16 e + h]`` (element e of vertex h's), the bind positions
    ``src[p_at + 16 c + h]`` and normals ``src[p_at + 16 (3 + c) + h]``; the same arithmetic, so a
    character skinned alone is bit for bit a block's lane."""
    if not (_is_c(src, types.float32, 1) and _is_c(out, types.float32, 1)):
        return None

    def codegen(context, builder, signature, args):
        src_v, m_v, p_v, out_v, o_v, on_v = args
        sptr = _data(context, builder, signature.args[0], src_v)
        optr = _data(context, builder, signature.args[3], out_v)
        size = _chunk(context)
        vt = ir.VectorType(ir.FloatType(), size)

        def load(start, e, at):
            return builder.load(_vector_at(builder, sptr, builder.add(start, ir.Constant(_I64, WIDTH * e + at)), vt),
                                align=4)

        for at in range(0, WIDTH, size):
            m = [load(m_v, e, at) for e in range(12)]
            p = [load(p_v, c, at) for c in range(3)]
            q = [load(p_v, 3 + c, at) for c in range(3)]
            _store_lanes(builder, _emit_ir(builder, m, p, q, vt), optr, o_v, on_v, at)
        return context.get_dummy_value()

    return types.void(src, types.int64, types.int64, out, types.int64, types.int64), codegen
