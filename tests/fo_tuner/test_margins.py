"""Tests of fo_tuner.margins: the controller's discrete state space against the kernel, the
margin computation against textbook loops, and time- vs frequency-domain delay margins."""
import math

import numpy as np
import pytest

from fo_controllers.laws import ControlLaw
from fo_tuner import margins as M

# each type's best of the default fo-tune (ros_ws/config/fo_controller.yaml at 5d6b1f1+,
# circle, d = 0), fixed here so that the test does not move with the shipped file
TUNED = {
    'PID': [[348.74713821236065, 5.303930591424309, 350.0],
            [350.0, 190.81291817795923, 350.0],
            [349.9448883595906, 350.0, 22.343483271559855]],
    'PTID': [[350.0, 18.348494714964612, 350.0, 350.0, 114.38102272324603],
             [350.0, 342.468067909319, 350.0, 349.9960794120385, 94.02169088012565],
             [350.0, 350.0, 64.11389616981484, 350.0, 114.5954607736752]],
    'FOPID': [[348.1683690536838, 58.99729483331679, 347.21543607976736, 0.06486770765932165,
               0.6191201497306476],
              [350.0, 350.0, 350.0, 0.8987152979044711, 0.1276709640969252],
              [350.0, 350.0, 47.415240518944394, 1.0256598941891266, 0.20126394417256396]],
    'FOPTID': [[343.5392796463005, 332.6501421648777, 350.0, 253.8925914275838,
                0.09825602454927879, 0.4385156697172272, 46.449592812372934],
               [350.0, 350.0, 347.71756548081413, 350.0, 1.0678251476041167,
                0.14176530207328603, 194.3770373606587],
               [350.0, 344.9352980949781, 274.70381257015026, 120.58370013920133,
                1.0695576347912683, 0.2986632513405148, 164.9132764257705]],
}


@pytest.mark.parametrize('ctype,params', [
    ('FOPTID', TUNED['FOPTID']),
    ('FOPTID', [[10, 5, 3, 2, 1.7, 1.99, 3], [4, 0, 1, 1, 0.0, 2.0, 1],
                [1, 2, 3, 4, 1.0, 0.5, 300]]),
    ('PID', TUNED['PID'])])
def test_controller_state_space_replays_the_kernel(ctype, params):
    """The probed (A, B, C, D) reproduce control_step on random inputs, per joint."""
    mats = M.controller_matrices(ctype, params)
    law = ControlLaw(ctype, np.asarray(params, float).reshape(1, -1))
    rng = np.random.default_rng(0)
    T = 300
    e, de = rng.normal(size=(T, 3)), rng.normal(size=(T, 3))
    u_ref = np.array([law.step(e[k], de[k]) for k in range(T)])
    for j, (A, B, C, D) in enumerate(mats):
        x = np.zeros(A.shape[0])
        u = np.empty(T)
        for k in range(T):
            inp = np.array([e[k, j], de[k, j]])
            u[k] = (C @ x + D @ inp)[0]
            x = A @ x + B @ inp
        np.testing.assert_allclose(u, u_ref[:, j], rtol=1e-9,
                                   atol=1e-9 * np.abs(u_ref[:, j]).max())


def test_integrator_loop_exact():
    """L(z) = K / (z - 1): |L| = 1 at 2 sin(w dt / 2) = K, PM = 90 deg - w dt / 2; with one more
    sample of delay, L = K / (z (z - 1)): phase -180 deg at w dt = pi / 3 where |L| = K, GM =
    1 / K. The integer delay margin from PM / wc equals the eigenvalue one."""
    ct = M._control()
    dt, K = 1e-3, 0.3
    m = M.loop_margins(ct.ss([[1.0]], [[1.0]], [[K]], [[0.0]], dt))
    wc = 2 / dt * math.asin(K / 2)
    pm = 90.0 - math.degrees(wc * dt / 2)
    assert m['crossover_rad_s'] == pytest.approx(wc, rel=1e-6)
    assert m['phase_margin_deg'] == pytest.approx(pm, abs=1e-4)
    assert m['delay_margin_ms'] == pytest.approx(math.radians(pm) / wc * 1e3, rel=1e-5)
    assert m['stable'] and m['delay_margin_samples'] == m['delay_margin_samples_eig']
    assert m['delay_margin_samples'] == math.ceil(math.radians(pm) / wc / dt) - 1
    L2 = ct.ss([[1.0]], [[1.0]], [[K]], [[0.0]], dt) * M._delay_ss(1, dt)
    m2 = M.loop_margins(L2)
    assert m2['gain_margin'] == pytest.approx(1 / K, rel=1e-5)
    assert m2['phase_crossover_rad_s'] == pytest.approx(math.pi / 3 / dt, rel=1e-5)
    assert m2['delay_margin_samples'] == m['delay_margin_samples'] - 1
    # K > 1 with one sample delay: closed loop z^2 - z + K unstable
    m3 = M.loop_margins(ct.ss([[1.0]], [[1.0]], [[1.2]], [[0.0]], dt) * M._delay_ss(1, dt))
    assert not m3['stable'] and m3['delay_margin_samples'] == -1


def test_pd_on_double_integrator_textbook():
    """The project's PID law (Ki = 0) on 1 / (D s^2): continuous PM = atan(Kd wc / Kp) with
    wc^4 = (Kp^2 + Kd^2 wc^2) / D^2; zero-order hold adds wc dt / 2 of lag."""
    Kp, Kd, D, dt = 100.0, 20.0, 1.0, 1e-3
    ctrl = M.controller_ss('PID', [[Kp, 0.0, Kd]] * 3, dt=dt)[0]
    m = M.loop_margins(M.loop_ss(ctrl, M.joint_plant_ss(D, 0.0, dt)))
    a = Kd ** 2 / D ** 2
    wc = math.sqrt((a + math.sqrt(a * a + 4 * Kp ** 2 / D ** 2)) / 2)
    pm = math.degrees(math.atan(Kd * wc / Kp)) - math.degrees(wc * dt / 2)
    assert m['crossover_rad_s'] == pytest.approx(wc, rel=2e-3)
    assert m['phase_margin_deg'] == pytest.approx(pm, abs=0.1)
    assert math.isinf(m['gain_margin'])          # phase stays above -180 deg up to Nyquist...
    assert m['stable'] and m['delay_margin_samples'] == m['delay_margin_samples_eig']
    # ... until a delay: 20 samples of delay on a 20.6 rad/s crossover cost 23.6 deg
    m20 = M.loop_margins(M.loop_ss(ctrl, M.joint_plant_ss(D, 0.0, dt), delay=20))
    assert m20['phase_margin_deg'] == pytest.approx(m['phase_margin_deg']
                                                    - math.degrees(20 * dt * wc), abs=0.05)


def test_time_and_frequency_delay_margins_agree():
    """The tuned controllers: the time-domain margin (episodes, 0..20 samples) and the
    frequency-domain one (3-joint linearisation at 12 path points, eigenvalues, finite
    horizon) agree within one sample; the strict frozen-point margin is never larger."""
    got = {}
    for ctype, x in TUNED.items():
        m = M.margins(ctype, x, loops=False)
        td, fd = m['time'], m['frequency']
        got[ctype] = (td['delay_margin'], fd['delay_margin_samples_horizon'])
        assert m['agree'], (ctype, got[ctype])
        assert fd['delay_margin_samples'] <= fd['delay_margin_samples_horizon']
        assert len(td['itae']) == 21 and not td['diverged'][0]
    # the finding: no tuned type survives 2 samples in both domains except FOPID
    assert all(v[1] <= 1 for v in got.values())


def test_loop_at_a_time_margins_consistent():
    """Per joint: the PM / wc delay margin agrees with the eigenvalues of the same loop with
    z^-d, and the result is JSON-able with the documented keys."""
    import json
    fd = M.frequency_margins('PID', TUNED['PID'], n_points=2)
    json.dumps(fd)
    assert len(fd['joints']) == 3
    for r in fd['joints']:
        for key in ('gain_margin', 'gain_margin_db', 'phase_margin_deg', 'crossover_rad_s',
                    'delay_margin_ms', 'delay_margin_samples', 'stable', 'D_jj'):
            assert key in r
        assert r['stable'] and r['crossover_rad_s'] > 0 and r['delay_margin_ms'] > 0
        assert r['delay_margin_samples'] == math.ceil(r['delay_margin_ms'] - 1e-6) - 1
    # the loop of joint 1 alone: PM / wc integer margin = eigenvalue margin
    ct = M._control()
    from fo_robot_sim import Arm
    ts, qs = M.path_points(None, 2)
    K = ct.append(*M.controller_ss('PID', TUNED['PID']))
    L = K * M.arm_plant_ss(Arm.rx60().mass_matrix(qs[0]))
    m = M.loop_margins(M._loop_at_a_time(L, 0))
    assert m['delay_margin_samples'] == m['delay_margin_samples_eig']
