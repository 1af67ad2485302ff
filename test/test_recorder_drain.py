"""The recorder's drain on Ctrl-C/SIGTERM keeps what was already sent.

A reliable reader delivers in order, so one sample the middleware drops on the way to a busy
recorder holds back every later sample of that writer until the writer repairs it (Fast DDS:
on its heartbeat, 3 s by default).  Seen in one of ten 6000-sample runs of five processes:
/rgpc/command 5623…5999 missing while measurement and /clock were complete.  Here a peer
plays that tail: it is sent late, after the drain has begun, and must be in the file.
"""

import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rgpc_ros.io.recording import read_messages
from rgpc_ros.interface import (CLOCK, COMMAND, DIAGNOSTICS, MEASUREMENT, PLANT_STATUS,
                                sample_of_ns, set_stamp)
from rgpc_ros.nodes.qos import qos_for
from rgpc_ros.nodes.recorder import REPAIR_QUIET, RecorderNode

from ros_helpers import executor_for, new_context, wait_for

pytestmark = pytest.mark.timeout(60)

TE = 0.01


class Source:
    """Publishes measurement, command and /clock stamped with sample k, like the loop."""

    def __init__(self, ctx):
        self.node = Node('tail_source', context=ctx)
        self.pub = {t: self.node.create_publisher(JointState if t != CLOCK else Clock, t,
                                                  qos_for(t)) for t in (MEASUREMENT, COMMAND,
                                                                        CLOCK)}
        self.diag = self.node.create_publisher(DiagnosticArray, DIAGNOSTICS,
                                               qos_for(DIAGNOSTICS))

    def send_done(self, samples):
        """The plant's report that its run of ``samples`` samples is complete (stamped with
        the sample after its last, as the plant does)."""
        st = DiagnosticStatus(name=PLANT_STATUS, message=f'run complete: {samples} samples',
                              values=[KeyValue(key='state', value='done'),
                                      KeyValue(key='samples', value=str(samples))])
        arr = DiagnosticArray(status=[st])
        set_stamp(arr.header.stamp, samples, TE)
        self.diag.publish(arr)

    def send(self, topic, k):
        if topic == CLOCK:
            msg = Clock()
            set_stamp(msg.clock, k, TE)
        else:
            msg = JointState(name=['x'], position=[float(k)])
            set_stamp(msg.header.stamp, k, TE)
        self.pub[topic].publish(msg)


def _rig(tmp_path):
    ctx = new_context()
    rec = RecorderNode(path=str(tmp_path / 'run.mcap'),
                       topics=[MEASUREMENT, COMMAND, CLOCK, DIAGNOSTICS], context=ctx)
    src = Source(ctx)
    ex = executor_for(ctx, [rec, src.node])
    assert wait_for(ex, lambda: all(p.get_subscription_count() >= 1
                                    for p in [*src.pub.values(), src.diag]), 10)
    return ctx, rec, src, ex


def _send_all(src, ks):
    for k in ks:
        for t in (MEASUREMENT, COMMAND, CLOCK):
            src.send(t, k)


def _timed_drain(ctx, rec, ex):
    """Drain, close, shut the context down; the seconds the drain took."""
    try:
        t0 = time.monotonic()
        rec.drain(ex)
        took = time.monotonic() - t0
        rec.close()
    finally:
        ctx.try_shutdown()
    return took


def _samples(path, topic):
    res = read_messages(str(path))
    assert res.complete
    return [sample_of_ns(m[3], TE) for m in res.messages if m[0] == topic]


def test_a_tail_held_back_past_the_quiet_time_is_recorded(tmp_path):
    ctx, rec, src, ex = _rig(tmp_path)
    for k in range(100):
        src.send(MEASUREMENT, k)
        src.send(CLOCK, k)
        if k < 60:
            src.send(COMMAND, k)
    assert wait_for(ex, lambda: rec.counts.get(COMMAND) == 60 and
                    rec.counts.get(MEASUREMENT) == 100, 10)
    # the held-back commands 60…99 arrive 2 s into the drain (a repair on a heartbeat)
    late = src.node.create_timer(2.0, lambda: [src.send(COMMAND, k) for k in range(60, 100)]
                                 and late.cancel())
    took = _timed_drain(ctx, rec, ex)
    assert _samples(tmp_path / 'run.mcap', COMMAND) == list(range(100))
    assert 2.0 <= took <= 2.0 + REPAIR_QUIET + 1.0, took


def test_a_running_loop_is_cut_soon_after_every_tail_reached_the_start(tmp_path):
    ctx, rec, src, ex = _rig(tmp_path)
    k = [0]

    def tick():                      # the loop keeps running at 100 Hz during the drain
        for t in (MEASUREMENT, CLOCK, COMMAND):
            src.send(t, k[0])
        k[0] += 1
    src.node.create_timer(TE, tick)
    assert wait_for(ex, lambda: rec.counts.get(COMMAND, 0) >= 50, 10)
    k_start = max(sample_of_ns(last, TE) for last, _ in rec.tails.values())
    took = _timed_drain(ctx, rec, ex)
    assert took < 2.0, took                   # not the drain_timeout, not the repair quiet
    for topic in (MEASUREMENT, COMMAND, CLOCK):
        ks = _samples(tmp_path / 'run.mcap', topic)
        assert ks == list(range(len(ks))) and ks[-1] >= k_start, (topic, ks[-5:], k_start)


def test_a_topic_whose_writer_is_gone_is_not_waited_for(tmp_path):
    """The controller died long ago, the plant still runs: the drain does not wait its
    drain_timeout for commands that will never come."""
    ctx, rec, src, ex = _rig(tmp_path)
    k = [0]

    def tick():
        for t in (MEASUREMENT, CLOCK) + ((COMMAND,) if k[0] < 20 else ()):
            src.send(t, k[0])
        k[0] += 1
    src.node.create_timer(TE, tick)
    assert wait_for(ex, lambda: k[0] >= 20 + int(REPAIR_QUIET / TE) + 50, 20)
    took = _timed_drain(ctx, rec, ex)
    assert took < 2.0, took
    assert _samples(tmp_path / 'run.mcap', COMMAND) == list(range(20))


def test_a_topic_held_back_from_its_first_sample_is_waited_for(tmp_path):
    """Seen in a fresh-clone run: the recorder had no command at all when the run ended (the
    first one held back, and with it every later one); the drain stopped as soon as the
    other topics were complete.  A matched publisher that has delivered nothing is waited
    for (its repair comes on the heartbeat)."""
    ctx, rec, src, ex = _rig(tmp_path)
    for k in range(100):
        src.send(MEASUREMENT, k)
        src.send(CLOCK, k)
    assert wait_for(ex, lambda: rec.counts.get(MEASUREMENT) == 100, 10)
    late = src.node.create_timer(2.0, lambda: [src.send(COMMAND, k) for k in range(100)]
                                 and late.cancel())
    took = _timed_drain(ctx, rec, ex)
    assert _samples(tmp_path / 'run.mcap', COMMAND) == list(range(100))
    assert 2.0 <= took <= 2.0 + REPAIR_QUIET + 1.0, took


def test_what_waits_in_the_queues_when_the_drain_begins_is_recorded(tmp_path):
    """Seen in CI (six 6000-sample runs of five processes): /rgpc/measurement 5997…5999
    missing.  The drain aimed at the newest sample the recorder had *written*, which a busy
    recorder is behind by what its queues hold; it stopped once that was reached, with the
    last samples delivered but not taken."""
    ctx, rec, src, ex = _rig(tmp_path)
    _send_all(src, range(50))
    assert wait_for(ex, lambda: rec.counts.get(COMMAND) == 50 and
                    rec.counts.get(MEASUREMENT) == 50 and rec.counts.get(CLOCK) == 50, 10)
    _send_all(src, range(50, 100))    # delivered to the recorder's queues, not yet taken
    time.sleep(0.3)
    took = _timed_drain(ctx, rec, ex)
    for topic in (MEASUREMENT, COMMAND, CLOCK):
        assert _samples(tmp_path / 'run.mcap', topic) == list(range(100)), topic
    assert took < 2.0, took


def test_a_run_reported_complete_is_recorded_to_its_last_sample(tmp_path):
    """The plant's 'run complete' can reach the recorder before its last samples (another
    writer: no order between them).  The drain that it starts takes the run to its last
    sample — and ends as soon as it has it, not after the repair quiet."""
    ctx, rec, src, ex = _rig(tmp_path)
    _send_all(src, range(50))
    src.send_done(100)
    assert wait_for(ex, lambda: rec.run_complete and rec.counts.get(MEASUREMENT) == 50, 10)
    late = src.node.create_timer(1.0, lambda: _send_all(src, range(50, 100)) or late.cancel())
    took = _timed_drain(ctx, rec, ex)
    for topic in (MEASUREMENT, COMMAND, CLOCK):
        assert _samples(tmp_path / 'run.mcap', topic) == list(range(100)), topic
    assert 1.0 <= took < 1.0 + REPAIR_QUIET - 1.0, took
