"""``/fo_foxglove``: live view of the running graph in Foxglove (``fo-bringup --foxglove [PORT]``).

A Foxglove WebSocket server (the ``foxglove-sdk`` package, the Foxglove-maintained SDK; it speaks
the same ws-protocol as the C++ ``foxglove_bridge``, which is not on PyPI: subprotocol
``foxglove.sdk.v1``, the former ``foxglove.websocket.v1`` renamed) in its own process, off the
lockstep loop's critical path. Open Foxglove -> *Open connection* -> *Foxglove WebSocket* ->
``ws://localhost:8765``; the shipped layout (``foxglove/fo_ros_layout.json``) works unchanged.

Channels (as foxglove_bridge advertises them: ``encoding: cdr``, ``schemaEncoding: ros2msg``,
``schemaName`` ``pkg/msg/Type``, the complete concatenated definition of
:func:`fo_robot_sim.bag.message_definition`):

* ``/joint_states``, ``/effort_controller/commands`` (torque), ``/fo_controller/tracking_error``,
  ``/fo_reference/joint_reference``, ``/fo_disturbance/torque``: one sample per 1/``rate_hz``
  of sim time (50 Hz: 20 ms), and at most ``max_wall_hz`` (60) per second of wall time, see
  below;
* every message: ``/fo_sim/status``, ``/fo_controller/parameter_changes``;
* the 3D scene, as in the bags (:class:`fo_robot_sim.bag._Scene`: ``/tf`` from the model's D-H
  chain at the sampled ``q``, ``/tf_static``, ``/robot_description`` = ``Arm.urdf()``,
  ``/fo_scene/wrist_path`` and ``/fo_scene/reference_path`` line strips, here of the last 6 s,
  every 0.5 s of sim time: each is rebuilt whole in Python). ``/robot_description``
  and ``/tf_static`` are sent at start and again whenever a client subscribes (the
  transient-local behaviour a ROS user expects).

Message log times and the server time (``time`` capability) are sim time (the sample's stamp),
as foxglove_bridge does with ``use_sim_time``.

Decimation, and why the graph never waits for this node
-------------------------------------------------------
A browser draws at most ~60 frames/s, and every reader of a per-step topic is one more delivery
per step for its publisher (~12-15 us each for a best-effort reader in another process,
simulator module doc). So by default (``source = log``) this node reads none of the lockstep
loop's per-step topics, and samples on an exact sim-time grid whatever the loop's speed.
Measured with ``benchmarks/bench_graph.py --layout composed --foxglove --source topics
--clients idle,read``, 12 s PID episodes: with a reading client, ``topics`` (three readers on the
loop's path) slows the composed lockstep loop from 9.5x to 6.2x real time (+34 %); ``log``, or no
client, costs nothing measurable.

* ``/fo_controller/command_log`` (the controller's rows ``[k, e, de, u]``, one message per 100
  steps): its rows on the sim-time grid give ``/effort_controller/commands`` (``u``) and
  ``/fo_controller/tracking_error`` (``e``), the same values the controller published;
* ``/fo_reference/joint_reference`` and ``/fo_disturbance/torque`` are published ahead of the
  simulator in bursts, off the critical path: read whole through *samplers* (best-effort
  subscriptions outside the executor's wait set, emptied by a timer: no callback per message)
  and logged on the grid; the disturbance only while ``/fo_disturbance`` is ``enabled`` (asked
  at start, then followed on ``/parameter_events``; disabled, it is zero and not streamed);
* ``/joint_states`` is rebuilt on the grid: ``q = q_ref - e``, ``dq = dq_ref - de`` (the
  controller's own definitions; equal to the simulator's values to rounding, ~1e-16 rad), effort
  = the torque the simulator applied in the step before: ``u`` of D steps earlier ``+ d``, with
  D the actuation delay in ``/fo_sim/status`` (``actuation_delay``; 0 before the first command
  arrives, as in the simulator's delay line).

``source = topics`` reads the per-step topics themselves instead, through keep-last-1 samplers
emptied ``rate_hz`` times per *wall* second (for a graph without our controller).
While no client is subscribed to any channel the node has no sampler at all (they are created
at the first subscription and destroyed when the last client leaves: no delivery per step for
their publishers, which in the composed graph run in the loop's own thread) and skips the
command log's rows.

**The wall-time cap** (``max_wall_hz``, 60; 0: none). Foxglove draws ~60 frames/s, but the
lockstep loop runs at ~3x real time (one process per node) to ~15x (composed), which would
make 150-750 grid samples per wall second (each: five messages, the transforms from the forward
kinematics, the path markers' points), work in Python for frames nobody sees. From the sim rate
over the last 0.2 s of wall time in which the sim advanced (so it holds across the pause between
episodes) the node streams one grid point in ``stride`` = ceil(sim rate x ``rate_hz`` /
``max_wall_hz``): at 3x, every 3rd (60 ms of sim time apart, still on the grid); paced at 1x,
all; the path markers likewise every 0.5 s x ``stride`` of sim time (~2 per wall second). Latest
wins: a skipped sample is counted (``stats['skipped']``, logged at shutdown and on a
change of stride), never queued.

**Slow clients.** Best effort everywhere: no publisher retransmits to, or waits for, this node.
What a client gets is bounded by the cap above; it leaves through the SDK, whose per-client
queue (``message_backlog``, 256) drops the oldest data message when the client does not read
(a reading client next to it keeps getting fresh data: each client has its own queue), and a
client whose control queue (time, status) overflows is disconnected. The server runs on the
SDK's threads; a client that stopped reading costs them nothing once its socket is full (the
SDK then only drops). This node cannot see one client's queue, so it keeps producing for a
stalled client what it would for a reading one, within the cap. One thing in the SDK (0.30.3)
does wait on a client: ``stop()`` writes a Close frame to each and waits until it is written,
forever for a client whose socket is full; :meth:`FoxgloveLive.stop_server` gives it
``stop_timeout`` (2 s) in a thread of its own and leaves it behind, so the node still exits.

Parameters (Foxglove's Parameters panel; capability ``parameters``)
-------------------------------------------------------------------
The parameters of the nodes in ``parameter_nodes`` (default ``['/fo_controller']``) under
foxglove_bridge's names ``/fo_controller.controller_type``, ``/fo_controller.PID.Kp``, ...
(a bare name means the first node). ``getParameters`` reads them through the node's own
``get_parameters`` / ``list_parameters`` services; ``setParameters`` calls its
``set_parameters`` (rcl_interfaces/srv/SetParameters), so the same validation as ``ros2 param
set`` applies. A refusal comes back as a ``status`` message (level error, the node's reason)
and the panel gets the unchanged value. Changes from elsewhere (``ros2 param set``, the tuner)
reach subscribed clients through ``/parameter_events``.

Node parameters: ``port`` (8765; 0: any free port, printed), ``host`` (127.0.0.1), ``rate_hz``
(50.0), ``max_wall_hz`` (60.0), ``source`` (log | topics), ``message_backlog`` (256),
``parameter_nodes``, ``scene`` (true), ``call_timeout`` (2.0 s), ``stop_timeout`` (2.0 s),
``dt`` (1e-3 s, the simulator's step), ``nice`` (10).

:class:`WsClient` is a minimal client of the protocol (standard library only), used by the
tests and ``benchmarks/bench_graph.py --foxglove``.
"""
from __future__ import annotations

import base64
import functools
import hashlib
import json
import os
import socket
import struct
import threading
import time
from typing import Dict, List, Optional, Tuple

import numpy as np

__all__ = ['FoxgloveLive', 'main', 'WsClient', 'SAMPLED_TOPICS', 'EVENT_TOPICS', 'split_name',
           'native_from_ros', 'ros_from_native', 'SUBPROTOCOLS', 'AHEAD_TOPICS']

#: The subprotocols a client offers: the SDK (and foxglove_bridge >= 3) accept only the first, the
#: same ws-protocol as the older ``foxglove.websocket.v1`` under a new name.
SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')

#: 1 kHz topics, sampled at ``rate_hz``: topic -> (type, stamped)
SAMPLED_TOPICS = {
    '/joint_states': ('sensor_msgs/msg/JointState', True),
    '/fo_reference/joint_reference': ('sensor_msgs/msg/JointState', True),
    '/effort_controller/commands': ('std_msgs/msg/Float64MultiArray', False),
    '/fo_controller/tracking_error': ('std_msgs/msg/Float64MultiArray', False),
    '/fo_disturbance/torque': ('sensor_msgs/msg/JointState', True),
}
#: of those, the ones published ahead of the simulator in bursts (off the critical path): read
#: whole and decimated on a sim-time grid (``rate_hz`` per sim second) instead of latest-only
AHEAD_TOPICS = ('/fo_reference/joint_reference', '/fo_disturbance/torque')
#: low-rate topics, every message: topic -> (type, latched)
EVENT_TOPICS = {
    '/fo_sim/status': ('std_msgs/msg/String', True),
    '/fo_controller/parameter_changes': ('std_msgs/msg/String', False),
}

# rcl_interfaces/msg/ParameterType
_NOT_SET, _BOOL, _INT, _DOUBLE, _STRING, _BYTES, _BOOLS, _INTS, _DOUBLES, _STRINGS = range(10)
_FIELD = {_BOOL: 'bool_value', _INT: 'integer_value', _DOUBLE: 'double_value',
          _STRING: 'string_value', _BYTES: 'byte_array_value', _BOOLS: 'bool_array_value',
          _INTS: 'integer_array_value', _DOUBLES: 'double_array_value',
          _STRINGS: 'string_array_value'}


# ------------------------------------------------------------------------------------------
# parameter conversion (plain Python: rcl_interfaces ParameterValue <-> native values)
def split_name(full: str, nodes: List[str]) -> Tuple[str, str]:
    """``'/fo_controller.PID.Kp'`` -> ``('/fo_controller', 'PID.Kp')``; a bare name belongs to
    ``nodes[0]``. Raises KeyError for another node."""
    for n in nodes:
        if full.startswith(n + '.'):
            return n, full[len(n) + 1:]
    if not full.startswith('/'):
        return nodes[0], full
    raise KeyError(f'{full!r} is not a parameter of {", ".join(nodes)}')


def native_from_ros(value) -> Tuple[object, int]:
    """(native value, ROS type) of an rcl_interfaces ParameterValue (None if not set)."""
    t = int(value.type)
    if t not in _FIELD:
        return None, t
    v = getattr(value, _FIELD[t])
    if t == _BYTES:
        return bytes(b if isinstance(b, int) else ord(b) for b in v), t
    if t in (_BOOLS, _INTS, _DOUBLES, _STRINGS):
        conv = {_BOOLS: bool, _INTS: int, _DOUBLES: float, _STRINGS: str}[t]
        return [conv(x) for x in v], t
    return {_BOOL: bool, _INT: int, _DOUBLE: float, _STRING: str}[t](v), t


def ros_from_native(value, want: int = _NOT_SET) -> Tuple[int, str, object]:
    """(ROS type, ParameterValue field, value) for a native value; ``want`` (the parameter's
    current type) turns whole numbers into doubles where the parameter is a double (Foxglove
    sends 350.0 as 350). Raises ValueError for what ROS cannot hold."""
    def kind(x):
        if isinstance(x, bool):
            return _BOOL
        if isinstance(x, int):
            return _INT
        if isinstance(x, float):
            return _DOUBLE
        if isinstance(x, str):
            return _STRING
        raise ValueError(f'unsupported parameter value {x!r}')
    if isinstance(value, (bytes, bytearray)):
        return _BYTES, _FIELD[_BYTES], bytes(value)
    if isinstance(value, (list, tuple)):
        kinds = {kind(x) for x in value}
        if want == _DOUBLES or kinds == {_INT, _DOUBLE} or kinds == {_DOUBLE} or \
                (not value and want in (_NOT_SET, _DOUBLES)):
            if _BOOL in kinds or _STRING in kinds:
                raise ValueError(f'mixed array {value!r}')
            return _DOUBLES, _FIELD[_DOUBLES], [float(x) for x in value]
        if not value:
            want = want if want in (_BOOLS, _INTS, _STRINGS) else _DOUBLES
            return want, _FIELD[want], []
        if len(kinds) != 1:
            raise ValueError(f'mixed array {value!r}')
        t = {_BOOL: _BOOLS, _INT: _INTS, _STRING: _STRINGS}[kinds.pop()]
        return t, _FIELD[t], list(value)
    k = kind(value)
    if k == _INT and want == _DOUBLE:
        k, value = _DOUBLE, float(value)
    return k, _FIELD[k], value


# ------------------------------------------------------------------------------------------
# a minimal ws-protocol client (standard library), for tests and benchmarks
class WsClient:
    """Foxglove WebSocket protocol client: RFC 6455 framing over a plain socket.

    State kept from what :meth:`pump` receives: ``server_info``, ``channels`` {id: channel},
    ``messages`` [(channel id, log time, payload)] (unless ``keep=False``), ``counts`` {channel
    id: n}, ``status`` [status ops], ``param_values`` [parameterValues ops], ``time`` (ns)."""

    def __init__(self, host: str = '127.0.0.1', port: int = 8765, timeout: float = 10.0,
                 keep: bool = True, recv_buffer: Optional[int] = None):
        self.sock = socket.create_connection((host, port), timeout)
        if recv_buffer:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(recv_buffer))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f'GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n'
                           f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n'
                           f'Sec-WebSocket-Version: 13\r\n'
                           f'Sec-WebSocket-Protocol: {", ".join(SUBPROTOCOLS)}'
                           '\r\n\r\n').encode())
        buf = b''
        while b'\r\n\r\n' not in buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError('server closed during the handshake')
            buf += chunk
        head, rest = buf.split(b'\r\n\r\n', 1)
        self._buf = bytearray(rest)
        self._frag = (None, b'')
        lines = head.decode('latin-1').split('\r\n')
        if ' 101 ' not in lines[0] + ' ':
            raise ConnectionError(f'handshake refused: {lines[0]}')
        hdr = {k.strip().lower(): v.strip()
               for k, v in (ln.split(':', 1) for ln in lines[1:] if ':' in ln)}
        want = base64.b64encode(hashlib.sha1((key + '258EAFA5-E914-47DA-95CA-C5AB0DC85B11')
                                             .encode()).digest()).decode()
        if hdr.get('sec-websocket-accept') != want:
            raise ConnectionError('bad Sec-WebSocket-Accept')
        self.protocol = hdr.get('sec-websocket-protocol')
        self.keep = keep
        self.server_info: Optional[dict] = None
        self.channels: Dict[int, dict] = {}
        self.subs: Dict[int, int] = {}            # subscription id -> channel id
        self.messages: List[Tuple[int, int, bytes]] = []
        self.counts: Dict[int, int] = {}
        self.status: List[dict] = []
        self.param_values: List[dict] = []
        self.time: Optional[int] = None
        self._next_sub = 1
        self.closed = False
        self.close_reason = None

    # -- framing ---------------------------------------------------------------------------
    def _send_frame(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 65536:
            head += bytes([0x80 | 126]) + struct.pack('>H', n)
        else:
            head += bytes([0x80 | 127]) + struct.pack('>Q', n)
        mask = os.urandom(4)
        m = (mask * (n // 4 + 1))[:n]
        body = ((int.from_bytes(payload, 'little') ^ int.from_bytes(m, 'little'))
                .to_bytes(n, 'little') if n else b'')
        self.sock.sendall(head + mask + body)

    def _need(self, end: int) -> None:
        while len(self._buf) < end:
            chunk = self.sock.recv(max(65536, end - len(self._buf)))
            if not chunk:
                raise ConnectionError('server closed the connection')
            self._buf += chunk

    def _frame(self):
        """(opcode, fin, payload) of the frame at the start of the buffer, reading as needed; the
        frame is consumed only once complete, so a timeout midway loses nothing."""
        self._need(2)
        b0, b1 = self._buf[0], self._buf[1]
        n, o = b1 & 0x7F, 2
        if n == 126:
            self._need(4)
            (n,), o = struct.unpack_from('>H', self._buf, 2), 4
        elif n == 127:
            self._need(10)
            (n,), o = struct.unpack_from('>Q', self._buf, 2), 10
        mask = None
        if b1 & 0x80:
            self._need(o + 4)
            mask, o = bytes(self._buf[o:o + 4]), o + 4
        self._need(o + n)
        payload = bytes(self._buf[o:o + n])
        del self._buf[:o + n]
        if mask:
            payload = bytes(c ^ mask[i % 4] for i, c in enumerate(payload))
        return b0 & 0x0F, b0 & 0x80, payload

    def recv(self, timeout: Optional[float] = None):
        """One message: ``('text', dict)`` or ``('binary', bytes)``; None on timeout."""
        self.sock.settimeout(timeout)
        try:
            while True:
                op, fin, payload = self._frame()
                if op == 0x9:                       # ping
                    self._send_frame(0xA, payload)
                    continue
                if op == 0xA:
                    continue
                if op == 0x8:
                    self.closed = True
                    code = struct.unpack('>H', payload[:2])[0] if len(payload) >= 2 else None
                    self.close_reason = (code, payload[2:].decode('utf-8', 'replace'))
                    raise ConnectionError(f'server sent close {self.close_reason}')
                if op != 0:
                    self._frag = (op, b'')
                first_op, data = self._frag
                self._frag = (first_op, data + payload)
                if fin:
                    break
        except socket.timeout:
            return None
        (first_op, data), self._frag = self._frag, (None, b'')
        if first_op == 0x1:
            return 'text', json.loads(data.decode('utf-8'))
        return 'binary', data

    def send(self, obj: dict) -> None:
        self._send_frame(0x1, json.dumps(obj).encode('utf-8'))

    # -- protocol --------------------------------------------------------------------------
    def pump(self, timeout: Optional[float] = 0.1):
        """Receive one message and record it (see the class doc); returns it (None: timeout)."""
        m = self.recv(timeout)
        if m is None:
            return None
        kind, body = m
        if kind == 'text':
            op = body.get('op')
            if op == 'serverInfo':
                self.server_info = body
            elif op == 'advertise':
                for ch in body.get('channels', []):
                    self.channels[int(ch['id'])] = ch
            elif op == 'unadvertise':
                for cid in body.get('channelIds', []):
                    self.channels.pop(int(cid), None)
            elif op == 'status':
                self.status.append(body)
            elif op == 'parameterValues':
                self.param_values.append(body)
        elif body[:1] == b'\x01':                    # message data
            sid, t = struct.unpack_from('<IQ', body, 1)
            cid = self.subs.get(sid, -1)
            self.counts[cid] = self.counts.get(cid, 0) + 1
            if self.keep:
                self.messages.append((cid, t, body[13:]))
        elif body[:1] == b'\x02':                    # time
            (self.time,) = struct.unpack_from('<Q', body, 1)
        return m

    def pump_until(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not pred():
            left = end - time.monotonic()
            if left <= 0:
                return bool(pred())
            self.pump(min(left, 0.2))
        return True

    def by_topic(self) -> Dict[str, List[Tuple[int, bytes]]]:
        """The kept ``messages`` grouped by their channel's topic: {topic: [(log time, payload)]},
        in arrival order."""
        out: Dict[str, List[Tuple[int, bytes]]] = {}
        for cid, t, payload in self.messages:
            out.setdefault(self.channels[cid]['topic'], []).append((t, payload))
        return out

    def channel_id(self, topic: str) -> Optional[int]:
        for cid, ch in self.channels.items():
            if ch['topic'] == topic:
                return cid
        return None

    def subscribe(self, channel_ids) -> None:
        subs = []
        for cid in channel_ids:
            self.subs[self._next_sub] = int(cid)
            subs.append({'id': self._next_sub, 'channelId': int(cid)})
            self._next_sub += 1
        self.send({'op': 'subscribe', 'subscriptions': subs})

    def request(self, op: str, timeout: float = 10.0, **fields) -> Optional[dict]:
        """getParameters / setParameters with an id; waits for the answering parameterValues."""
        rid = f'{op}-{time.monotonic_ns()}'
        self.send(dict(op=op, id=rid, **fields))
        found = []

        def done():
            found[:] = [p for p in self.param_values if p.get('id') == rid]
            return bool(found)
        self.pump_until(done, timeout)
        return found[0] if found else None

    def close(self) -> None:
        try:
            self._send_frame(0x8, struct.pack('>H', 1000))
        except OSError:
            pass
        try:
            self.sock.close()
        except OSError:
            pass


# ------------------------------------------------------------------------------------------
# the node (rclpy from here on, imported lazily so that the helpers above stay plain Python)
@functools.lru_cache(maxsize=None)
def _node_class():
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from .common import decode_float64_multiarray, decode_joint_state

    QOS_SAMPLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                            reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE)
    QOS_AHEAD = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                           reliability=ReliabilityPolicy.BEST_EFFORT,
                           durability=DurabilityPolicy.VOLATILE)
    TOPIC_DISTURBANCE = '/fo_disturbance/torque'
    MARKER_PERIOD_NS = 500_000_000       # path markers every 0.5 s of sim time (x stride)

    class FoxgloveLive(Node):
        """``/fo_foxglove`` (module doc)."""

        def __init__(self, **kw):
            super().__init__('fo_foxglove', **kw)
            import foxglove
            from foxglove.websocket import Capability
            from .common import QOS_LATCHED, QOS_EVENTS, decode_stamp
            self._decode_stamp = decode_stamp
            self._qos_ahead, self._qos_sample = QOS_AHEAD, QOS_SAMPLE
            self.declare_parameter('port', 8765)
            self.declare_parameter('host', '127.0.0.1')
            self.declare_parameter('rate_hz', 50.0)
            self.declare_parameter('message_backlog', 256)
            self.declare_parameter('parameter_nodes', ['/fo_controller'])
            self.declare_parameter('scene', True)
            self.declare_parameter('call_timeout', 2.0)
            self.declare_parameter('source', 'log')
            self.declare_parameter('dt', 1e-3)
            # at most this many grid samples per wall second reach the clients (module doc)
            self.declare_parameter('max_wall_hz', 60.0)
            self.declare_parameter('stop_timeout', 2.0)
            # the live view is best effort: it yields the CPU to the control loop (niceness added
            # to this process; 0 keeps the scheduler's default)
            self.declare_parameter('nice', 10)
            gp = lambda n: self.get_parameter(n).value  # noqa: E731
            if int(gp('nice')) > 0:
                try:
                    os.nice(int(gp('nice')))
                except OSError:
                    pass
            self.rate_hz = float(gp('rate_hz'))
            if not self.rate_hz > 0:
                raise ValueError(f'rate_hz must be > 0, got {self.rate_hz}')
            self.call_timeout = float(gp('call_timeout'))
            self.source = str(gp('source'))
            if self.source not in ('log', 'topics'):
                raise ValueError(f"source must be 'log' or 'topics', got {self.source!r}")
            self.dt_ns = int(round(float(gp('dt')) * 1e9))
            self.param_nodes = [n if n.startswith('/') else '/' + n for n in gp('parameter_nodes')]
            self._lock = threading.Lock()
            self._resend = False                     # a client subscribed: re-send latched
            self._status_q: List[Tuple[str, object]] = []
            self._latched: Dict[str, Tuple[bytes, int]] = {}
            self._types: Dict[str, int] = {}         # full parameter name -> ROS type
            self.last_stamp = -1
            self.grid_ns = max(1, int(round(1e9 / self.rate_hz)))
            self.max_wall_hz = float(gp('max_wall_hz'))
            if not self.max_wall_hz >= 0:
                raise ValueError(f'max_wall_hz must be >= 0 (0: no cap), got {self.max_wall_hz}')
            self.stop_timeout = float(gp('stop_timeout'))
            self._next_ahead = {t: 0 for t in AHEAD_TOPICS}
            # grid samples streamed / skipped by the wall-time cap; stride: one grid point in
            # ``stride`` is streamed (1: all), from the sim rate over the last window
            self.stats = {'ticks': 0, 'logged': 0, 'samples': 0, 'skipped': 0, 'stride': 1}
            self.stride = 1
            self._rate_mark: Optional[Tuple[float, int]] = None   # (wall s, sim ns) at window start
            self.channels: Dict[str, object] = {}
            for topic, (typ, _) in list(SAMPLED_TOPICS.items()) + list(EVENT_TOPICS.items()):
                self._channel(topic, typ)
            self.scene = None
            if bool(gp('scene')):
                self._scene_setup()
            # samplers: subscriptions outside the executor's wait set (module doc)
            from fo_robot_sim.bag import message_class as get_message
            self.samplers = {}
            self._get_message = get_message
            self._dist_enabled = None if self.source == 'log' else True
            self._dist_fut = None
            for topic, (typ, latched) in EVENT_TOPICS.items():
                self.create_subscription(get_message(typ), topic, self._event_cb(topic, latched),
                                         QOS_LATCHED if latched else QOS_EVENTS, raw=True)
            if self.source == 'log':
                from .common import JOINT_NAMES, Float64ArrayCodec, JointStateCodec
                self._js = JointStateCodec(JOINT_NAMES)
                self._cmd, self._err = Float64ArrayCodec(3), Float64ArrayCodec(3)
                self._ref: Dict[int, tuple] = {}        # grid k -> (q_ref, dq_ref)
                self._dist: Dict[int, object] = {}      # k (one before a grid point) -> d
                self._u_hist = np.zeros((0, 3))         # u of the steps before this batch
                self._delay = 0                         # actuation delay (samples), /fo_sim/status
                self._last_k = -1
                self.create_subscription(get_message('std_msgs/msg/Float64MultiArray'),
                                         '/fo_controller/command_log', self._on_command_log,
                                         QOS_EVENTS, raw=True)
            self._param_setup()
            listener = _Listener(self)
            self.server = foxglove.start_server(
                name='fo-ros', host=str(gp('host')), port=int(gp('port')),
                capabilities=[Capability.Parameters, Capability.Time], server_listener=listener,
                message_backlog_size=int(gp('message_backlog')))
            self.port = self.server.port
            # log: the tick only empties the samplers of the ahead topics (and the command log
            # does it too): 25 Hz is plenty; topics: it is the sampling
            self.create_timer(1.0 / (min(self.rate_hz, 25.0) if self.source == 'log'
                                     else self.rate_hz), self._tick)
            self.get_logger().info(
                f'Foxglove WebSocket server on ws://{gp("host")}:{self.port} '
                f'(source {self.source}, {self.rate_hz:g} Hz sampling, parameters of '
                f'{", ".join(self.param_nodes)})')

        # -- channels ---------------------------------------------------------------------
        def _channel(self, topic, typ):
            ch = self.channels.get(topic)
            if ch is not None:
                return ch
            import foxglove
            from fo_robot_sim.bag import message_definition
            try:
                schema = foxglove.Schema(name=typ, encoding='ros2msg',
                                         data=message_definition(typ).encode('utf-8'))
            except Exception as exc:
                self.get_logger().warning(f'{topic}: no schema for {typ} ({exc}); not streamed')
                self.channels[topic] = None
                return None
            ch = foxglove.Channel(topic, schema=schema, message_encoding='cdr')
            self.channels[topic] = ch
            return ch

        def _log(self, topic, data, t, latched=False):
            ch = self.channels.get(topic)
            if ch is None:
                return
            if latched:
                self._latched[topic] = (bytes(data), t)
            elif not ch.has_sinks():
                return
            ch.log(bytes(data), log_time=max(int(t), 0))
            self.stats['logged'] += 1

        def _scene_setup(self):
            try:
                from fo_robot_sim.bag import _Scene
                from fo_robot_sim.model import Arm
                from fo_robot_sim import tf as T
                from rclpy.serialization import serialize_message
                from std_msgs.msg import String
                from fo_robot_sim.bag import exact_cdr
            except Exception as exc:          # the 3D scene is optional
                self.get_logger().warning(f'no 3D scene ({exc})')
                return
            self._Scene, self.arm = _Scene, Arm.rx60()
            self.scene = self._new_scene()
            self._scene_types = {_Scene.TOPIC_TF: T.TF_MESSAGE_TYPE,
                                 _Scene.TOPIC_TF_STATIC: T.TF_MESSAGE_TYPE,
                                 _Scene.TOPIC_URDF: 'std_msgs/msg/String',
                                 _Scene.TOPIC_PATH: 'visualization_msgs/msg/Marker',
                                 _Scene.TOPIC_REF_PATH: 'visualization_msgs/msg/Marker'}
            for topic, typ in self._scene_types.items():
                self._channel(topic, typ)
            urdf = String(data=self.arm.urdf())
            self._log(_Scene.TOPIC_URDF, exact_cdr(urdf, serialize_message(urdf)), 0, latched=True)
            self._log(_Scene.TOPIC_TF_STATIC, T.tf_message_cdr(0, T.static_transforms(self.arm)), 0,
                      latched=True)

        def _new_scene(self):
            # the bags' scene, with fewer and shorter path markers (each is rebuilt whole: a
            # few ms of Python for a 6 s path)
            return self._Scene(arm=self.arm, marker_period_ns=MARKER_PERIOD_NS * self.stride,
                               window_s=6.0)

        def _streaming(self):
            """Whether any client is subscribed to any channel."""
            return any(ch is not None and ch.has_sinks() for ch in self.channels.values())

        def _scene_wanted(self):
            return any(self.channels.get(t) is not None and self.channels[t].has_sinks()
                       for t in (self._Scene.TOPIC_TF, self._Scene.TOPIC_PATH,
                                 self._Scene.TOPIC_REF_PATH))

        def _feed_scene(self, topic, data, t):
            try:
                out = self.scene.on_message(topic, data, t)
            except Exception as exc:
                self.get_logger().warning(f'3D scene off ({exc})', throttle_duration_sec=10.0)
                return
            for stopic, styp, cdr, lt, qos in out or ():
                self._channel(stopic, styp)
                self._log(stopic, cdr, lt, latched=stopic in (self._Scene.TOPIC_URDF,
                                                               self._Scene.TOPIC_TF_STATIC))

        # -- the sampling tick (rate_hz) --------------------------------------------------
        @staticmethod
        def _take_latest(sub):
            last = None
            with sub.handle:
                while True:
                    r = sub.handle.take_message(sub.msg_type, True)
                    if r is None:
                        return last
                    last = r[0]

        def _add_sampler(self, topic):
            typ, stamped = SAMPLED_TOPICS[topic]
            sub = self.create_subscription(self._get_message(typ), topic, lambda _d: None,
                                           self._qos_ahead if topic in AHEAD_TOPICS
                                           else self._qos_sample, raw=True)
            self._subscriptions.remove(sub)          # not in the executor's wait set
            self.samplers[topic] = (sub, stamped)

        def _wanted_samplers(self):
            """The per-step topics to read now: none while no client is subscribed (no reader:
            no delivery per step for their publishers); ``source = log``: the ahead topics, the
            disturbance only while /fo_disturbance is enabled (disabled, it publishes zeros);
            ``topics``: all."""
            if not self._streaming():
                return set()
            if self.source == 'topics':
                return set(SAMPLED_TOPICS)
            return {t for t in AHEAD_TOPICS if t != TOPIC_DISTURBANCE or self._dist_enabled}

        def _sync_samplers(self):
            """Creates and destroys the samplers to match :meth:`_wanted_samplers`."""
            want = self._wanted_samplers()
            for topic in want - set(self.samplers):
                self._add_sampler(topic)
                self._next_ahead[topic] = 0
            for topic in set(self.samplers) - want:
                sub, _ = self.samplers.pop(topic)
                sub.destroy()
                if self.source == 'log':
                    (self._dist if topic == TOPIC_DISTURBANCE else self._ref).clear()

        def _set_dist(self, on):
            """``source = log``: whether /fo_disturbance is enabled (its torque read only then)."""
            self._dist_enabled = bool(on)
            self._sync_samplers()

        def _poll_dist(self):
            """Ask /fo_disturbance whether it is enabled, until it has answered once (then
            /parameter_events keeps us informed)."""
            from rcl_interfaces.srv import GetParameters
            if self._dist_enabled is not None and self._dist_fut is None:
                return
            if self._dist_fut is None:
                if self.stats['ticks'] % 25 == 1 and self._dist_cli.service_is_ready():
                    self._dist_fut = self._dist_cli.call_async(
                        GetParameters.Request(names=['enabled']))
                return
            if self._dist_fut.done():
                fut, self._dist_fut = self._dist_fut, None
                try:
                    v = fut.result().values[0]
                    if v.type == _BOOL:
                        self._set_dist(v.bool_value)
                except Exception:
                    pass

        def _tick(self):
            self.stats['ticks'] += 1
            self._sync_samplers()
            if self.source == 'log':
                self._poll_dist()
            if self._status_q:
                from foxglove import StatusLevel
                with self._lock:
                    q, self._status_q = self._status_q, []
                for msg, level in q:
                    self.server.publish_status(msg, getattr(StatusLevel, level))
            if self._resend:
                self._resend = False
                for topic, (data, t) in list(self._latched.items()):
                    self.channels[topic].log(data, log_time=max(t, 0))
            scene = self.scene is not None and self._scene_wanted()
            for topic, (sub, stamped) in self.samplers.items():
                if topic in AHEAD_TOPICS:
                    self._take_ahead(topic, sub, scene)
                    continue
                data = self._take_latest(sub)
                if data is None:
                    continue
                if stamped:
                    t = self._decode_stamp(data)
                    if topic == '/joint_states':
                        if t < self.last_stamp and self.scene is not None:   # reset: new episode
                            self.scene = self._new_scene()
                        self.last_stamp = t
                        self.server.broadcast_time(max(t, 0))
                else:
                    t = self.last_stamp
                self._log(topic, data, t)
                if scene and topic in self._Scene.INPUTS:
                    self._feed_scene(topic, data, t)

        def _take_ahead(self, topic, sub, scene):
            """Everything queued; logs the samples on the sim-time grid (one per ``grid_ns``).
            (The hot loop of this node: ~2 messages per sim step, so kept lean.) With no client
            subscribed it takes nothing (the samplers go at the next tick)."""
            if not self._streaming():
                return
            nxt = self._next_ahead[topic]
            g, dt_ns = self.grid_ns, self.dt_ns
            log = self.source == 'log'
            is_ref = topic == '/fo_reference/joint_reference'
            keep_d = log and not is_ref
            take, typ = sub.handle.take_message, sub.msg_type
            unpack = struct.unpack_from
            with sub.handle:
                while True:
                    r = take(typ, True)
                    if r is None:
                        break
                    data = r[0]
                    sec, nsec = unpack('<iI' if data[1] == 1 else '>iI', data, 4)
                    t = sec * 1_000_000_000 + nsec
                    if t + 50 * g < nxt:                    # time went back: a reset
                        nxt = 0
                    if keep_d and (t + dt_ns) % g == 0:     # d of the step before a grid point
                        self._dist[t // dt_ns] = decode_joint_state(data)[4].copy()
                    if t < nxt:
                        continue
                    nxt = (t // g + 1) * g
                    if log and is_ref:
                        _, _, qr, dqr, _ = decode_joint_state(data)
                        self._ref[t // dt_ns] = (qr.copy(), dqr.copy())
                    if (t // g) % self.stride:              # the wall-time cap (module doc)
                        continue
                    self._log(topic, data, t)
                    if scene and is_ref:
                        self._feed_scene(topic, data, t)
            self._next_ahead[topic] = nxt
            if is_ref:
                self._update_stride(nxt)

        def _update_stride(self, t_ns):
            """The wall-time cap: from the sim rate over the last >= 0.2 s of wall time, stream
            one grid point in ``stride`` so that at most ``max_wall_hz`` grid samples per wall
            second go out (lockstep at 3x real time, 50 Hz grid, cap 60: every 3rd, 60 ms of sim
            time apart; paced at 1x: all). Latest wins: the skipped ones are counted, not queued."""
            now = time.monotonic()
            if self._rate_mark is None or t_ns < self._rate_mark[1]:
                self._rate_mark = (now, t_ns)
                return
            w0, t0 = self._rate_mark
            if now - w0 < 0.2:
                return
            self._rate_mark = (now, t_ns)
            if t_ns == t0:                  # paused (between episodes): keep the last stride
                return
            sim_rate = (t_ns - t0) * 1e-9 / (now - w0)           # sim s per wall s
            want = sim_rate * self.rate_hz / self.max_wall_hz if self.max_wall_hz > 0 else 1.0
            stride = max(1, int(np.ceil(want - 1e-9)))
            if stride != self.stride:
                self.get_logger().info(
                    f'{sim_rate:.2f}x real time: streaming every {stride}. grid sample '
                    f'(max_wall_hz {self.max_wall_hz:g}; {self.stats["skipped"]} skipped so far)',
                    throttle_duration_sec=10.0)
            self.stride = self.stats['stride'] = stride
            if self.scene is not None:          # path markers: ~2 per wall second, likewise
                self.scene.marker_period = MARKER_PERIOD_NS * stride

        def _on_command_log(self, data):
            """``source = log``: rows [k, e, de, u] of 100 steps; the grid rows become
            /joint_states (q = q_ref - e, dq = dq_ref - de, effort = the applied torque of the
            step before: u of D steps earlier + d, D the actuation delay),
            /effort_controller/commands (u) and /fo_controller/tracking_error (e)."""
            try:
                _, flat = decode_float64_multiarray(data)
                rows = np.asarray(flat).reshape(-1, 10)
            except Exception:
                return
            if not rows.shape[0]:
                return
            ks = rows[:, 0].astype(np.int64)
            if ks[0] < self._last_k:                            # a reset: a new episode
                self._u_hist = np.zeros((0, 3))
            # u of step m at U[m - m0]: the earlier batches' last D + 1 rows, then this one's
            U = np.concatenate([self._u_hist, rows[:, 7:10]])
            m0 = int(ks[0]) - self._u_hist.shape[0]
            self._u_hist = U[-(self._delay + 1):].copy()
            if not self._streaming():                   # no client: only the state kept
                self._last_k = int(ks[-1])
                return
            scene = self.scene is not None and self._scene_wanted()
            for topic, (sub, _) in self.samplers.items():   # the references up to now
                self._take_ahead(topic, sub, scene)
            g = max(1, self.grid_ns // self.dt_ns)
            if ks[0] < self._last_k and self.scene is not None:    # a reset: a new episode
                self.scene = self._new_scene()
            on_grid = np.flatnonzero(ks % g == 0)
            mine = ks[on_grid] % (g * self.stride) == 0
            streamed = on_grid[mine]
            for k in ks[on_grid[~mine]]:                        # skipped by the wall-time cap
                self._ref.pop(int(k), None)
                self._dist.pop(int(k) - 1, None)
            self.stats['samples'] += streamed.size
            self.stats['skipped'] += on_grid.size - streamed.size
            for i in streamed:
                k = int(ks[i])
                e, de, u = rows[i, 1:4], rows[i, 4:7], rows[i, 7:10]
                # the torque of step k - 1 (what moved the arm to this state): the command of
                # step k - 1 - D (D = the actuation delay; zero before the first one arrives)
                m = k - 1 - self._delay
                u_prev = U[m - m0] if m >= m0 and m >= 0 else np.zeros(3)
                t = k * self.dt_ns
                self._cmd.data[:] = u
                self._log('/effort_controller/commands', self._cmd.encode(), t)
                self._err.data[:] = e
                self._log('/fo_controller/tracking_error', self._err.encode(), t)
                ref = self._ref.pop(k, None)
                if ref is None:
                    continue
                js = self._js
                np.subtract(ref[0], e, out=js.q)
                np.subtract(ref[1], de, out=js.dq)
                d = self._dist.pop(k - 1, None)
                js.tau[:] = u_prev if (d is None or k == 0) else u_prev + d
                if k == 0:
                    js.tau[:] = 0.0
                b = js.encode(t)
                self.last_stamp = t
                self._log('/joint_states', b, t)
                self.server.broadcast_time(t)
                if scene:
                    self._feed_scene('/joint_states', b, t)
            self._last_k = int(ks[-1])
            k = self._last_k
            for dct in (self._ref, self._dist):
                if len(dct) > 4000:
                    for kk in [kk for kk in dct if kk < k - 2000 or kk > k + 2000]:
                        del dct[kk]

        def _event_cb(self, topic, latched):
            status = topic == '/fo_sim/status' and self.source == 'log'

            def cb(data):
                if status:
                    self._on_sim_status(data)
                self._log(topic, data, self.last_stamp, latched=latched)
            return cb

        def _on_sim_status(self, data):
            """The actuation delay in effect (``actuation_delay`` of the simulator's status JSON,
            a std_msgs/String): the rebuilt joint-state effort is the command of D steps before."""
            try:
                n = struct.unpack_from('<I' if data[1] == 1 else '>I', data, 4)[0]
                d = json.loads(bytes(data[8:8 + n]).rstrip(b'\x00')).get('actuation_delay')
            except Exception:
                return
            if isinstance(d, int) and not isinstance(d, bool) and 0 <= d <= 100000:
                self._delay = d

        # -- parameters -------------------------------------------------------------------
        def _param_setup(self):
            from rcl_interfaces.msg import ParameterEvent
            from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
            self._srv = {n: {'list': self.create_client(ListParameters, f'{n}/list_parameters'),
                             'get': self.create_client(GetParameters, f'{n}/get_parameters'),
                             'set': self.create_client(SetParameters, f'{n}/set_parameters')}
                         for n in self.param_nodes}
            from .common import QOS_EVENTS
            self.create_subscription(ParameterEvent, '/parameter_events', self._on_param_event,
                                     QOS_EVENTS)
            self._dist_cli = self.create_client(GetParameters, '/fo_disturbance/get_parameters')

        def _call(self, node, kind, request):
            """Service call from the server's thread while the executor spins the responses in
            the main thread; None on timeout."""
            cli = self._srv[node][kind]
            end = time.monotonic() + self.call_timeout
            while not cli.service_is_ready():
                if time.monotonic() > end:
                    return None
                time.sleep(0.01)
            fut = cli.call_async(request)
            while not fut.done():
                if time.monotonic() > end:
                    cli.remove_pending_request(fut)
                    return None
                time.sleep(0.002)
            return fut.result()

        def _fox(self, full, value):
            import foxglove
            native, t = native_from_ros(value)
            self._types[full] = t
            if native is None:
                return foxglove.Parameter(full)
            hint = {_DOUBLE: foxglove.ParameterType.Float64,
                    _DOUBLES: foxglove.ParameterType.Float64Array,
                    _BYTES: foxglove.ParameterType.ByteArray}.get(t)
            return foxglove.Parameter(full, value=native, type=hint)

        def get_parameters(self, names) -> list:
            from rcl_interfaces.srv import GetParameters, ListParameters
            want: Dict[str, List[str]] = {}
            if not names:
                for n in self.param_nodes:
                    r = self._call(n, 'list', ListParameters.Request())
                    if r is not None:
                        want[n] = list(r.result.names)
            else:
                for full in names:
                    try:
                        n, p = split_name(full, self.param_nodes)
                    except KeyError:
                        continue
                    want.setdefault(n, []).append(p)
            out = []
            for n, ps in want.items():
                r = self._call(n, 'get', GetParameters.Request(names=ps))
                if r is None:
                    continue
                for p, v in zip(ps, r.values):
                    out.append(self._fox(f'{n}.{p}', v))
            return out

        def set_parameters(self, params) -> list:
            from rcl_interfaces.msg import Parameter, ParameterValue
            from rcl_interfaces.srv import SetParameters
            by_node: Dict[str, list] = {}
            names = []
            for fp in params:
                try:
                    n, p = split_name(fp.name, self.param_nodes)
                    full = f'{n}.{p}'
                    if full not in self._types:
                        self.get_parameters([full])
                    t, field, v = ros_from_native(fp.get_value(), self._types.get(full, _NOT_SET))
                except (KeyError, ValueError) as exc:
                    self._status(f'{fp.name}: refused: {exc}')
                    continue
                pv = ParameterValue(type=t)
                setattr(pv, field, v)
                by_node.setdefault(n, []).append(Parameter(name=p, value=pv))
                names.append(full)
            for n, ps in by_node.items():
                r = self._call(n, 'set', SetParameters.Request(parameters=ps))
                if r is None:
                    self._status(f'{n}: set_parameters did not answer within '
                                 f'{self.call_timeout:g} s')
                    continue
                for p, res in zip(ps, r.results):
                    if not res.successful:
                        self._status(f'{n}.{p.name}: refused by {n}: {res.reason}')
                        self.get_logger().warning(f'{n}.{p.name} refused: {res.reason}')
            return self.get_parameters(names) if names else []

        def _status(self, msg, level='Error'):
            with self._lock:
                self._status_q.append((msg, level))

        def _on_param_event(self, ev):
            if ev.node == '/fo_disturbance' and self.source == 'log':
                for p in list(ev.new_parameters) + list(ev.changed_parameters):
                    if p.name == 'enabled' and p.value.type == _BOOL:
                        self._set_dist(p.value.bool_value)
            if ev.node not in self.param_nodes:
                return
            ps = [self._fox(f'{ev.node}.{p.name}', p.value)
                  for p in list(ev.new_parameters) + list(ev.changed_parameters)]
            if ps:
                self.server.publish_parameter_values(ps)

        def stop_server(self) -> bool:
            """Stops the WebSocket server; False if that did not finish within
            ``stop_timeout``. (The SDK sends each client a Close frame and waits until it is
            written: for a client that stopped reading, whose socket is full, that wait never ends,
            so it runs in a daemon thread that is left behind.)"""
            done = threading.Event()

            def stop():
                try:
                    self.server.stop()
                except Exception:
                    pass
                done.set()
            threading.Thread(target=stop, name='fo_foxglove_stop', daemon=True).start()
            if done.wait(self.stop_timeout):
                return True
            self.get_logger().warning(
                f'server stop did not finish within {self.stop_timeout:g} s (a client that '
                'does not read); leaving it behind')
            return False

        def destroy_node(self):
            self.stop_server()
            self.get_logger().info(
                f'streamed {self.stats["samples"]} grid samples, {self.stats["skipped"]} skipped '
                f'by the wall-time cap (max_wall_hz {self.max_wall_hz:g})')
            for sub, _ in self.samplers.values():
                try:
                    sub.destroy()
                except Exception:
                    pass
            for ch in self.channels.values():
                try:
                    ch is not None and ch.close()
                except Exception:
                    pass
            return super().destroy_node()

    class _Listener:
        """foxglove.websocket.ServerListener: called on the SDK's threads."""

        def __init__(self, owner):
            self.owner = owner

        def on_subscribe(self, client, channel):
            self.owner._resend = True

        def on_unsubscribe(self, client, channel):
            return None

        def on_get_parameters(self, client, param_names, request_id=None):
            try:
                return self.owner.get_parameters(list(param_names))
            except Exception as exc:
                self.owner._status(f'getParameters failed: {exc}')
                return []

        def on_set_parameters(self, client, parameters, request_id=None):
            try:
                return self.owner.set_parameters(list(parameters))
            except Exception as exc:
                self.owner._status(f'setParameters failed: {exc}')
                return []

        def on_parameters_subscribe(self, param_names):
            return None

        def on_parameters_unsubscribe(self, param_names):
            return None

    return FoxgloveLive


def __getattr__(name):
    if name == 'FoxgloveLive':
        return _node_class()
    raise AttributeError(name)


def main(args=None) -> int:
    from .common import run_node
    cls = _node_class()
    return run_node(cls, args)


if __name__ == '__main__':
    raise SystemExit(main())
