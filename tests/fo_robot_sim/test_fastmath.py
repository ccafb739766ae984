"""fo_robot_sim.fastmath: branch-free sincos, fma, sign (against numpy / exact arithmetic)."""
import re

import numba
import numpy as np
import pytest

from fo_robot_sim.fastmath import CACHE_LINE, data_ptr, fma, sincos, sign, sin, cos, zeros_aligned


@numba.njit(error_model='numpy')
def _sincos_lanes(x, s, c):
    for i in range(x.shape[0]):
        a, b = sincos(x[i])
        s[i] = a
        c[i] = b


@numba.njit(error_model='numpy')
def _sincos_one(x):
    return sincos(x)


@numba.njit(error_model='numpy')
def _fma(a, b, c):
    return fma(a, b, c)


@numba.njit(error_model='numpy')
def _sign_lanes(x, out):
    for i in range(x.shape[0]):
        out[i] = sign(x[i])


@numba.njit(error_model='numpy')
def _sin_cos(x):
    return sin(x), cos(x)


def _eval(x):
    x = np.ascontiguousarray(x, dtype=np.float64)
    s = np.empty_like(x)
    c = np.empty_like(x)
    _sincos_lanes(x, s, c)
    return s, c


@pytest.mark.parametrize('R', [1.0, 4.0, 10.0, 1e3, 1e5])
def test_sincos_matches_numpy_to_1e_15(R):
    x = np.random.default_rng(int(R)).uniform(-R, R, 400_000)
    s, c = _eval(x)
    assert np.abs(s - np.sin(x)).max() <= 1e-15
    assert np.abs(c - np.cos(x)).max() <= 1e-15
    # measured: 1.1e-16 (one half-ulp of 1) everywhere in this range
    if R <= 1e3:
        assert np.abs(s - np.sin(x)).max() <= 2.3e-16
        assert np.abs(c - np.cos(x)).max() <= 2.3e-16


def test_sincos_near_quadrant_boundaries_and_special_values():
    k = np.arange(-700, 701)
    base = k * (np.pi / 4)
    x = np.concatenate([base, np.nextafter(base, np.inf), np.nextafter(base, -np.inf),
                        base + 1e-9, base - 1e-9,
                        [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-8, np.pi, -np.pi, 1e6, -1e6]])
    s, c = _eval(x)
    assert np.abs(s - np.sin(x)).max() <= 1e-15
    assert np.abs(c - np.cos(x)).max() <= 1e-15
    # tiny arguments: sin x = x exactly, cos x = 1 exactly
    s, c = _eval(np.array([1e-300, -1e-300, 5e-324, 0.0]))
    assert np.array_equal(s, [1e-300, -1e-300, 5e-324, 0.0])
    assert np.array_equal(c, [1.0, 1.0, 1.0, 1.0])
    s, c = _eval(np.array([np.nan, np.inf, -np.inf]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))


def test_sincos_identity_and_scalar_helpers():
    x = np.random.default_rng(3).uniform(-50, 50, 10_000)
    s, c = _eval(x)
    assert np.abs(s * s + c * c - 1.0).max() < 5e-16
    for xi in x[:20]:
        a, b = _sin_cos(xi)
        assert abs(a - np.sin(xi)) <= 2.3e-16 and abs(b - np.cos(xi)) <= 2.3e-16


def test_vector_lanes_equal_scalar_calls_bitwise():
    x = np.random.default_rng(7).uniform(-1e3, 1e3, 1001)
    s, c = _eval(x)
    one = np.array([_sincos_one(v) for v in x])
    assert np.array_equal(one[:, 0], s) and np.array_equal(one[:, 1], c)


def test_fma_is_fused():
    e = 2.0 ** -30
    # (1 + e)(1 - e) - 1 = -e^2 exactly; the unfused product rounds to 1 and gives 0
    assert _fma(1.0 + e, 1.0 - e, -1.0) == -(e * e)
    assert (1.0 + e) * (1.0 - e) - 1.0 == 0.0
    assert _fma(2.0, 3.0, 4.0) == 10.0
    assert _fma(3, 4, 5) == 17.0                      # integers are cast
    assert np.isnan(_fma(np.inf, 0.0, 1.0))


def test_sign():
    x = np.array([3.0, -2.0, 0.0, -0.0, 1e-320, -1e-320, np.inf, -np.inf, np.nan])
    out = np.empty_like(x)
    _sign_lanes(x, out)
    assert np.array_equal(out[:8], [1, -1, 0, 0, 1, -1, 1, -1])
    assert np.isnan(out[8])


def test_sincos_loop_is_vectorised_without_libm_calls():
    asm = _sincos_lanes.inspect_asm(_sincos_lanes.signatures[0])
    assert not re.search(r'call\w*\s+\S*(sin|cos)\b', asm)
    packed = re.findall(r'\tv(?:mul|add|sub|fmadd\w*|rndscale)pd\s+[^\n]*%[yz]mm', asm)
    assert len(packed) > 20, 'expected packed AVX2/AVX-512 arithmetic in the lane loop'


@numba.njit
def _aligned_many(n1s):
    out = np.empty((n1s.size, 3), np.int64)
    for i in range(n1s.size):
        a = zeros_aligned(3, n1s[i], 8)
        out[i, 0] = a.ctypes.data % CACHE_LINE
        out[i, 1] = a.size
        out[i, 2] = int(np.abs(a).sum() == 0.0) + 2 * int(a.flags.c_contiguous)
        a[:] = 7.0                         # the whole block is writable
    return out, a


def test_zeros_aligned_is_a_zeroed_cache_line_aligned_c_array_that_is_freed():
    from numba.core.runtime import _nrt_python, rtsys
    _nrt_python.memsys_enable_stats()
    n1 = np.arange(1, 40)
    _aligned_many(n1[:1])                  # compile
    before = rtsys.get_allocation_stats()
    out, last = _aligned_many(n1)
    assert np.all(out[:, 0] == 0)          # numpy / numba's own alignment is 32 bytes
    assert np.array_equal(out[:, 1], 3 * n1 * 8)
    assert np.all(out[:, 2] == 3)
    assert last.shape == (3, 39, 8) and np.all(last == 7.0)
    del last, out
    after = rtsys.get_allocation_stats()
    # every block allocated in the call was freed again (the returned ones with their names)
    assert (after.alloc - before.alloc) == (after.free - before.free)


# ----------------------------------------------------------------------------- 8-lane vectors
from fo_robot_sim import fastmath as _fm  # noqa: E402


@numba.njit(error_model='numpy')
def _v8_ops(a, b, out, m_out, lim):
    pa, pb, po = data_ptr(a), data_ptr(b), data_ptr(out)
    x = _fm.v8_load(pa, 0)
    y = _fm.v8_load(pb, 0)
    _fm.v8_store(po, 0, _fm.v8_add(x, y))
    _fm.v8_store(po, 8, _fm.v8_sub(x, y))
    _fm.v8_store(po, 16, _fm.v8_mul(x, y))
    _fm.v8_store(po, 24, _fm.v8_abs(x))
    _fm.v8_store(po, 32, _fm.v8_sub(_fm.v8_splat(lim), y))
    masks = (_fm.v8_lt(x, y), _fm.v8_le(x, y), _fm.v8_gt(x, y),
             _fm.m8_and(_fm.v8_lt(_fm.v8_abs(x), _fm.v8_splat(np.inf)), _fm.v8_le(y, _fm.v8_splat(lim))))
    for i in range(4):
        _fm.v8_store(po, 40 + 8 * i, _fm.v8_where(masks[i], x, y))
        m_out[i] = _fm.m8_count(masks[i])


def test_v8_ops_equal_the_scalar_operations_lane_by_lane():
    """Each vector operation gives, lane by lane, the bits of the scalar operation it stands for
    (the engine's lane loops rely on it), special values included."""
    rng = np.random.default_rng(3)
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -1.5, 1e308])
    lim = 0.25
    for trial in range(50):
        a = rng.standard_normal(8) * 10.0 ** rng.integers(-5, 5, 8)
        b = rng.standard_normal(8)
        if trial < 8:
            a[trial] = special[trial]
            b[(trial + 3) % 8] = special[(trial + 5) % 8]
        out = np.zeros(72)
        m = np.zeros(4, np.int64)
        _v8_ops(a, b, out, m, lim)
        with np.errstate(all='ignore'):
            expect = [a + b, a - b, a * b, np.abs(a), lim - b]
            masks = [a < b, a <= b, a > b, (np.abs(a) < np.inf) & (b <= lim)]
        for i, ex in enumerate(expect):
            np.testing.assert_array_equal(out[8 * i:8 * i + 8].view(np.int64), ex.view(np.int64))
        for i, mk in enumerate(masks):
            np.testing.assert_array_equal(out[40 + 8 * i:48 + 8 * i].view(np.int64),
                                          np.where(mk, a, b).view(np.int64))
            assert m[i] == mk.sum()


@numba.njit(error_model='numpy')
def _sincos_floor_quadrant(x, s_out, c_out):
    """The quadrant as fastmath.sincos applied it before (floors, exact 0/1-weight selects),
    on the same reduced sin r, cos r: the reference for the int64-bit quadrant."""
    for i in range(x.shape[0]):
        s, c, k = _fm._sincos_reduced(x[i])
        h = np.floor(0.5 * k)
        odd = k - 2.0 * h
        neg_s = h - 2.0 * np.floor(0.5 * h)
        h1 = np.floor(0.5 * (k + 1.0))
        neg_c = h1 - 2.0 * np.floor(0.5 * h1)
        ev = 1.0 - odd
        s_out[i] = (1.0 - 2.0 * neg_s) * (odd * c + ev * s)
        c_out[i] = (1.0 - 2.0 * neg_c) * (odd * s + ev * c)


def test_sincos_quadrant_from_integer_bits_keeps_the_floor_quadrants_bits():
    """sincos takes k mod 4 from int64(k) and selects; the floor-based arithmetic selects it
    replaced give the same bits for every finite |x| < 2**53 pi / 2 (signed zeros, quadrant
    boundaries and negative k included; beyond, k + 1 rounded in the floor version) and NaN
    where they gave NaN."""
    rng = np.random.default_rng(11)
    x = np.concatenate([rng.uniform(-10.0, 10.0, 1_000_000), rng.uniform(-1e6, 1e6, 300_000),
                        rng.uniform(-1e15, 1e15, 10_000), np.arange(-4000, 4001) * (np.pi / 4),
                        np.nextafter(np.arange(-200, 201) * (np.pi / 4), np.inf),
                        [0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1.4e16, -1.4e16,
                         np.inf, -np.inf, np.nan]])
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_lanes(x, s, c)
    s0, c0 = np.empty_like(x), np.empty_like(x)
    _sincos_floor_quadrant(x, s0, c0)
    fin = np.isfinite(x)
    for a, b in ((s, s0), (c, c0)):
        np.testing.assert_array_equal(a[fin].view(np.int64), b[fin].view(np.int64))
        assert np.isnan(a[~fin]).all() and np.isnan(b[~fin]).all()
    assert np.signbit(s[x == 0.0]).sum() == 0      # sin(+-0) = +0, as before


# ----------------------------------------------------------------------------- work counter
@numba.njit(parallel=True)
def _take_all(n, workers, per_worker):
    """Every worker takes items from one shared counter until none is left (as the engine's
    dynamic schedule does); returns who took each item and how many each took."""
    ctr = np.zeros(8, np.int64)
    owner = np.full(n, -1, np.int64)
    for w in numba.prange(workers):
        i = _fm.fetch_add(ctr, 0, 1)
        while i < n:
            owner[i] = w
            per_worker[w] += 1
            x = 0.0
            for k in range(20000):          # some work, so that the workers overlap
                x += np.sin(k * 1e-3 + i)
            if x == 1e300:
                owner[i] = -2
            i = _fm.fetch_add(ctr, 0, 1)
    # read atomically: a plain ctr[0] after the prange returned 0 (the array's value at its
    # allocation), so the parfor code does not order it after the workers' atomics
    return owner, _fm.fetch_add(ctr, 0, 0)


def test_fetch_add_hands_out_each_item_exactly_once_across_threads():
    n, workers = 400, max(2, numba.get_num_threads())
    per = np.zeros(workers, np.int64)
    owner, final = _take_all(n, workers, per)
    assert np.all(owner >= 0)                      # every item taken ...
    assert per.sum() == n                          # ... by exactly one worker
    assert np.array_equal(np.bincount(owner, minlength=workers), per)
    assert final == n + workers                    # each worker's last take found none left
    if numba.get_num_threads() >= 2:
        assert np.count_nonzero(per) >= 2          # the items were shared out


@numba.njit
def _fetch_add_scalar(a, i, v):
    return _fm.fetch_add(a, i, v)


def test_fetch_add_returns_the_old_value():
    a = np.array([5, 7, 9], np.int64)
    assert _fetch_add_scalar(a, 1, 3) == 7 and a.tolist() == [5, 10, 9]
    assert _fetch_add_scalar(a, 2, -4) == 9 and a.tolist() == [5, 10, 5]


# ----------------------------------------------------------------------------- straight-line lane code
@pytest.mark.parametrize('name', ['sincos', '_sincos_reduced', 'sign'])
def test_lane_math_has_no_branches_in_numbas_ir(name):
    """The per-lane math the plant's 8-lane loop inlines is one basic block in numba's IR: a
    conditional expression there is lowered as branches, which LLVM must turn back into
    selects before it vectorises (five in sincos made the engine's cold compile 82 -> 271 s;
    the optimised IR looks the same either way). Use ``fastmath.select``."""
    from numba.core.compiler import run_frontend
    assert len(run_frontend(getattr(_fm, name).py_func).blocks) == 1


def test_select_is_the_conditional_expression():
    @numba.njit(error_model='numpy')
    def both(c, a, b):
        return _fm.select(c, a, b), (a if c else b)
    for c in (True, False):
        for a, b in ((1.5, -2.0), (-0.0, 0.0), (np.nan, np.inf), (3, 4.0)):
            got, ref = both(c, a, b)
            assert np.array_equal(np.float64(got), np.float64(ref), equal_nan=True)
            assert np.signbit(got) == np.signbit(ref)
