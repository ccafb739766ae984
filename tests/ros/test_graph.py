"""The live node graph (separate processes, real DDS): 1 kHz publication, parity with the plain
path, run-time switching and refusal of bad parameters. One graph for the module (started by
fo_tuner.graph_eval through the bring-up), on this module's ROS_DOMAIN_ID."""
import json
import math

import numpy as np
import pytest

from fo_tuner import episode as ep
from fo_tuner import graph_eval

PID = [350, 5, 350, 350, 190, 350, 350, 350, 22]
FOPID = [348, 59, 347, 0.065, 0.62, 350, 350, 350, 0.90, 0.13, 350, 350, 47, 1.03, 0.20]
FOPTID = [346, 345, 349, 278, 0.16, 0.45, 193,
          349, 350, 350, 350, 1.04, 0.125, 208,
          337, 350, 262, 223, 1.10, 0.32, 177]


@pytest.fixture(scope='module')
def sess(ros_domain):
    s = graph_eval.session(startup_timeout=150.0)
    yield s
    graph_eval.shutdown()


def _collect(s, topic, msg_type):
    """Raw subscription on the session node; returns (list of stamps ns, subscription)."""
    from fo_robot_sim.nodes.common import QOS_STREAM, decode_stamp
    stamps = []
    sub = s.node.create_subscription(msg_type, topic, lambda d: stamps.append(decode_stamp(d)),
                                     QOS_STREAM, raw=True)
    return stamps, sub


def test_1khz_joint_states_and_clock(sess):
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    js, sub_js = _collect(sess, '/joint_states', JointState)
    clk, sub_clk = _collect(sess, '/clock', Clock)
    sess.ex.spin_until(lambda: sub_js.get_publisher_count() > 0 and sub_clk.get_publisher_count() > 0, 10)
    sess.ex.spin_once(0.3)
    try:
        r = graph_eval.evaluate_in_graph('PID', PID, duration=2.0)
        sess.ex.spin_until(lambda: len(js) >= 2000 and len(clk) >= 2000, 10.0)
        sess.ex.spin_once(0.2)
    finally:
        sess.node.destroy_subscription(sub_js)
        sess.node.destroy_subscription(sub_clk)
    assert not r['diverged'] and r['steps_completed'] == 2000
    want = np.arange(2000, dtype=np.int64) * 1_000_000
    for stamps in (js, clk):
        got = np.array(stamps, dtype=np.int64)
        # the simulator's one documented repeat: state 0 re-sent when the first command has not
        # come within resend_timeout (a DDS discovery race at the start); nothing else repeats
        if got.size == 2001 and got[0] == got[1] == 0:
            got = got[1:]
        assert got.size == 2000, f'{got.size} messages'
        assert np.array_equal(got, want)              # exactly 1 ms apart, in order, none missing
    print(f"graph episode: {r['real_time_factor']:.2f}x real time")


@pytest.mark.parametrize('ctype,x,dist', [('PID', PID, False), ('FOPTID', FOPTID, True)])
def test_parity_with_plain_path(sess, ctype, x, dist):
    dur = 2.5                                        # the Eq. 31 disturbance starts at 2 s
    g = graph_eval.evaluate_in_graph(ctype, x, duration=dur, disturbance=dist)
    p = ep.run_episode(ep.EpisodeSpec(duration=dur, disturbance=dist), ctype, x, record=True)
    assert not g['diverged'] and g['steps_completed'] == p.n_steps == 2500
    for key in ('itae', 'iae', 'ise', 'itse'):
        assert g[key] == pytest.approx(float(getattr(p, key)[0]), rel=1e-9, abs=0)
    np.testing.assert_allclose(g['mae'], p.mae[0], rtol=1e-9, atol=0)
    np.testing.assert_allclose(g['rms_torque'], p.rms_torque[0], rtol=1e-9, atol=0)
    # in practice bit for bit: the same kernels in the same order, floats unchanged over DDS
    assert g['itae'] == float(p.itae[0]) and np.array_equal(g['mae'], p.mae[0])
    assert np.array_equal(g['u'], p.u[0]) and np.array_equal(g['e'], p.e[0])


def test_switching_and_refusals(sess):
    from fo_controllers.nodes.controller import DEFAULTS
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    node, ex = sess.node, sess.ex
    dur = 3.0
    n = 3000
    events = []
    sub = node.create_subscription(String, '/fo_controller/parameter_changes',
                                   lambda m: events.append(json.loads(m.data)), 1000)
    try:
        node.set_params(ex, 'fo_sim', {'mode': 'lockstep', 'trajectory': 'circle', 'duration': dur,
                                       'friction': False, 'dq_limit_factor': 10.0})
        node.set_params(ex, 'fo_reference', {'trajectory': 'circle', 'duration': dur})
        node.set_params(ex, 'fo_disturbance', {'enabled': False})
        pid = {'controller_type': 'PID', 'Kp': PID[0::3], 'Ki': PID[1::3], 'Kd': PID[2::3],
               'lam': [1.0, 1.0, 1.0], 'mu': [1.0, 1.0, 1.0], 'oustaloup_N': 5,
               'oustaloup_wb': 0.01, 'oustaloup_wh': 100.0}
        fopid = {'controller_type': 'FOPID', 'Kp': FOPID[0::5], 'Ki': FOPID[1::5],
                 'Kd': FOPID[2::5], 'lam': FOPID[3::5], 'mu': FOPID[4::5]}
        node.set_params(ex, 'fo_controller', pid, force=True)
        episode = node.start_episode(ex, n)
        assert ex.spin_until(lambda: node.rows_received() >= 800, 60.0), 'episode does not run'
        # ros2 param set /fo_controller controller_type FOPID  (mid-run, lockstep keeps going)
        res = node.set_params_each(ex, 'fo_controller', fopid)
        assert all(ok for _, ok, _ in res), res
        bad = [
            ('controller_type', 'XYZ', 'unknown controller_type'),
            ('Kp', [100.0, float('nan'), 100.0], 'not finite'),
            ('Ki', [-1.0, 1.0, 1.0], 'outside the allowed range'),
            ('n', [0.0, 2.0, 2.0], 'n >= 1'),
            ('Kd', [1.0, 2.0], '3 values'),
            ('mu', [0.5, 2.5, 0.5], 'outside the allowed range'),
            ('oustaloup_wb', 1000.0, 'wb'),
            ('oustaloup_wh', 5000.0, 'Nyquist'),
            ('oustaloup_N', 0, 'integer >= 1'),
            ('controller_type', 3, 'type'),
        ]
        for name, value, why in bad:
            [(pn, ok, reason)] = node.set_params_each(ex, 'fo_controller', {name: value})
            assert pn == name and not ok, (name, value)
            assert why.lower() in reason.lower(), (name, reason)
        r = node.wait_episode(ex, episode, 120.0)
        ex.spin_once(0.2)
        st = json.loads(node.call(ex, Trigger, '/fo_controller/get_status').message)
    finally:
        node.destroy_subscription(sub)
        node.forget_settings()
    # the run went on to the end, on the new type, with the old gains kept after the refusals
    assert r['status']['state'] == 'done' and r['steps'] == n and r['missing'] == 0
    assert st['controller_type'] == 'FOPID'
    assert st['params']['Kp'] == [float(v) for v in FOPID[0::5]]
    assert st['params']['lam'] == [float(v) for v in FOPID[3::5]]
    assert st['oustaloup'] == [5, 0.01, 100.0]
    applied = [e for e in events if e.get('event') == 'applied' and e.get('from') == 'PID']
    assert len(applied) == 1 and applied[0]['controller_type'] == 'FOPID'
    refused = [e for e in events if e.get('event') == 'refused']
    assert len(refused) >= len(bad) - 1        # the wrong-type one is refused by rclpy itself
    ks = applied[0]['step']
    assert 800 <= ks < n
    # bumpless: the torque at the switch continues the old law's output
    u = r['u']
    du = np.abs(np.diff(u, axis=0))
    typical = np.max(du[ks - 200:ks - 1], axis=0)
    assert np.all(np.isfinite(u))
    assert np.all(du[ks - 1] <= 3 * typical + 1e-9), (du[ks - 1], typical)
    assert applied[0]['bumpless'] and applied[0]['tau'] == DEFAULTS.get('bumpless_tau', 0.05)
    assert math.isfinite(r['status']['q'][0])
