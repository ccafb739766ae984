"""Oustaloup approximation (Eqs. 12-15) and its Tustin discretisation, checked against s^alpha.

Truth: the ideal response of s^alpha at s = jw is w^alpha with phase alpha * 90 deg.  Measured
errors for N = 5, band 1e-2..1e2 rad/s (printed with ``pytest -s``; see also the module table in
the test report): inside [10 wb, wh/10] at most ~0.04 dB and ~5 deg (alpha = 0.9; the error grows
with the distance of the fractional part f from 1/2), over the whole band ~2.7 dB and ~40 deg
(at the band edges the approximation flattens out, the phase error there is about
min(f, 1-f) * 45 deg).
"""
import math

import numpy as np
import pytest
import scipy.signal as ss

from fo_controllers import oustaloup_zpk
from fo_controllers.oustaloup import (cascade_response, check_band, discrete_sos, parallel_sections,
                                      fractional_sections, oustaloup_frequencies, split_order,
                                      tustin_sections)

ALPHAS = (0.3, -0.3, 0.5, -0.5, 0.9, 1.5, -1.7)
WB, WH = 1e-2, 1e2


def ideal(w, alpha):
    return (1j * w) ** alpha


def errors(h, w, alpha):
    """max |magnitude error| in dB and max |phase error| in degrees vs s^alpha."""
    mag = 20 * np.log10(np.abs(h)) - 20 * alpha * np.log10(w)
    ph = np.degrees(np.angle(h / ideal(w, alpha)))
    return np.max(np.abs(mag)), np.max(np.abs(ph))


def test_zpk_structure_and_formula():
    for alpha in ALPHAS + (0.0, 1.0, -1.0, 2.0, -2.0, 2.7, -0.999):
        for N in (1, 3, 5):
            z, p, k = oustaloup_zpk(alpha, N=N, wb=WB, wh=WH)
            m = math.floor(alpha)
            f = alpha - m
            nsec = 2 * N + 1 if f > 0 else 0
            assert z.shape == (nsec + max(m, 0),)
            assert p.shape == (nsec + max(-m, 0),)
            assert np.all(np.isreal(z)) and np.all(np.isreal(p))
            assert np.all(z <= 0) and np.all(p <= 0)
            assert np.count_nonzero(z == 0) == max(m, 0)
            assert np.count_nonzero(p == 0) == max(-m, 0)
            if f > 0:
                # Eqs. 13-14 written out here, k = -N..N
                kk = np.arange(-N, N + 1)
                wz = WB * (WH / WB) ** ((kk + N + 0.5 - f / 2) / (2 * N + 1))
                wp = WB * (WH / WB) ** ((kk + N + 0.5 + f / 2) / (2 * N + 1))
                np.testing.assert_allclose(-z[:nsec], wz, rtol=1e-13)
                np.testing.assert_allclose(-p[:nsec], wp, rtol=1e-13)
                assert k == pytest.approx(WH ** f, rel=1e-14)
            else:
                assert k == 1.0


def test_paper_gain_equals_wh_power_only_for_unit_geometric_band():
    for f in (0.2, 0.5, 0.9):
        wz, wp = oustaloup_frequencies(f, 5, WB, WH)
        k_paper = (WH / WB) ** (-f / 2) * np.prod(wp / wz)      # Eq. 15
        assert k_paper == pytest.approx(WH ** f, rel=1e-12)       # wb * wh = 1
        wb2, wh2 = 1e-1, 1e3                                     # wb * wh = 100
        wz, wp = oustaloup_frequencies(f, 5, wb2, wh2)
        k_paper2 = (wh2 / wb2) ** (-f / 2) * np.prod(wp / wz)
        assert abs(k_paper2 / wh2 ** f - 1) > 0.1
        # our gain wh^f keeps |H(jw)| ~ w^f inside any band
        z, p, k = oustaloup_zpk(f, 5, wb2, wh2)
        w = np.array([1.0, 10.0, 100.0])
        _, h = ss.freqs_zpk(z, p, k, w)
        np.testing.assert_allclose(np.abs(h), w ** f, rtol=0.01)


@pytest.mark.parametrize('alpha', ALPHAS)
def test_analog_bode_vs_ideal(alpha):
    z, p, k = oustaloup_zpk(alpha, N=5, wb=WB, wh=WH)
    w_in = np.logspace(-1, 1, 801)
    w_all = np.logspace(-2, 2, 1601)
    _, h_in = ss.freqs_zpk(z, p, k, w_in)
    _, h_all = ss.freqs_zpk(z, p, k, w_all)
    mag_in, ph_in = errors(h_in, w_in, alpha)
    mag_all, ph_all = errors(h_all, w_all, alpha)
    print(f'\nanalog  N=5 alpha={alpha:+.1f}: [0.1,10] {mag_in:.3f} dB {ph_in:.2f} deg; '
          f'[0.01,100] {mag_all:.3f} dB {ph_all:.2f} deg')
    assert mag_in < 0.1 and ph_in < 6.0
    assert mag_all < 3.0 and ph_all < 45.0
    # at the band centre only the ripple is left (~1 deg for f = 0.9, N = 5), magnitude exact
    _, hc = ss.freqs_zpk(z, p, k, np.array([1.0]))
    assert abs(np.degrees(np.angle(hc[0] / ideal(1.0, alpha)))) < 1.5
    assert abs(20 * np.log10(abs(hc[0]))) < 0.01


def test_bilinear_sections_match_scipy_bilinear_zpk():
    dt = 1e-3
    for f in (0.1, 0.5, 0.7, 0.99):
        z, p, k = oustaloup_zpk(f, 5, WB, WH)
        zd, pd, kd = ss.bilinear_zpk(z, p, k, fs=1.0 / dt)
        gain, d, a = fractional_sections(f, dt, 5, WB, WH)
        # ours: gain * prod (1 + d z^-1)/(1 + a z^-1) -> zeros -d, poles -a
        np.testing.assert_allclose(np.sort(-d), np.sort(zd.real), rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.sort(-a), np.sort(pd.real), rtol=0, atol=1e-14)
        assert gain == pytest.approx(kd, rel=1e-12)


def test_discrete_sections_stable_and_minimum_phase():
    for dt in (1e-4, 1e-3, 1e-2):
        for f in np.linspace(0.0, 0.999, 37):
            gain, d, a = fractional_sections(f, dt, 5, WB, WH)
            assert np.all(np.abs(a) < 1) and np.all(np.abs(d) < 1)
            assert gain > 0
    b0, d, a = tustin_sections([1e-2, 1.0, 1e2], [2e-2, 2.0, 2e2], 1e-3)
    assert np.all(np.abs(a) < 1)


@pytest.mark.parametrize('alpha', ALPHAS)
def test_discrete_bode_vs_ideal(alpha):
    """scipy's sosfreqz of our cascade (times the exact discrete integer part) vs s^alpha."""
    dt = 1e-3
    m, f = split_order(alpha)
    sos = discrete_sos(f, dt, 5, WB, WH)
    for lo, hi, tol_db, tol_deg in ((-1, 1, 0.1, 6.0), (-2, 2, 3.0, 45.0)):
        w = np.logspace(lo, hi, 801)
        _, h = ss.sosfreqz(sos, worN=w * dt)             # worN in rad/sample
        zi = np.exp(-1j * w * dt)
        h = h * ((1 - zi) / dt) ** m                       # backward difference / rectangular sum
        # our own evaluation of the same cascade agrees with scipy's
        g, d, a = fractional_sections(f, dt, 5, WB, WH)
        np.testing.assert_allclose(cascade_response(w, dt, d, a, g) * ((1 - zi) / dt) ** m, h,
                                   rtol=1e-10)
        mag, ph = errors(h, w, alpha)
        print(f'\ndiscrete dt=1ms alpha={alpha:+.1f}: [{10.0**lo:g},{10.0**hi:g}] '
              f'{mag:.3f} dB {ph:.2f} deg')
        # integer-part discretisation adds |m| * w dt / 2 rad of phase (0.3 deg at 10 rad/s)
        assert mag < tol_db and ph < tol_deg + abs(m) * np.degrees(w[-1] * dt / 2)


def test_integer_orders_are_exact():
    assert [x.tolist() for x in oustaloup_zpk(0.0)[:2]] == [[], []]
    assert oustaloup_zpk(0.0)[2] == 1.0
    z, p, k = oustaloup_zpk(2.0)
    assert z.tolist() == [0.0, 0.0] and p.tolist() == [] and k == 1.0
    z, p, k = oustaloup_zpk(-1.0)
    assert z.tolist() == [] and p.tolist() == [0.0] and k == 1.0
    g, d, a = fractional_sections(0.0, 1e-3)
    assert g == 1.0 and not d.any() and not a.any()


def test_split_order():
    for alpha in (0.0, 0.3, -0.3, 1.0, -1.0, 1.5, -1.7, 2.0, -2.0, 5.25):
        m, f = split_order(alpha)
        assert isinstance(m, int) and 0.0 <= f < 1.0
        assert m + f == pytest.approx(alpha, abs=1e-15)
    assert split_order(-1e-17) == (0, 0.0)        # alpha - floor(alpha) would round to 1.0


@pytest.mark.parametrize('kwargs, what', [
    (dict(alpha=float('nan')), 'alpha'), (dict(alpha=float('inf')), 'alpha'),
    (dict(alpha=1j), 'alpha'), (dict(alpha='0.5'), 'alpha'), (dict(alpha=None), 'alpha'),
    (dict(alpha=0.5, N=0), 'N'), (dict(alpha=0.5, N=2.5), 'N'), (dict(alpha=0.5, N=True), 'N'),
    (dict(alpha=0.5, wb=0.0), 'wb'), (dict(alpha=0.5, wb=-1.0), 'wb'),
    (dict(alpha=0.5, wb=10.0, wh=1.0), 'wb'), (dict(alpha=0.5, wh=float('inf')), 'wb'),
])
def test_zpk_validation(kwargs, what):
    with pytest.raises(ValueError, match=what):
        oustaloup_zpk(**kwargs)


def test_band_validation_with_dt():
    assert check_band(5, WB, WH, 1e-3) == (5, WB, WH, 1e-3)
    with pytest.raises(ValueError, match='Nyquist'):
        check_band(5, WB, WH, 0.05)                    # pi/dt = 62.8 < wh
    for dt in (0.0, -1e-3, float('nan')):
        with pytest.raises(ValueError, match='dt'):
            check_band(5, WB, WH, dt)
    with pytest.raises(ValueError, match=r'\[0, 1\)'):
        fractional_sections(1.0, 1e-3)


@pytest.mark.parametrize('f', [1e-3, 0.25, 0.5, 0.9, 1.0 - 1.0 / 300])
def test_parallel_form_equals_scipy_cascade_response(f):
    """parallel_sections = the Tustin cascade as a partial-fraction sum: frequency response
    against scipy's sosfreqz of discrete_sos, and time response against lfilter."""
    dt = 1e-3
    g, r0, c, r = parallel_sections(f, dt)
    assert np.all(r < 0) or np.all(r > 0)              # interlaced zeros/poles: no cancellation
    assert np.all(np.abs(c) < 1)                       # stable terms
    w = np.logspace(-3, math.log10(math.pi / dt), 400) * dt      # rad/sample
    zi = np.exp(-1j * w)
    h_par = g * (r0 + (r[:, None] / (1.0 - c[:, None] * zi[None])).sum(axis=0))
    _, h_ref = ss.sosfreqz(discrete_sos(f, dt), worN=w)
    # both sides evaluate 1 - c e^-jw with c ~ 1 - 1e-5 at the lowest w: ~5 digits lost there
    assert np.max(np.abs(h_par - h_ref) / np.abs(h_ref)) < 1e-10
    x = np.random.default_rng(3).standard_normal(5000)
    v = np.zeros_like(c)
    y = np.empty_like(x)
    for n in range(x.size):
        v = c * v + x[n]
        y[n] = g * (r0 * x[n] + np.dot(r, v))
    y_ref = ss.sosfilt(discrete_sos(f, dt), x)
    assert np.max(np.abs(y - y_ref)) < 1e-12 * np.max(np.abs(y_ref))


def test_parallel_form_identity_and_arrays():
    g, r0, c, r = parallel_sections(0.0, 1e-3)
    assert (g, r0) == (1.0, 1.0) and not c.any() and not r.any()
    f = np.array([0.0, 0.3, 0.7])
    G, R0, C, Rk = parallel_sections(f, 1e-3, N=3)
    assert G.shape == R0.shape == (3,) and C.shape == Rk.shape == (7, 3)
    np.testing.assert_array_equal(G, fractional_sections(f, 1e-3, N=3)[0])     # same gain
    for i, fi in enumerate(f):
        gi, r0i, ci, ri = parallel_sections(fi, 1e-3, N=3)
        assert G[i] == gi and R0[i] == r0i
        np.testing.assert_array_equal(C[:, i], ci)
        np.testing.assert_array_equal(Rk[:, i], ri)


def _residues_numpy(wz, wp, C):
    """The (M, M, ...) numpy form of the residue product that parallel_sections used before its
    compiled loop (kept here as the reference the loop must match bit for bit)."""
    M = wp.shape[0]
    r = 2.0 * C / (wp - C)
    diag = np.eye(M, dtype=bool).reshape((M, M) + (1,) * (wp.ndim - 1))
    for k in range(M):
        r = r * ((wp - wz[k]) / (wz[k] + C))
        r = r / np.where(diag[k], 1.0, (wp - wp[k]) / (wp[k] + C))
    return r


@pytest.mark.parametrize('N,band', [(5, (1e-2, 1e2)), (2, (1e-3, 1e3)), (8, (0.1, 50.0))])
def test_parallel_residues_bitwise_equal_to_the_array_form(N, band):
    from fo_controllers.oustaloup import oustaloup_frequencies
    dt = 1e-3
    f = np.random.default_rng(N).uniform(0.0, 1.0, (3, 37))
    f[0, :4] = 0.0                                      # identity lanes too
    g, r0, c, r = parallel_sections(f, dt, N, *band)
    wz, wp = oustaloup_frequencies(f, N, *band)
    ref = np.where(f == 0.0, 0.0, _residues_numpy(wz, wp, 2.0 / dt))
    assert r.shape == ref.shape == (2 * N + 1, 3, 37)
    assert np.array_equal(r, ref)                       # not just close: the same bits
    for i in (0, 5, 36):                                # and batch-independent
        assert np.array_equal(parallel_sections(f[1, i], dt, N, *band)[3], r[:, 1, i])
