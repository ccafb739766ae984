"""Reference trajectories: geometry, smooth start, mutual consistency of q, dq, ddq, limits."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from fo_robot_sim import kinematics as kin
from fo_robot_sim.trajectory import (CIRCLE, FIGURE_EIGHT, Trajectory, circle, figure_eight,
                                     get_trajectory, ramp_phase, trajectory_names)

NAMES = ('circle', 'figure_eight')
# finite-difference tolerances (central differences, dt = 1 ms; truncation ~ dt^2/6 * |q'''|)
FD_TOL_DQ = 1e-5      # rad/s
FD_TOL_DDQ = 1e-4     # rad/s^2


@pytest.fixture(scope='module')
def trajs():
    return {name: get_trajectory(name) for name in NAMES}


def test_registry_and_defaults(trajs):
    assert set(NAMES) <= set(trajectory_names())
    for name, tr in trajs.items():
        assert isinstance(tr, Trajectory) and tr.name == name
        assert tr.n == 12000 and len(tr) == 12000
        assert tr.dt == pytest.approx(1e-3)
        assert tr.duration == pytest.approx(12.0) and tr.duration >= 10.0
        assert tr.t[0] == 0.0
        np.testing.assert_allclose(np.diff(tr.t), 1e-3, rtol=1e-9)
        for a in (tr.q, tr.dq, tr.ddq, tr.x, tr.dx, tr.ddx):
            assert a.shape == (12000, 3) and a.dtype == np.float64 and np.all(np.isfinite(a))
    with pytest.raises(ValueError):
        get_trajectory('square')
    short = get_trajectory('circle', dt=2e-3, duration=10.0)
    assert short.n == 5000 and short.dt == pytest.approx(2e-3)
    # same path, coarser sampling: samples coincide
    np.testing.assert_allclose(short.q, trajs['circle'].q[:10000:2], atol=1e-12)


def test_task_space_path_and_fk(trajs):
    for tr in trajs.values():
        np.testing.assert_allclose(kin.fk(tr.q), tr.x, atol=1e-9)
        np.testing.assert_allclose(np.einsum('kij,kj->ki', kin.jacobian(tr.q), tr.dq), tr.dx,
                                   atol=1e-12)
    c = trajs['circle']
    centre, e1, e2 = (np.array(v) for v in (CIRCLE.centre, CIRCLE.e1, CIRCLE.e2))
    r = c.x - centre
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), CIRCLE.size[0], atol=1e-12)
    np.testing.assert_allclose(r @ np.cross(e1, e2), 0.0, atol=1e-12)          # planar
    np.testing.assert_allclose(c.x[0], centre + CIRCLE.size[0] * e1, atol=1e-12)
    # periodic once the ramp is over
    k = int(round(CIRCLE.period / c.dt))
    np.testing.assert_allclose(c.q[1500 + k:], c.q[1500:-k], atol=1e-9)
    f = trajs['figure_eight']
    centre = np.array(FIGURE_EIGHT.centre)
    np.testing.assert_allclose(f.x[0], centre, atol=1e-12)
    A, B = FIGURE_EIGHT.size
    d = f.x - centre
    a, b = d @ np.array(FIGURE_EIGHT.e1), d @ np.array(FIGURE_EIGHT.e2)
    # Gerono: b = (B/2) sin 2phi = B sin phi cos phi  =>  (b / B)^2 = (a/A)^2 (1 - (a/A)^2)
    np.testing.assert_allclose((b / B) ** 2, (a / A) ** 2 * (1 - (a / A) ** 2), atol=1e-12)
    assert a.max() == pytest.approx(A, abs=1e-6) and a.min() == pytest.approx(-A, abs=1e-6)
    # the path crosses itself: it passes through the centre again after the ramp
    assert np.linalg.norm(d[3000:], axis=1).min() < 1e-3


def test_starts_at_rest_smoothly(trajs):
    for tr in trajs.values():
        np.testing.assert_array_equal(tr.dq[0], 0.0)
        np.testing.assert_array_equal(tr.ddq[0], 0.0)
        np.testing.assert_array_equal(tr.dx[0], 0.0)
        # C^2 blend: no step anywhere (per-sample changes bounded by the jerk times dt)
        assert np.abs(np.diff(tr.q, axis=0)).max() < 2e-3        # rad per ms
        assert np.abs(np.diff(tr.dq, axis=0)).max() < 5e-3       # rad/s per ms
        assert np.abs(np.diff(tr.ddq, axis=0)).max() < 2e-2      # rad/s^2 per ms
        # leaving rest gently: after 10 ms the speed is still tiny (dq ~ t^3)
        assert np.abs(tr.dq[10]).max() < 1e-4


def test_ramp_phase():
    w, T = 2.0, 1.0
    t = np.linspace(0, 3, 30001)
    phi, dphi, ddphi = ramp_phase(t, w, T)
    assert phi[0] == dphi[0] == ddphi[0] == 0.0
    h = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(phi, h)[1:-1], dphi[1:-1], atol=1e-7)
    np.testing.assert_allclose(np.gradient(dphi, h)[1:-1], ddphi[1:-1], atol=1e-6)
    np.testing.assert_allclose(dphi[t >= T], w)
    np.testing.assert_allclose(phi[-1], w * (3 - T / 2))
    p, dp, ddp = ramp_phase(t, w, 0.0)
    np.testing.assert_allclose(p, w * t)


def test_q_dq_ddq_consistent(trajs):
    for tr in trajs.values():
        h = tr.dt
        fd_dq = (tr.q[2:] - tr.q[:-2]) / (2 * h)
        fd_ddq = (tr.dq[2:] - tr.dq[:-2]) / (2 * h)
        fd_dx = (tr.x[2:] - tr.x[:-2]) / (2 * h)
        assert np.abs(fd_dq - tr.dq[1:-1]).max() < FD_TOL_DQ
        assert np.abs(fd_ddq - tr.ddq[1:-1]).max() < FD_TOL_DDQ
        assert np.abs(fd_dx - tr.dx[1:-1]).max() < 1e-6
        # second differences of q match ddq as well
        fd2 = (tr.q[2:] - 2 * tr.q[1:-1] + tr.q[:-2]) / h ** 2
        assert np.abs(fd2 - tr.ddq[1:-1]).max() < 1e-3


def test_limits_speeds_branch(trajs):
    for tr in trajs.values():
        assert np.all(kin.within_limits(tr.q))
        assert np.all(tr.q < kin.RX60_Q_MAX - math.radians(10))
        assert np.all(tr.q > kin.RX60_Q_MIN + math.radians(10))
        # well within the nominal speeds (287/287/319 deg/s): below a quarter of them
        assert np.all(np.abs(tr.dq).max(axis=0) < 0.25 * kin.RX60_DQ_MAX)
        # one fixed branch, away from the singular sets
        assert np.all(kin.branch_index(tr.q) == kin.BRANCHES.index('left_up'))
        assert tr.meta['branch'] == 'left_up' and tr.meta['within_limits']
        assert np.all(np.abs(np.sin(tr.q[:, 2])) > math.sin(math.radians(45)))   # elbow bent
        assert np.hypot(tr.x[:, 0], tr.x[:, 1]).min() > 0.25                      # off the axis
        assert np.linalg.svd(kin.jacobian(tr.q), compute_uv=False).min() > 0.1
        # exercising the dynamics: every joint moves by at least 20 deg
        assert np.all(np.ptp(tr.q, axis=0) > math.radians(20))
        s = tr.summary()
        assert s['name'] == tr.name and len(s['dq_max_deg_s']) == 3


def test_figure_eight_differs_from_circle(trajs):
    c, f = trajs['circle'], trajs['figure_eight']
    assert np.abs(c.x - f.x).max() > 0.1
    assert np.abs(c.q - f.q).max() > math.radians(20)
    assert np.linalg.norm(c.q[0] - f.q[0]) > 0.1


def test_overrides_and_arm_like():
    arm = SimpleNamespace(dh=np.array(kin.RX60_DH), tool=kin.RX60_TOOL,
                          q_min=kin.RX60_Q_MIN, q_max=kin.RX60_Q_MAX)
    a = circle(duration=2.0, arm=arm)
    b = circle(duration=2.0)
    np.testing.assert_array_equal(a.q, b.q)
    c = circle(duration=2.0, radius=0.1, period=5.0, centre=(0.4, 0.0, 0.45))
    np.testing.assert_allclose(np.linalg.norm(c.x - [0.4, 0.0, 0.45], axis=1), 0.1, atol=1e-12)
    e = figure_eight(duration=2.0, size=(0.1, 0.05), period=8.0)
    assert e.n == 2000
    with pytest.raises(kin.UnreachableError):
        circle(duration=1.0, centre=(0.6, 0.0, 0.5))
