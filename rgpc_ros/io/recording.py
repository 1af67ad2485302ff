"""MCAP recordings in the ROS 2 conventions rosbag2 and Foxglove read — no rclpy needed.

Files are written with the ``mcap`` package: profile ``ros2``, schemas ``ros2msg`` carrying the
complete message definition byte for byte as rosbag2 writes it (:func:`message_definition`:
nested types after 80-'=' delimiters and ``MSG: pkg/Type`` lines named as in the field),
each channel's ``topic_type_hash`` (RIHS01, from the installed type description), messages
``cdr``, zstd-compressed chunks with message indexes,
each channel's ``offered_qos_profiles`` in rosbag2's YAML with integer enums, a ``rosbag2``
metadata record (``serialized_metadata``, version 8, and ``ROS_DISTRO``) and an ``rgpc``
metadata record with the run's parameters.  :func:`write_bag_metadata` writes the same
metadata as ``metadata.yaml`` beside the file, so ``ros2 bag info DIR`` works too.

Reading (:class:`RecordingReader`, streaming; :func:`read_messages`, all in memory) takes a
file or a rosbag2 directory, goes through the summary and index when a file is complete, and
falls back to a record-by-record scan when it is not (a recorder killed with SIGKILL): every
complete chunk is recovered and the reader says how much.  Times are in nanoseconds.
"""

import json
import os
import re
import struct
import sys
from dataclasses import dataclass, field

import yaml

from ..core.errors import RgpcError

__all__ = ['RecordingError', 'message_definition', 'msg_dependencies', 'type_hash', 'qos_yaml',
           'McapRecorder', 'read_messages', 'ReadResult', 'RecordingReader', 'recording_files',
           'write_bag_metadata', 'merge_bag_metadata', 'stamp_ns_of_cdr']

INFINITE = {'sec': 9223372036, 'nsec': 854775807}   # RMW_DURATION_INFINITE
#: rosbag2_cpp's PRIMITIVE_TYPES (LocalMessageDefinitionSource): every other field type is a
#: dependency (note: it has no ``wstring``, so rosbag2 cannot resolve a .msg using one either)
_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'}
#: rosbag2_cpp's MSG_FIELD_TYPE_REGEX: the first word of a line (comment lines start with '#'
#: and never match; bounded strings ``string<=N`` do not either)
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$')
DELIMITER = '=' * 80 + '\n'


class RecordingError(RgpcError, OSError):
    """A recording cannot be written or read; the message says which file and why."""


def _share_dirs():
    dirs = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    dirs.append(sys.prefix)
    return [os.path.join(d, 'share') for d in dirs]


def _split_type(type_name):
    """'pkg/Type' or 'pkg/msg/Type' → (pkg, 'msg', 'Type'); RecordingError otherwise."""
    m = _TYPE_NAME.match(type_name)
    if m is None:
        raise RecordingError(f'message type {type_name!r} is not pkg/Type or pkg/msg/Type')
    return m.group(1), m.group(2) or 'msg', m.group(3)


def _interface_file(type_name, ext):
    pkg, ns, name = _split_type(type_name)
    for share in _share_dirs():
        path = os.path.join(share, pkg, ns, name + ext)
        if os.path.isfile(path):
            return path
    raise RecordingError(f'message definition {pkg}/{ns}/{name}{ext} not found in '
                         f'{", ".join(_share_dirs())}')


def _msg_text(type_name):
    with open(_interface_file(type_name, '.msg'), encoding='utf-8', newline='') as fh:
        return fh.read()


def msg_dependencies(text, package):
    """Field types of a .msg text that are messages, as rosbag2 collects them: a sorted set of
    names as written in the field (``std_msgs/Header``), a bare ``Type`` prefixed with the
    package of the file (``diagnostic_msgs/KeyValue``)."""
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        typ = m.group(1)
        if typ in _PRIMITIVES:
            continue
        deps.add(typ if '/' in typ else f'{package}/{typ}')
    return sorted(deps)


def message_definition(type_name):
    """Complete ``ros2msg`` definition of ``pkg/msg/Type``, byte for byte as rosbag2 writes it
    (rosbag2_cpp ``LocalMessageDefinitionSource::get_full_text``): the type's .msg file as
    installed (comments kept), then depth first, each dependency once in sorted order of its
    name, ``'\n' + 80 '=' + '\n' + 'MSG: ' + name + '\n' + its .msg file``, where ``name`` is
    the type as written in the field (``std_msgs/Header``, ``builtin_interfaces/Time``) — the
    name Foxglove's parser looks the field's type up by."""
    seen = set()

    def full(name, depth):
        if depth <= 0:
            raise RecordingError(f'{type_name}: message definitions nest too deep')
        text = _msg_text(name)
        out = [text]
        for dep in msg_dependencies(text, _split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out.append('\n' + DELIMITER + f'MSG: {dep}\n' + full(dep, depth - 1))
        return ''.join(out)

    return full(type_name, 50)


def type_hash(type_name):
    """The type's RIHS01 hash (``RIHS01_<64 hex>``) from the type description the installed
    type support ships (``share/<pkg>/msg/<Type>.json``, generated by rosidl on Jazzy), or ''
    when there is none (then rosbag2 writes '' too)."""
    try:
        path = _interface_file(type_name, '.json')
        with open(path, encoding='utf-8') as fh:
            doc = json.load(fh)
    except (RecordingError, OSError, ValueError):
        return ''
    want = '/'.join(_split_type(type_name))
    for entry in doc.get('type_hashes', []):
        if entry.get('type_name') == want:
            return str(entry.get('hash_string', ''))
    return ''


def qos_yaml(reliable=True, transient_local=False, depth=10, keep_all=False):
    """One offered QoS profile in rosbag2's YAML (metadata version 8: integer enums)."""
    prof = [{'history': 2 if keep_all else 1, 'depth': depth, 'reliability': 1 if reliable else 2,
             'durability': 1 if transient_local else 2, 'deadline': dict(INFINITE),
             'lifespan': dict(INFINITE), 'liveliness': 1,
             'liveliness_lease_duration': dict(INFINITE),
             'avoid_ros_namespace_conventions': False}]
    return yaml.safe_dump(prof, sort_keys=False)


def stamp_ns_of_cdr(data):
    """Time stamp of a CDR message whose first field is a builtin_interfaces/Time (a Header,
    Clock, ParameterEvent …): little-endian int32 sec, uint32 nanosec after the 4-byte
    encapsulation header.  Returns None for big-endian or short data."""
    if len(data) < 12 or data[1] != 1:
        return None
    sec, nsec = struct.unpack_from('<iI', data, 4)
    return sec * 1_000_000_000 + nsec


_UINT64 = 2 ** 64


@dataclass
class _Topic:
    channel_id: int
    type_name: str
    qos: str = ''
    count: int = 0
    type_hash: str = ''


class McapRecorder:
    """Append-only MCAP writer; open fails at once with a RecordingError naming the reason."""

    def __init__(self, path, metadata=None, chunk_size=32 * 1024):
        from mcap.writer import CompressionType, Writer
        self.path = path
        try:
            d = os.path.dirname(os.path.abspath(path))
            os.makedirs(d, exist_ok=True)
            self._fh = open(path, 'wb')
        except OSError as exc:
            raise RecordingError(f'cannot write recording {path}: {exc.strerror}') from exc
        self._writer = Writer(self._fh, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library='rgpc_ros')
        self._schemas = {}
        self.topics = {}
        self.first_ns = None
        self.last_ns = None
        self.closed = False
        self.error = None
        self.publish_time_replaced = 0
        self.lost = {}           #: topic → messages the middleware reported lost (metadata)
        if metadata:
            self._writer.add_metadata('rgpc', {k: str(v) for k, v in metadata.items()})

    def add_metadata(self, name, values):
        """A metadata record ``name`` (string → string) in the file."""
        self._writer.add_metadata(name, {k: str(v) for k, v in values.items()})

    def add_topic(self, topic, type_name, qos):
        """Register a channel (schema from the installed .msg files)."""
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg',
                data=message_definition(type_name).encode('utf-8'))
        thash = type_hash(type_name)
        cid = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': qos, 'topic_type_hash': thash})
        self.topics[topic] = _Topic(cid, type_name, qos, type_hash=thash)
        self.lost.setdefault(topic, 0)

    def write(self, topic, data, log_ns, publish_ns=None):
        """One serialized (CDR) message; raises RecordingError when the disk refuses it.

        ``publish_ns`` outside MCAP's uint64 (a stamp before 1970) is replaced by the
        receive time ``log_ns``: the message is kept as it came, its own stamp intact in
        the CDR, and the count of replacements goes into the ``rgpc_publish_time`` record."""
        t = self.topics[topic]
        if publish_ns is not None and not 0 <= publish_ns < _UINT64:
            publish_ns = None
            self.publish_time_replaced += 1
        try:
            self._writer.add_message(channel_id=t.channel_id, log_time=log_ns, data=data,
                                     publish_time=publish_ns if publish_ns is not None
                                     else log_ns, sequence=t.count)
        except OSError as exc:
            self.error = f'cannot write recording {self.path}: {exc.strerror}'
            raise RecordingError(self.error) from exc
        t.count += 1
        if self.first_ns is None:
            self.first_ns = log_ns
        self.last_ns = log_ns

    def flush(self):
        """Push what Python buffers to the OS (so a SIGKILL loses at most the open chunk)."""
        try:
            self._fh.flush()
        except OSError as exc:
            self.error = f'cannot write recording {self.path}: {exc.strerror}'
            raise RecordingError(self.error) from exc

    def close(self):
        """Finish the file (summary, indexes, rosbag2 metadata) and write metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.add_metadata('rgpc_publish_time', {
                'rule': 'publish time = the message stamp; a stamp MCAP cannot hold (before '
                        '1970) is replaced by the receive time',
                'replaced': str(self.publish_time_replaced)})
            self._writer.add_metadata('rosbag2', {
                'serialized_metadata': yaml.safe_dump(self.bag_metadata(), sort_keys=False),
                'ROS_DISTRO': 'jazzy'})
            self._writer.finish()
            self._fh.close()
            write_bag_metadata(self.path, self.bag_metadata())
        except OSError as exc:
            self.error = f'cannot finish recording {self.path}: {exc.strerror}'
            raise RecordingError(self.error) from exc

    def bag_metadata(self):
        first = self.first_ns or 0
        last = self.last_ns or first
        topics = []
        for name, t in self.topics.items():
            topics.append({'topic_metadata': {
                'name': name, 'type': t.type_name, 'serialization_format': 'cdr',
                'offered_qos_profiles': t.qos,
                'type_description_hash': t.type_hash},
                'message_count': t.count})
        total = sum(t.count for t in self.topics.values())
        return {'rosbag2_bagfile_information': {
            'version': 8, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': last - first},
            'starting_time': {'nanoseconds_since_epoch': first},
            'message_count': total, 'topics_with_message_count': topics,
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [os.path.basename(self.path)],
            'files': [{'path': os.path.basename(self.path),
                       'starting_time': {'nanoseconds_since_epoch': first},
                       'duration': {'nanoseconds': last - first}, 'message_count': total}],
            'custom_data': {'messages_lost': str(sum(self.lost.values())),
                            'messages_lost_by_topic': json.dumps(self.lost, sort_keys=True)},
            'ros_distro': 'jazzy'}}


def write_bag_metadata(path, meta):
    """metadata.yaml beside ``path`` (rosbag2 reads a directory through it)."""
    with open(os.path.join(os.path.dirname(os.path.abspath(path)), 'metadata.yaml'), 'w',
              encoding='utf-8') as fh:
        yaml.safe_dump(meta, fh, sort_keys=False)


def merge_bag_metadata(metas):
    """One rosbag2 metadata of several files written one after the other into one directory
    (``bag_metadata()`` of each, in order): a split bag, as ``ros2 bag record`` writes one —
    rosbag2 readers then read every file of the directory."""
    infos = [m['rosbag2_bagfile_information'] for m in metas]
    out = dict(infos[-1])
    counts, topics = {}, {}
    for info in infos:
        for t in info['topics_with_message_count']:
            name = t['topic_metadata']['name']
            topics.setdefault(name, t['topic_metadata'])
            counts[name] = counts.get(name, 0) + t['message_count']
    first = min(i['starting_time']['nanoseconds_since_epoch'] for i in infos)
    last = max(i['starting_time']['nanoseconds_since_epoch'] + i['duration']['nanoseconds']
               for i in infos)
    lost = {}
    for info in infos:
        for t, n in json.loads(info['custom_data']['messages_lost_by_topic']).items():
            lost[t] = lost.get(t, 0) + n
    out.update({
        'duration': {'nanoseconds': last - first},
        'starting_time': {'nanoseconds_since_epoch': first},
        'message_count': sum(i['message_count'] for i in infos),
        'topics_with_message_count': [{'topic_metadata': meta, 'message_count': counts[name]}
                                      for name, meta in topics.items()],
        'relative_file_paths': [p for i in infos for p in i['relative_file_paths']],
        'files': [f for i in infos for f in i['files']],
        'custom_data': {'messages_lost': str(sum(lost.values())),
                        'messages_lost_by_topic': json.dumps(lost, sort_keys=True)}})
    return {'rosbag2_bagfile_information': out}


@dataclass
class ReadResult:
    """Messages read from a file: (topic, schema name, log_ns, publish_ns, cdr bytes)."""

    messages: list
    schemas: dict            #: schema name → ros2msg text
    metadata: dict           #: metadata records by name
    complete: bool           #: False when the file was truncated and recovered
    note: str = ''
    channels: dict = field(default_factory=dict)   #: topic → (schema name, channel metadata)


_MAGIC = b'\x89MCAP0\r\n'


def recording_files(path):
    """The MCAP files of a recording: ``[path]`` for a file; for a rosbag2 directory the
    files its ``metadata.yaml`` lists (``relative_file_paths``), else its ``*.mcap`` in name
    order.  RecordingError (one line) when there is nothing MCAP to read."""
    if not os.path.isdir(path):
        return [path]
    files = []
    meta = os.path.join(path, 'metadata.yaml')
    if os.path.isfile(meta):
        try:
            with open(meta, encoding='utf-8') as fh:
                info = yaml.safe_load(fh)['rosbag2_bagfile_information']
        except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
            raise RecordingError(f'{path}: unreadable metadata.yaml ({exc})') from exc
        storage = info.get('storage_identifier', 'mcap')
        if storage != 'mcap':
            raise RecordingError(f'{path}: a rosbag2 directory with {storage} storage; only '
                                 'mcap is read (ros2 bag convert it to mcap)')
        files = [os.path.join(path, f) for f in info.get('relative_file_paths') or []]
    if not files:
        files = sorted(os.path.join(path, f) for f in os.listdir(path)
                       if f.endswith('.mcap'))
    if not files:
        raise RecordingError(f'{path}: a directory without .mcap files (neither a rosbag2 '
                             'directory nor a recording)')
    return files


class RecordingReader:
    """Stream the messages of an MCAP file or a rosbag2 directory, one at a time (memory
    independent of the recording's length and of its time stamps).

    :meth:`messages` yields ``(topic, schema name, log_ns, publish_ns, cdr bytes)``: from an
    indexed file in log-time order, from a truncated one (no summary: a recorder killed with
    SIGKILL) in file order, every complete chunk recovered.  ``schemas``, ``channels``,
    ``metadata`` (records by name), ``complete`` and ``note`` describe what was read; for a
    truncated file they are complete only once :meth:`messages` has run to its end.
    """

    def __init__(self, path):
        self.path = path
        self.files = recording_files(path)
        self.schemas, self.channels, self.metadata = {}, {}, {}
        self.complete, self.note = True, ''
        self._summaries = [self._summary(f) for f in self.files]

    def _summary(self, name):
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
        try:
            fh = open(name, 'rb')
        except OSError as exc:
            raise RecordingError(f'cannot read recording {name}: {exc.strerror}') from exc
        with fh:
            if fh.read(8) != _MAGIC:
                raise RecordingError(f'{name}: not an MCAP file (bad magic bytes)')
            fh.seek(0)
            try:
                reader = make_reader(fh)
                summary = reader.get_summary()
                if summary is None:
                    return None
                for s in summary.schemas.values():
                    self.schemas[s.name] = s.data.decode('utf-8')
                for c in summary.channels.values():
                    if c.schema_id in summary.schemas:
                        self.channels[c.topic] = (summary.schemas[c.schema_id].name,
                                                  dict(c.metadata))
                for m in reader.iter_metadata():
                    self.metadata.setdefault(m.name, dict(m.metadata))
                return summary
            except (McapError, struct.error, ValueError, EOFError, KeyError, AssertionError,
                    OSError):
                return None

    def messages(self, topics=None, log_time_order=True):
        """Every message (of ``topics`` when given: a set of topic names); in file order
        without ``log_time_order`` (cheaper: no merge of the chunks)."""
        for name, summary in zip(self.files, self._summaries):
            if summary is not None:
                yield from self._indexed(name, topics, log_time_order)
            else:
                yield from self._stream(name, topics)

    @staticmethod
    def _indexed(name, topics, log_time_order):
        from mcap.reader import make_reader
        with open(name, 'rb') as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            if not log_time_order and summary.chunk_indexes:
                yield from _chunk_messages(fh, summary, topics)
                return
            for schema, channel, message in reader.iter_messages(
                    topics=list(topics) if topics is not None else None,
                    log_time_order=log_time_order):
                yield (channel.topic, schema.name if schema else '', message.log_time,
                       message.publish_time, message.data)

    def _stream(self, name, topics):
        from mcap.exceptions import McapError
        from mcap.records import Channel, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader
        schemas, channels, n, note = {}, {}, 0, ''
        with open(name, 'rb') as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    if isinstance(rec, Message):
                        ch = channels.get(rec.channel_id)
                        if ch is None or (topics is not None and ch.topic not in topics):
                            continue
                        n += 1
                        yield (ch.topic, schemas[ch.schema_id].name, rec.log_time,
                               rec.publish_time, rec.data)
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                        self.schemas[rec.name] = rec.data.decode('utf-8')
                    elif isinstance(rec, Channel) and rec.schema_id in schemas:
                        channels[rec.id] = rec
                        self.channels[rec.topic] = (schemas[rec.schema_id].name,
                                                    dict(rec.metadata))
                    elif isinstance(rec, Metadata):
                        self.metadata.setdefault(rec.name, dict(rec.metadata))
            except (McapError, struct.error, ValueError, EOFError, KeyError, AssertionError,
                    OSError) as exc:
                note = f'{type(exc).__name__}: {exc}'
        if not schemas and not n:
            raise RecordingError(f'{name}: no readable MCAP records ({note or "empty"})')
        self.complete = False
        self.note = (f'truncated file: recovered {n} messages from the complete chunks '
                     f'({note})')


_RECORD = struct.Struct('<BQ')             # opcode, length
_MESSAGE = struct.Struct('<HIQQ')          # channel id, sequence, log time, publish time
_OP_MESSAGE = 0x05


def _chunk_messages(fh, summary, topics):
    """The messages of every chunk in file order, parsed straight from the decompressed
    bytes (MCAP spec: Message = opcode 0x05, uint64 length, uint16 channel_id, uint32
    sequence, uint64 log_time, uint64 publish_time, data) — the mcap package's record
    objects cost several times more per message on a long recording."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    chans = {}
    for cid, c in summary.channels.items():
        if topics is None or c.topic in topics:
            sch = summary.schemas.get(c.schema_id)
            chans[cid] = (c.topic, sch.name if sch else '')
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if topics is not None and not any(cid in chans for cid in ci.message_index_offsets):
            continue
        fh.seek(ci.chunk_start_offset + _RECORD.size)
        chunk = Chunk.read(ReadDataStream(fh))
        if chunk.compression == 'zstd':
            import zstandard
            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif chunk.compression == 'lz4':
            import lz4.frame
            data = lz4.frame.decompress(chunk.data)
        else:
            data = bytes(chunk.data)
        o, end = 0, len(data)
        while o + _RECORD.size <= end:
            op, ln = _RECORD.unpack_from(data, o)
            o += _RECORD.size
            if op == _OP_MESSAGE:
                cid, _seq, log_ns, pub_ns = _MESSAGE.unpack_from(data, o)
                ch = chans.get(cid)
                if ch is not None:
                    yield ch[0], ch[1], log_ns, pub_ns, data[o + _MESSAGE.size:o + ln]
            o += ln


def read_messages(path):
    """Read every message of an MCAP file or rosbag2 directory into memory (log-time order),
    recovering a truncated file; RecordingError if it is not MCAP at all.  For long
    recordings stream them with :class:`RecordingReader` instead."""
    reader = RecordingReader(path)
    msgs = [(t, s, lt, pt, bytes(d)) for t, s, lt, pt, d in reader.messages()]
    if not reader.complete or len(reader.files) > 1:
        msgs.sort(key=lambda m: m[2])
    return ReadResult(msgs, dict(reader.schemas), reader.metadata, reader.complete,
                      note=reader.note, channels=dict(reader.channels))


def run_metadata(params, law, mode, extra=None):
    """The ``rgpc`` metadata record: JSON parameters and the run's law and mode."""
    out = {'params': json.dumps(params, default=str), 'law': law, 'mode': mode}
    out.update(extra or {})
    return out
