"""The JointState CDR codec of the nodes' hot path (rgpc_ros.cdr) against rclpy's own
serializer, for the loop's layouts and odd ones: what it packs rclpy reads as the message,
what rclpy writes it reads field for field.  (rclpy's bytes are not compared byte for byte:
its padding and trailing bytes are not initialised.)"""

import math

import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from rgpc_ros.cdr import CdrError, JointStateLayout, decode_joint_state, encode_clock

LAYOUTS = [  # frame_id, names, len(position), len(velocity), len(effort)
    ('actuator', ['actuator_measured', 'actuator_true'], 2, 0, 2),
    ('', ['actuator'], 1, 0, 1),
    ('x', ['load_disturbance', 'measurement_noise'] * 3, 6, 0, 0),
    ('odd frame', ['a', 'bcd', 'efghi'], 3, 3, 3),
    ('', [], 0, 0, 0),
    ('é', ['ü'], 0, 1, 0),
]


def _msg(frame, names, npos, nvel, neff, sec=12, nanosec=340_000_000):
    m = JointState(name=list(names), position=[0.5 + i for i in range(npos)],
                   velocity=[-1.25 * i for i in range(nvel)],
                   effort=[math.pi * i for i in range(neff)])
    m.header.frame_id = frame
    m.header.stamp = Time(sec=sec, nanosec=nanosec)
    return m


@pytest.mark.parametrize('layout', LAYOUTS)
def test_pack_gives_the_message_to_rclpy(layout):
    frame, names, npos, nvel, neff = layout
    m = _msg(*layout)
    packed = JointStateLayout(names, frame, npos, nvel, neff).pack(
        12, 340_000_000, list(m.position), list(m.velocity), list(m.effort))
    assert deserialize_message(packed, JointState) == m


@pytest.mark.parametrize('layout', LAYOUTS)
def test_decode_reads_rclpy_bytes(layout):
    m = _msg(*layout, sec=-3, nanosec=999_999_999)
    v = decode_joint_state(serialize_message(m))
    assert (v.header.stamp.sec, v.header.stamp.nanosec) == (-3, 999_999_999)
    assert v.header.frame_id == m.header.frame_id and v.name == list(m.name)
    for field in ('position', 'velocity', 'effort'):
        assert list(getattr(v, field)) == list(getattr(m, field))
    assert deserialize_message(serialize_message(m), JointState) == m


def test_decode_refuses_what_it_cannot_read():
    good = serialize_message(_msg(*LAYOUTS[0]))
    for bad in (b'', good[:20], b'\x00\x00' + good[2:], good[:-12]):
        with pytest.raises(CdrError):
            decode_joint_state(bad)


@pytest.mark.parametrize('layout', LAYOUTS)
def test_unpack_reads_its_own_layout_and_nothing_else(layout):
    frame, names, npos, nvel, neff = layout
    m = _msg(*layout)
    lay = JointStateLayout(names, frame, npos, nvel, neff)
    v = lay.unpack(lay.pack(12, 340_000_000, list(m.position), list(m.velocity),
                            list(m.effort)))
    assert (v.header.stamp.sec, v.header.stamp.nanosec) == (12, 340_000_000)
    assert v.header.frame_id == frame and v.name == names
    for field in ('position', 'velocity', 'effort'):
        assert list(getattr(v, field)) == list(getattr(m, field))
    other = JointStateLayout(names + ['extra'], frame, npos + 1, nvel, neff)
    assert lay.unpack(other.pack(1, 2, [0.0] * (npos + 1), [0.0] * nvel, [0.0] * neff)) is None


@pytest.mark.parametrize('sec, nanosec', [(0, 0), (12, 340_000_000), (2**31 - 1, 999_999_999),
                                          (-5, 1)])
def test_clock_bytes_are_rclpys(sec, nanosec):
    """The plant's raw /clock is what rclpy's serializer writes for rosgraph_msgs/Clock, and
    reads back as the same time."""
    from rosgraph_msgs.msg import Clock
    msg = Clock(clock=Time(sec=sec, nanosec=nanosec))
    assert encode_clock(sec, nanosec) == serialize_message(msg)
    back = deserialize_message(encode_clock(sec, nanosec), Clock)
    assert (back.clock.sec, back.clock.nanosec) == (sec, nanosec)
