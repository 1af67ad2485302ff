"""Hostile peers: a foreign rclpy publisher on the loop's own topics, against the five nodes
running as separate processes in real time (config/paper.yaml, primary law, no measurement
noise so that 1 % of the reference is a crisp bound).

Each burst of one kind of hostile message must be refused and counted (the nodes'
/rgpc/diagnostics say by reason), the true output must stay finite and be back within 1 % of
the reference afterwards, no sample may be answered twice, and the recorder must keep every
message whatever its stamp (the file read by the mcap reader and by rosbags).
"""

import json
import math
import threading
import time
from collections import Counter

import pytest
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from rgpc_ros.io.recording import read_messages
from rgpc_ros.interface import (ACTUATOR, COMMAND, D_NAME, DIAGNOSTICS, DISTURBANCE, ETA_NAME,
                                MEASUREMENT, TICK, Y_MEASURED, Y_TRUE, stamp_of)
from rgpc_ros.nodes.qos import WINDOW_QOS
from rgpc_ros.nodes.runtime import make_executor

from process_helpers import LoopProcesses
from ros_helpers import process_env

TE = 0.01
REFERENCE = 1.0
TOLERANCE = 0.01 * REFERENCE            # "back within 1 % of the reference"
BURST = 40                              # hostile messages per burst
INT32_MAX = 2 ** 31 - 1
FIGURES = {}                            # case → max |y − w| after its burst (printed at the end)

pytestmark = pytest.mark.timeout(240)


class Observer:
    """The foreign peer: watches the loop (true y, commands per sample, diagnostics) and
    publishes hostile messages on its topics.  Spun on a thread of its own.
    ``measurement_qos``: its reader of the measurements (None: reliable, depth 1000)."""

    measurement_qos = None

    def __init__(self, domain):
        self.ctx = rclpy.Context()
        self.ctx.init(domain_id=domain)
        self.node = Node('hostile', context=self.ctx)
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.y = {}                     # k → true y (the plant's measurements only)
        self.last_meas = None
        self.commands = Counter()       # k → commands the controller sent for it
        self.last_cmd = None
        self.diag = {}                  # status name → {key: value}
        n = self.node
        n.create_subscription(JointState, MEASUREMENT, self._on_meas,
                              self.measurement_qos or deep)
        n.create_subscription(JointState, COMMAND, self._on_cmd, deep)
        n.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on_diag, deep)
        self.pub = {}
        self.ex = make_executor('single_threaded', self.ctx)
        self.ex.add_node(n)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def arm(self):
        """The hostile publishers, once the loop runs (a controller that sees another
        publisher on its command topic before it commands does not join: doc/faults.md)."""
        n = self.node
        self.pub = {MEASUREMENT: n.create_publisher(JointState, MEASUREMENT, 10),
                    COMMAND: n.create_publisher(JointState, COMMAND, 10),
                    DISTURBANCE: n.create_publisher(JointState, DISTURBANCE, WINDOW_QOS),
                    TICK: n.create_publisher(Header, TICK, 10)}
        time.sleep(1.0)                 # discovery: the first hostile message must arrive

    def _spin(self):
        while not self._stop and self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                if self._stop:
                    return
                raise

    def _on_meas(self, m):
        if m.header.frame_id != 'actuator':
            return                      # ours
        k = round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / TE)
        self.y[k] = m.position[1]
        self.last_meas = m

    def _on_cmd(self, m):
        if m.header.frame_id == 'hostile':
            return
        k = round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / TE)
        self.commands[k] += 1
        self.last_cmd = m

    def _on_diag(self, m):
        for st in m.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    @property
    def k(self):
        return max(self.y) if self.y else -1

    def count(self, node, key):
        return int(self.diag.get(f'rgpc/{node}', {}).get(key, 0))

    def wait(self, cond, timeout):
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > timeout:
                return False
            time.sleep(0.02)
        return True

    def max_error(self, k0, k1):
        ys = [self.y[k] for k in range(k0, k1) if k in self.y]
        assert ys, (k0, k1)
        return max(abs(v - REFERENCE) if math.isfinite(v) else math.inf for v in ys)

    def close(self):
        self._stop = True
        self._thread.join(timeout=5)
        self.node.destroy_node()
        self.ex.shutdown()
        self.ctx.try_shutdown()


@pytest.fixture(scope='module')
def hostile(tmp_path_factory):
    env = process_env()
    logdir = tmp_path_factory.mktemp('hostile')
    path = logdir / 'rec' / 'run.mcap'
    with LoopProcesses(logdir, ['scenario.noise.variance:=0.0'], env=env) as procs:
        procs.start('design_server')
        procs.start('disturbance')
        procs.start('controller', 'law:=primary', 'mode:=real_time', 'diagnostics_period:=20')
        procs.start('recorder', f'path:={path}', 'flush_period:=0.2')
        procs.start('plant', 'mode:=real_time', 'steps:=-1', 'diagnostics_period:=20')
        obs = Observer(int(env['ROS_DOMAIN_ID']))
        try:
            ok = obs.wait(lambda: obs.k > 300 and obs.max_error(obs.k - 50, obs.k) < TOLERANCE,
                          90)
            dead = procs.ended()
            assert ok and not dead, (obs.k, dead)
            obs.arm()
            yield obs, procs, path
        finally:
            obs.close()
    print('\nmax |y − w| in the second after each burst:',
          json.dumps({k: float(f'{v:.3g}') for k, v in FIGURES.items()}, indent=1))


def _joint(names, position, effort=(), k=None, stamp=None):
    m = JointState(name=list(names), position=[float(x) for x in position],
                   effort=[float(x) for x in effort])
    m.header.stamp = stamp if stamp is not None else stamp_of(k, TE)
    m.header.frame_id = 'hostile'
    return m


def _burst(obs, topic, make):
    """Publish BURST hostile messages, each made from the loop's current sample."""
    for _ in range(BURST):
        obs.pub[topic].publish(make(obs.k))
        time.sleep(0.002)


def _recovered(obs, case, k_burst):
    """Wait a second; the true y since the burst is finite, and within 1 % at the end."""
    k_end = obs.k + 100
    assert obs.wait(lambda: obs.k >= k_end, 10), 'the loop stopped'
    err_all = obs.max_error(k_burst, k_end)
    err_end = obs.max_error(k_end - 30, k_end)
    FIGURES[case] = err_all
    assert math.isfinite(err_all), case
    assert err_end < TOLERANCE, (case, err_end)


def _refused(obs, node, key, before, at_least=1):
    assert obs.wait(lambda: obs.count(node, key) >= before + at_least, 5), \
        (node, key, before, obs.diag.get(f'rgpc/{node}'))


MEAS_CASES = {
    'names': lambda k: _joint(['gripper', Y_TRUE], [3.0, 3.0], [0.0, 0.0], k + 1),
    'lengths': lambda k: _joint([Y_MEASURED, Y_TRUE], [3.0], [0.0, 0.0], k + 1),
    'out_of_bounds': lambda k: _joint([Y_MEASURED, Y_TRUE], [1e300, 1e300], [0.0, 0.0], k + 1),
    'non_finite': lambda k: _joint([Y_MEASURED, Y_TRUE], [math.nan, math.inf], [0, 0], k + 1),
    'not_expected': lambda k: _joint([Y_MEASURED, Y_TRUE], [3.0, 3.0], [0, 0], 200_000_000_000),
    'stamp_range': lambda k: _joint([Y_MEASURED, Y_TRUE], [3.0, 3.0], [0, 0], -100_000_000),
    'stamp_range at the int32 limit': lambda k: _joint(
        [Y_MEASURED, Y_TRUE], [1.0, 1.0], [0, 0], stamp=Time(sec=INT32_MAX, nanosec=999_999_999)),
}


CMD_CASES = {
    'names': lambda k: _joint(['gripper'], [1.0], [1.75], k),
    'lengths': lambda k: _joint([ACTUATOR], [1.0], [1.75, 2.0], k),
    'out_of_bounds': lambda k: _joint([ACTUATOR], [1.0], [1e300], k),
    'non_finite': lambda k: _joint([ACTUATOR], [1.0], [math.nan], k),
    'not_expected': lambda k: _joint([ACTUATOR], [1.0], [1.75], 200_000_000_000),
    'stamp_range': lambda k: _joint([ACTUATOR], [1.0], [1.75], -100_000_000),
}


DIST_CASES = {
    'names': lambda k: _joint(['gripper', ETA_NAME], [0.35, 0.0], k=k + 3),
    'lengths': lambda k: _joint([D_NAME, ETA_NAME], [], k=k + 3),
    'out_of_bounds': lambda k: _joint([D_NAME, ETA_NAME], [1e300, 0.0], k=k + 3),
    'non_finite': lambda k: _joint([D_NAME, ETA_NAME], [math.nan, math.inf], k=k + 3),
    'late': lambda k: _joint([D_NAME, ETA_NAME], [0.35, 0.0], k=k - 100),
    'too_far_ahead': lambda k: _joint([D_NAME, ETA_NAME], [0.35, 0.0], k=200_000_000_000),
    'stamp_range': lambda k: _joint([D_NAME, ETA_NAME], [0.35, 0.0], k=-100_000_000),
}


#: the kind of message (its refusal counters: refused.<kind>.<reason>) → its topic, the node
#: that refuses it, the cases by name (the reason it is refused, then what makes it special)
HOSTILE = {'measurement': (MEASUREMENT, 'controller', MEAS_CASES),
           'command': (COMMAND, 'plant', CMD_CASES),
           'disturbance': (DISTURBANCE, 'plant', DIST_CASES)}


@pytest.mark.parametrize('kind, case', [(kind, case) for kind, (_, _, cases) in HOSTILE.items()
                                        for case in cases])
def test_hostile_messages_refused(hostile, kind, case):
    obs = hostile[0]
    topic, node, cases = HOSTILE[kind]
    key = f'refused.{kind}.{case.split()[0]}'
    before, k0 = obs.count(node, key), obs.k
    _burst(obs, topic, cases[case])
    _refused(obs, node, key, before, BURST // 2)
    _recovered(obs, f'{kind} {case}', k0)


def test_twenty_thousand_duplicates_not_answered(hostile):
    obs = hostile[0]

    def refused():    # a copy is a duplicate while it is the last sample answered, then stale
        return sum(obs.count('controller', f'refused.measurement.{r}')
                   for r in ('duplicate', 'stale'))
    before, k0 = refused(), obs.k
    copy = obs.last_meas            # a real measurement, answered by now
    k_copy = round((copy.header.stamp.sec + copy.header.stamp.nanosec * 1e-9) / TE)
    assert obs.wait(lambda: obs.commands[k_copy] >= 1, 2)
    pub = obs.pub[MEASUREMENT]
    for _ in range(20_000):
        pub.publish(copy)
    assert obs.wait(lambda: refused() >= before + 1000, 5), refused() - before
    # the burst is over when the controller has refused its last copy (on 2 loaded cores the
    # 20 000 copies take it seconds, with real measurements lost meanwhile): then 1 s to settle
    seen = [refused(), time.monotonic()]

    def drained():
        if refused() != seen[0]:
            seen[:] = [refused(), time.monotonic()]
        return time.monotonic() - seen[1] > 0.5
    assert obs.wait(drained, 30), 'the controller still refuses copies after 30 s'
    _recovered(obs, 'measurement 20000 duplicates', k0)
    FIGURES['duplicates refused'] = refused() - before
    assert obs.commands[k_copy] == 1
    answered_twice = [k for k, n in obs.commands.items() if n > 1]
    assert not answered_twice, answered_twice[:10]


def test_duplicate_commands_refused(hostile):
    obs = hostile[0]
    def refused():
        return sum(obs.count('plant', f'refused.command.{r}') for r in ('duplicate', 'stale'))
    before, k0 = refused(), obs.k
    copy = obs.last_cmd             # the controller's, applied by now
    for _ in range(2000):
        obs.pub[COMMAND].publish(copy)
    # copies that reach the plant while it still holds that sample are duplicates, later
    # ones stale; either way not applied
    assert obs.wait(lambda: refused() >= before + 100, 5), refused() - before
    _recovered(obs, 'command 2000 duplicates', k0)


def test_hostile_ticks_do_not_flood(hostile):
    """README: "a tick with an absurd stamp: the disturbance node refuses it" — counted on
    /rgpc/diagnostics (rgpc/disturbance) by reason: 2e9 s is a sample index too far ahead
    of what was published, −1e6 s and the int32 limit are no sample index at Te."""
    obs = hostile[0]

    def refused(reason):
        return obs.count('disturbance', f'refused.tick.{reason}')
    before = {r: refused(r) for r in ('too_far_ahead', 'stamp_range')}
    k0 = obs.k
    for sec in (2_000_000_000, -1_000_000, INT32_MAX):
        obs.pub[TICK].publish(Header(stamp=Time(sec=sec, nanosec=0), frame_id='hostile'))
    expect = {'too_far_ahead': before['too_far_ahead'] + 1,
              'stamp_range': before['stamp_range'] + 2}
    assert obs.wait(lambda: {r: refused(r) for r in expect} == expect, 10), \
        (obs.diag.get('rgpc/disturbance'), expect)
    _recovered(obs, 'tick absurd stamps', k0)


def test_recorder_keeps_every_stamp(hostile):
    """Runs last in this module: stops the recorder and reads its file with two readers."""
    obs, procs, path = hostile
    k0 = obs.k
    for stamp in (Time(sec=-1_000_000, nanosec=0), Time(sec=-1, nanosec=5),
                  Time(sec=INT32_MAX, nanosec=999_999_999)):
        obs.pub[MEASUREMENT].publish(_joint([Y_MEASURED, Y_TRUE], [1.0, 1.0], [0, 0],
                                            stamp=stamp))
    _recovered(obs, 'recorder stamps', k0)
    rec = procs['recorder']
    assert rec.proc.poll() is None, rec.log[-2000:]
    assert procs.stop('recorder') == 0, rec.log[-2000:]
    res = read_messages(str(path))
    assert res.complete, res.note
    assert int(res.metadata['rgpc_publish_time']['replaced']) >= 2
    from mcap.reader import make_reader
    with open(path, 'rb') as fh:
        n_mcap = sum(1 for _ in make_reader(fh).iter_messages())
    assert n_mcap == len(res.messages)
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    secs, n = set(), 0
    with Reader(path.parent) as reader:
        for conn, _t, raw in reader.messages():
            n += 1
            if conn.topic == MEASUREMENT:
                secs.add(ts.deserialize_cdr(raw, conn.msgtype).header.stamp.sec)
    assert n == n_mcap
    assert {-1_000_000, -1, INT32_MAX} <= secs
    FIGURES['recorded messages'] = n
