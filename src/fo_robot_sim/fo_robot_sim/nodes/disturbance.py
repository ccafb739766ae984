"""``/fo_disturbance``: the Eq. 31 external joint torque (console script ``disturbance``).

Publishes ``/fo_disturbance/torque`` (sensor_msgs/JointState, effort = tau_d in N m; no
position/velocity), one sample per sim step stamped ``t_k``, published ahead of the sim clock
like the reference (follows ``clock_topic``, default ``/fo_sim/tick``; look-ahead 250 steps;
:class:`~fo_robot_sim.nodes.common.LookaheadStreamer`). The simulator adds it to the command
(``tau = u + d[k]``) and, in lockstep, waits for the sample of each step. When ``enabled`` is
false the node still publishes, zeros, so the lockstep handshake is the same either way.

Samples: ``fo_robot_sim.disturbance.disturbance_torque(t, amplitude, offset, t_start, omega)`` on
blocks ``t = arange(k0, k1) * dt`` (the same bits as the vectorised call of ``fo_tuner.episode``).

Parameters: ``enabled`` (true), ``amplitude`` ([250, 350, 450] N m), ``offset`` (same),
``t_start`` (2.0 s), ``omega`` (1.0 rad/s), ``dt`` (1e-3), ``lookahead`` (250),
``clock_topic``, ``peak_fraction`` (0.0) and ``rated_torque`` ([126, 71, 38] N m).
``peak_fraction`` 0 = Eq. 31 as printed (``amplitude``/``offset`` as given); > 0 = the resistible
variant: Eq. 31's shape with amplitude = offset = peak_fraction x rated_torque / 2, so joint j's
series peaks at peak_fraction x rated_torque[j] (``fo_robot_sim.disturbance.eq31`` with
``peak_from_scale(peak_fraction, rated_torque)``; ``amplitude`` and ``offset`` are then ignored). Changes apply to samples not yet published (change them while the simulator
is stopped for a clean episode).
"""
from __future__ import annotations

import math

import numpy as np

from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .common import (JOINT_NAMES, QOS_CLOCK, QOS_STREAM, TOPIC_SIM_TICK, TOPIC_DISTURBANCE,
                     JointStateCodec, LookaheadStreamer, decode_stamp, dt_to_ns, raw_publisher,
                     run_node)

BLOCK = 4096


class DisturbanceNode(Node):
    def __init__(self, **kw):
        super().__init__('fo_disturbance', **kw)
        from fo_robot_sim.disturbance import (EQ31_AMPLITUDE, EQ31_OFFSET, EQ31_OMEGA,
                                              EQ31_T_START, RATED_TORQUE)
        self.declare_parameter('enabled', True)
        self.declare_parameter('amplitude', list(EQ31_AMPLITUDE))
        self.declare_parameter('offset', list(EQ31_OFFSET))
        self.declare_parameter('t_start', float(EQ31_T_START))
        self.declare_parameter('omega', float(EQ31_OMEGA))
        self.declare_parameter('peak_fraction', 0.0)
        self.declare_parameter('rated_torque', list(RATED_TORQUE))
        self.declare_parameter('dt', 1e-3)
        self.declare_parameter('lookahead', 250)
        self.declare_parameter('clock_topic', TOPIC_SIM_TICK)
        self.dt = float(self.get_parameter('dt').value)
        self.dt_ns = dt_to_ns(self.dt)
        self._cfg = self._read_cfg({})
        self._block = (None, None)
        self.pub = self.create_publisher(JointState, TOPIC_DISTURBANCE, QOS_STREAM)
        self._pub = raw_publisher(self.pub)
        self.streamer = LookaheadStreamer(self._publish, int(self.get_parameter('lookahead').value))
        self.streamer.n = 2 ** 62
        self._js = JointStateCodec(JOINT_NAMES, n_pos=0, n_vel=0, n_eff=3)
        self.add_on_set_parameters_callback(self._on_params)
        self.create_subscription(Clock, self.get_parameter('clock_topic').value, self._on_clock,
                                 QOS_CLOCK, raw=True)
        self.get_logger().info(f'Eq. 31 disturbance {"on" if self._cfg["enabled"] else "off"}: {self._cfg}')

    def _read_cfg(self, override):
        def g(n):
            return override[n] if n in override else self.get_parameter(n).value
        cfg = {'enabled': bool(g('enabled')), 'amplitude': [float(x) for x in g('amplitude')],
               'offset': [float(x) for x in g('offset')], 't_start': float(g('t_start')),
               'omega': float(g('omega')), 'peak_fraction': float(g('peak_fraction')),
               'rated_torque': [float(x) for x in g('rated_torque')]}
        from fo_robot_sim.disturbance import eq31_amplitude, peak_from_scale
        peak = peak_from_scale(cfg['peak_fraction'], cfg['rated_torque'])   # ValueError if bad
        if peak is not None:   # Eq. 31's shape, peak = fraction x rated torque (A = peak / 2)
            a = eq31_amplitude(peak).tolist()
            cfg['amplitude'], cfg['offset'] = a, list(a)
        for key in ('amplitude', 'offset'):
            if len(cfg[key]) != 3 or not all(math.isfinite(x) for x in cfg[key]):
                raise ValueError(f'{key} needs 3 finite values')
        for key in ('t_start', 'omega'):
            if not math.isfinite(cfg[key]):
                raise ValueError(f'{key} must be finite')
        return cfg

    def _on_params(self, params):
        over = {}
        for p in params:
            if p.name == 'dt':
                return SetParametersResult(successful=False, reason='dt is fixed at start-up')
            if p.name == 'lookahead':
                if not (isinstance(p.value, int) and p.value >= 0):
                    return SetParametersResult(successful=False, reason='lookahead must be an int >= 0')
                self.streamer.lookahead = int(p.value)
                continue
            over[p.name] = p.value
        try:
            cfg = self._read_cfg(over)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._cfg = cfg
        self._block = (None, None)
        return SetParametersResult(successful=True)

    def sample(self, k):
        """Torque (3,) at step k."""
        b0, D = self._block
        if b0 is None or not (b0 <= k < b0 + BLOCK):
            b0 = (k // BLOCK) * BLOCK
            c = self._cfg
            if c['enabled']:
                from fo_robot_sim.disturbance import disturbance_torque
                t = np.arange(b0, b0 + BLOCK) * self.dt
                D = np.asarray(disturbance_torque(t, c['amplitude'], c['offset'], c['t_start'],
                                                  c['omega']), dtype=np.float64)
            else:
                D = np.zeros((BLOCK, 3))
            self._block = (b0, D)
        return D[k - b0]

    def _on_clock(self, data):
        self.streamer.on_clock(decode_stamp(data) // self.dt_ns)

    def _publish(self, k):
        js = self._js
        js.tau[:] = self.sample(k)
        self._pub(js.encode(k * self.dt_ns))


def main(args=None):
    return run_node(DisturbanceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
