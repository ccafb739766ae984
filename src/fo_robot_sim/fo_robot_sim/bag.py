"""MCAP bags with a rosbag2 (Jazzy) ``metadata.yaml``: writer, reader and crash recovery.

Part of the ROS shell (rclpy is used for CDR serialisation only; no node, no ``rclpy.init``).

Layout written by :class:`BagWriter`::

    bags/<name>/
        metadata.yaml       rosbag2_bagfile_information, version 9 (what rosbag2 Jazzy writes)
        <name>_0.mcap       profile "ros2", ros2msg schemas, cdr messages, zstd/lz4 chunks

* Schemas: ``name = pkg/msg/Type``, ``encoding = ros2msg``, data = the complete concatenated
  definition in the rosbag2 form (main ``.msg`` text, then for every dependency, depth first and
  each once: ``\\n`` + 80 ``=`` + ``\\nMSG: pkg/Type\\n`` + its text), read from the installed
  ``share/<pkg>/msg/<Type>.msg`` files (falls back to a definition generated from the rclpy
  message class when no ``.msg`` file is installed).
* Channels: ``message_encoding = cdr``, metadata ``offered_qos_profiles`` (a YAML string, the
  rosbag2 v9 form with ``keep_last``/``reliable``/... names) and ``topic_type_hash`` (RIHS01 from
  the installed ``<Type>.json`` type description, empty if unknown).
* The MCAP itself (records, chunks, message/chunk indexes, statistics, summary, CRCs, footer)
  is written by the mcap library's ``mcap.writer.Writer``; Schema and Channel records are also
  written top-level the moment a topic is registered (so a killed run still names its topics).
  What no library does is kept here: the rosbag2 ``metadata.yaml``, the QoS channel metadata,
  the ros2msg schemas with full definitions, exact CDR lengths, Ctrl-C/SIGTERM finalisation.
* Chunks close every ``chunk_size`` bytes **and** at least every ``flush_interval_s`` seconds of
  wall time (checked on each write and by a small background thread), and the file stream is
  flushed to the OS each time: a process killed with SIGKILL leaves a file that is complete up to
  its last chunk; :func:`recover` (command line: ``fo-bag recover bags/<name>``) reads it with
  mcap's ``StreamReader`` up to the last complete chunk and writes a valid bag again.
* At close: a ``rosbag2`` metadata record (key ``serialized_metadata``, like rosbag2 Jazzy's
  ``update_metadata``), summary (schemas, channels, statistics, chunk indexes, summary offsets),
  footer, and ``metadata.yaml`` rewritten atomically (it is also written at open and whenever a
  topic is registered, with the counts known then).

Cost (``benchmarks/bench_bag.py``, 3-joint JointState CDR): mcap's ``Writer`` 3.2 us/message,
``BagWriter.write_serialized`` 4.5 us/message CPU (a 1 kHz run with 8 topics: ~4 % of a core).

Log times are whatever the caller gives (here: sim time in ns).
"""
from __future__ import annotations

import atexit
import importlib
import importlib.util
import json
import os
import re
import signal
import struct
import sys
import threading
import time
import weakref
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, Iterator, List, Optional, Tuple, Union

import yaml
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema
from mcap.opcode import Opcode

try:  # pragma: no cover - version lookup only
    from importlib.metadata import version as _pkg_version
    _VERSION = _pkg_version('fo_robot_sim')
except Exception:  # pragma: no cover
    _VERSION = '0'

__all__ = [
    'BagWriter', 'BagClosedError', 'read_bag', 'read_bag_raw', 'iter_raw_messages', 'recover', 'RecoverResult',
    'load_metadata', 'install_signal_handlers', 'message_definition', 'type_description_hash',
    'type_name_of', 'exact_cdr', 'message_class', 'qos_profile', 'qos_yaml', 'DEFAULT_QOS',
    'METADATA_VERSION', 'uninstall_signal_handlers',
]

MCAP_MAGIC = b'\x89MCAP0\r\n'
METADATA_VERSION = 9           # rosbag2 Jazzy
ROS_DISTRO = 'jazzy'
PROFILE = 'ros2'
LIBRARY = f'fo-ros fo_robot_sim.bag {_VERSION}'
SEPARATOR = '=' * 80
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}   # RMW_DURATION_INFINITE

PathLike = Union[str, os.PathLike]


class BagClosedError(RuntimeError):
    """Raised when writing to a bag closed by ``close()``."""


# --------------------------------------------------------------------------------------------
# type names, message definitions, type hashes
# --------------------------------------------------------------------------------------------

_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})


def _normalise_type(type_name: str) -> Tuple[str, str, str]:
    """``'pkg/Type'`` or ``'pkg/msg/Type'`` -> ``('pkg', 'msg', 'Type')``."""
    parts = type_name.strip().split('/')
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f'not a ROS message type name: {type_name!r}')


def type_name_of(msg_or_type: Any) -> str:
    """``'pkg/msg/Type'`` for an rclpy message instance, message class or type-name string."""
    if isinstance(msg_or_type, str):
        return '/'.join(_normalise_type(msg_or_type))
    cls = msg_or_type if isinstance(msg_or_type, type) else type(msg_or_type)
    mod = cls.__module__.split('.')
    if len(mod) < 2:
        raise ValueError(f'{cls!r} is not a generated ROS message class')
    return f'{mod[0]}/{mod[1]}/{cls.__name__}'


def message_class(type_name: str):
    """The rclpy message class for ``pkg/msg/Type`` (imports ``pkg.msg``)."""
    pkg, ns, name = _normalise_type(type_name)
    return getattr(importlib.import_module(f'{pkg}.{ns}'), name)


def _share_dirs(pkg: str) -> List[Path]:
    """Candidate ``share/<pkg>`` directories: ament index, this interpreter's prefixes, and the
    prefix the package's Python module was installed into."""
    out: List[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory
        out.append(Path(get_package_share_directory(pkg)))
    except Exception:
        pass
    ament = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    for prefix in (sys.prefix, sys.base_prefix, *ament):
        if prefix:
            out.append(Path(prefix) / 'share' / pkg)
    try:
        spec = importlib.util.find_spec(pkg)
        if spec is not None and spec.origin:
            # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py -> <prefix>/share/<pkg>
            out.append(Path(spec.origin).resolve().parents[4] / 'share' / pkg)
    except Exception:
        pass
    seen, uniq = set(), []
    for p in out:
        if p not in seen:
            seen.add(p)
            uniq.append(p)
    return uniq


def _interface_file(type_name: str, ext: str) -> Optional[Path]:
    pkg, ns, name = _normalise_type(type_name)
    for d in _share_dirs(pkg):
        f = d / ns / f'{name}.{ext}'
        if f.is_file():
            return f
    return None


def _msg_dependencies(text: str, pkg: str) -> List[str]:
    """Non-primitive field types of a ``.msg`` text as ``pkg/Type``, sorted (rosbag2 order)."""
    deps = set()
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        tok = line.split()[0]
        tok = tok.split('[', 1)[0].split('<', 1)[0]
        if not re.fullmatch(r'[A-Za-z0-9_/]+', tok) or tok in _PRIMITIVES:
            continue
        if '/' in tok:
            parts = tok.split('/')
            tok = f'{parts[0]}/{parts[-1]}'
        else:
            tok = f'{pkg}/{tok}'
        deps.add(tok)
    return sorted(deps)


_IDL_TO_MSG = {'boolean': 'bool', 'octet': 'byte', 'float': 'float32', 'double': 'float64',
               'long double': 'float64'}


def _idl_field_to_msg(t: str) -> Tuple[str, Optional[str]]:
    """rclpy ``get_fields_and_field_types`` entry -> (.msg type, nested ``pkg/Type`` or None)."""
    suffix = ''
    m = re.fullmatch(r'sequence<(.+?)(?:,\s*(\d+))?>', t)
    if m:
        t, bound = m.group(1), m.group(2)
        suffix = f'[<={bound}]' if bound else '[]'
    else:
        m = re.fullmatch(r'(.+)\[(\d+)\]', t)
        if m:
            t, suffix = m.group(1), f'[{m.group(2)}]'
    m = re.fullmatch(r'(w?string)<(\d+)>', t)
    if m:
        t = f'{m.group(1)}<={m.group(2)}'
    t = _IDL_TO_MSG.get(t, t)
    nested = t if '/' in t else None
    if nested:
        parts = nested.split('/')
        nested = f'{parts[0]}/{parts[-1]}'
        t = nested
    return t + suffix, nested


def _generated_msg_text(type_name: str) -> str:
    """A ``.msg`` text rebuilt from the rclpy class (fields only, no constants/comments)."""
    cls = message_class(type_name)
    lines = []
    for fname, ftype in cls.get_fields_and_field_types().items():
        mtype, _ = _idl_field_to_msg(ftype)
        lines.append(f'{mtype} {fname}')
    return '\n'.join(lines) + '\n'


# .msg texts of types that are not installed here (tf2_msgs is not on PyPI); their dependencies
# are read from the installed packages as usual
_BUILTIN_MSG_TEXT = {'tf2_msgs/msg/TFMessage': 'geometry_msgs/TransformStamped[] transforms\n'}
# and their RIHS01 type hashes (Jazzy; checked against rosbags' hash of the definition in tests)
_BUILTIN_TYPE_HASH = {'tf2_msgs/msg/TFMessage':
                      'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'}


@lru_cache(maxsize=None)
def _msg_text(type_name: str) -> Tuple[str, bool]:
    """(.msg text, from_file)."""
    f = _interface_file(type_name, 'msg')
    if f is not None:
        return f.read_text(encoding='utf-8'), True
    builtin = _BUILTIN_MSG_TEXT.get(type_name_of(type_name))
    if builtin is not None:
        return builtin, True
    return _generated_msg_text(type_name), False


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Complete concatenated ros2msg definition, as rosbag2 writes it into MCAP schemas.

    Raises ``LookupError`` if neither a ``.msg`` file nor the rclpy class can be found.
    """
    seen = set()

    def rec(tname: str, depth: int) -> str:
        if depth > 50:
            raise RuntimeError(f'message definition recursion too deep for {type_name}')
        try:
            text, _ = _msg_text(tname)
        except Exception as exc:
            raise LookupError(f'no message definition found for {tname}') from exc
        pkg = _normalise_type(tname)[0]
        out = text
        for dep in _msg_dependencies(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            out += '\n' + SEPARATOR + '\nMSG: ' + dep + '\n' + rec(dep, depth + 1)
        return out

    return rec(type_name_of(type_name), 0)


@lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """RIHS01 type hash from the installed ``<Type>.json`` type description ('' if unknown)."""
    tname = type_name_of(type_name)
    f = _interface_file(tname, 'json')
    if f is None:
        return _BUILTIN_TYPE_HASH.get(tname, '')
    try:
        data = json.loads(f.read_text(encoding='utf-8'))
        for entry in data.get('type_hashes', []):
            if entry.get('type_name') == tname:
                return str(entry.get('hash_string', ''))
    except Exception:
        pass
    return ''


# --------------------------------------------------------------------------------------------
# exact CDR length of an rclpy message
# --------------------------------------------------------------------------------------------
# ``rclpy.serialization.serialize_message`` (rmw_fastrtps ``rmw_serialize``) returns a buffer of
# the *estimated* serialized size, which counts alignment padding for empty sequences of 8-byte
# types; the tail beyond the real CDR data is uninitialised memory. Over the wire (and hence in
# rosbag2 recordings) only the real data is sent. ``exact_cdr`` cuts the buffer to the real
# length, computed from the message (XCDR1 alignment, relative to the end of the 4-byte
# encapsulation header), so bags hold deterministic, exactly sized payloads that strict readers
# (e.g. rosbags) accept.

_BASIC_SIZE = {'boolean': 1, 'octet': 1, 'char': 1, 'int8': 1, 'uint8': 1, 'int16': 2,
               'uint16': 2, 'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8,
               'double': 8}
_SIZERS: Dict[type, Callable[[Any, int], int]] = {}


def _type_sizer(t) -> Callable[[Any, int], int]:
    from rosidl_parser import definition as d
    if isinstance(t, d.BasicType):
        sz = _BASIC_SIZE[t.typename]          # KeyError for wchar / long double: unsupported
        return lambda v, p: p + (-p % sz) + sz
    if isinstance(t, d.AbstractWString):
        raise KeyError('wstring')
    if isinstance(t, d.AbstractString):
        def string(v, p):
            p += (-p % 4) + 5
            return p + (len(v) if v.isascii() else len(v.encode('utf-8')))
        return string
    if isinstance(t, d.NamespacedType):
        name = '/'.join([*t.namespaces, t.name])
        holder: List[Callable[[Any, int], int]] = []

        def nested(v, p):
            if not holder:
                holder.append(_class_sizer(message_class(name)))
            return holder[0](v, p)
        return nested
    if isinstance(t, (d.AbstractSequence, d.Array)):
        vt = t.value_type
        is_seq = isinstance(t, d.AbstractSequence)
        if isinstance(vt, d.BasicType):
            esz = _BASIC_SIZE[vt.typename]

            def prim(v, p):
                if is_seq:
                    p += (-p % 4) + 4
                n = len(v)
                return p + (-p % esz) + n * esz if n else p
            return prim
        elem = _type_sizer(vt)

        def seq(v, p):
            if is_seq:
                p += (-p % 4) + 4
            for x in v:
                p = elem(x, p)
            return p
        return seq
    raise KeyError(type(t).__name__)


def _class_sizer(cls) -> Callable[[Any, int], int]:
    f = _SIZERS.get(cls)
    if f is None:
        names = list(cls.get_fields_and_field_types())
        fields = [(n, _type_sizer(t)) for n, t in zip(names, cls.SLOT_TYPES)]
        if not fields:      # empty message: CDR carries one dummy uint8
            _SIZERS[cls] = f = lambda msg, p: p + 1
            return f

        def f(msg, p):
            for n, sz in fields:
                p = sz(getattr(msg, n), p)
            return p
        _SIZERS[cls] = f
    return f


def exact_cdr(msg: Any, data: bytes) -> bytes:
    """``data`` (from ``serialize_message(msg)``) cut to the real CDR length of ``msg``."""
    try:
        n = 4 + _class_sizer(type(msg))(msg, 0)
    except Exception:
        return data
    return data[:n] if n <= len(data) else data


# --------------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------------

DEFAULT_QOS = {
    'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile',
    'deadline': dict(INFINITE_DURATION), 'lifespan': dict(INFINITE_DURATION),
    'liveliness': 'automatic', 'liveliness_lease_duration': dict(INFINITE_DURATION),
    'avoid_ros_namespace_conventions': False,
}

_POLICY_NAMES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


_SYSTEM_DEFAULT = {'history': 'keep_last', 'reliability': 'reliable', 'durability': 'volatile',
                   'liveliness': 'automatic'}


def _duration_dict(d: Any) -> Dict[str, int]:
    if isinstance(d, dict):
        return {'sec': int(d['sec']), 'nsec': int(d['nsec'])}
    ns = int(getattr(d, 'nanoseconds', d))
    if ns <= 0:           # unspecified -> what a live DDS endpoint reports (infinite)
        return dict(INFINITE_DURATION)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def qos_profile(qos: Any = None, **overrides) -> Dict[str, Any]:
    """A rosbag2 v9 QoS dict from ``None`` (defaults), a dict (merged over the defaults) or an
    ``rclpy.qos.QoSProfile``; keyword overrides last (e.g. ``depth=1``)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in DEFAULT_QOS.items()}
    if qos is None:
        pass
    elif isinstance(qos, dict):
        out.update(qos)
    else:   # rclpy QoSProfile (duck typed)
        for k in ('history', 'reliability', 'durability', 'liveliness'):
            v = getattr(qos, k)
            out[k] = _POLICY_NAMES[k].get(int(v), 'unknown')
        out['depth'] = int(qos.depth)
        for k in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            out[k] = getattr(qos, k)
        out['avoid_ros_namespace_conventions'] = bool(qos.avoid_ros_namespace_conventions)
    out.update(overrides)
    for k in ('history', 'reliability', 'durability', 'liveliness'):
        if isinstance(out[k], int):
            out[k] = _POLICY_NAMES[k].get(out[k], 'unknown')
        out[k] = str(getattr(out[k], 'name', out[k])).lower()
        if out[k] == 'system_default':      # what a live DDS endpoint reports for it
            out[k] = _SYSTEM_DEFAULT[k]
    for k in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        out[k] = _duration_dict(out[k])
    out['depth'] = int(out['depth'])
    out['avoid_ros_namespace_conventions'] = bool(out['avoid_ros_namespace_conventions'])
    return {k: out[k] for k in DEFAULT_QOS}


def qos_yaml(profiles: List[Dict[str, Any]]) -> str:
    """The YAML string rosbag2 stores in the MCAP channel metadata ``offered_qos_profiles``."""
    if not profiles:
        return ''
    return _dump_yaml(list(profiles))


#: PyYAML's safe loader on libyaml's parser where the wheel has it (the same documents; a bag's
#: metadata.yaml in ~6 ms instead of ~55).
_SafeLoader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _parse_qos_yaml(text: str) -> List[Dict[str, Any]]:
    if not text:
        return []
    try:
        data = yaml.load(text, Loader=_SafeLoader)
        return [qos_profile(d) for d in data] if isinstance(data, list) else []
    except Exception:
        return []


# --------------------------------------------------------------------------------------------
# metadata.yaml
# --------------------------------------------------------------------------------------------

@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: List[Dict[str, Any]]
    type_hash: str
    count: int = 0


def _bag_info(files: List[Tuple[str, int, int, int]], topics: Iterable[_Topic],
              custom_data: Optional[Dict[str, str]]) -> Dict[str, Any]:
    """``rosbag2_bagfile_information`` body. ``files``: (relative path, count, start, end)."""
    counts = [f[1] for f in files]
    with_msgs = [f for f in files if f[1] > 0]
    start = min((f[2] for f in with_msgs), default=0)
    end = max((f[3] for f in with_msgs), default=0)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': int(max(0, end - start))},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': int(sum(counts)),
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': 'cdr',
                'offered_qos_profiles': [dict(q) for q in t.qos],
                'type_description_hash': t.type_hash,
            }, 'message_count': int(t.count)}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f[0] for f in files],
        'files': [{'path': f[0],
                   'starting_time': {'nanoseconds_since_epoch': int(f[2] if f[1] else 0)},
                   'duration': {'nanoseconds': int(max(0, f[3] - f[2]) if f[1] else 0)},
                   'message_count': int(f[1])} for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


class _NoAliasDumper(getattr(yaml, 'CSafeDumper', yaml.SafeDumper)):
    """PyYAML's safe dumper, on libyaml's emitter where the wheel has it (a bag's metadata.yaml,
    rewritten as topics register and chunks close, in ~3 ms instead of ~20; the same text for
    the bags of fo-reproduce, compared), never writing anchors and aliases."""
    def ignore_aliases(self, data):
        return True


def _dump_yaml(obj: Any) -> str:
    return yaml.dump(obj, Dumper=_NoAliasDumper, sort_keys=False, default_flow_style=False,
                     width=1 << 20)


def _write_metadata_yaml(bag_dir: Path, info: Dict[str, Any]) -> None:
    tmp = bag_dir / '.metadata.yaml.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        f.write(_dump_yaml({'rosbag2_bagfile_information': info}))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, bag_dir / 'metadata.yaml')


def load_metadata(path: PathLike) -> Dict[str, Any]:
    """The ``rosbag2_bagfile_information`` dict of a bag directory (or of the directory holding
    the given ``.mcap`` file)."""
    p = Path(path)
    d = p if p.is_dir() else p.parent
    with open(d / 'metadata.yaml', encoding='utf-8') as f:
        return yaml.load(f, Loader=_SafeLoader)['rosbag2_bagfile_information']


# --------------------------------------------------------------------------------------------
# the MCAP file: mcap's own Writer (no policy here: no timers, no metadata.yaml)
# --------------------------------------------------------------------------------------------

_COMPRESSIONS = ('zstd', 'lz4', 'none')


class _McapFile:
    """A chunked MCAP file written by ``mcap.writer.Writer`` (records, chunks, message and chunk
    indexes, statistics, summary, CRCs, footer are the library's).

    Two additions, both made of the library's own record classes:

    * Schema and Channel records are also written as top-level records the moment they are
      registered (the library puts them into the next chunk only, and drops nothing: the
      chunk copy stays, which MCAP allows), so a recording killed before its first chunk still
      names its topics, types and QoS;
    * per-topic counts and times, and ``unflushed`` (messages not yet in a closed chunk), for the
      ``metadata.yaml`` and the time-based flush of :class:`BagWriter`.
    """

    def __init__(self, path: Path, compression: str, chunk_size: int, mode: str = 'xb'):
        from mcap.writer import CompressionType, Writer
        if compression not in _COMPRESSIONS:
            raise ValueError(f'compression must be one of {_COMPRESSIONS}, not {compression!r}')
        self.path = path
        self.compression = '' if compression == 'none' else compression
        self.chunk_size = int(chunk_size)
        self.stream = open(path, mode)
        ctype = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                 'none': CompressionType.NONE}[compression]
        self.writer = Writer(self.stream, chunk_size=self.chunk_size, compression=ctype)
        self.writer.start(profile=PROFILE, library=LIBRARY)
        self.stream.flush()
        self.schemas: Dict[str, int] = {}           # type name -> schema id
        self.topics: Dict[str, _Topic] = {}         # topic -> _Topic (insertion = channel order)
        self.by_id: Dict[int, _Topic] = {}
        self.count = 0
        self.start = 0
        self.end = 0
        self.unflushed = 0
        self.finished = False

    def _top_level(self, record) -> None:
        """Write ``record`` (an mcap.records Schema/Channel) to the data section now. Between
        two calls the Writer holds nothing but its open chunk (in memory) and takes chunk
        offsets from ``stream.tell()``, so a record written here lands before that chunk."""
        from mcap.data_stream import RecordBuilder
        rb = RecordBuilder()
        record.write(rb)
        self.stream.write(rb.end())
        self.stream.flush()

    # -- registration ---------------------------------------------------------------------------
    def add_schema(self, type_name: str, encoding: str, data: bytes) -> int:
        sid = self.schemas.get(type_name)
        if sid is None:
            sid = self.writer.register_schema(type_name, encoding, bytes(data))
            self.schemas[type_name] = sid
            self._top_level(Schema(id=sid, name=type_name, encoding=encoding, data=bytes(data)))
        return sid

    def add_channel(self, topic: str, type_name: str, schema_id: int, qos: List[Dict[str, Any]],
                    type_hash: str) -> _Topic:
        meta = {'offered_qos_profiles': qos_yaml(qos), 'topic_type_hash': type_hash}
        cid = self.writer.register_channel(topic, 'cdr', schema_id, meta)
        self._top_level(Channel(id=cid, schema_id=schema_id, topic=topic,
                                message_encoding='cdr', metadata=meta))
        t = _Topic(topic, type_name, cid, qos, type_hash)
        self.topics[topic] = t
        self.by_id[cid] = t
        return t

    # -- messages -------------------------------------------------------------------------------
    def add_message(self, t: _Topic, data: bytes, log_time: int, publish_time: int,
                    sequence: int) -> None:
        self.writer.add_message(t.channel_id, log_time, data, publish_time,
                                sequence & 0xFFFFFFFF)
        if self.count == 0:
            self.start = self.end = log_time
        elif log_time < self.start:
            self.start = log_time
        elif log_time > self.end:
            self.end = log_time
        self.count += 1
        t.count += 1
        self.unflushed += 1

    def flush(self, fsync: bool = False) -> None:
        """Close the open chunk (if it has messages) and flush the stream to the OS."""
        self.writer.flush()
        if fsync:
            os.fsync(self.stream.fileno())
        self.unflushed = 0

    def finish(self, metadata_record: Optional[Dict[str, str]] = None, fsync: bool = True) -> None:
        if self.finished:
            return
        self.writer.flush()
        if metadata_record is not None:
            self.writer.add_metadata('rosbag2', metadata_record)
        self.writer.finish()
        self.stream.flush()
        if fsync:
            os.fsync(self.stream.fileno())
        self.stream.close()
        self.finished = True
        self.unflushed = 0


# --------------------------------------------------------------------------------------------
# the 3D scene of a recording (Foxglove 3D panel): derived from /joint_states in the recorder
# --------------------------------------------------------------------------------------------

class _Scene:
    """Messages for a 3D replay, computed from what the bag records (no node publishes them):

    * ``/robot_description`` (std_msgs/String, transient local, once): ``arm.urdf()``;
    * ``/tf_static`` (tf2_msgs/TFMessage, transient local, once): the fixed wrist-centre frame;
    * ``/tf`` (tf2_msgs/TFMessage): ``base_link -> link_1 -> link_2 -> link_3`` from the model's
      D-H chain (:mod:`fo_robot_sim.tf`) at the ``q`` of ``/joint_states``, every ``tf_period``
      of sim time (100 Hz), stamped with the joint state's stamp (sim time);
    * ``/fo_scene/wrist_path`` and ``/fo_scene/reference_path`` (visualization_msgs/Marker
      LINE_STRIP in ``base_link``): the actual (``fk(q)``) and reference (``fk(q_ref)`` of
      ``/fo_reference/joint_reference``) wrist-centre paths, points every ``point_period``,
      the whole path of the last ``window`` s in each marker (so a seek in Foxglove shows it at
      once), one marker each every ``marker_period`` (0.25 s of sim time).

    Log times are those of the input message that produced them (each path marker is drawn
    from its own input's stream, so the order in which a recorder takes the two does not
    matter).
    """

    INPUTS = ('/joint_states', '/fo_reference/joint_reference')
    TOPIC_TF, TOPIC_TF_STATIC, TOPIC_URDF = '/tf', '/tf_static', '/robot_description'
    TOPIC_PATH, TOPIC_REF_PATH = '/fo_scene/wrist_path', '/fo_scene/reference_path'

    def __init__(self, arm=None, auto: bool = False, tf_period_ns: int = 10_000_000,
                 point_period_ns: int = 20_000_000, marker_period_ns: int = 250_000_000,
                 window_s: float = 15.0):
        from fo_robot_sim.model import Arm
        from fo_robot_sim.nodes.common import decode_joint_state, decode_stamp
        from fo_robot_sim.kinematics import fk
        from fo_robot_sim import tf as T
        self._decode_js, self._decode_stamp, self._fk, self._tf = \
            decode_joint_state, decode_stamp, fk, T
        self.arm = arm if arm is not None else Arm.rx60()
        self.auto = auto
        self.tf_period = int(tf_period_ns)
        self.point_period = int(point_period_ns)
        self.marker_period = int(marker_period_ns)
        self.window = int(window_s * 1e9)
        self.started = False
        self.next_tf = 0
        self.next_marker = {t: 0 for t in self.INPUTS}     # each input draws its own path
        self.next_point = {t: 0 for t in self.INPUTS}
        self.paths: Dict[str, Any] = {t: [] for t in self.INPUTS}    # [(stamp, xyz)]
        self.owned: set = set()        # topics this scene writes
        self.last_stamp = 0
        self.blocked: set = set()      # topics the recording carries itself: not written here

    def _restart(self) -> None:
        self.next_tf = 0
        self.next_marker = {t: 0 for t in self.INPUTS}
        self.next_point = {t: 0 for t in self.INPUTS}
        self.paths = {t: [] for t in self.INPUTS}
        self.last_stamp = 0

    @classmethod
    def make(cls, scene: Any) -> Optional['_Scene']:
        if scene is None or scene is False:
            return None
        if isinstance(scene, _Scene):
            return scene
        if isinstance(scene, str):
            if scene != 'auto':
                raise ValueError(f"scene must be 'auto', True, False or an Arm, not {scene!r}")
            return cls(auto=True)
        if scene is True:
            return cls()
        return cls(arm=scene)

    # -- messages ---------------------------------------------------------------------------
    def _start(self, log_time: int, names) -> Optional[list]:
        arm = self.arm
        if self.auto and tuple(names) != tuple(arm.joint_names):
            return None
        from std_msgs.msg import String
        from rclpy.serialization import serialize_message
        from fo_robot_sim import tf as T
        latched = qos_profile(None, depth=1, durability='transient_local')
        urdf = String(data=arm.urdf())
        self.started = True
        return [(self.TOPIC_URDF, 'std_msgs/msg/String',
                 exact_cdr(urdf, serialize_message(urdf)), log_time, latched),
                (self.TOPIC_TF_STATIC, T.TF_MESSAGE_TYPE,
                 T.tf_message_cdr(0, T.static_transforms(arm)), log_time, latched)]

    def on_message(self, topic: str, data: bytes, log_time: int) -> Optional[list]:
        """(topic, type, cdr, log_time, qos) to write after ``data`` on ``topic``; None: this
        bag gets no scene (``'auto'`` and not the project's arm)."""
        T, fk = self._tf, self._fk
        if self.started:                  # most joint states produce nothing: stamp only
            stamp = self._decode_stamp(data)
            if topic == '/joint_states' and stamp < self.last_stamp - self.tf_period:
                self._restart()           # sim time went back (a new episode): start over
            if stamp < self.next_point[topic] and stamp < self.next_marker[topic] and (
                    topic != '/joint_states' or stamp < self.next_tf):
                return []
        stamp, _, pos, _, _ = self._decode_js(data)
        out: list = []
        if not self.started:
            # the first input starts the scene, whichever topic: a recorder may take a whole
            # queue of reference samples (published ahead of the sim) before the first state
            from rclpy.serialization import deserialize_message
            from sensor_msgs.msg import JointState
            start = self._start(log_time, deserialize_message(data, JointState).name)
            if start is None:
                return None
            out += start
        if pos.shape != (self.arm.n,):
            return out
        if topic == '/joint_states':
            self.last_stamp = stamp
        if stamp >= self.next_point[topic]:
            self.next_point[topic] = (stamp // self.point_period + 1) * self.point_period
            path = self.paths[topic]
            path.append((stamp, fk(pos, self.arm)))
            while path and path[0][0] < stamp - self.window:
                path.pop(0)
        if topic == '/joint_states' and stamp >= self.next_tf:
            self.next_tf = (stamp // self.tf_period + 1) * self.tf_period
            out.append((self.TOPIC_TF, T.TF_MESSAGE_TYPE,
                        T.tf_message_cdr(stamp, T.joint_transforms(pos, self.arm)), log_time,
                        None))
        if stamp >= self.next_marker[topic]:   # each path drawn from its own input's stream
            self.next_marker[topic] = (stamp // self.marker_period + 1) * self.marker_period
            path = self.paths[topic]
            if path[-1][0] != stamp:          # the path ends at the wrist, now
                path = path + [(stamp, fk(pos, self.arm))]
            dst, rgba = ((self.TOPIC_PATH, (0.36, 0.84, 0.66, 1.0)) if topic == '/joint_states'
                         else (self.TOPIC_REF_PATH, (0.97, 0.87, 0.44, 1.0)))
            out.append((dst, 'visualization_msgs/msg/Marker', self._marker(stamp, dst, path, rgba),
                        log_time, None))
        return out

    @staticmethod
    def _marker(stamp: int, ns: str, path, rgba) -> bytes:
        from builtin_interfaces.msg import Time
        from geometry_msgs.msg import Point
        from rclpy.serialization import serialize_message
        from std_msgs.msg import ColorRGBA
        from visualization_msgs.msg import Marker
        m = Marker()
        m.header.stamp = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        m.header.frame_id = 'base_link'
        m.ns = ns
        m.id = 0
        m.type = Marker.LINE_STRIP
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = 0.004
        m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        # one sentinel point through rclpy, then the real points spliced in as float64 bytes:
        # no field after ``points`` needs 8-byte alignment, and 24 (N - 1) bytes keep it anyway
        sentinel = (-1.2345678901234567e300, 2.0e-300, 3.0e299)
        m.points = [Point(x=sentinel[0], y=sentinel[1], z=sentinel[2])]
        one = exact_cdr(m, serialize_message(m))
        i = one.find(struct.pack('<3d', *sentinel))
        if i < 0 or one[1] != 1:         # not little-endian CDR as expected: the slow way
            m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for _, p in path]
            return exact_cdr(m, serialize_message(m))
        # the count (1) is just before the first point, or before 4 bytes of padding
        count_at = i - 4 if one[i - 4:i] == struct.pack('<I', 1) else i - 8
        assert one[count_at:count_at + 4] == struct.pack('<I', 1)
        import numpy as np
        pts = np.asarray([p for _, p in path], dtype='<f8').reshape(-1, 3)
        return (one[:count_at] + struct.pack('<I', len(pts)) + one[count_at + 4:i]
                + pts.tobytes() + one[i + 24:])


# --------------------------------------------------------------------------------------------
# BagWriter
# --------------------------------------------------------------------------------------------

class BagWriter:
    """Write a rosbag2-compatible MCAP bag directory ``path_dir`` (= ``bags/<name>``).

    Parameters
    ----------
    path_dir : bag directory; ``<name>`` is its last component. Created (with parents). Must not
        hold a bag already unless ``overwrite=True`` (which removes ``metadata.yaml`` and
        ``*.mcap`` there).
    compression : ``'zstd'`` (default), ``'lz4'`` or ``'none'`` (MCAP chunk compression; the
        rosbag2 ``compression_mode`` stays empty as with rosbag2's own chunk compression).
    chunk_size : close a chunk once its uncompressed size exceeds this many bytes.
    flush_interval_s : close the open chunk and flush the file at least this often (wall time),
        so a SIGKILL loses at most about this much. ``None`` disables the time-based flush.
    background_flush : also run the time-based flush from a daemon thread (covers idle periods).
    fsync : ``os.fsync`` after every time-based flush (survives power loss, not only SIGKILL).
    custom_data : ``custom_data`` of ``metadata.yaml`` (str -> str).
    default_qos : QoS dict/``QoSProfile`` used for topics registered without one.
    register_atexit : finalise at interpreter exit if still open.
    scene : the 3D scene derived from ``/joint_states`` for Foxglove (see :class:`_Scene`):
        ``'auto'`` (default) adds it when the bag's ``/joint_states`` names the joints of the
        project's arm (``Arm.rx60()``), ``True`` or an ``Arm`` always (that arm), ``False``/``None``
        never.

    ``write(topic, msg, log_time_ns)`` registers ``topic`` on first use with ``type(msg)``; use
    :meth:`register` first to give a QoS or to have the topic in the ``metadata.yaml`` written
    before the first message. Thread-safe; see :func:`install_signal_handlers` for Ctrl-C.
    """

    def __init__(self, path_dir: PathLike, *, compression: str = 'zstd',
                 chunk_size: int = 256 * 1024, flush_interval_s: Optional[float] = 0.5,
                 background_flush: bool = True, fsync: bool = False,
                 custom_data: Optional[Dict[str, str]] = None, default_qos: Any = None,
                 overwrite: bool = False, register_atexit: bool = True, scene: Any = 'auto'):
        self.path = Path(path_dir).absolute()
        self.name = self.path.name
        if not self.name:
            raise ValueError(f'bad bag directory {path_dir!r}')
        self.path.mkdir(parents=True, exist_ok=True)
        existing = [p for p in self.path.iterdir()
                    if p.name == 'metadata.yaml' or p.suffix == '.mcap']
        if existing:
            if not overwrite:
                unfinished = [p for p in existing if p.suffix == '.mcap' and not _is_complete(p)]
                hint = (f' (not finalised: its recording was killed; `fo-bag recover {self.path}`'
                        ' makes it a valid bag)') if unfinished else ''
                raise FileExistsError(f'{self.path} already holds a bag ({existing[0].name})'
                                      f'{hint}; pass overwrite=True or choose another directory')
            for p in existing:
                p.unlink()
        self.relative_file = f'{self.name}_0.mcap'
        self.mcap_path = self.path / self.relative_file
        self.compression = compression or 'none'
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.default_qos = qos_profile(default_qos)
        self.flush_interval_s = flush_interval_s
        self.fsync = bool(fsync)
        self._lock = threading.Lock()
        self._owner: Optional[int] = None
        self._file = _McapFile(self.mcap_path, self.compression, chunk_size)
        self._seq: Dict[str, int] = {}
        self._scene = _Scene.make(scene)
        self._last_flush = time.monotonic()
        self._closed = False
        self._closed_quietly = False      # closed by a signal/atexit: later writes are dropped
        self._pending_close = False       # a signal arrived while this writer was busy
        self.dropped_after_close = 0
        self._stop = threading.Event()
        self._flusher: Optional[threading.Thread] = None
        self._write_metadata()
        if flush_interval_s is not None and background_flush:
            self._flusher = threading.Thread(target=_flusher_loop, args=(weakref.ref(self),
                                             float(flush_interval_s), self._stop),
                                             name=f'bag-flush-{self.name}', daemon=True)
            self._flusher.start()
        if register_atexit:
            atexit.register(_atexit_close, weakref.ref(self))

    # -- context manager ------------------------------------------------------------------
    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- state ----------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        return self._file.count

    @property
    def topics(self) -> Dict[str, str]:
        """topic -> type name."""
        return {t.name: t.type for t in self._file.topics.values()}

    def topic_counts(self) -> Dict[str, int]:
        return {t.name: t.count for t in self._file.topics.values()}

    def info(self) -> Dict[str, Any]:
        """The ``rosbag2_bagfile_information`` dict for what has been written so far."""
        f = self._file
        return _bag_info([(self.relative_file, f.count, f.start, f.end)], f.topics.values(),
                         self.custom_data)

    # -- locking helpers --------------------------------------------------------------------
    def _acquire(self) -> None:
        self._lock.acquire()
        self._owner = threading.get_ident()

    def _release(self) -> None:
        self._owner = None
        self._lock.release()
        if self._pending_close and not self._closed:
            _deferred_signal_close(self)

    # -- registration -------------------------------------------------------------------------
    def register(self, topic: str, msg_type: Any, *, qos: Any = None,
                 msgdef: Optional[str] = None, type_hash: Optional[str] = None,
                 schema_encoding: str = 'ros2msg') -> None:
        """Register ``topic`` with ``msg_type`` (class, instance or ``'pkg/msg/Type'``).

        ``qos``: one QoS (dict or ``QoSProfile``) or a list of them (the offered profiles);
        ``msgdef``/``type_hash`` override the definition/hash looked up from the install.
        Re-registering a topic with the same type is a no-op.
        """
        tname = type_name_of(msg_type)
        if self._closed:
            raise BagClosedError(f'bag {self.name} is closed')
        self._acquire()
        try:
            self._register_locked(topic, tname, qos, msgdef, type_hash, schema_encoding)
        finally:
            self._release()

    def _register_locked(self, topic, tname, qos, msgdef, type_hash, schema_encoding) -> _Topic:
        t = self._file.topics.get(topic)
        if t is not None:
            if t.type != tname:
                raise ValueError(f'topic {topic} is registered as {t.type}, not {tname}')
            return t
        if msgdef is None:
            msgdef = message_definition(tname)
        if type_hash is None:
            type_hash = type_description_hash(tname)
        if qos is None:
            qos_list = [dict(self.default_qos)]
        elif isinstance(qos, (list, tuple)):
            qos_list = [qos_profile(q) for q in qos]
        else:
            qos_list = [qos_profile(qos)]
        sid = self._file.add_schema(tname, schema_encoding, msgdef.encode('utf-8'))
        t = self._file.add_channel(topic, tname, sid, qos_list, type_hash)
        self._seq[topic] = 0
        try:
            self._write_metadata()
        except OSError:
            pass
        return t

    # -- writing --------------------------------------------------------------------------------
    def write(self, topic: str, msg: Any, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Serialise an rclpy message (CDR) and write it with the given log time (ns)."""
        from rclpy.serialization import serialize_message
        self.write_serialized(topic, exact_cdr(msg, serialize_message(msg)), log_time_ns,
                              publish_time_ns, type_name=type_name_of(msg))

    def write_serialized(self, topic: str, data: bytes, log_time_ns: int,
                         publish_time_ns: Optional[int] = None, *,
                         type_name: Optional[str] = None) -> None:
        """Write CDR bytes. ``type_name`` is needed only if ``topic`` is not registered yet."""
        if self._closed:
            if self._closed_quietly:
                self.dropped_after_close += 1
                return
            raise BagClosedError(f'bag {self.name} is closed')
        log_time = int(log_time_ns)
        pub_time = log_time if publish_time_ns is None else int(publish_time_ns)
        if log_time < 0 or pub_time < 0:
            raise ValueError('times must be >= 0 ns')
        self._acquire()
        try:
            if self._closed:          # closed while we waited for the lock
                self.dropped_after_close += 1
                return
            if self._scene is not None and topic in self._scene.owned:
                # the recording has this topic itself (e.g. a node publishes /tf): it wins
                self._scene.owned.discard(topic)
                self._scene.blocked.add(topic)
            self._write_locked(topic, data, log_time, pub_time, type_name)
            if self._scene is not None and topic in _Scene.INPUTS:
                self._scene_input(topic, data, log_time)
            if self.flush_interval_s is not None:
                now = time.monotonic()
                if now - self._last_flush >= self.flush_interval_s:
                    self._flush_locked(now)
        finally:
            self._release()

    def _write_locked(self, topic, data, log_time, pub_time, type_name, qos=None) -> None:
        t = self._file.topics.get(topic)
        if t is None:
            if type_name is None:
                raise ValueError(f'topic {topic} is not registered; give type_name')
            t = self._register_locked(topic, type_name_of(type_name), qos, None, None,
                                      'ros2msg')
        elif (type_name is not None and type_name != t.type
              and type_name_of(type_name) != t.type):
            raise ValueError(f'topic {topic} is registered as {t.type}, not {type_name}')
        seq = self._seq[topic] = self._seq[topic] + 1
        self._file.add_message(t, bytes(data), log_time, pub_time, seq)

    def _scene_input(self, topic, data, log_time) -> None:
        """Derived 3D-scene messages (/tf, markers, ...) of a recorded joint state; a failure
        switches the scene off with one line on stderr, never the recording."""
        try:
            out = self._scene.on_message(topic, bytes(data), log_time)
        except Exception as exc:
            print(f'fo_robot_sim.bag: 3D scene of {self.name} switched off: {exc!r}',
                  file=sys.stderr)
            self._scene = None
            return
        if out is None:           # 'auto' and not the project's arm: no scene
            self._scene = None
            return
        scene = self._scene
        for t2, type2, data2, lt2, qos2 in out:
            if t2 in scene.blocked:
                continue
            if t2 not in scene.owned:
                if t2 in self._file.topics:       # recorded from the graph already
                    scene.blocked.add(t2)
                    continue
                scene.owned.add(t2)
            self._write_locked(t2, data2, lt2, lt2, type2, qos2)

    def _flush_locked(self, now: Optional[float] = None) -> None:
        self._file.flush(fsync=self.fsync)
        self._last_flush = time.monotonic() if now is None else now

    def flush(self) -> None:
        """Close the open chunk and flush the file to the OS now."""
        if self._closed:
            return
        self._acquire()
        try:
            if not self._closed:
                self._flush_locked()
        finally:
            self._release()

    def _timed_flush(self, interval: float) -> None:
        """Called by the background thread."""
        if self._closed or not self._lock.acquire(timeout=interval):
            return
        self._owner = threading.get_ident()
        try:
            if (not self._closed and self._file.unflushed
                    and time.monotonic() - self._last_flush >= interval):
                self._flush_locked()
        finally:
            self._release()

    # -- closing ----------------------------------------------------------------------------------
    def _write_metadata(self) -> None:
        _write_metadata_yaml(self.path, self.info())

    def _close_locked(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        info = self.info()
        self._file.finish({'serialized_metadata': _dump_yaml(info)}, fsync=True)
        _write_metadata_yaml(self.path, info)

    def close(self) -> None:
        """Finalise: last chunk, ``rosbag2`` metadata record, summary, footer, metadata.yaml.
        Idempotent."""
        if self._closed:
            return
        self._acquire()
        try:
            self._close_locked()
        finally:
            self._release()
        fl = self._flusher
        if fl is not None and fl is not threading.current_thread():
            fl.join(timeout=2.0)

    def _close_quietly(self) -> None:
        self._closed_quietly = True
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            if not self._closed:
                self.close()
        except Exception:
            pass


def _flusher_loop(ref: 'weakref.ref[BagWriter]', interval: float, stop: threading.Event) -> None:
    while not stop.wait(interval / 2.0):
        w = ref()
        if w is None:
            return
        try:
            w._timed_flush(interval)
        except Exception:   # never kill the process from the flusher
            pass
        del w


def _atexit_close(ref: 'weakref.ref[BagWriter]') -> None:
    w = ref()
    if w is not None and not w.closed:
        try:
            w._close_quietly()
        except Exception:
            pass


# --------------------------------------------------------------------------------------------
# signal handling
# --------------------------------------------------------------------------------------------

class _SignalState:
    def __init__(self):
        self.writers: 'weakref.WeakSet[BagWriter]' = weakref.WeakSet()
        self.previous: Dict[int, Any] = {}
        self.pending: Optional[int] = None
        self.lock = threading.Lock()


_SIG = _SignalState()


def install_signal_handlers(*writers: BagWriter,
                            signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)
                            ) -> Callable[[], None]:
    """Finalise ``writers`` on SIGINT/SIGTERM, then hand the signal on.

    After the bags are closed the previous handler is restored and gets the signal: SIGINT with
    Python's default handler raises ``KeyboardInterrupt`` (in the main thread), SIGTERM with the
    default action terminates the process with the usual status. If a signal arrives while a
    writer is in the middle of a write (e.g. the handler interrupts the main thread inside
    ``write``), closing is deferred to the end of that write. Signals that are ignored when this
    is called (e.g. SIGINT of a background job started with ``&``) stay ignored. Call from the main thread, after
    ``rclpy.init`` if rclpy is used (this replaces rclpy's SIGINT handler; KeyboardInterrupt then
    ends ``rclpy.spin``). Returns a function that uninstalls the handlers.
    Further writers can be added by calling this again.
    """
    if threading.current_thread() is not threading.main_thread():
        raise RuntimeError('install_signal_handlers must be called from the main thread')
    for w in writers:
        _SIG.writers.add(w)
    for s in signals:
        s = int(s)
        cur = signal.getsignal(s)
        if cur is _on_signal or cur == signal.SIG_IGN:   # respect an ignored signal (nohup, &)
            continue
        _SIG.previous[s] = cur
        signal.signal(s, _on_signal)
    return uninstall_signal_handlers


def uninstall_signal_handlers() -> None:
    """Restore the handlers replaced by :func:`install_signal_handlers` (main thread only)."""
    for s, prev in list(_SIG.previous.items()):
        try:
            if signal.getsignal(s) is _on_signal:
                signal.signal(s, prev if prev is not None else signal.SIG_DFL)
        except (ValueError, TypeError):   # not main thread / odd previous handler
            pass
    _SIG.previous.clear()


def _on_signal(signum: int, frame: Any) -> None:
    main = threading.main_thread().ident
    deferred = False
    for w in list(_SIG.writers):
        if w.closed:
            continue
        if w._lock.acquire(blocking=False):
            _close_held(w)
            continue
        owner = w._owner
        if owner is not None and owner != main:
            # another thread is inside the writer: wait for it (it cannot wait for us)
            if w._lock.acquire(timeout=5.0):
                _close_held(w)
                continue
        # the interrupted main thread holds the writer: close when it lets go
        w._pending_close = True
        deferred = True
    if deferred:
        _SIG.pending = signum
        return
    _hand_on_signal(signum)


def _close_held(w: BagWriter) -> None:
    """Close ``w`` whose lock the caller has just acquired; never raises."""
    w._owner = threading.get_ident()
    try:
        w._closed_quietly = True
        w._close_locked()
    except Exception as exc:   # the signal must still be handed on
        print(f'fo_robot_sim.bag: closing {w.path} on signal failed: {exc!r}', file=sys.stderr)
    finally:
        w._owner = None
        w._lock.release()


def _deferred_signal_close(w: BagWriter) -> None:
    w._pending_close = False
    try:
        w._close_quietly()
    finally:
        with _SIG.lock:
            remaining = [x for x in _SIG.writers if x._pending_close and not x.closed]
            signum, _SIG.pending = (_SIG.pending, None) if not remaining else (None, _SIG.pending)
        if signum is not None:
            _hand_on_signal(signum)


def _hand_on_signal(signum: int) -> None:
    prev = _SIG.previous.get(signum, signal.SIG_DFL)
    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        uninstall_signal_handlers()
    if prev is signal.SIG_IGN:
        return
    if callable(prev) and prev not in (signal.SIG_DFL, signal.SIG_IGN):
        if in_main:
            prev(signum, None)           # e.g. default_int_handler -> KeyboardInterrupt
        else:
            signal.raise_signal(signum)  # our handler runs again in main, finds nothing open
        return
    # SIG_DFL, or a handler installed from C (getsignal() -> None)
    if signum == signal.SIGINT:
        if in_main:
            raise KeyboardInterrupt
        import _thread
        _thread.interrupt_main()
        return
    if in_main:
        signal.signal(signum, signal.SIG_DFL)
        signal.raise_signal(signum)
    else:
        os.kill(os.getpid(), signum)


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------

def _bag_files(path: PathLike) -> List[Path]:
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise FileNotFoundError(str(p))
    md = p / 'metadata.yaml'
    if md.is_file():
        try:
            rel = load_metadata(p).get('relative_file_paths') or []
            files = [p / Path(r).name for r in rel]
            files = [f for f in files if f.is_file()]
            if files:
                return files
        except Exception:
            pass
    files = sorted(p.glob('*.mcap'))
    if not files:
        raise FileNotFoundError(f'no .mcap file in {p}')
    return files


def _is_complete(path: Path) -> bool:
    """True if the file ends with a footer and the closing magic."""
    size = path.stat().st_size
    if size < 8 + 9 + 20 + 8:
        return False
    with open(path, 'rb') as f:
        f.seek(size - 37)
        tail = f.read(37)
    return tail[-8:] == MCAP_MAGIC and tail[0] == Opcode.FOOTER and \
        struct.unpack('<Q', tail[1:9])[0] == 20


@dataclass
class _ScanResult:
    header: Optional[Header] = None
    complete: bool = False          # reached the footer
    valid_bytes: int = 0            # offset after the last complete record used
    chunks: int = 0
    error: str = ''


def _scan(path: Path, result: _ScanResult) -> Iterator[List[Any]]:
    """Yield lists of Schema/Channel/Message records (one list per chunk or top-level record)
    up to the last complete, valid chunk, read with mcap's own ``StreamReader``. Fills
    ``result``.

    A killed writer leaves a file that ends inside a record: the stream reader raises there
    (end of file, or a length beyond the file), and a chunk whose CRC does not match ends the
    usable data too; everything before is kept, chunk by chunk (a chunk is used whole or not at
    all).
    """
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader, breakup_chunk
    with open(path, 'rb') as f:
        size = os.fstat(f.fileno()).st_size
        if size < 8 or f.read(8) != MCAP_MAGIC:
            raise ValueError(f'{path}: not an MCAP file')
        f.seek(0)
        result.valid_bytes = 8
        records = StreamReader(f, emit_chunks=True, record_size_limit=size).records
        while True:
            try:
                rec = next(records)
                if isinstance(rec, Chunk):
                    inner = [r for r in breakup_chunk(rec, validate_crc=True)
                             if isinstance(r, (Schema, Channel, Message))]
                    result.chunks += 1
                elif isinstance(rec, (Schema, Channel, Message)):
                    inner = [rec]
                else:
                    inner = None
                    if isinstance(rec, Header):
                        result.header = rec
                    elif isinstance(rec, Footer):
                        result.complete = True
            except StopIteration:
                return
            except (McapError, ValueError, EOFError, struct.error, MemoryError, OSError) as exc:
                result.error = f'{type(exc).__name__}: {exc}'   # a damaged record ends the data
                return
            except Exception as exc:            # zstd/lz4 errors on a damaged chunk
                result.error = f'{type(exc).__name__}: {exc}'
                return
            result.valid_bytes = f.tell()
            if inner:
                yield inner


def _decoder_for(kind: str):
    """Return f(schema, channel, data) -> decoded message."""
    if kind == 'raw':
        return lambda schema, channel, data: data
    if kind == 'rclpy':
        from rclpy.serialization import deserialize_message
        cache: Dict[str, Any] = {}

        def dec(schema, channel, data):
            cls = cache.get(schema.name)
            if cls is None:
                cls = cache[schema.name] = message_class(schema.name)
            return deserialize_message(data, cls)
        return dec
    if kind == 'mcap_ros2':
        from mcap_ros2.decoder import DecoderFactory
        factory = DecoderFactory()

        def dec(schema, channel, data):
            fn = factory.decoder_for(channel.message_encoding, schema)
            if fn is None:
                raise ValueError(f'cannot decode {channel.topic} ({schema.name})')
            return fn(data)
        return dec
    raise ValueError(f"decode must be 'mcap_ros2', 'rclpy' or 'raw', not {kind!r}")


_WARNED: set = set()


def _warn_unfinished(f: Path) -> None:
    """Say once per file that a killed recording is being read, and what repairs it."""
    if f in _WARNED:
        return
    _WARNED.add(f)
    print(f'fo_robot_sim.bag: {f} is not finalised (its recording was killed?): reading it up '
          f'to its last complete chunk. `fo-bag recover {f.parent}` makes it a valid bag for '
          'rosbag2 and rosbags.', file=sys.stderr)


def read_bag_raw(path: PathLike, topics: Optional[Iterable[str]] = None
                 ) -> Iterator[Tuple[Schema, Channel, Message]]:
    """(schema, channel, message) records of a bag directory or ``.mcap`` file.

    Complete files are read through their index in log-time order; a file without footer
    (a killed writer) is scanned up to its last complete chunk, in file order.
    """
    want = set(topics) if topics is not None else None
    for f in _bag_files(path):
        if not _is_complete(f):
            _warn_unfinished(f)
        if _is_complete(f):
            from mcap.reader import make_reader
            with open(f, 'rb') as fh:
                reader = make_reader(fh)
                for schema, channel, message in reader.iter_messages(
                        topics=list(want) if want is not None else None, log_time_order=True):
                    yield schema, channel, message
            continue
        schemas: Dict[int, Schema] = {}
        channels: Dict[int, Channel] = {}
        for group in _scan(f, _ScanResult()):
            msgs = []
            for r in group:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                else:
                    msgs.append(r)
            msgs.sort(key=lambda m: m.log_time)
            for m in msgs:
                ch = channels.get(m.channel_id)
                if ch is None or (want is not None and ch.topic not in want):
                    continue
                yield schemas.get(ch.schema_id), ch, m


_REC_HEAD = struct.Struct('<BQ')               # every record: opcode, length of its content
_MSG_HEAD = struct.Struct('<HIQQ')             # Message record: channel, sequence, log / publish time


def _chunk_bytes(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed as mcap's own reader does (the same zstd / lz4 modules)."""
    if chunk.compression == 'zstd':
        import zstandard
        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(chunk.data)
    if chunk.compression:
        raise ValueError(f'unsupported MCAP chunk compression {chunk.compression!r}')
    return bytes(chunk.data)


def iter_raw_messages(path: PathLike, topics: Optional[Iterable[str]] = None
                      ) -> Iterator[Tuple[str, bytes, int]]:
    """``(topic, CDR bytes, log_time_ns)`` of a bag directory or ``.mcap`` file, in **file
    order** (chunk by chunk, each chunk's records as written), for readers that key the messages
    themselves (by stamp, say) and want speed.

    A complete file is read through its summary's chunk index, only the chunks that hold a
    wanted channel, each chunk's Message records parsed straight from its bytes: ~10x mcap's
    ``iter_messages``, which builds a record object for every record and orders every message
    through a heap. A file without summary or chunk index, or without footer (a killed writer),
    goes through :func:`read_bag_raw`. The same messages as :func:`read_bag_raw` (tested)."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    want = set(topics) if topics is not None else None
    rec, head = _REC_HEAD.unpack_from, _MSG_HEAD.unpack_from
    for f in _bag_files(path):
        with open(f, 'rb') as fh:
            summary = make_reader(fh).get_summary() if _is_complete(f) else None
            indexed = summary is not None and bool(summary.chunk_indexes)
            if indexed:
                chans = {cid: ch.topic for cid, ch in summary.channels.items()
                         if want is None or ch.topic in want}
                for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                    if not any(cid in chans for cid in ci.message_index_offsets):
                        continue
                    fh.seek(ci.chunk_start_offset + _REC_HEAD.size)
                    data = _chunk_bytes(Chunk.read(ReadDataStream(fh)))
                    o, end = 0, len(data)
                    while o < end:
                        op, length = rec(data, o)
                        o += _REC_HEAD.size           # the record's content: data[o:o + length]
                        if op == Opcode.MESSAGE:
                            cid, _, log_time, _ = head(data, o)
                            topic = chans.get(cid)
                            if topic is not None:
                                yield topic, data[o + _MSG_HEAD.size:o + length], log_time
                        o += length
        if not indexed:
            for _, channel, message in read_bag_raw(f, topics):
                yield channel.topic, message.data, message.log_time


def read_bag(path: PathLike, topics: Optional[Iterable[str]] = None, *,
             decode: str = 'mcap_ros2') -> Iterator[Tuple[str, Any, int]]:
    """Iterate ``(topic, msg, log_time_ns)`` of a bag directory or ``.mcap`` file.

    ``decode``: ``'mcap_ros2'`` (mcap-ros2-support's dynamic decoder, default), ``'rclpy'``
    (real rclpy message objects) or ``'raw'`` (CDR bytes). Works on killed (truncated) files up
    to their last complete chunk.
    """
    dec = _decoder_for(decode)
    for schema, channel, message in read_bag_raw(path, topics):
        yield channel.topic, dec(schema, channel, message.data), message.log_time


# --------------------------------------------------------------------------------------------
# recovery
# --------------------------------------------------------------------------------------------

@dataclass
class RecoverResult:
    path: Path                      # the recovered .mcap file
    was_complete: bool              # the file already had a footer (only metadata.yaml rewritten)
    message_count: int
    chunks: int
    bytes_dropped: int              # tail bytes that were not usable
    backup: Optional[Path] = None   # the original file, kept when rewritten
    topic_counts: Dict[str, int] = field(default_factory=dict)
    error: str = ''


def recover(path: PathLike, *, backup: bool = True, compression: str = 'zstd',
            chunk_size: int = 1024 * 1024) -> RecoverResult:
    """Make a bag whose writer was killed valid again.

    ``path``: bag directory or ``.mcap`` file. Reads the file as far as its last complete chunk,
    writes a new, finalised MCAP (same schemas, channels incl. QoS metadata, messages with their
    log/publish times and sequence numbers) in its place and rewrites ``metadata.yaml`` from what
    was recovered (keeping ``custom_data`` of an existing one). With ``backup=True`` the original
    is kept as ``<file>.truncated``. A file that is already complete is left alone and only its
    ``metadata.yaml`` is regenerated. Single-file bags only (what :class:`BagWriter` writes).
    """
    files = _bag_files(path)
    if len(files) != 1:
        raise ValueError(f'recover handles single-file bags, {path} has {len(files)}')
    src = files[0]
    bag_dir = src.parent
    custom = None
    try:
        custom = load_metadata(bag_dir).get('custom_data')
    except Exception:
        pass

    res = _ScanResult()
    size = src.stat().st_size
    tmp = src.with_name(src.name + '.recovering')
    complete = _is_complete(src)
    out = None if complete else _McapFile(tmp, compression, chunk_size, mode='wb')
    schemas: Dict[int, Schema] = {}
    channels: Dict[int, Channel] = {}
    topics: Dict[int, _Topic] = {}       # source channel id -> topic
    count = 0
    start = end = 0
    try:
        for group in _scan(src, res):
            for r in group:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    if r.id in topics:      # repeated in the summary section
                        continue
                    channels[r.id] = r
                    sc = schemas.get(r.schema_id)
                    tname = sc.name if sc is not None else ''
                    qos = _parse_qos_yaml(r.metadata.get('offered_qos_profiles', ''))
                    thash = r.metadata.get('topic_type_hash', '')
                    if out is not None:
                        sid = out.add_schema(tname, sc.encoding if sc else 'ros2msg',
                                             sc.data if sc else b'')
                        topics[r.id] = out.add_channel(r.topic, tname, sid, qos, thash)
                    else:
                        topics[r.id] = _Topic(r.topic, tname, r.id, qos, thash)
                else:
                    t = topics.get(r.channel_id)
                    if t is None:
                        continue
                    if out is not None:
                        out.add_message(t, r.data, r.log_time, r.publish_time, r.sequence)
                    else:
                        t.count += 1
                    start = r.log_time if count == 0 else min(start, r.log_time)
                    end = r.log_time if count == 0 else max(end, r.log_time)
                    count += 1
        tlist = list(topics.values())
        info = _bag_info([(src.name, count, start, end)], tlist, custom)
        backup_path = None
        if out is not None:
            out.finish({'serialized_metadata': _dump_yaml(info)}, fsync=True)
            if backup:
                backup_path = src.with_name(src.name + '.truncated')
                os.replace(src, backup_path)
            os.replace(tmp, src)
        _write_metadata_yaml(bag_dir, info)
    except BaseException:
        if out is not None and not out.finished:
            try:
                out.stream.close()
            except Exception:
                pass
        if tmp.exists():
            tmp.unlink()
        raise
    return RecoverResult(path=src, was_complete=complete, message_count=count, chunks=res.chunks,
                         bytes_dropped=0 if complete else size - res.valid_bytes,
                         backup=backup_path, topic_counts={t.name: t.count for t in tlist},
                         error=res.error)
