"""Branch-free elementary functions for vectorised njit lane loops.

numba lowers ``math.sin``/``math.cos`` to libm calls, which LLVM cannot vectorise; a lane loop
that calls them runs one lane at a time.  The functions here use only arithmetic, ``np.floor``
(``llvm.floor`` -> ``vrndscalepd``) and exact 0/1 arithmetic selects, so a loop
``for b in range(B)`` that calls them is compiled to packed AVX2/AVX-512 code.  They are
``inline='always'`` njit functions; call them from other njit code.  No ``fastmath``: every
operation is IEEE-rounded, so a lane gives the same bits whether it is computed in a SIMD
register or alone (B = 1 and B = 8 agree bit for bit).

``fma(a, b, c)``
    ``a * b + c`` with one rounding (``llvm.fma.f64``), deterministic and vectorisable.

``sincos(x) -> (sin x, cos x)``
    Cody-Waite reduction ``r = x - k pi/2`` with ``k = floor(x 2/pi + 1/2)`` and pi/2 split into
    33 + 33 + 53 bits (fdlibm's ``pio2_1``, ``pio2_2``, ``pio2_2t``): ``k pio2_1`` and ``k pio2_2``
    are exact for ``|k| < 2**20``, i.e. ``|x| < 1.6e6``.  Then fdlibm's minimax kernels on
    ``|r| <= pi/4`` (sin: degree 13, cos: degree 14, both below 2**-58 relative), and the
    quadrant ``k mod 4`` (from the bits of ``int64(k)``) applied with selects and signs ``+-1``
    (the same bits as the exact arithmetic selects ``o*c + (1-o)*s`` it replaced).  Measured
    against numpy (tests/fo_robot_sim/test_fastmath.py): max abs error
    about 2.2e-16 over |x| < 1e3, about 4e-16 up to |x| < 1e5 (absolute error grows like
    |x| * 2**-80 from the reduction; relative error near the zeros of sin/cos is about 1e-16 /
    |sin x|, as for any absolute-accurate reduction at this precision).  NaN/inf give NaN.

``sign(x)``
    ``np.sign`` of a float (1, -1, 0; NaN for NaN), compiled to compares and blends.
"""
import numpy as np
import numba
from numba.core import cgutils, types
from numba.core import compiler as _numba_compiler
from numba.extending import intrinsic

__all__ = ['fma', 'sincos', 'sin', 'cos', 'sign', 'prefer_512', 'SINCOS_MAX_ARG',
           'NOALIAS_PIPELINE', 'data_ptr', 'stack_f64', 'zeros_aligned', 'CACHE_LINE',
           'fetch_add', 'select']

# |x| below which the three-part reduction is exact-product (k < 2**20)
SINCOS_MAX_ARG = 1.6e6
# |k| below which sincos takes the quadrant from int64(k)
_K_INT = 1.0e18

_INVPIO2 = 6.36619772367581382433e-01    # 2/pi
_PIO2_1 = 1.57079632673412561417e+00     # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11     # next 33 bits
_PIO2_2T = 2.02226624879595063154e-21    # pi/2 - (pio2_1 + pio2_2)

# fdlibm __kernel_sin: sin(r) = r + r^3 (S1 + z S2 + ... + z^5 S6), z = r^2, |r| <= pi/4
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
# fdlibm __kernel_cos: cos(r) = 1 - z/2 + z^2 (C1 + z C2 + ... + z^5 C6)
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (``llvm.fma.f64``: ``vfmadd`` on x86-64, vectorised as
    ``vfmadd...pd``).  IEEE-754 fused multiply-add is exactly specified, so a lane gives the
    same bits in a vector register or alone -- unlike ``fastmath`` contraction, which LLVM may
    apply differently to the vector body and a scalar remainder.  Arguments are cast to
    float64."""
    for t in (a, b, c):
        if not isinstance(t, (types.Float, types.Integer, types.Boolean)):
            return None
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, sig, args):
        return builder.fma(args[0], args[1], args[2])
    return sig, codegen


@intrinsic
def select(typingctx, cond, a, b):
    """``a if cond else b`` for float64 values as one LLVM ``select`` (no branch). numba lowers a
    conditional expression as control flow, and LLVM has to turn every such diamond back into
    a select before it can vectorise: in the plant's 8-lane loop (five a sincos) that took
    the engine's compile from ~80 to ~270 s.  The value is the same."""
    if not isinstance(cond, types.Boolean):
        return None
    for t in (a, b):
        if not isinstance(t, (types.Float, types.Integer)):
            return None
    sig = types.float64(cond, types.float64, types.float64)

    def codegen(context, builder, sig, args):
        return builder.select(args[0], args[1], args[2])
    return sig, codegen


@numba.njit(inline='always', error_model='numpy')
def _sincos_reduced(x):
    """(sin r, cos r, k) with x = r + k pi/2, |r| <= pi/4 (k integral-valued)."""
    k = np.floor(x * _INVPIO2 + 0.5)
    # k pio2_1 and k pio2_2 are exact products (33-bit constants, |k| < 2**20): the first two
    # fma are plain exact subtractions, the third rounds once
    r = fma(-k, _PIO2_2T, fma(-k, _PIO2_2, fma(-k, _PIO2_1, x)))
    z = r * r
    ps = fma(z, fma(z, fma(z, fma(z, fma(z, _S6, _S5), _S4), _S3), _S2), _S1)
    s = fma(r * z, ps, r)
    pc = fma(z, fma(z, fma(z, fma(z, fma(z, _C6, _C5), _C4), _C3), _C2), _C1)
    hz = 0.5 * z
    w = 1.0 - hz
    # fdlibm's compensated 1 - z/2: w + ((1 - w) - hz) recovers the rounding of 1 - hz
    c = w + fma(z * z, pc, (1.0 - w) - hz)
    return s, c, k


@numba.njit(inline='always', error_model='numpy')
def sincos(x):
    """(sin x, cos x), branch-free and vectorisable; see the module docstring for accuracy."""
    s, c, k = _sincos_reduced(x)
    # quadrant k mod 4 from the integer k (two's complement: its low bits are k mod 4 for
    # negative k too; k is set to 0 where it is not finite or too large for an int64, where
    # the result is NaN or far outside the accuracy range anyway); then sin x = +-(s or c),
    # cos x = +-(c or s).  c >= cos(pi/4) is never zero and s is zero only with r, so
    # "select, then + 0.0" is exactly the arithmetic select odd c + (1 - odd) s with floors
    # this replaced (whose x*0 term turned a -0.0 into +0.0), and the signs are products
    # with +-1 as there: the same bits for every finite |x| < 2**53 pi / 2 (tested; beyond,
    # the floors' k + 1 rounded), with fewer vector operations (no floor, no 0/1 weights)
    # (selects, not conditional expressions: see select)
    ki = np.int64(select(abs(k) < _K_INT, k, 0.0))
    odd = (ki & 1) != 0
    m_s = select((ki & 2) != 0, -1.0, 1.0)
    m_c = select(((ki + 1) & 2) != 0, -1.0, 1.0)
    return m_s * (select(odd, c, s) + 0.0), m_c * (select(odd, s, c) + 0.0)


@numba.njit(inline='always', error_model='numpy')
def sin(x):
    return sincos(x)[0]


@numba.njit(inline='always', error_model='numpy')
def cos(x):
    return sincos(x)[1]


@numba.njit(inline='always', error_model='numpy')
def sign(x):
    """np.sign for a float: 1.0, -1.0, 0.0 (NaN for NaN); LLVM lowers it to selects."""
    return np.sign(x)


def target_has_avx512() -> bool:
    """Whether numba compiles for a target with AVX-512 (its CPU features, as its cache keys;
    honours ``NUMBA_CPU_FEATURES``). Where a kernel's best form depends on it (the control
    step's fast path, the plant's 8-lane step), the choice is a compile-time constant."""
    from numba.core import config
    from numba.core.codegen import get_host_cpu_features
    feats = config.CPU_FEATURES if config.CPU_FEATURES is not None else get_host_cpu_features()
    return '+avx512f' in feats.split(',')


@intrinsic
def prefer_512(typingctx):
    """Ask LLVM for 512-bit vectors in the enclosing njit function (string attribute
    ``"prefer-vector-width"="512"``; by default LLVM uses 256-bit vectors on AVX-512 CPUs).
    Call it first thing in a kernel. A no-op where AVX-512 is absent or if llvmlite refuses the
    attribute; per-lane arithmetic is unchanged either way. (Used by the plant and control kernels.)"""
    def codegen(context, builder, sig, args):
        try:
            set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        except Exception:   # pragma: no cover - future llvmlite
            pass
        return context.get_dummy_value()
    return types.none(), codegen


# ----------------------------------------------------------------------------- pointers
@intrinsic
def stack_f64(typingctx, n):
    """Pointer to ``n`` (a literal int) float64 slots on the stack (entry-block alloca)."""
    if not isinstance(n, types.IntegerLiteral):
        return None
    size = n.literal_value

    def codegen(context, builder, sig, args):
        return cgutils.alloca_once(builder, context.get_value_type(types.float64), size=size)
    return types.CPointer(types.float64)(n), codegen


@intrinsic
def fetch_add(typingctx, arr, i, v):
    """Atomically add ``v`` to ``arr[i]`` (an int64 array, ``i`` unchecked) and return the old
    value (LLVM ``atomicrmw add``, sequentially consistent): a work counter that the threads of
    a ``prange`` share, so each takes the next item when it is free (dynamic scheduling)."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.int64
            and isinstance(i, types.Integer) and isinstance(v, types.Integer)):
        return None
    sig = types.int64(arr, i, v)

    def codegen(context, builder, sig, args):
        a = context.make_array(sig.args[0])(context, builder, args[0])
        idx = context.cast(builder, args[1], sig.args[1], types.intp)
        val = context.cast(builder, args[2], sig.args[2], types.int64)
        return builder.atomic_rmw('add', builder.gep(a.data, [idx]), val, 'seq_cst')
    return sig, codegen


#: bytes of a cache line, and of one 512-bit vector of 8 float64 lanes.
CACHE_LINE = 64


@intrinsic
def zeros_aligned(typingctx, n0, n1, n2):
    """``np.zeros((n0, n1, n2))`` (float64, C order) whose data starts on a cache line (64 bytes).

    numpy and numba align arrays to 32 bytes only (both give 32 mod 64 on this machine), so the
    8-lane rows (64 bytes) of a lanes-last buffer straddle two cache lines and every 512-bit load
    or store of a row is a split access, which the load ports pay twice.  Measured with
    ``benchmarks/bench_control.py --align --with-plant``: control_step FOPTID at B = 8 takes
    19.4 ns per candidate-step on 32-mod-64 buffers and 12.8 ns on aligned ones (PID 5.3 / 4.1),
    a closed-loop step with the plant 31.2 / 24.2 ns.  The array is
    an ordinary NRT allocation (numba's own ``np.empty`` lowering, asked for 64-byte alignment),
    so it is freed like any other; arithmetic and results are unchanged."""
    if not all(isinstance(t, types.Integer) for t in (n0, n1, n2)):
        return None
    arrtype = types.Array(types.float64, 3, 'C')

    def codegen(context, builder, sig, args):
        from numba.np.arrayobj import _empty_nd_impl
        from numba.core.imputils import impl_ret_new_ref
        shapes = [context.cast(builder, a, t, types.intp) for a, t in zip(args, sig.args)]
        context.get_preferred_array_alignment = lambda ty: CACHE_LINE   # this call only
        try:
            ary = _empty_nd_impl(context, builder, arrtype, shapes)
        finally:
            del context.get_preferred_array_alignment
        cgutils.memset(builder, ary.data, builder.mul(ary.itemsize, ary.nitems), 0)
        return impl_ret_new_ref(context, builder, arrtype, ary._getvalue())
    return arrtype(n0, n1, n2), codegen


@intrinsic
def data_ptr(typingctx, arr):
    """``arr.data`` as a float64 pointer.  The kernels check shapes and C-contiguity first,
    then hand pointers and sizes to the ``*_ptr`` workers: with no array variables there,
    numba keeps no NRT incref/decref pairs (atomics, ~80 ns a call) around the loops, and
    ``p[i * B + l]`` is a plain contiguous access (``arr[i, c0 + l]`` is lowered with a
    negative-index select that LLVM vectorises as gathers/scatters)."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.float64):
        return None
    sig = types.CPointer(types.float64)(arr)

    def codegen(context, builder, sig, args):
        return context.make_array(sig.args[0])(context, builder, args[0]).data
    return sig, codegen


# ----------------------------------------------------------------------------- pipelines
class _NoAliasCompiler(_numba_compiler.Compiler):
    """Numba's default pipeline with ``noalias`` array arguments and no NRT refcounting, for
    per-step kernels that take arrays, allocate nothing and call no other jitted function that
    does (numba compiles their callees with the same flags).

    * ``noalias``: otherwise LLVM must assume that the arrays overlap, guards every lane loop
      with run-time overlap checks and, for short loops, falls back to scalar code.  Contract
      for callers: within one call, an array the kernel writes overlaps no other argument.
    * no NRT: numba increfs every array argument on entry and decrefs it on exit, and its
      pruning pass keeps the pairs in kernels with loops.  Each is an atomic (``lock xadd``)
      that also drains the out-of-order window: about 70 ns per call of a five-array kernel,
      paid every 1 ms step of every 8-lane chunk of the tuner.  Borrowing the arguments is safe
      because such a kernel creates, keeps and returns no arrays.

    Arithmetic is unchanged (no fastmath): results are bit for bit those of the default
    pipeline."""

    def __init__(self, typingctx, targetctx, library, args, return_type, flags, locals):
        flags = flags.copy()
        flags.nrt = False
        flags.noalias = True
        super().__init__(typingctx, targetctx, library, args, return_type, flags, locals)


#: ``pipeline_class`` of the per-step kernels (numba's default where these flags are missing).
NOALIAS_PIPELINE = (_NoAliasCompiler if all(hasattr(_numba_compiler.Flags, f) for f in ('nrt', 'noalias'))
                    else _numba_compiler.Compiler)


# ----------------------------------------------------------------------------- 8-lane vectors
# A value type for one 512-bit vector of 8 float64 lanes (``f64x8``, LLVM ``<8 x double>``) and
# its lane mask (``m8``, ``<8 x i1>``), with the few operations the engine's per-step lane
# loops need.  numba's loop vectoriser leaves such short loops over pointer or strided rows
# scalar (and LLVM turns their selects into branches); written with these, a lane loop is a
# handful of vector instructions.  Each operation is the IEEE operation numba would emit for
# one lane (``fsub``, ``fmul``, ``llvm.fabs``, ``fcmp olt``/``ole``/``ogt``, ``select``), so the
# lanes get the bits of the scalar loop they replace.
from numba.core.datamodel import models as _models
from numba.extending import register_model as _register_model
# llvmlite's IR builder as numba itself imports it (numba pins the llvmlite it runs on)
from numba.core.cgutils import ir as _ir

VLANES = 8


class _F64x8(types.Type):
    def __init__(self):
        super().__init__(name='f64x8')


class _M8(types.Type):
    def __init__(self):
        super().__init__(name='m8')


f64x8 = _F64x8()
m8 = _M8()
_V8_IR = _ir.VectorType(_ir.DoubleType(), VLANES)
_M8_IR = _ir.VectorType(_ir.IntType(1), VLANES)


@_register_model(_F64x8)
class _F64x8Model(_models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, _V8_IR)


@_register_model(_M8)
class _M8Model(_models.PrimitiveModel):
    def __init__(self, dmm, fe_type):
        super().__init__(dmm, fe_type, _M8_IR)


def ir_v8_ptr(builder, p, i):
    """IR: ``p + i`` (``p`` a double pointer, ``i`` an int64) as a ``<8 x double>`` pointer."""
    return builder.bitcast(builder.gep(p, [i]), _V8_IR.as_pointer())


def ir_v8_splat(builder, x):
    """IR: the double ``x`` in all 8 lanes."""
    v = builder.insert_element(_ir.Constant(_V8_IR, _ir.Undefined), x,
                               _ir.Constant(_ir.IntType(32), 0))
    return builder.shuffle_vector(v, _ir.Constant(_V8_IR, _ir.Undefined),
                                  _ir.Constant(_ir.VectorType(_ir.IntType(32), VLANES),
                                               [0] * VLANES))


def ir_v8_fma(builder, a, b, c):
    """IR: lane-wise ``a * b + c`` rounded once (``llvm.fma.v8f64``)."""
    fn = cgutils.get_or_insert_function(builder.module, _ir.FunctionType(_V8_IR, [_V8_IR] * 3),
                                        'llvm.fma.v8f64')
    return builder.call(fn, [a, b, c])


@intrinsic
def v8_load(typingctx, p, i):
    """The 8 float64 at ``p[i] .. p[i + 7]`` (``p`` a float64 pointer, any alignment)."""
    if not (isinstance(p, types.CPointer) and p.dtype == types.float64
            and isinstance(i, types.Integer)):
        return None

    def codegen(context, builder, sig, args):
        i64 = context.cast(builder, args[1], sig.args[1], types.intp)
        return builder.load(ir_v8_ptr(builder, args[0], i64), align=8)
    return f64x8(p, i), codegen


@intrinsic
def v8_store(typingctx, p, i, v):
    """``p[i] .. p[i + 7] = v``."""
    if not (isinstance(p, types.CPointer) and p.dtype == types.float64
            and isinstance(i, types.Integer) and v == f64x8):
        return None

    def codegen(context, builder, sig, args):
        i64 = context.cast(builder, args[1], sig.args[1], types.intp)
        builder.store(args[2], ir_v8_ptr(builder, args[0], i64), align=8)
        return context.get_dummy_value()
    return types.none(p, i, v), codegen


@intrinsic
def v8_splat(typingctx, x):
    """``x`` in every lane."""
    if not isinstance(x, (types.Float, types.Integer)):
        return None

    def codegen(context, builder, sig, args):
        return ir_v8_splat(builder, context.cast(builder, args[0], sig.args[0], types.float64))
    return f64x8(x), codegen


def _v8_binary(name, emit, out=f64x8):
    def typer(typingctx, a, b):
        if not (a == f64x8 and b == f64x8):
            return None

        def codegen(context, builder, sig, args):
            return emit(builder, args[0], args[1])
        return out(a, b), codegen
    typer.__name__ = name
    typer.__doc__ = f'Lane-wise ``{name}``.'
    return intrinsic(typer)


v8_add = _v8_binary('v8_add', lambda b, x, y: b.fadd(x, y))
v8_sub = _v8_binary('v8_sub', lambda b, x, y: b.fsub(x, y))
v8_mul = _v8_binary('v8_mul', lambda b, x, y: b.fmul(x, y))
v8_lt = _v8_binary('v8_lt', lambda b, x, y: b.fcmp_ordered('<', x, y), m8)
v8_le = _v8_binary('v8_le', lambda b, x, y: b.fcmp_ordered('<=', x, y), m8)
v8_gt = _v8_binary('v8_gt', lambda b, x, y: b.fcmp_ordered('>', x, y), m8)


@intrinsic
def v8_abs(typingctx, a):
    """Lane-wise ``abs`` (``llvm.fabs``)."""
    if a != f64x8:
        return None

    def codegen(context, builder, sig, args):
        fn = cgutils.get_or_insert_function(builder.module, _ir.FunctionType(_V8_IR, [_V8_IR]),
                                            'llvm.fabs.v8f64')
        return builder.call(fn, [args[0]])
    return f64x8(a), codegen


@intrinsic
def m8_and(typingctx, a, b):
    """Lane-wise ``a & b`` of two masks."""
    if not (a == m8 and b == m8):
        return None

    def codegen(context, builder, sig, args):
        return builder.and_(args[0], args[1])
    return m8(a, b), codegen


@intrinsic
def v8_where(typingctx, m, a, b):
    """Lane-wise ``a if m else b``."""
    if not (m == m8 and a == f64x8 and b == f64x8):
        return None

    def codegen(context, builder, sig, args):
        return builder.select(args[0], args[1], args[2])
    return f64x8(m, a, b), codegen


@intrinsic
def m8_count(typingctx, m):
    """The number of true lanes of ``m`` (int64)."""
    if m != m8:
        return None

    def codegen(context, builder, sig, args):
        i8 = _ir.IntType(8)
        bits = builder.bitcast(args[0], i8)
        fn = cgutils.get_or_insert_function(builder.module, _ir.FunctionType(i8, [i8]),
                                            'llvm.ctpop.i8')
        return builder.zext(builder.call(fn, [bits]), _ir.IntType(64))
    return types.int64(m), codegen
