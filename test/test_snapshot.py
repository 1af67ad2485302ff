"""Snapshot recording as a user has it: the loop's nodes and recorder_node as separate
processes, a fault injected at a known sample (the plant's ``nan_samples``), and the snapshot
file the recorder writes around it opened with rosbags and with Foxglove's own readers; and a
snapshot asked for on ``~/snapshot``."""

import glob
import math
import os

import pytest

from foxglove_helpers import foxglove_read
from process_helpers import LoopProcesses

pytestmark = pytest.mark.timeout(300)

TE = 0.01                  # config/paper.yaml
FAULT = 300                # the sample whose measured output is NaN
BEFORE, AFTER = 1.0, 0.5   # snapshot_seconds, snapshot_after
DIAG_PERIOD = 10           # the controller's diagnostics period [samples]
STEPS = 700


def rosbags_samples(bag_dir):
    """{topic: {sample k: message}} of a bag directory, read by rosbags (metadata.yaml +
    MCAP), the JointStates decoded by its own type store."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(bag_dir) as reader:
        for conn, _t, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            stamp = getattr(msg, 'header', None)
            if conn.msgtype == 'sensor_msgs/msg/JointState' and stamp is not None:
                k = round((stamp.stamp.sec + stamp.stamp.nanosec * 1e-9) / TE)
                out.setdefault(conn.topic, {})[k] = msg
            else:
                out.setdefault(conn.topic, {})[len(out.get(conn.topic, {}))] = msg
    return out


@pytest.fixture(scope='module')
def fault_run(tmp_path_factory):
    """A lock-step run of STEPS samples with a NaN measurement at FAULT, recorded with snapshot
    mode on; returns (recording directory, recorder log)."""
    d = tmp_path_factory.mktemp('snap')
    prefix = f'snap{os.getpid()}'
    with LoopProcesses(d, prefix=prefix) as nodes:
        nodes.start('design_server')
        nodes.start('disturbance')
        nodes.start('controller', 'law:=robustified', f'diagnostics_period:={DIAG_PERIOD}')
        rec = nodes.start('recorder', f'path:={d / "run" / "run.mcap"}',
                          f'snapshot_seconds:={BEFORE}', f'snapshot_after:={AFTER}',
                          'stop_after_run:=false')   # (it answers ~/snapshot after the run)
        assert rec.wait_log('snapshot mode:', 120), rec.log
        plant = nodes.start('plant', f'steps:={STEPS}', f'nan_samples:=[{FAULT}]',
                            'wait_for_nodes:=[recorder]')
        assert plant.wait_log(f'run complete: {STEPS} samples', 120), \
            '\n'.join(f'--- {n}\n{log[-1500:]}' for n, log in nodes.logs().items())
        asked = ask_for_snapshot()
        assert nodes.stop('recorder') == 0, rec.log
    return d / 'run', rec.log, asked


def ask_for_snapshot():
    """Call the recorder's ~/snapshot (std_srvs/Trigger) as a user does; its response."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger
    ctx = rclpy.Context()
    ctx.init(domain_id=int(os.environ['ROS_DOMAIN_ID']))
    try:
        node = rclpy.create_node('snapshot_client', context=ctx)
        cli = node.create_client(Trigger, '/recorder/snapshot')
        assert cli.wait_for_service(timeout_sec=30)
        fut = cli.call_async(Trigger.Request())
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.spin_until_future_complete(fut, timeout_sec=30)
        assert fut.done()
        return fut.result()
    finally:
        ctx.try_shutdown()


def snapshot_files(run_dir):
    """{reason: path} of the snapshots beside a recording (reason from its rgpc metadata)."""
    from rgpc_ros.io.recording import read_messages
    files = glob.glob(str(run_dir / 'snapshots' / '*' / 'snapshot.mcap'))
    return {read_messages(f).metadata['rgpc']['snapshot_reason']: f for f in files}


def test_a_fault_yields_a_snapshot_of_the_window_around_it_with_every_sample(fault_run):
    run_dir, log, _ = fault_run
    files = [f for r, f in snapshot_files(run_dir).items() if r != '~/snapshot service']
    assert len(files) == 1, (files, log[-2000:])           # one fault, one snapshot
    assert f'snapshot written: {files[0]}' in log
    samples = rosbags_samples(os.path.dirname(files[0]))
    meta = foxglove_read(files[0])                            # Foxglove's readers take it too
    trigger = int(meta['metadata']['rgpc']['snapshot_trigger_ns'])
    assert 'rgpc/controller: bad_measurements 0 → 1' in meta['metadata']['rgpc'][
        'snapshot_reason']
    kt = round(trigger / 1e9 / TE)
    # the controller reports the bad sample within one diagnostics period
    assert FAULT <= kt < FAULT + DIAG_PERIOD, kt
    want = set(range(kt - round(BEFORE / TE), kt + round(AFTER / TE) + 1))
    for topic in ('/rgpc/measurement', '/rgpc/command'):
        got = set(samples[topic])
        assert got == want, (topic, sorted(want - got)[:10], sorted(got - want)[:10])
        stamps = {round((s[0] + s[1] * 1e-9) / TE) for s in meta['channels'][topic]['stamps']}
        assert stamps == want, topic
    assert math.isnan(samples['/rgpc/measurement'][FAULT].position[0])
    assert not any(math.isnan(m.position[0]) for k, m in samples['/rgpc/measurement'].items()
                   if k != FAULT)
    assert '/rgpc/design' in samples             # the law's design, latched, is in the file
    assert meta['profile'] == 'ros2'


def test_a_snapshot_asked_for_on_the_service_holds_the_last_seconds(fault_run):
    """Asked for after the run: the last BEFORE s of it, finished when the recorder stops."""
    run_dir, log, asked = fault_run
    assert asked.success, asked.message
    path = snapshot_files(run_dir)['~/snapshot service']
    assert asked.message == path and f'snapshot written: {path}' in log
    samples = rosbags_samples(os.path.dirname(path))
    want = set(range(STEPS - 1 - round(BEFORE / TE), STEPS))
    assert set(samples['/rgpc/measurement']) == set(samples['/rgpc/command']) == want
    foxglove_read(path)


def test_the_whole_run_is_still_recorded_beside_the_snapshot(fault_run):
    run_dir, _, _ = fault_run
    samples = rosbags_samples(str(run_dir))
    assert set(samples['/rgpc/measurement']) == set(range(STEPS))


# -- the rules, without ROS ------------------------------------------------------------------
@pytest.mark.parametrize('reports, want', [
    ([('rgpc/plant', 0, 'ok', {'late_commands': '0'})], [None]),
    ([('rgpc/plant', 1, 'misses', {})], ['rgpc/plant WARN: misses']),
    ([('rgpc/x', 2, 'broken', {})], ['rgpc/x ERROR: broken']),
    ([('rgpc/controller', 0, 'running', {'bad_measurements': '1'})],
     ['rgpc/controller: bad_measurements 0 → 1']),
    ([('c', 0, '', {'bad_measurements': '2'}), ('c', 0, '', {'bad_measurements': '2'}),
      ('c', 0, '', {'bad_measurements': '3'})], ['c: bad_measurements 0 → 2', None,
                                                   'c: bad_measurements 2 → 3']),
    ([('c', 0, '', {'frames_dropped': '9', 'bad_measurements': 'n/a'})], [None]),
    ([('a', 0, '', {'late_commands': '1'}), ('b', 0, '', {'late_commands': '1'})],
     ['a: late_commands 0 → 1', 'b: late_commands 0 → 1']),     # counted per status name
])
def test_which_diagnostics_report_is_a_fault(reports, want):
    from rgpc_ros.io.snapshot import FaultWatch
    watch = FaultWatch()
    assert [watch.fault(*r) for r in reports] == want


def _joint_state_cdr(k):
    """A CDR message whose stamp is sample k (what the buffer reads the loop time from)."""
    import struct
    sec, nsec = divmod(k * 10_000_000, 1_000_000_000)
    return b'\x00\x01\x00\x00' + struct.pack('<iI', sec, nsec) + b'\x00' * 8


def test_the_buffer_keeps_its_window_and_a_second_trigger_extends_the_snapshot(tmp_path):
    from rgpc_ros.io.recording import qos_yaml, read_messages
    from rgpc_ros.io.snapshot import RETAIN_MARGIN, SnapshotBuffer
    buf = SnapshotBuffer(0.5, 0.2, str(tmp_path))
    buf.add_topic('/rgpc/measurement', 'sensor_msgs/msg/JointState', qos_yaml())
    for k in range(300):
        buf.take('/rgpc/measurement', _joint_state_cdr(k), k, k)
    assert len(buf._ring) <= (0.5 + RETAIN_MARGIN) / TE + 1       # memory stays bounded
    path = buf.trigger('test', at_ns=299 * 10_000_000)
    for k in range(300, 330):
        buf.take('/rgpc/measurement', _joint_state_cdr(k), k, k)
    assert buf.trigger('again') == path                           # extends: one file
    for k in range(330, 450):
        done = buf.take('/rgpc/measurement', _joint_state_cdr(k), k, k)
        if done:
            break
    assert done == path and buf.written == [path]
    ks = [m[2] for m in read_messages(path).messages]
    assert ks == list(range(249, 329 + 21))                       # 299 − 50 … 329 + 20
