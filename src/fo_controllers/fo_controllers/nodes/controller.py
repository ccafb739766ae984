"""``/fo_controller``: PID / FOPID / PTID / FOPTID joint controller node (console script
``controller``).

A thin shell over :func:`fo_controllers.laws.control_step` (B = 1, lanes-last buffers), the
same kernel and call order as ``fo_tuner.episode``: for the joint state stamped t_k and the
reference sample stamped t_k, ``e = q_ref - q``, ``de = dq_ref - dq`` (measured velocity),
``u = control_step(e, de)``.

Topics
------
subscribes ``/joint_states`` (sensor_msgs/JointState) and ``/fo_reference/joint_reference``
(JointState: q_ref, dq_ref, ddq_ref), paired by **message stamp** (never this node's clock; the
two streams may arrive in any order: states wait for their reference sample, and with
``lockstep = false`` a state without one uses the latest older sample). The reference's
``header.frame_id`` names its series (trajectory, duration, generation): when it changes, the
samples kept from the previous series are dropped.
publishes, for each state:
  ``/fo_controller/command_stamped`` (JointState, stamp = the state's stamp: effort = u,
  position = e, velocity = de) -- the copy the simulator's lockstep matches, and the series the
  tuner / recorder collect; then ``/effort_controller/commands`` (std_msgs/Float64MultiArray,
  data = u: ros2_control's JointGroupEffortController interface); then
  ``/fo_controller/tracking_error`` (Float64MultiArray, data = e).
  ``/fo_controller/command_log`` (Float64MultiArray, layout steps x 10): rows
  ``[k, e(3), de(3), u(3)]`` in batches of ``log_every`` (100) steps, flushed early after 20 ms
  without a state and at a reset -- the whole series at 1 % of the message rate, for the tuner
  (``fo_tuner.graph_eval``) without adding a reader to the lockstep loop.
  ``/fo_controller/parameter_changes`` (std_msgs/String JSON): every accepted or refused
  parameter change (with the reason), every switch applied (step, offset); plus rclpy's usual
  ``/parameter_events``.

Repeated and stale stamps: a state with the stamp just answered gets the cached command again
(the simulator re-sends a state after a discovery race; the law is not stepped twice); an older
stamp is dropped, except stamp 0, which starts a new episode (law state zeroed). The service
``/fo_controller/reset`` (std_srvs/Trigger) does the same explicitly.

Parameters (``ros2_ws/config/fo_controller.yaml``, ``fo_controller: ros__parameters:``)
---------------------------------------------------------------------------------------
``controller_type`` (PID | FOPID | PTID | FOPTID); per-joint double arrays of length 3 ``Kp``,
``Ki``, ``Kd``, ``Kt`` (gains, [0, 350]), ``lam``, ``mu`` ([0, 2]), ``n`` ([1, 300]) -- each type
uses its subset (``fo_controllers.laws.param_names``); ``oustaloup_N`` (int >= 1), ``oustaloup_wb``,
``oustaloup_wh`` (0 < wb < wh < pi/dt rad/s); ``dt`` (1e-3, fixed); ``lockstep`` (true);
``bumpless_tau`` (s, default 0.05; 0 = no bumpless transfer); ``publish_tracking_error`` (true);
``log_every`` (100).

Run-time changes (``ros2 param set`` = ``/fo_controller/set_parameters``)
-----------------------------------------------------------------------
Every value is checked on its own (type, length 3, finite, bounds, band, and a trial packing of
the coefficients); a bad one is refused with ``SetParametersResult(successful=False, reason=...)``
and the node keeps its settings and keeps running. Integer arrays are accepted for the double
arrays. Accepted changes are collected and applied together at the next control step.

Bumpless switching: at the first step after a change both the old and the new law are stepped on
the same (e, de); the output difference ``delta = u_old - u_new`` becomes an offset added to the
new law's output and decaying as ``delta * exp(-(k - k_s) dt / bumpless_tau)``, so the torque is
continuous at the switch and the new law takes over with time constant ``bumpless_tau``. The new
law does not start from zero: the law-independent integrator states (``I1 = s^-1 e``,
``I2 = s^-2 e``, previous ``de``) are carried over, and when only gains change (same type,
orders and band, so the same filter sections) the whole state is carried over; only new
fractional sections start at zero. A change made before an episode has started (after a reset)
applies directly, without offset -- the episode is then bit for bit the plain path's.
"""
from __future__ import annotations

import math
import time

import numpy as np

from rclpy.node import Node
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from fo_robot_sim.nodes.common import (QOS_EVENTS, QOS_STREAM, TOPIC_COMMAND_STAMPED,
                                       TOPIC_COMMANDS, TOPIC_JOINT_STATES, TOPIC_PARAM_CHANGES,
                                       TOPIC_REFERENCE, TOPIC_TRACKING_ERROR, JOINT_NAMES,
                                       TOPIC_COMMAND_LOG, Float64ArrayCodec, JointStateCodec,
                                       decode_joint_state, dt_to_ns, encode_float64_matrix,
                                       json_dumps, run_node)

from .. import laws as _laws

_ALL = ('Kp', 'Ki', 'Kd', 'Kt', 'lam', 'mu', 'n')
_LO, _HI = _laws.bounds('FOPTID')
_BOUND = {name: (float(_LO[i]), float(_HI[i])) for i, name in enumerate(_laws.param_names('FOPTID'))}

#: Defaults: the PID gains of fo_tuner's tests (rounded GWO-PSO result on the circle); neutral
#: fractional settings (Kt = 0, integer orders, n = 1).
DEFAULTS = {
    'controller_type': 'PID',
    'Kp': [350.0, 350.0, 350.0], 'Ki': [5.0, 190.0, 350.0], 'Kd': [350.0, 350.0, 22.0],
    'Kt': [0.0, 0.0, 0.0], 'lam': [1.0, 1.0, 1.0], 'mu': [1.0, 1.0, 1.0], 'n': [1.0, 1.0, 1.0],
    'oustaloup_N': 5, 'oustaloup_wb': 1e-2, 'oustaloup_wh': 1e2,
}


def params_from_config(cfg):
    """The laws' parameter array (3, P) of ``cfg`` (dict with controller_type and the arrays)."""
    names = _laws.param_names(cfg['controller_type'])
    return np.array([[float(cfg[nm][j]) for nm in names] for j in range(3)], dtype=np.float64)


def config_from_params(ctype, params):
    """Inverse of :func:`params_from_config`: {name: [3 values]} for ``params`` (3*P,) or (3, P)."""
    names = _laws.param_names(ctype)
    p = np.asarray(params, dtype=np.float64).reshape(3, len(names))
    return {nm: [float(v) for v in p[:, i]] for i, nm in enumerate(names)}


def check_value(name, value, cfg):
    """Reason string if ``value`` is not acceptable for parameter ``name`` (else None)."""
    if name == 'controller_type':
        if value not in _laws.CONTROLLER_TYPES:
            return f'unknown controller_type {value!r}; expected one of {list(_laws.CONTROLLER_TYPES)}'
        return None
    if name in _ALL:
        if isinstance(value, (str, bytes, bool)) or not hasattr(value, '__len__'):
            return f'{name} must be an array of 3 numbers, got {value!r}'
        vals = list(value)
        if len(vals) != 3:
            return f'{name} must have 3 values (one per joint), got {len(vals)}'
        lo, hi = _BOUND[name]
        for j, v in enumerate(vals):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                return f'{name}[{j}] = {v!r} is not a number'
            v = float(v)
            if not math.isfinite(v):
                return f'{name}[{j}] = {v!r} is not finite'
            if v < lo or v > hi:
                extra = ' (n >= 1: the tilt order -1/n must lie in [-1, -1/300]; n = 0 is meaningless)' \
                    if name == 'n' else ''
                return f'{name}[{j}] = {v!r} is outside the allowed range [{lo:g}, {hi:g}]{extra}'
        return None
    if name == 'oustaloup_N':
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            return f'oustaloup_N must be an integer >= 1, got {value!r}'
        return None
    if name in ('oustaloup_wb', 'oustaloup_wh'):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)) \
                or float(value) <= 0:
            return f'{name} must be a finite number > 0 rad/s, got {value!r}'
        return None
    if name == 'bumpless_tau':
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)) \
                or float(value) < 0:
            return f'bumpless_tau must be a finite number >= 0 s, got {value!r}'
        return None
    return None


class ControllerNode(Node):
    def __init__(self, **kw):
        super().__init__('fo_controller', **kw)
        dyn = ParameterDescriptor(dynamic_typing=True)
        self.declare_parameter('controller_type', DEFAULTS['controller_type'],
                               ParameterDescriptor(description='PID | FOPID | PTID | FOPTID'))
        for name in _ALL:
            self.declare_parameter(name, list(DEFAULTS[name]), dyn)
        self.declare_parameter('oustaloup_N', DEFAULTS['oustaloup_N'])
        self.declare_parameter('oustaloup_wb', DEFAULTS['oustaloup_wb'], dyn)
        self.declare_parameter('oustaloup_wh', DEFAULTS['oustaloup_wh'], dyn)
        self.declare_parameter('dt', 1e-3, ParameterDescriptor(read_only=True))
        self.declare_parameter('lockstep', True)
        self.declare_parameter('bumpless_tau', 0.05, dyn)
        self.declare_parameter('publish_tracking_error', True)
        self.declare_parameter('log_every', 100)

        self.dt = float(self.get_parameter('dt').value)
        self.dt_ns = dt_to_ns(self.dt)
        self.lockstep = bool(self.get_parameter('lockstep').value)
        self.bumpless_tau = float(self.get_parameter('bumpless_tau').value)
        self.publish_error = bool(self.get_parameter('publish_tracking_error').value)
        cfg = {n: self.get_parameter(n).value for n in ('controller_type', 'oustaloup_N',
                                                         'oustaloup_wb', 'oustaloup_wh') + _ALL}
        for n in _ALL:
            cfg[n] = [float(v) for v in cfg[n]]
        for n, v in cfg.items():
            why = check_value(n, v, cfg)
            if why:
                raise ValueError(f'bad initial parameter: {why}')
        self._cfg = cfg
        self._build_law(cfg)            # raises on a bad combination (e.g. band)
        self._pending = None
        self._switch_count = 0

        self.e = np.zeros((3, 1))
        self.de = np.zeros((3, 1))
        self.u = np.zeros((3, 1))
        self.offset = np.zeros((3, 1))
        self._e1, self._de1, self._u1 = self.e[:, 0], self.de[:, 0], self.u[:, 0]
        self._decay = 0.0
        self._offset_on = False
        self.last_k = -1
        self._pending_state = None       # (k, q, dq) waiting for its reference sample
        self._refs = {}                  # k -> (q_ref, dq_ref)
        self._ref_gen = None
        self._dropped = 0
        self._steps = 0
        self._last_cmd_ready = False
        self._t_rx = time.perf_counter()
        self._time_to_cmd = 0.0
        self._time_total = 0.0

        # reference first: when both are ready in one wait, the sample is stored before the state
        # raw CDR in and out on the per-step topics (fo_robot_sim/nodes/common.py, "Raw CDR")
        self.create_subscription(JointState, TOPIC_REFERENCE, self._on_ref, QOS_STREAM, raw=True)
        self.create_subscription(JointState, TOPIC_JOINT_STATES, self._on_state, QOS_STREAM, raw=True)
        self.pub_cmd_stamped = self.create_publisher(JointState, TOPIC_COMMAND_STAMPED, QOS_STREAM)
        self.pub_cmd = self.create_publisher(Float64MultiArray, TOPIC_COMMANDS, QOS_STREAM)
        self.pub_err = self.create_publisher(Float64MultiArray, TOPIC_TRACKING_ERROR, QOS_STREAM)
        self.pub_changes = self.create_publisher(String, TOPIC_PARAM_CHANGES, QOS_EVENTS)
        self.pub_log = self.create_publisher(Float64MultiArray, TOPIC_COMMAND_LOG, QOS_STREAM)
        self.log_every = max(1, int(self.get_parameter('log_every').value))
        self._log = np.zeros((self.log_every, 10))
        self._log_n = 0
        self._last_state_wall = time.monotonic()
        self.create_timer(0.02, self._log_idle_flush)
        self.create_service(Trigger, '~/reset', self._srv_reset)
        self.create_service(Trigger, '~/get_status', self._srv_status)
        self.add_on_set_parameters_callback(self._on_params)

        self._js = JointStateCodec(JOINT_NAMES)
        self._last_cmd_bytes = b''
        self._cmd = Float64ArrayCodec(3)
        self._err = Float64ArrayCodec(3)
        self._warmup()
        self.get_logger().info(f'{cfg["controller_type"]} controller, '
                               f'{dict((n, cfg[n]) for n in _laws.param_names(cfg["controller_type"]))}')

    # ------------------------------------------------------------------ law
    def _warmup(self):
        # compile / load the njit kernel now, not at the first lockstep step
        st = self.state.copy()
        _laws.control_step(np.zeros((3, 1)), np.zeros((3, 1)), self.coef, st, np.zeros((3, 1)))

    def _make_law(self, cfg):
        p = params_from_config(cfg)
        coef = _laws.pack_coef(cfg['controller_type'], p, self.dt, int(cfg['oustaloup_N']),
                               float(cfg['oustaloup_wb']), float(cfg['oustaloup_wh']))
        coef = np.ascontiguousarray(coef)
        return coef, np.ascontiguousarray(_laws.new_state(coef))

    def _build_law(self, cfg):
        self.coef, self.state = self._make_law(cfg)
        self.ctype = cfg['controller_type']

    def _carry_state(self, old_coef, old_state, new_coef, new_state):
        """Carry what does not depend on the law into the new state (see the module doc)."""
        if (old_coef.shape == new_coef.shape
                and np.array_equal(old_coef[:, _laws.C_IE:, :], new_coef[:, _laws.C_IE:, :])
                and np.array_equal(old_coef[:, :_laws.C_KP, :], new_coef[:, :_laws.C_KP, :])):
            new_state[...] = old_state           # same type, orders and band: only gains differ
            return 'full'
        for row in (_laws.S_I1, _laws.S_I2, _laws.S_DP):
            new_state[:, row, :] = old_state[:, row, :]
        return 'integrators'

    # ------------------------------------------------------------------ parameters
    def _on_params(self, params):
        cand = dict(self._cfg)
        misc = {}
        for p in params:
            name, value = p.name, p.value
            if name in ('dt',):
                return self._refuse(p, 'dt is fixed at start-up')
            if name == 'lockstep':
                if not isinstance(value, bool):
                    return self._refuse(p, 'lockstep must be a bool')
                misc[name] = value
                continue
            if name == 'publish_tracking_error':
                if not isinstance(value, bool):
                    return self._refuse(p, 'publish_tracking_error must be a bool')
                misc[name] = value
                continue
            if p.type_ == ParameterType.PARAMETER_NOT_SET:
                return self._refuse(p, f'{name} cannot be unset')
            why = check_value(name, value, cand)
            if why:
                return self._refuse(p, why)
            if name == 'bumpless_tau':
                misc[name] = float(value)
            elif name in _ALL:
                cand[name] = [float(v) for v in value]
            elif name in ('oustaloup_wb', 'oustaloup_wh'):
                cand[name] = float(value)
            elif name in cand:
                cand[name] = value
        try:
            self._make_law(cand)          # band vs Nyquist, wb < wh, packing
        except (ValueError, TypeError) as exc:
            return self._refuse(params[0] if len(params) == 1 else None, str(exc))
        if 'lockstep' in misc:
            self.lockstep = misc['lockstep']
        if 'publish_tracking_error' in misc:
            self.publish_error = misc['publish_tracking_error']
        if 'bumpless_tau' in misc:
            self.bumpless_tau = misc['bumpless_tau']
        if cand != self._cfg:
            self._cfg = cand
            self._pending = dict(cand)
            self._report({'event': 'accepted', 'params': {p.name: _pv(p.value) for p in params},
                          'controller_type': cand['controller_type'], 'applies_at_step': self.last_k + 1})
        return SetParametersResult(successful=True)

    def _refuse(self, p, reason):
        what = p.name if p is not None else 'parameters'
        self.get_logger().warn(f'refused {what} = {_pv(p.value) if p is not None else ""}: {reason}')
        self._report({'event': 'refused', 'param': what,
                      'value': _pv(p.value) if p is not None else None, 'reason': reason})
        return SetParametersResult(successful=False, reason=reason)

    def _report(self, d):
        d.setdefault('node', 'fo_controller')
        d.setdefault('step', self.last_k)
        d.setdefault('t', max(self.last_k, 0) * self.dt)
        self.pub_changes.publish(String(data=json_dumps(d)))

    # ------------------------------------------------------------------ reset / status
    def reset(self):
        """New episode: zero law state and offset; pending parameters apply without offset."""
        if self._pending is not None:
            self._build_law(self._pending)
            self._pending = None
        else:
            self.state[...] = 0.0
        self.offset[...] = 0.0
        self._offset_on = False
        if getattr(self, '_log_n', 0):
            self._flush_log()
        self.last_k = -1
        self._pending_state = None
        self._last_cmd_ready = False
        self._t_rx = time.perf_counter()
        self._time_to_cmd = 0.0
        self._time_total = 0.0

    def _srv_reset(self, req, resp):
        self.reset()
        self._refs.clear()
        resp.success = True
        resp.message = json_dumps(self.status())
        return resp

    def status(self):
        return {'node': 'fo_controller', 'controller_type': self.ctype, 'step': self.last_k,
                'steps': self._steps, 'dropped': self._dropped, 'switches': self._switch_count,
                'lockstep': self.lockstep, 'offset_active': self._offset_on,
                'mean_state_to_command_us': self._time_to_cmd / max(self._steps, 1) * 1e6,
                'mean_step_us': self._time_total / max(self._steps, 1) * 1e6,
                'params': {n: self._cfg[n] for n in _laws.param_names(self.ctype)},
                'oustaloup': [self._cfg['oustaloup_N'], self._cfg['oustaloup_wb'], self._cfg['oustaloup_wh']]}

    def _srv_status(self, req, resp):
        resp.success = True
        resp.message = json_dumps(self.status())
        return resp

    # ------------------------------------------------------------------ data
    def _on_ref(self, data):
        ns, gen, pos, vel, _ = decode_joint_state(data)
        if gen != self._ref_gen:
            if self._ref_gen is not None:
                self._refs.clear()        # a new reference series: drop the old samples
            self._ref_gen = gen
        if len(pos) != 3 or len(vel) != 3:
            return
        k = ns // self.dt_ns
        self._refs[k] = (pos, vel)
        ps = self._pending_state
        if ps is not None and ps[0] == k:
            self._pending_state = None
            self._control(*ps)

    def _on_state(self, data):
        self._t_rx = time.perf_counter()
        ns, _, q, dq, _ = decode_joint_state(data)
        k = ns // self.dt_ns
        if k == self.last_k:
            if self._last_cmd_ready:
                self.pub_cmd_stamped.publish(self._last_cmd_bytes)   # repeated state: same command
            return
        if k < self.last_k:
            if k != 0:
                self._dropped += 1
                return
            self.reset()                                    # stamp 0 again: a new episode
        if len(q) != 3 or len(dq) != 3:
            self._dropped += 1
            return
        if k in self._refs:
            self._control(k, q, dq)
            return
        if not self.lockstep:
            older = [kk for kk in self._refs if kk <= k]
            if older:
                self._control(k, q, dq, self._refs[max(older)])
                return
        self._pending_state = (k, q, dq)

    def _control(self, k, q, dq, ref=None):
        if ref is None:
            ref = self._refs.pop(k)
        qr, dqr = ref
        e, de, u = self.e, self.de, self.u
        e1, de1, u1 = self._e1, self._de1, self._u1          # (3,) views of the (3, 1) buffers
        # exactly fo_tuner.episode: e = q_ref - q, de = dq_ref - dq (element-wise, same bits)
        np.subtract(qr, q, out=e1)
        np.subtract(dqr, dq, out=de1)
        if self._pending is not None:
            self._switch(k)
        _laws.control_step(e, de, self.coef, self.state, u)
        self._refs.pop(k, None)
        if self._offset_on:
            u += self.offset
            self.offset *= self._decay
            if np.max(np.abs(self.offset)) < 1e-12:
                self._offset_on = False
                self.offset[...] = 0.0
        self.last_k = k
        self._steps += 1
        if len(self._refs) > 50000:                 # leftovers of aborted episodes
            for kk in [kk for kk in self._refs if kk <= k]:
                del self._refs[kk]
        js = self._js
        js.q[:] = e1
        js.dq[:] = de1
        js.tau[:] = u1
        b = js.encode(k * self.dt_ns)
        self.pub_cmd_stamped.publish(b)
        t1 = time.perf_counter()
        self._time_to_cmd += t1 - self._t_rx
        self._last_cmd_bytes = b
        self._last_cmd_ready = True
        self._cmd.data[:] = u1
        self.pub_cmd.publish(self._cmd.encode())
        if self.publish_error:
            self._err.data[:] = e1
            self.pub_err.publish(self._err.encode())
        row = self._log[self._log_n]
        row[0] = k
        np.concatenate((e1, de1, u1), out=row[1:10])
        self._log_n += 1
        if self._log_n == self.log_every:
            self._flush_log()
        self._last_state_wall = time.monotonic()
        self._time_total += time.perf_counter() - self._t_rx

    def _flush_log(self):
        if self._log_n:
            self.pub_log.publish(encode_float64_matrix(self._log[:self._log_n], ('steps', 'k_e_de_u')))
            self._log_n = 0

    def _log_idle_flush(self):
        if self._log_n and time.monotonic() - self._last_state_wall > 0.02:
            self._flush_log()

    def _switch(self, k):
        """Apply the pending configuration at step k (bumpless, see the module doc)."""
        cfg = self._pending
        self._pending = None
        if self.last_k < 0:                    # nothing run yet in this episode: plain switch
            self._build_law(cfg)
            self._report({'event': 'applied', 'step': k, 'controller_type': self.ctype,
                          'bumpless': False})
            return
        old_coef, old_state = self.coef, self.state
        new_coef, new_state = self._make_law(cfg)
        how = self._carry_state(old_coef, old_state, new_coef, new_state)
        u_old = np.zeros((3, 1))
        u_new = np.zeros((3, 1))
        _laws.control_step(self.e, self.de, old_coef, old_state.copy(), u_old)
        _laws.control_step(self.e, self.de, new_coef, new_state.copy(), u_new)
        delta = u_old + self.offset - u_new          # include a still-decaying earlier offset
        if self.bumpless_tau > 0 and np.all(np.isfinite(delta)):
            self.offset[...] = delta
            self._decay = math.exp(-self.dt / self.bumpless_tau)
            self._offset_on = True
        else:
            self.offset[...] = 0.0
            self._offset_on = False
        self.coef, self.state = new_coef, new_state
        old_type, self.ctype = self.ctype, cfg['controller_type']
        self._switch_count += 1
        self._report({'event': 'applied', 'step': k, 't': k * self.dt, 'from': old_type,
                      'controller_type': self.ctype, 'bumpless': self._offset_on,
                      'offset': self.offset[:, 0].tolist(), 'tau': self.bumpless_tau,
                      'state_carried': how})
        self.get_logger().info(f'switched {old_type} -> {self.ctype} at t = {k * self.dt:.3f} s, '
                               f'offset {np.round(self.offset[:, 0], 3).tolist()} N m decaying '
                               f'with tau = {self.bumpless_tau} s')


def _pv(v):
    if isinstance(v, (list, tuple)) or hasattr(v, 'tolist'):
        return [float(x) if isinstance(x, (int, float)) else x for x in list(v)]
    return v


def main(args=None):
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
