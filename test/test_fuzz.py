"""Malformed input on every subscription of every node (issue 26): the loop's nodes run as
separate processes (config/paper.yaml, real time), and a foreign publisher sends each topic
they subscribe to raw bytes that are no message of its type — random bytes, every truncation
of a valid message, another type's CDR, a big-endian header, huge strings and arrays.  Every
node must live on (nothing raises out of a callback), the loop must keep running and the
plant and controller count what they refused (``refused.<what>.malformed`` …)."""

import random
import time

import pytest
from rclpy.serialization import serialize_message
from rclpy._rclpy_pybind11 import RCLError
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterEvent
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

from rgpc_ros.interface import (ACTUATOR, CLOCK, COMMAND, DESIGN, DIAGNOSTICS, DISTURBANCE,
                                MEASUREMENT, PARAMETER_EVENTS, TICK, Y_MEASURED, Y_TRUE)
from rgpc_ros.nodes.qos import LATCHED_QOS, WINDOW_QOS

from process_helpers import LoopProcesses
from ros_helpers import process_env
from test_misbehaving import START, Watcher, _diag

pytestmark = pytest.mark.timeout(600)

#: every topic a loop node subscribes to → its type (the recorder subscribes to all of them)
SUBSCRIBED = {MEASUREMENT: JointState, COMMAND: JointState, DISTURBANCE: JointState,
              TICK: Header, CLOCK: Clock, DIAGNOSTICS: DiagnosticArray, DESIGN: String,
              PARAMETER_EVENTS: ParameterEvent}
HUGE = 1_000_000


def _valid(typ):
    """A valid message of ``typ``, serialized (CDR)."""
    if typ is JointState:
        m = JointState(name=[Y_MEASURED, Y_TRUE], position=[1.0, 1.0], effort=[0.0, 0.0])
    elif typ is Header:
        m = Header(frame_id='10')
    elif typ is Clock:
        m = Clock(clock=Time(sec=1))
    elif typ is DiagnosticArray:
        m = DiagnosticArray(status=[DiagnosticStatus(name='rgpc/plant', values=[
            KeyValue(key='state', value='running')])])
    elif typ is String:
        m = String(data='{"design_id": "x"}')
    else:
        m = typ()
    return serialize_message(m)


def _huge(typ):
    """Messages of ``typ`` with huge strings or arrays, serialized."""
    if typ is JointState:
        return [serialize_message(JointState(name=['x' * HUGE], position=[0.0], effort=[0.0])),
                serialize_message(JointState(name=[ACTUATOR] * 100_000)),
                serialize_message(JointState(name=[ACTUATOR], position=[1.0] * 200_000,
                                             effort=[1.0] * 200_000))]
    if typ is Header:
        return [serialize_message(Header(frame_id='9' * HUGE))]
    if typ is String:
        return [serialize_message(String(data='{' * HUGE))]
    if typ is DiagnosticArray:
        return [serialize_message(DiagnosticArray(status=[DiagnosticStatus(
            name='rgpc/plant', message='m' * HUGE)] * 3))]
    return []


def payloads(typ, rng):
    """Raw byte strings that are no valid ``typ`` (or barely one)."""
    valid = _valid(typ)
    out = [bytes(rng.getrandbits(8) for _ in range(n)) for n in (1, 3, 4, 7, 12, 40, 200)]
    out += [b'\x00\x01\x00\x00' + bytes(rng.getrandbits(8) for _ in range(n))
            for n in (8, 16, 64)]
    out += [valid[:n] for n in range(1, len(valid))]                  # every truncation
    out += [b'\x00\x00' + valid[2:]]                                 # big-endian header
    out += [_valid(other) for other in (Header, String, Clock, JointState) if other is not typ]
    out += [valid + b'\xff' * 64]                                    # trailing bytes
    out += _huge(typ)
    return out


def _qos(topic):
    return LATCHED_QOS if topic == DESIGN else WINDOW_QOS


def test_malformed_bytes_on_every_subscription_leave_every_node_alive(tmp_path):
    env = process_env()
    watcher = Watcher(int(env['ROS_DOMAIN_ID']))
    path = tmp_path / 'rec' / 'run.mcap'
    sent = {}
    try:
        with LoopProcesses(tmp_path, env=env) as procs:
            procs.start('design_server')
            procs.start('disturbance')
            procs.start('controller', 'law:=primary', 'mode:=real_time',
                        'diagnostics_period:=20')
            procs.start('recorder', f'path:={path}')
            procs.start('plant', 'mode:=real_time', 'steps:=-1', 'diagnostics_period:=20')
            assert watcher.wait(lambda: watcher.k > 300, START), watcher.k
            pubs = {t: watcher.node.create_publisher(typ, t, _qos(t))
                    for t, typ in SUBSCRIBED.items()}
            time.sleep(1.5)                    # discovery: every node matches the fuzzer
            rng = random.Random(26)
            for topic, typ in SUBSCRIBED.items():
                sent[topic] = 0
                for data in payloads(typ, rng):
                    try:
                        pubs[topic].publish(data)
                    except RCLError:          # bytes the middleware will not even send
                        continue
                    sent[topic] += 1
                    time.sleep(0.002)
            k_end = watcher.k
            assert watcher.wait(lambda: watcher.k > k_end + 200, 30), 'the loop stopped'
            assert not procs.ended(), {m: procs[m].log[-2000:] for m in procs.ended()}
            logs = procs.logs()
            assert watcher.wait(lambda: int(_diag(watcher, 'plant',
                                                  'refused.command.malformed')) > 0, 10)
            assert int(_diag(watcher, 'controller', 'refused.measurement.malformed')) > 0
            assert procs.stop('recorder') == 0
            for module, text in logs.items():
                assert 'Traceback' not in text, (module, text[-3000:])
    finally:
        watcher.close()
    from rgpc_ros.io.recording import read_messages
    res = read_messages(str(path))
    assert res.complete, res.note
    assert len(res.metadata) and 'rgpc_run_end' not in res.metadata   # no run split by junk
    print('\nmalformed messages sent per topic:', sent)
