"""A 16 x 16 float32 transpose-and-store for the kernels, written as LLVM vector shuffles.

numba has no vector types, and LLVM does not turn a strided copy loop into shuffles: copying
the skinning kernel's staged outputs (lane = character) out to each character's row with scalar
loads and stores took twice as long as computing them. :func:`transpose_store` loads 16 rows of
16 floats, transposes them with four rounds of perfect-shuffle interleaves (64 two-source
shuffles: one ``vpermt2ps`` each with AVX-512, a few instructions each on AVX2 or NEON; LLVM
lowers the generic vector code to whatever the CPU has) and writes 16 contiguous runs of 16.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

WIDTH = 16

_F32XW = ir.VectorType(ir.FloatType(), WIDTH)
_I64 = ir.IntType(64)
_MASK = ir.VectorType(ir.IntType(32), WIDTH)
# interleave of the low halves (a0 b0 a1 b1 ...) and of the high halves of two vectors
_LOW = ir.Constant(_MASK, [x for i in range(WIDTH // 2) for x in (i, WIDTH + i)])
_HIGH = ir.Constant(_MASK, [x for i in range(WIDTH // 2, WIDTH) for x in (i, WIDTH + i)])
_ROUNDS = WIDTH.bit_length() - 1  # log2(WIDTH) perfect shuffles transpose a WIDTH x WIDTH matrix


@intrinsic
def transpose_store(typingctx, src, start, dst, offsets, at):
    """``dst.flat[offsets[b] + at + i] = src[start + 16 * i + b]`` for ``i, b < 16``.

    ``src`` and ``dst`` are C-contiguous float32 arrays, ``offsets`` an int64 array of at least 16
    element offsets into ``dst``. Nothing is bounds-checked: the caller guarantees every index.
    Equal offsets are allowed (the stores go in order of ``b``).
    """
    if not (isinstance(src, types.Array) and src.dtype == types.float32 and src.layout == "C"
            and isinstance(dst, types.Array) and dst.dtype == types.float32 and dst.layout == "C"
            and isinstance(offsets, types.Array) and offsets.dtype == types.int64):
        return None
    sig = types.void(src, types.int64, dst, offsets, types.int64)

    def codegen(context, builder, signature, args):
        src_v, start_v, dst_v, off_v, at_v = args
        start_v = context.cast(builder, start_v, signature.args[1], types.int64)
        at_v = context.cast(builder, at_v, signature.args[4], types.int64)
        sptr = context.make_array(signature.args[0])(context, builder, src_v).data
        dptr = context.make_array(signature.args[2])(context, builder, dst_v).data
        optr = context.make_array(signature.args[3])(context, builder, off_v).data
        rows = []
        for i in range(WIDTH):
            p = builder.gep(sptr, [builder.add(start_v, ir.Constant(_I64, WIDTH * i))])
            rows.append(builder.load(builder.bitcast(p, _F32XW.as_pointer()), align=4))
        for _ in range(_ROUNDS):
            half = WIDTH // 2
            rows = [builder.shuffle_vector(rows[i], rows[i + half], mask)
                    for i in range(half) for mask in (_LOW, _HIGH)]
        for b in range(WIDTH):
            offset = builder.load(builder.gep(optr, [ir.Constant(_I64, b)]))
            p = builder.gep(dptr, [builder.add(offset, at_v)])
            builder.store(rows[b], builder.bitcast(p, _F32XW.as_pointer()), align=4)
        return context.get_dummy_value()

    return sig, codegen
