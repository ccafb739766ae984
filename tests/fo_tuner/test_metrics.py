"""fo_tuner.metrics against hand-computed values on synthetic signals."""
import math

import numpy as np
import pytest

from fo_tuner import metrics as m

DT = 1e-3


def _grid(n):
    return np.arange(n) * DT


def test_constant_error_closed_forms():
    n, c = 1000, 0.25
    t = _grid(n)
    e = np.zeros((n, 3))
    e[:, 1] = -c                       # sign must not matter for the absolute criteria
    u = np.zeros((n, 3))
    u[:, 2] = 4.0
    # sum_k t_k = dt n (n - 1) / 2
    st = DT * n * (n - 1) / 2
    assert m.itae(t, e, DT) == pytest.approx(c * st * DT, rel=1e-12)
    assert m.iae(e, DT) == pytest.approx(c * n * DT, rel=1e-12)
    assert m.ise(e, DT) == pytest.approx(c * c * n * DT, rel=1e-12)
    assert m.itse(t, e, DT) == pytest.approx(c * c * st * DT, rel=1e-12)
    np.testing.assert_allclose(m.mae(e), [0.0, c, 0.0], rtol=1e-12)
    np.testing.assert_allclose(m.rms(u), [0.0, 0.0, 4.0], rtol=1e-12)


def test_ramp_error_hand_values():
    # e = t on joint 1 over 4 samples at dt = 0.5: t = 0, .5, 1, 1.5
    dt = 0.5
    t = np.arange(4) * dt
    e = np.zeros((4, 3))
    e[:, 0] = t
    assert m.itae(t, e, dt) == pytest.approx((0 + .25 + 1 + 2.25) * dt)       # sum t^2 dt
    assert m.iae(e, dt) == pytest.approx((0 + .5 + 1 + 1.5) * dt)
    assert m.ise(e, dt) == pytest.approx((0 + .25 + 1 + 2.25) * dt)
    assert m.itse(t, e, dt) == pytest.approx((0 + .125 + 1 + 3.375) * dt)    # sum t^3 dt
    assert m.mae(e)[0] == pytest.approx(0.75)


def test_joints_are_summed_and_mae_is_per_joint():
    n = 500
    t = _grid(n)
    e = np.stack([np.full(n, 1.0), np.full(n, -2.0), np.full(n, 3.0)], axis=1)
    np.testing.assert_allclose(m.mae(e), [1.0, 2.0, 3.0])
    assert m.iae(e, DT) == pytest.approx(6.0 * n * DT)
    assert m.itae(t, e, DT) == pytest.approx(6.0 * DT * DT * n * (n - 1) / 2)


def test_sine_mae_and_rms():
    n = 100000                            # 100 s, many whole periods of sin(2 pi t)
    t = _grid(n)
    s = np.sin(2 * np.pi * t)
    e = np.stack([s, 0 * s, 0 * s], axis=1)
    assert m.mae(e)[0] == pytest.approx(2 / math.pi, rel=1e-5)   # sampled: O(1/n^2) off
    assert m.rms(e)[0] == pytest.approx(1 / math.sqrt(2), rel=1e-6)


def test_series_metrics_matches_batched_and_sequential_sums():
    rng = np.random.default_rng(1)
    n = 777
    t = _grid(n)
    e = rng.normal(size=(2, n, 3))
    u = rng.normal(size=(2, n, 3)) * 50
    out = m.series_metrics(t, e, u, DT)
    for b in range(2):
        # the engine's running sums, written as a plain loop
        s = np.zeros((m.NSUMS, 3))
        for k in range(n):
            ae = np.abs(e[b, k])
            e2 = e[b, k] * e[b, k]
            s[m.S_ITAE] += t[k] * ae
            s[m.S_IAE] += ae
            s[m.S_ISE] += e2
            s[m.S_ITSE] += t[k] * e2
            s[m.S_U2] += u[b, k] * u[b, k]
        fin = m.finalize(s[:, :, None], [n], [False], n, DT)
        for key in ("itae", "iae", "ise", "itse"):
            assert fin[key][0] == out[key][b]                       # same bits
            assert out[key][b] == pytest.approx(getattr(m, key)(*(
                (t, e[b], DT) if key in ("itae", "itse") else (e[b], DT))))
        np.testing.assert_array_equal(fin["mae"][0], out["mae"][b])
        np.testing.assert_array_equal(fin["rms_torque"][0], out["rms_torque"][b])
        np.testing.assert_allclose(out["mae"][b], np.abs(e[b]).mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(out["rms_torque"][b], np.sqrt((u[b] ** 2).mean(axis=0)),
                                   rtol=1e-12)


def test_penalty_values_and_costs():
    n = 1000
    assert m.penalty(n, n) == m.PENALTY_BASE
    assert m.penalty(0, n) == 2 * m.PENALTY_BASE
    assert m.penalty(250, n) == pytest.approx(1.75e6)
    sums = np.zeros((m.NSUMS, 3, 3))
    sums[m.S_ITAE] = 0.1
    sums[m.S_IAE, :, 2] = np.nan           # a diverged lane's sums may be anything
    d = m.finalize(sums, [n, 500, 10], [False, True, True], n, DT)
    c = m.cost_from_sums(d, "itae")
    assert c[0] == pytest.approx(0.3 * DT)
    assert c[1] == pytest.approx(1.5e6) and c[2] == pytest.approx(1.99e6)
    assert np.all(np.isfinite(m.cost_from_sums(d, "iae")))
    # a diverged lane always ranks behind a completed one, an earlier blow-up behind a later one
    assert c[0] < m.PENALTY_BASE <= c[1] < c[2]
    with pytest.raises(ValueError):
        m.cost_from_sums(d, "nope")
