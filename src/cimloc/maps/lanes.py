"""Vector-lane steps of the HMGM likelihood passes (:mod:`cimloc.maps.hmgm_likelihood`), written as
LLVM vector code because the loop vectorizer leaves them scalar.

- :func:`pow2`: ``2^k`` from its exponent bits (a shift and a no-op cast, where ``ldexp`` is a call).
- :func:`lanes_max`: the largest of ``w[0, :n]``, one running maximum per lane.  A maximum in
  order keeps the first of equal values; per lane it may keep another, which differs only in the
  sign of a zero (and no use of it in the passes depends on that sign).  NaNs are skipped in both.
- :func:`compress_terms`: the columns of a block of :data:`LANES` whose term is kept, in order,
  into consecutive columns of another array, by one vector compress per row (AVX-512's
  ``vcompresspd``; LLVM's generic ``llvm.experimental.vector.compress``, so other targets get a
  slower expansion, not an error), in place of a scalar copy (four stores a candidate and a
  branch-free count).

The last two compute exactly the float operations of their scalar forms (a subtraction and a
comparison, selects), so the passes' results do not change by a bit.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["LANES", "compress_terms", "lanes_max", "pow2"]

#: The vector width (float64 lanes of AVX-512) the likelihood passes are padded to.
LANES = 8

_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_VEC = ir.VectorType(ir.DoubleType(), LANES)
_IVEC = ir.VectorType(_I64, LANES)


@intrinsic
def _f64_bits(typingctx, bits):
    """The float64 whose IEEE bits are the int64 ``bits`` (a no-op cast, vectorizes)."""
    if not isinstance(bits, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@njit(cache=True, inline="always")
def pow2(k):
    """``2^k`` exactly for ``-1022 <= k <= 1023``, from its exponent bits."""
    return _f64_bits(np.int64(k + 1023) << 52)


def _is_c2d(a) -> bool:
    return isinstance(a, types.Array) and a.ndim == 2 and a.dtype == types.float64 and a.layout == "C"


def _splat(builder, x, vt):
    v = ir.Constant(vt, ir.Undefined)
    for lane in range(LANES):
        v = builder.insert_element(v, x, ir.Constant(_I32, lane))
    return v


def _row_vec(builder, arr, row, col):
    """A pointer to ``arr[row, col:col + LANES]`` as a vector (``arr`` a C-contiguous 2-d float64 array)."""
    ncol = builder.extract_value(arr.shape, 1)
    p = builder.gep(arr.data, [builder.add(builder.mul(ir.Constant(_I64, row), ncol), col)])
    return builder.bitcast(p, _VEC.as_pointer())


def _max(builder, a, b):
    """``max(a, b)`` as Numba's builtin: ``b if b > a else a``."""
    return builder.select(builder.fcmp_ordered(">", b, a), b, a)


@intrinsic
def lanes_max(typingctx, w, n_pad):
    """``max(w[0, :n_pad])`` (``-inf`` for none; ``n_pad`` a multiple of :data:`LANES`)."""
    if not _is_c2d(w):
        return None

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        acc = cgutils.alloca_once_value(builder, _splat(builder, ir.Constant(ir.DoubleType(), float("-inf")), _VEC))
        with cgutils.for_range_slice(builder, ir.Constant(_I64, 0), args[1], ir.Constant(_I64, LANES)) as (t, _):
            v = builder.load(_row_vec(builder, arr, 0, t), align=8)
            builder.store(_max(builder, builder.load(acc), v), acc)
        v = builder.load(acc)
        lane = [builder.extract_element(v, ir.Constant(_I32, i)) for i in range(LANES)]
        while len(lane) > 1:
            lane = [_max(builder, lane[i], lane[i + 1]) for i in range(0, len(lane), 2)]
        return lane[0]

    return types.float64(w, types.int64), codegen


@intrinsic
def compress_terms(typingctx, w, buf, t, n, k, top, neg_skip):
    """Columns ``t + l < n`` (``l < LANES``) of ``w[0:4]`` with ``w[0, t + l] - top > neg_skip``, in
    order, into ``buf[0:4, k:]``: ``w[0] - top`` into ``buf[0]``, ``w[1:4]`` as they are.

    ``LANES`` columns are written from ``k`` (those past the count are zeros); ``w`` must have
    ``LANES`` columns from ``t``.  Returns the count.
    """
    if not (_is_c2d(w) and _is_c2d(buf)):
        return None

    def codegen(context, builder, signature, args):
        w_val, buf_val, t_val, n_val, k_val, top_val, ns_val = args
        src = context.make_array(signature.args[0])(context, builder, w_val)
        dst = context.make_array(signature.args[1])(context, builder, buf_val)
        du = builder.fsub(builder.load(_row_vec(builder, src, 0, t_val), align=8), _splat(builder, top_val, _VEC))
        keep = builder.fcmp_ordered(">", du, _splat(builder, ns_val, _VEC))
        lanes = builder.add(_splat(builder, t_val, _IVEC), ir.Constant(_IVEC, list(range(LANES))))
        keep = builder.and_(keep, builder.icmp_signed("<", lanes, _splat(builder, n_val, _IVEC)))
        fnty = ir.FunctionType(_VEC, [_VEC, ir.VectorType(ir.IntType(1), LANES), _VEC])
        compress = cgutils.get_or_insert_function(builder.module, fnty, "llvm.experimental.vector.compress.v8f64")
        for row in range(4):
            v = du if row == 0 else builder.load(_row_vec(builder, src, row, t_val), align=8)
            packed = builder.call(compress, [v, keep, ir.Constant(_VEC, None)])
            builder.store(packed, _row_vec(builder, dst, row, k_val), align=8)
        i8 = ir.IntType(LANES)
        popcount = cgutils.get_or_insert_function(builder.module, ir.FunctionType(i8, [i8]), "llvm.ctpop.i8")
        return builder.zext(builder.call(popcount, [builder.bitcast(keep, i8)]), _I64)

    sig = types.int64(w, buf, types.int64, types.int64, types.int64, types.float64, types.float64)
    return sig, codegen
