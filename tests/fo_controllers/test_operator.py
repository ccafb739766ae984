"""FractionalOperator: the discrete s^alpha, simulated, against its ideal and exact special cases."""
import numpy as np
import pytest
import scipy.signal as ss

from fo_controllers import FractionalOperator, oustaloup_zpk
from fo_controllers.oustaloup import discrete_sos, split_order

rng = np.random.default_rng(1234)


def steady_phasor(t, y, w):
    """Least-squares phasor P of y(t) ~ Re(P exp(j w t)) + slow drift (quadratic), per column."""
    tc = t - t.mean()
    X = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t), tc, tc ** 2])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coef[0] - 1j * coef[1]


def test_alpha_one_is_exact_backward_difference():
    dt = 1e-3
    x = rng.standard_normal((300, 4))
    op = FractionalOperator(1.0, dt)
    y = op.run(x)
    want = np.diff(x, axis=0, prepend=np.zeros((1, 4))) / dt        # x[-1] = 0
    np.testing.assert_array_equal(y, want)
    assert op.n_sections == 0 and op.zpk[0].tolist() == [0.0]


def test_alpha_zero_is_identity():
    x = rng.standard_normal((100, 3))
    np.testing.assert_array_equal(FractionalOperator(0.0, 1e-3).run(x), x)


def test_alpha_minus_one_is_rectangular_integrator():
    dt = 1e-3
    x = rng.standard_normal((300, 2))
    y = FractionalOperator(-1.0, dt).run(x)
    acc = np.zeros(2)
    for n in range(x.shape[0]):
        acc = acc + x[n] * dt                      # I[n] = I[n-1] + x[n] dt
        np.testing.assert_array_equal(y[n], acc)


def test_integer_orders_two():
    dt = 1e-2
    x = rng.standard_normal(50)
    d1 = np.diff(x, prepend=0.0) / dt
    d2 = np.diff(d1, prepend=0.0) / dt
    np.testing.assert_allclose(FractionalOperator(2.0, dt).run(x), d2, rtol=1e-12, atol=1e-9)
    i1 = np.cumsum(x * dt)
    i2 = np.cumsum(i1 * dt)
    np.testing.assert_allclose(FractionalOperator(-2.0, dt).run(x), i2, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('alpha, dt', [(0.5, 1e-3), (-0.5, 1e-3), (0.3, 1e-2), (-0.3, 1e-2),
                                       (0.9, 1e-2), (1.5, 1e-2), (-1.7, 1e-2)])
def test_sine_steady_state(alpha, dt):
    """Response to cos(w t): amplitude w^alpha, phase lead alpha * 90 deg (w inside the band)."""
    w = np.array([0.5, 2.0, 8.0])
    T = 60.0 if dt < 5e-3 else 100.0
    t = np.arange(int(round(T / dt))) * dt
    op = FractionalOperator(alpha, dt)
    y = op.run(np.cos(np.outer(t, w)))
    keep = t > T - 25.0
    P = np.array([steady_phasor(t[keep], y[keep, i], w[i]) for i in range(w.size)])
    # 1) the simulation is the discrete filter whose response frequency_response() reports
    Hd = op.frequency_response(w)
    np.testing.assert_allclose(np.abs(P), np.abs(Hd), rtol=2e-3)
    np.testing.assert_allclose(np.angle(P / Hd), 0.0, atol=np.radians(0.2))
    # 2) and that is s^alpha within the Oustaloup in-band error (N = 5: < 0.1 dB, < 6 deg)
    mag_db = 20 * np.log10(np.abs(P)) - 20 * alpha * np.log10(w)
    ph_deg = np.degrees(np.angle(P)) - alpha * 90.0
    ph_deg = (ph_deg + 180.0) % 360.0 - 180.0
    assert np.all(np.abs(mag_db) < 0.1), mag_db
    assert np.all(np.abs(ph_deg) < 6.0), ph_deg


def test_frequency_response_matches_scipy():
    dt = 1e-3
    w = np.logspace(-2, 2, 200)
    for alpha in (0.3, -0.3, 1.5, -1.7):
        op = FractionalOperator(alpha, dt)
        m, f = split_order(alpha)
        _, h = ss.sosfreqz(discrete_sos(f, dt), worN=w * dt)
        h = h * ((1 - np.exp(-1j * w * dt)) / dt) ** m
        np.testing.assert_allclose(op.frequency_response(w), h, rtol=1e-10)
        # the discrete filter is close to the analog Oustaloup filter (Tustin, band << Nyquist)
        z, p, k = oustaloup_zpk(alpha)
        _, ha = ss.freqs_zpk(z, p, k, w)
        np.testing.assert_allclose(np.abs(op.frequency_response(w)), np.abs(ha), rtol=1e-2)


def test_batching_scalar_and_shapes_agree():
    dt = 1e-3
    x = rng.standard_normal((200, 4, 2))
    for alpha in (0.4, -1.3, 1.2):
        full = FractionalOperator(alpha, dt).run(x)
        for i in range(4):
            for k in range(2):
                op = FractionalOperator(alpha, dt)
                ys = [op.step(float(v)) for v in x[:, i, k]]
                assert isinstance(ys[0], float)
                np.testing.assert_array_equal(np.array(ys), full[:, i, k])


def test_reset_and_shape_errors():
    op = FractionalOperator(0.5, 1e-3)
    x = rng.standard_normal((20, 3))
    y1 = op.run(x)
    with pytest.raises(ValueError, match='shape'):
        op.step(np.zeros(4))
    op.reset()
    assert op.shape is None
    np.testing.assert_array_equal(op.run(x), y1)
    op.reset()
    op.step(np.zeros(4))                          # another shape after reset is fine
    assert op.shape == (4,)


def test_zpk_property_and_validation():
    op = FractionalOperator(-0.7, 1e-3, N=3, wb=1e-1, wh=1e1)
    z, p, k = op.zpk
    z2, p2, k2 = oustaloup_zpk(-0.7, N=3, wb=1e-1, wh=1e1)
    np.testing.assert_array_equal(z, z2)
    np.testing.assert_array_equal(p, p2)
    assert k == k2 and op.n_sections == 7 and op.m == -1
    for kwargs in (dict(alpha=float('nan'), dt=1e-3), dict(alpha=0.5, dt=0.0),
                   dict(alpha=0.5, dt=1e-3, N=0), dict(alpha=0.5, dt=1e-3, wb=2e2),
                   dict(alpha=0.5, dt=0.1)):
        with pytest.raises(ValueError):
            FractionalOperator(**kwargs)


def test_numpy_reference_cascade_gives_the_same_bits():
    from fo_controllers.oustaloup import cascade_step, fractional_sections
    dt = 1e-3
    x = rng.standard_normal((200, 5))
    g, d, a = fractional_sections(0.37, dt)
    s = np.zeros((d.size, 5))
    ref = np.array([g * cascade_step(x[n], s, d, a) for n in range(x.shape[0])])
    np.testing.assert_array_equal(FractionalOperator(0.37, dt).run(x), ref)
