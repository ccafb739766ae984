"""Pieces of the node graph that need no DDS: the raw CDR codecs (against rclpy's own
serialisation), the look-ahead streamer, and the controller's parameter checks."""
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fo_robot_sim.nodes import common as c


@pytest.mark.parametrize('names,frame,counts', [
    (c.JOINT_NAMES, '', (3, 3, 3)),
    (c.JOINT_NAMES, 'circle:12:1', (3, 3, 3)),
    (c.JOINT_NAMES, '', (0, 0, 3)),
    ((), 'xyz', (3, 0, 3)),
    (('a', 'bb', 'ccc', 'dddd', 'e'), 'ab', (3, 3, 0)),
])
def test_joint_state_codec_matches_rclpy(names, frame, counts):
    rng = np.random.default_rng(1)
    cd = c.JointStateCodec(names, frame, *counts)
    vals = [rng.normal(size=n) for n in counts]
    cd.q[:], cd.dq[:], cd.tau[:] = vals
    ns = 1_234_567_890_123
    data = cd.encode(ns)
    m = deserialize_message(data, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1234, 567_890_123)
    assert m.header.frame_id == frame and list(m.name) == list(names)
    for got, want in zip((m.position, m.velocity, m.effort), vals):
        assert np.array_equal(np.asarray(got), want)
    # and our decoder reads rclpy's serialisation
    ns2, fr, p, v, e = c.decode_joint_state(serialize_message(m))
    assert ns2 == ns and fr == frame
    for got, want in zip((p, v, e), vals):
        assert np.array_equal(got, want)
    assert c.decode_stamp(data) == ns


def test_float64_codecs_match_rclpy():
    f = c.Float64ArrayCodec(3)
    f.data[:] = [1.5, -2.25, math.pi]
    m = deserialize_message(f.encode(), Float64MultiArray)
    assert list(m.data) == [1.5, -2.25, math.pi] and len(m.layout.dim) == 0
    assert np.array_equal(c.decode_float64_array(serialize_message(m)), [1.5, -2.25, math.pi])
    m.layout.dim = [MultiArrayDimension(label='rows', size=1, stride=3),
                    MultiArrayDimension(label='c', size=3, stride=3)]
    assert np.array_equal(c.decode_float64_array(serialize_message(m)), [1.5, -2.25, math.pi])
    a = np.arange(30.0).reshape(3, 10)
    m2 = deserialize_message(c.encode_float64_matrix(a, ('steps', 'k_e_de_u')), Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in m2.layout.dim] == [('steps', 3, 30), ('k_e_de_u', 10, 10)]
    dims, flat = c.decode_float64_multiarray(serialize_message(m2))
    assert dims == [('steps', 3, 30), ('k_e_de_u', 10, 10)] and np.array_equal(flat.reshape(3, 10), a)


def test_clock_codec():
    data = c.encode_clock(5_000_000_007)
    m = deserialize_message(data, Clock)
    assert (m.clock.sec, m.clock.nanosec) == (5, 7)
    assert c.decode_stamp(serialize_message(m)) == 5_000_000_007


def test_stamps_are_exact_integers():
    dt_ns = c.dt_to_ns(1e-3)
    assert dt_ns == 1_000_000
    for k in (0, 1, 999, 1000, 12_345_678):
        ns = k * dt_ns
        assert c.decode_stamp(c.encode_clock(ns)) // dt_ns == k
    with pytest.raises(ValueError):
        c.dt_to_ns(1e-10 / 3)


def test_lookahead_streamer():
    sent = []
    s = c.LookaheadStreamer(sent.append, lookahead=5)
    s.n = 12
    s.on_clock(0)
    assert sent == [0, 1, 2, 3, 4, 5]
    s.on_clock(3)
    assert sent[6:] == [6, 7, 8]
    sent.clear()
    s.on_clock(3)                 # repeated clock: the window again
    assert sent == [3, 4, 5, 6, 7, 8]
    sent.clear()
    s.on_clock(10)                # jump past the window: from the clock on, capped at n - 1
    assert sent == [10, 11]
    sent.clear()
    s.on_clock(0)                 # reset: from 0 again
    assert sent == [0, 1, 2, 3, 4, 5]


@pytest.mark.parametrize('name,value,why', [
    ('controller_type', 'PIDX', 'unknown controller_type'),
    ('Kp', [1.0, float('nan'), 1.0], 'not finite'),
    ('Kp', [1.0, float('inf'), 1.0], 'not finite'),
    ('Ki', [-1.0, 0.0, 0.0], 'outside the allowed range'),
    ('Kd', [351.0, 0.0, 0.0], 'outside the allowed range'),
    ('n', [0.0, 1.0, 1.0], 'n = 0 is meaningless'),
    ('lam', [2.5, 1.0, 1.0], 'outside'),
    ('mu', [1.0, 1.0], '3 values'),
    ('Kt', 'abc', 'array of 3'),
    ('oustaloup_N', 0, 'integer >= 1'),
    ('oustaloup_wb', -1.0, '> 0'),
    ('bumpless_tau', float('nan'), 'bumpless_tau'),
])
def test_controller_refuses_bad_values(name, value, why):
    from fo_controllers.nodes.controller import DEFAULTS, check_value
    reason = check_value(name, value, dict(DEFAULTS))
    assert reason and why in reason


def test_controller_accepts_good_values_and_config_round_trip():
    from fo_controllers.laws import param_names
    from fo_controllers.nodes.controller import (DEFAULTS, check_value, config_from_params,
                                                 params_from_config)
    for name, value in (('controller_type', 'FOPTID'), ('Kp', [0, 350, 1]), ('n', [1.0, 300.0, 2.5]),
                        ('oustaloup_N', 3), ('oustaloup_wh', 200.0), ('bumpless_tau', 0.0)):
        assert check_value(name, value, dict(DEFAULTS)) is None
    x = np.arange(1.0, 22.0) / 10
    cfg = dict(DEFAULTS, controller_type='FOPTID', **config_from_params('FOPTID', x))
    assert np.array_equal(params_from_config(cfg).reshape(-1), x)
    assert list(config_from_params('FOPTID', x)) == list(param_names('FOPTID'))


@pytest.fixture()
def ctx(ros_domain):
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    rclpy.try_shutdown(context=context)


def _node(ctx, *args):
    from fo_controllers.nodes.controller import ControllerNode
    return ControllerNode(context=ctx, cli_args=['--ros-args', *args] if args else None)


def test_controller_loads_the_params_file_fo_tune_writes(ctx, tmp_path):
    """Tune (tiny budget), then ``ros2 run fo_controllers controller --ros-args --params-file
    <out>/fo_controller.yaml``: every tuned type's set is loaded as it is, the active one runs."""
    import json
    from fo_controllers.laws import pack_coef
    from fo_tuner import cli
    out = tmp_path / 'tune'
    assert cli.main(['--no-ros', '--controllers', 'PID,FOPTID', '--runs', '1', '--iterations', '2',
                     '--population', '6', '--jobs', '1', '--quiet', '--no-margins', '--out', str(out)]) == 0
    res = json.loads((out / 'results.json').read_text())
    path = out / 'fo_controller.yaml'
    assert path.is_file()
    n = _node(ctx, '--params-file', str(path), '-p', 'controller_type:=FOPTID')
    try:
        for ct in ('PID', 'FOPTID'):
            x = np.asarray(res['controllers'][ct]['best']['x'])
            from fo_controllers.laws import param_names
            P = len(param_names(ct))
            for i, name in enumerate(param_names(ct)):
                assert list(n.get_parameter(f'{ct}.{name}').value) == x.reshape(3, P)[:, i].tolist()
        assert n.ctype == 'FOPTID'
        want = pack_coef('FOPTID', np.asarray(res['controllers']['FOPTID']['best']['x']))
        assert np.array_equal(n.coef, want)                 # the tuned candidate, bit for bit
        assert list(n.get_parameter('Kp').value) == n._sets['FOPTID']['Kp']   # alias
    finally:
        n.destroy_node()


def test_controller_per_type_sets_and_flat_aliases(ctx, tmp_path):
    from rclpy.parameter import Parameter
    from fo_controllers.nodes.controller import TYPE_DEFAULTS
    # an old-style file: flat gains go into the active type's set
    old = tmp_path / 'old.yaml'
    old.write_text('fo_controller:\n  ros__parameters:\n    controller_type: PTID\n'
                   '    Kp: [10.0, 20.0, 30.0]\n    Kt: [1.0, 2.0, 3.0]\n    lam: [0.5, 0.5, 0.5]\n')
    n = _node(ctx, '--params-file', str(old))
    try:
        assert n._sets['PTID']['Kp'] == [10.0, 20.0, 30.0] and n._sets['PTID']['Kt'] == [1.0, 2.0, 3.0]
        assert n._sets['FOPTID'] == TYPE_DEFAULTS['FOPTID']          # lam: no effect on PTID
        assert list(n.get_parameter('lam').value) == [0.5, 0.5, 0.5]
        # ros2 param set controller_type FOPTID: that type's own set, aliases re-synced
        [r] = n.set_parameters([Parameter('controller_type', value='FOPTID')])
        assert r.successful and n.ctype == 'FOPTID'           # no step yet: applied at once
        n._sync_params()
        assert list(n.get_parameter('Kp').value) == TYPE_DEFAULTS['FOPTID']['Kp']
        # ros2 param set Kd ...: writes the active type's set (and its namespaced parameter)
        [r] = n.set_parameters([Parameter('Kd', value=[5, 6, 7])])        # integers accepted
        assert r.successful and n._sets['FOPTID']['Kd'] == [5.0, 6.0, 7.0]
        n._sync_params()
        assert list(n.get_parameter('FOPTID.Kd').value) == [5.0, 6.0, 7.0]
        # another type's set is stored for later, the running law does not change
        coef = n.coef.copy()
        [r] = n.set_parameters([Parameter('PID.Ki', value=[1.0, 2.0, 3.0])])
        assert r.successful and np.array_equal(n.coef, coef) and n._sets['PID']['Ki'] == [1.0, 2.0, 3.0]
        # the old interface: a type change with flat gains gives the new type the flat values
        r = n.set_parameters_atomically([Parameter('controller_type', value='PID'),
                                         Parameter('Kp', value=[7.0, 8.0, 9.0])])
        assert r.successful
        assert n._sets['PID'] == {'Kp': [7.0, 8.0, 9.0], 'Ki': TYPE_DEFAULTS['FOPTID']['Ki'],
                                  'Kd': [5.0, 6.0, 7.0]}
        # refusals with a reason, settings kept
        for name, value, why in (('FOPTID.lam', [0.5, 2.5, 0.5], 'FOPTID.lam[1]'),
                                 ('PID.Kd', [float('nan'), 1.0, 1.0], 'not finite'),
                                 ('controller_type', 'PIDX', 'unknown controller_type'),
                                 ('Kp', [1.0, 2.0], '3 values')):
            [r] = n.set_parameters([Parameter(name, value=value)])
            assert not r.successful and why in r.reason, (name, r.reason)
        assert n._type == 'PID' and n._sets['PID']['Kp'] == [7.0, 8.0, 9.0]
    finally:
        n.destroy_node()


def test_reference_loops_its_last_period_seamlessly(ctx):
    from fo_robot_sim.nodes.reference import ReferenceNode
    from fo_robot_sim.trajectory import get_trajectory
    n = ReferenceNode(context=ctx, cli_args=['--ros-args', '-p', 'loop:=true', '-p', 'duration:=5.0'])
    try:
        assert n.looping and n.period == 4000 and n.n == 5000 and n.streamer.n > 10 ** 9
        assert [n.index(k) for k in (0, 4999, 5000, 8999, 9000, 123456)] == \
            [0, 4999, 1000, 4999, 1000, 1000 + (123456 - 1000) % 4000]
        long = get_trajectory('circle', dt=1e-3, duration=14.0)
        k = np.arange(5000, 14000)
        idx = np.array([n.index(int(i)) for i in k])
        np.testing.assert_allclose(n.q[idx], long.q[k], rtol=0, atol=1e-12)     # the path itself
        np.testing.assert_allclose(n.dq[idx], long.dq[k], rtol=0, atol=1e-12)
    finally:
        n.destroy_node()


def test_simulator_actuation_delay_line(ctx):
    """actuation_delay = 2: tau_k = u_{k-2} + d_k, zeros before (as EpisodeSpec.delay)."""
    from fo_robot_sim.nodes.simulator import SimulatorNode
    n = SimulatorNode(context=ctx, cli_args=['--ros-args', '-p', 'autostart:=false',
                                             '-p', 'actuation_delay:=2', '-p', 'duration:=1.0'])
    try:
        applied = []
        for k in range(5):
            assert n._step([k + 1.0, 0.0, 0.0], [0.5, 0.0, 0.0])
            applied.append(float(n.tau[0, 0]))
        assert applied == [0.5, 0.5, 1.5, 2.5, 3.5]
        from rclpy.parameter import Parameter
        [r] = n.set_parameters([Parameter('actuation_delay', value=-1)])
        assert not r.successful and 'actuation_delay' in r.reason
        assert n.status()['actuation_delay'] == 2 and n.status()['deadline'] is None   # lockstep
    finally:
        n.destroy_node()
