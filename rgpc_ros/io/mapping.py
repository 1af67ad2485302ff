"""Which messages of a recording are the loop's signals: the mapping of roles to topics
(:class:`LoopMapping`, :class:`Source`: this package's layout by default, or a rig's —
``/joint_states`` one joint of several and any state interface, a controller's
``~/commands`` ``data[i]``) and the per-role series read from a recording (:func:`read_series`:
stamp [ns] or none, receive time [ns], the values), in receive order.  What the samples are
is :mod:`rgpc_ros.io.replay`'s."""

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import RgpcError
from ..interface import (ACTUATOR, CLOCK, COMMAND, D_NAME, DIAGNOSTICS, DISTURBANCE, ETA_NAME,
                         MEASUREMENT, Y_MEASURED, Y_TRUE)
from ..rig import STATE_INTERFACES
from .recording import stamp_ns_of_cdr

__all__ = ['Source', 'LoopMapping', 'STATE_INTERFACES', 'read_series']

_NS = 1_000_000_000
_JOINT_STATE = 'sensor_msgs/msg/JointState'
_ARRAY = 'std_msgs/msg/Float64MultiArray'
_FLOAT = 'std_msgs/msg/Float64'


# -- what to read --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Source:
    """A topic and, optionally, what in it: a joint name (JointState) or an index (a JointState
    joint or a Float64MultiArray's ``data[i]``)."""

    topic: str
    select: str = None

    @classmethod
    def parse(cls, spec):
        """'TOPIC' or 'TOPIC:JOINT' or 'TOPIC:INDEX' (ROS names hold no ':')."""
        topic, _, sel = str(spec).partition(':')
        if not topic.startswith('/') or len(topic) < 2:
            raise RgpcError(f'{spec!r}: expected /TOPIC[:JOINT|INDEX]')
        return cls(topic, sel or None)

    def __str__(self):
        return self.topic + (f':{self.select}' if self.select is not None else '')


@dataclass(frozen=True)
class LoopMapping:
    """Where the loop's signals are in a recording; the defaults are this package's topics."""

    measurement: Source = Source(MEASUREMENT)
    command: Source = Source(COMMAND)
    reference: Source = None             #: None: the command's position (rgpc layout)
    state_interface: str = 'position'    #: what of the measured joint is y

    @property
    def rgpc_measurement(self):
        """The measurement is this package's (y_true and the applied command in it)."""
        return (self.measurement.topic == MEASUREMENT and
                self.measurement.select in (None, Y_MEASURED) and
                self.state_interface == 'position')


class _NoMatch(Exception):
    """A message that does not hold what the mapping asks for (the reason in words)."""


def _index(names, src, default, what, count=None):
    """Index of the joint (or entry) ``src.select`` names; ``default`` when none is given."""
    sel = src.select
    if sel is None:
        if default is not None and default in names:
            return names.index(default)
        if len(names) == 1 or count == 1:
            return 0
        listed = ', '.join(names) if names else f'{count} values'
        raise _NoMatch(f'{src.topic} carries {listed}: say which with --{what} '
                       f'{src.topic}:{"JOINT" if names else "INDEX"}')
    if sel in names:
        return names.index(sel)
    n = len(names) if names else count
    if sel.isdigit() and int(sel) < (n or 0):
        return int(sel)
    have = f'joints: {", ".join(names)}' if names else f'data of length {count}'
    raise _NoMatch(f'--{what} {src}: no {"joint" if names or not sel.isdigit() else "index"} '
                   f'{sel!r} in {src.topic} ({have})')


def _joint_value(msg, idx, iface, topic):
    arr = getattr(msg, iface)
    if idx >= len(arr):
        lens = ', '.join(f'{f} {len(getattr(msg, f))}' for f in STATE_INTERFACES)
        raise _NoMatch(f'{topic} has no {iface} for joint {msg.name[idx]!r} ({lens})')
    return float(arr[idx])


def _measurement(msg, mp):
    """(y, y_true, applied u(k − 1)) of one measurement."""
    names = list(msg.name)
    idx = _index(names, mp.measurement, Y_MEASURED, 'measurement')
    y = _joint_value(msg, idx, mp.state_interface, mp.measurement.topic)
    y_true = applied = math.nan
    if mp.rgpc_measurement and Y_TRUE in names:
        j = names.index(Y_TRUE)
        y_true = float(msg.position[j]) if j < len(msg.position) else math.nan
        applied = float(msg.effort[idx]) if idx < len(msg.effort) else math.nan
    return y, y_true, applied


def _command(msg, kind, src):
    """(u, w) of one command; w None when the command carries no reference."""
    if kind == _JOINT_STATE:
        names = list(msg.name)
        idx = _index(names, src, ACTUATOR, 'command')
        if len(msg.effort) > idx:
            w = float(msg.position[idx]) if len(msg.position) > idx else None
            return float(msg.effort[idx]), w
        return _joint_value(msg, idx, 'position', src.topic), None
    return _scalar(msg, kind, src, 'command'), None


def _scalar(msg, kind, src, what):
    if kind == _ARRAY:
        data = list(msg.data)
        return float(data[_index([], src, None, what, count=len(data))])
    if kind == _FLOAT:
        return float(msg.data)
    if kind == _JOINT_STATE:
        idx = _index(list(msg.name), src, None, what)
        return _joint_value(msg, idx, 'position', src.topic)
    raise _NoMatch(f'{src.topic} is {kind}: --{what} reads sensor_msgs/JointState, '
                   'std_msgs/Float64MultiArray or std_msgs/Float64')


def _kind(schema):
    pkg, _, name = schema.partition('/')
    return f'{pkg}/msg/{name.rpartition("/")[2]}' if name else schema


class _Decoders:
    """CDR → message, by schema name: JointState through the package's fast reader
    (:mod:`rgpc_ros.cdr`: a message with the last one's layout by its arrays alone), a
    Float64MultiArray with an empty layout directly, everything else (and any JointState it
    does not take) through
    mcap_ros2's decoder built from the schema text stored in the recording."""

    def __init__(self, reader):
        self.reader, self.cache, self.layouts = reader, {}, {}

    def __call__(self, schema, data):
        if _kind(schema) == _ARRAY:
            msg = _float64_array(data)
            if msg is not None:
                return msg
        if _kind(schema) == _JOINT_STATE:
            from ..cdr import CdrError, JointStateLayout, decode_joint_state
            layout = self.layouts.get(schema)
            msg = layout.unpack(data) if layout is not None else None
            if msg is not None:            # the same layout as the last one: arrays only
                return msg
            try:
                msg = decode_joint_state(data)
            except CdrError:
                msg = None
            if msg is not None:
                self.layouts[schema] = JointStateLayout(
                    msg.name, msg.header.frame_id, len(msg.position), len(msg.velocity),
                    len(msg.effort))
                return msg
        dec = self.cache.get(schema)
        if dec is None:
            from mcap.records import Schema
            from mcap_ros2.decoder import DecoderFactory
            text = self.reader.schemas.get(schema, '')
            dec = DecoderFactory().decoder_for('cdr', Schema(
                id=1, name=schema, encoding='ros2msg', data=text.encode('utf-8')))
            if dec is None:
                raise RgpcError(f'{self.reader.path}: cannot decode {schema}')
            self.cache[schema] = dec
        return dec(bytes(data))


class _Data:
    __slots__ = ('data',)

    def __init__(self, data):
        self.data = data


def _float64_array(data):
    """std_msgs/Float64MultiArray from little-endian CDR with an empty layout (what
    ros2_control's command topics carry), or None (then mcap_ros2 decodes it): encapsulation
    (4 bytes), dim count (uint32) = 0, data_offset (uint32), data count (uint32), 8-aligned
    float64s."""
    import struct
    if len(data) < 16 or data[1] != 1:
        return None
    ndim, _offset, n = struct.unpack_from('<III', data, 4)
    start = 4 + ((16 - 4 + 7) // 8) * 8 if n else 16
    if ndim or start + 8 * n > len(data):
        return None
    return _Data(struct.unpack_from(f'<{n}d', data, start))


def _stamp(msg):
    st = msg.header.stamp
    return int(st.sec) * _NS + int(st.nanosec)


# -- the raw pass ----------------------------------------------------------------------------------
@dataclass
class _Series:
    """One role's messages in log-time order: stamp (ns, or -1: none), log time, values."""

    stamp: list = field(default_factory=list)
    log: list = field(default_factory=list)
    values: list = field(default_factory=list)
    unmatched: int = 0
    reason: str = ''

    def add(self, stamp, log, values):
        self.stamp.append(-1 if stamp is None else stamp)
        self.log.append(log)
        self.values.append(values)

    def sort(self):
        """Into log-time order (read in file order; stable for equal times)."""
        order = np.argsort(np.array(self.log, np.int64), kind='stable')
        if np.any(np.diff(order) != 1):
            self.stamp = [self.stamp[i] for i in order]
            self.log = [self.log[i] for i in order]
            self.values = [self.values[i] for i in order]

    def arrays(self, sel=None):
        """(stamps, log times) as int64 arrays; a topic stamped 0 throughout (a driver that
        does not stamp) counts as unstamped (−1)."""
        s, lg = np.array(self.stamp, np.int64), np.array(self.log, np.int64)
        if len(s) > 1 and not np.any(s > 0):
            s = np.full(len(s), -1, np.int64)
        if sel is not None:
            return s[sel], lg[sel]
        return s, lg


def read_series(reader, mp):
    """One pass over the recording: the series of every role, counts and laws seen."""
    dec = _Decoders(reader)
    roles = {'measurement': mp.measurement.topic, 'command': mp.command.topic}
    if mp.reference is not None:
        roles['reference'] = mp.reference.topic
    wanted = set(roles.values()) | {CLOCK, DIAGNOSTICS}
    if mp.rgpc_measurement:
        wanted.add(DISTURBANCE)
    series = {r: _Series() for r in ('measurement', 'command', 'reference', 'disturbance',
                                     'clock')}
    laws = []
    for topic, schema, log_ns, _pub, data in reader.messages(wanted, log_time_order=False):
        kind = _kind(schema)
        if topic == CLOCK and topic not in roles.values():
            ns = stamp_ns_of_cdr(bytes(data[:12]))
            if ns is not None:
                series['clock'].add(ns, log_ns, None)
            continue
        if topic == DIAGNOSTICS and topic not in roles.values():
            for st in dec(schema, data).status:
                vals = {kv.key: kv.value for kv in st.values}
                if 'law' in vals and (not laws or laws[-1] != vals['law']):
                    laws.append(vals['law'])
            continue
        msg = dec(schema, data)
        if topic == DISTURBANCE and mp.rgpc_measurement and topic not in roles.values():
            pos = list(msg.position)
            pairs = []
            for i in range(min(len(msg.name), len(pos)) // 2):
                pair = dict(zip(msg.name[2 * i:2 * i + 2], pos[2 * i:2 * i + 2]))
                pairs.append((pair.get(D_NAME, 0.0), pair.get(ETA_NAME, 0.0)))
            series['disturbance'].add(_stamp(msg), log_ns, pairs)
            continue
        stamped = kind == _JOINT_STATE
        for role, rtopic in roles.items():
            if rtopic != topic:
                continue
            ser = series[role]
            try:
                if role == 'measurement':
                    if kind != _JOINT_STATE:
                        raise _NoMatch(f'--measurement {mp.measurement}: {topic} is {kind}, '
                                       'not sensor_msgs/JointState')
                    vals = _measurement(msg, mp)
                elif role == 'command':
                    vals = _command(msg, kind, mp.command)
                else:
                    vals = _scalar(msg, kind, mp.reference, 'reference')
            except _NoMatch as exc:
                ser.unmatched += 1
                ser.reason = ser.reason or str(exc)
                continue
            except (AttributeError, TypeError, ValueError, IndexError) as exc:
                ser.unmatched += 1
                ser.reason = ser.reason or f'{topic}: unreadable message ({exc})'
                continue
            ser.add(_stamp(msg) if stamped else None, log_ns, vals)
    for ser in series.values():
        ser.sort()
    return series, laws
