"""sensor_msgs/JointState (and rosgraph_msgs/Clock) in its CDR wire form, without rclpy:
the loop's hot path.

Per sample the controller takes one measurement and the plant one command; building and
parsing those as rclpy message objects costs more than the rest of the sample (bench,
doc/performance.md: ≈ 24 µs to deserialize a two-joint JointState in Python, ≈ 16 µs to build
one).  The nodes therefore subscribe to them raw and read them with :func:`decode_joint_state`
(a few µs), and publish bytes packed from a :class:`JointStateLayout` template.  Anything
these do not take (another encoding, a truncated message) goes through rclpy's own
deserializer, and every message is validated the same way whatever decoded it.

The format is XCDR1 little endian (encapsulation ``00 01 00 00``), as Fast DDS writes it:
primitives aligned to their size counted from the end of the 4-byte encapsulation header,
strings as uint32 length (terminating NUL included) + bytes + NUL, sequences as uint32
count + elements.  JointState = Header (Time stamp: int32 sec, uint32 nanosec; string
frame_id), string[] name, float64[] position, velocity, effort; Clock = Time clock
(:func:`encode_clock`: the lock-step plant's /clock at every sample).
"""

import struct

__all__ = ['CdrError', 'JointStateView', 'decode_joint_state', 'JointStateLayout',
           'encode_clock']

_ENCAPSULATION = b'\x00\x01\x00\x00'   # CDR, little endian
_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_BASE = 4                                # alignment counts from after the encapsulation


def encode_clock(sec, nanosec):
    """rosgraph_msgs/Clock at ``sec``, ``nanosec`` as CDR bytes (what rclpy's serializer
    writes for it: 12 bytes)."""
    return _ENCAPSULATION + _TIME.pack(sec, nanosec)


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR JointState this decoder reads."""


class _Stamp:
    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec, nanosec):
        self.sec, self.nanosec = sec, nanosec


class _Header:
    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp, frame_id):
        self.stamp, self.frame_id = stamp, frame_id


class JointStateView:
    """A decoded JointState with the attributes of the rclpy message the nodes read
    (``header.stamp.sec``, ``header.stamp.nanosec``, ``header.frame_id``, ``name``,
    ``position``, ``velocity``, ``effort``)."""

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')

    def __init__(self, sec, nanosec, frame_id, name, position, velocity, effort):
        self.header = _Header(_Stamp(sec, nanosec), frame_id)
        self.name, self.position, self.velocity, self.effort = name, position, velocity, effort


def _align(o, n):
    return _BASE + ((o - _BASE + n - 1) // n) * n


def _string(data, o):
    o = _align(o, 4)
    (n,) = _U32.unpack_from(data, o)
    o += 4
    if n == 0 or o + n > len(data) or data[o + n - 1] != 0:
        raise CdrError('bad string')
    return data[o:o + n - 1].decode('utf-8'), o + n


def decode_joint_state(data):
    """JointStateView of CDR bytes; raises :class:`CdrError` for anything else."""
    try:
        if len(data) < 16 or data[:2] != _ENCAPSULATION[:2]:
            raise CdrError('not little-endian CDR')
        sec, nanosec = _TIME.unpack_from(data, 4)
        frame, o = _string(data, 12)
        o = _align(o, 4)
        (n,) = _U32.unpack_from(data, o)
        o += 4
        if n > len(data):
            raise CdrError('name count beyond the message')
        names = []
        for _ in range(n):
            s, o = _string(data, o)
            names.append(s)
        arrays = []
        for _ in range(3):
            o = _align(o, 4)
            (m,) = _U32.unpack_from(data, o)
            o += 4
            if m:
                o = _align(o, 8)
                if o + 8 * m > len(data):
                    raise CdrError('array beyond the message')
                arrays.append(struct.unpack_from(f'<{m}d', data, o))
                o += 8 * m
            else:
                arrays.append(())
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise CdrError(str(exc)) from exc
    return JointStateView(sec, nanosec, frame, names, *arrays)


def _encode(sec, nanosec, frame_id, names, arrays):
    """CDR bytes and the offset of each array's first element."""
    out = bytearray(_ENCAPSULATION)
    out += _TIME.pack(sec, nanosec)

    def pad(n):
        out.extend(b'\x00' * (_align(len(out), n) - len(out)))

    def string(s):
        pad(4)
        b = s.encode('utf-8') + b'\x00'
        out.extend(_U32.pack(len(b)))
        out.extend(b)
    string(frame_id)
    pad(4)
    out += _U32.pack(len(names))
    for s in names:
        string(s)
    offsets = []
    for values in arrays:
        pad(4)
        out += _U32.pack(len(values))
        if values:
            pad(8)
        offsets.append(len(out))
        out += struct.pack(f'<{len(values)}d', *values)
    return out, offsets


class JointStateLayout:
    """CDR bytes of JointState messages of one layout (frame id, joint names and array
    lengths fixed), packed from a template: ``pack(sec, nanosec, position, velocity,
    effort)``; :meth:`unpack` reads a message of the same layout packed so (zero padding)."""

    def __init__(self, names, frame_id='', n_position=0, n_velocity=0, n_effort=0):
        self.counts = (n_position, n_velocity, n_effort)
        buf, self._offsets = _encode(0, 0, frame_id, list(names),
                                     [[0.0] * n for n in self.counts])
        self._template = bytes(buf)
        self._packs = [struct.Struct(f'<{n}d') for n in self.counts]
        self._frame_id, self._names = frame_id, list(names)
        # the bytes between the stamp and the arrays' values: frame id, names, counts, padding
        starts = [12] + [off + 8 * n for off, n in zip(self._offsets, self.counts)][:-1]
        self._fixed = [(a, b, self._template[a:b]) for a, b in zip(starts, self._offsets)]
        self._end = self._offsets[-1] + 8 * n_effort
        self._arrays = [(off, off + 8 * n, p) for off, n, p in
                        zip(self._offsets, self.counts, self._packs)]

    def unpack(self, data):
        """JointStateView of ``data`` when it has this layout byte for byte between the stamp
        and the arrays (what :meth:`pack` writes), else None (use
        :func:`decode_joint_state`)."""
        if len(data) < self._end or data[:2] != _ENCAPSULATION[:2]:
            return None
        for a, b, fixed in self._fixed:
            if data[a:b] != fixed:
                return None
        sec, nanosec = _TIME.unpack_from(data, 4)
        pos, vel, eff = (p.unpack_from(data, a) if b > a else () for a, b, p in self._arrays)
        return JointStateView(sec, nanosec, self._frame_id, list(self._names), pos, vel, eff)

    def pack(self, sec, nanosec, position=(), velocity=(), effort=()):
        b = bytearray(self._template)
        _TIME.pack_into(b, 4, sec, nanosec)
        for p, off, values in zip(self._packs, self._offsets, (position, velocity, effort)):
            if values:
                p.pack_into(b, off, *values)
        return bytes(b)
