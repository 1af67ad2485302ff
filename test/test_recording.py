"""Runs recorded to MCAP: round trip, an independent reader (rosbags), replay metrics equal
the live run's, truncated and garbage files."""

import os

import numpy as np
import pytest

from rgpc_ros.cli import main as rgpc
from rgpc_ros.io.recording import RecordingError, read_messages
from rgpc_ros.io.replay import load_run
from rgpc_ros.core.simulate import Signals, table1_metrics

from process_helpers import PAPER_FLAT
from ros_helpers import executor_for, new_context, record

pytestmark = pytest.mark.timeout(120)

@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp('run')
    path = d / 'robustified.mcap'
    log, counts = record(path, dict(PAPER_FLAT, **{'scenario.duration': 5.0}))
    return path, log, counts


def test_round_trip_every_sample_in_order(recorded):
    path, log, counts = recorded
    res = read_messages(str(path))
    assert res.complete
    meas = [m for m in res.messages if m[0] == '/rgpc/measurement']
    cmd = [m for m in res.messages if m[0] == '/rgpc/command']
    assert len(meas) == len(cmd) == len(log) == 501
    stamps = [m[3] for m in meas]
    assert stamps == sorted(stamps) and stamps[1] - stamps[0] == 10_000_000
    assert {m[1] for m in meas} == {'sensor_msgs/msg/JointState'}
    assert res.channels['/rgpc/measurement'][1]['offered_qos_profiles'].startswith('- history: 2')
    assert 'MSG: std_msgs/Header\n' in res.schemas['sensor_msgs/msg/JointState']
    assert 'rosbag2' in res.metadata and 'serialized_metadata' in res.metadata['rosbag2']
    # /clock at every sample (clock_every default 1): the loop's time at every k
    assert counts['/clock'] == len(log)


def test_independent_reader_rosbags(recorded):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    path, log, _ = recorded
    ts = get_typestore(Stores.ROS2_JAZZY)
    n = {}
    with Reader(path.parent) as reader:
        for conn, _t, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            n[conn.topic] = n.get(conn.topic, 0) + 1
            if conn.topic == '/rgpc/disturbance':      # a window: a (d, η) pair per sample
                n['disturbance samples'] = n.get('disturbance samples', 0) + len(msg.name) // 2
            if conn.topic == '/rgpc/command':
                last = msg
    assert n['/rgpc/measurement'] == n['/rgpc/command'] == len(log)
    assert n['disturbance samples'] >= len(log)
    assert last.effort[0] == pytest.approx(log[-1, 3], abs=0)


def test_replay_gives_the_live_metrics(recorded):
    path, log, _ = recorded
    run = load_run(str(path))
    live = Signals(t=log[:, 0] * 0.01, w=run.signals.w, y=log[:, 2], ym=log[:, 1], u=log[:, 3],
                   d=run.signals.d, eta=run.signals.eta)
    assert run.metrics() == table1_metrics(live, run.scenario)
    np.testing.assert_array_equal(run.signals.u, log[:, 3])
    assert run.law == 'robustified'


def test_rgpc_replay_cli(recorded, tmp_path, capsys):
    path, _, _ = recorded
    assert rgpc(['replay', str(path), '--json', '--report', str(tmp_path),
                 '--against', str(path)], out=__import__('io').StringIO()) == 0
    assert (tmp_path / 'fig5_outputs.png').is_file()


def test_truncated_file_recovered_with_a_note(recorded, tmp_path):
    path, log, _ = recorded
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    res = read_messages(str(cut))
    assert not res.complete and 'recovered' in res.note
    n = sum(1 for m in res.messages if m[0] == '/rgpc/command')
    assert 0 < n < len(log)
    run = load_run(str(cut))
    assert len(run.signals.t) > 0 and 'truncated' in run.note


@pytest.mark.parametrize('content, match', [
    (b'', 'not an MCAP file'), (b'garbage' * 100, 'not an MCAP file'),
    (b'\x89MCAP0\r\n' + b'\x00' * 3, 'no readable MCAP records')])
def test_garbage_file_clear_error(tmp_path, content, match, capsys):
    p = tmp_path / 'bad.mcap'
    p.write_bytes(content)
    with pytest.raises(RecordingError, match=match):
        read_messages(str(p))
    assert rgpc(['replay', str(p)]) == 2
    err = capsys.readouterr().err
    assert match in err and 'Traceback' not in err and len(err.strip().splitlines()) == 1


def test_unwritable_path_fails_at_once(tmp_path):
    from rgpc_ros.io.recording import McapRecorder
    ro = tmp_path / 'ro'
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        if os.access(ro, os.W_OK):          # root ignores permissions: use a file as a dir
            blocker = tmp_path / 'file'
            blocker.write_text('x')
            target = blocker / 'run.mcap'
        else:
            target = ro / 'run.mcap'
        with pytest.raises(RecordingError, match='cannot write recording'):
            McapRecorder(str(target))
    finally:
        os.chmod(ro, 0o700)


@pytest.mark.parametrize('mode, rate', [('lock_step', 1.0), ('timed', 4.0)])
def test_player_republishes_the_recording(recorded, mode, rate):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from rgpc_ros.nodes.player import PlayerNode
    from ros_helpers import wait_for
    from rclpy.parameter import Parameter
    path, log, _ = recorded
    ctx = new_context()
    sub_node = Node('listener', context=ctx)
    got = []
    sub_node.create_subscription(JointState, '/rgpc/command',
                                 lambda m: got.append(m.effort[0]), 2000)
    sub_node.create_subscription(JointState, '/rgpc/measurement', lambda m: None, 2000)
    player = PlayerNode(context=ctx, parameter_overrides=[
        Parameter('path', value=str(path)), Parameter('mode', value=mode),
        Parameter('rate', value=rate), Parameter('wait_for_subscribers', value=1)])
    ex = executor_for(ctx, [sub_node, player])
    try:
        assert wait_for(ex, lambda: player.done and len(got) >= len(log), 30)
    finally:
        player.destroy_node()
        sub_node.destroy_node()
        ex.shutdown()
        ctx.try_shutdown()
    assert got == list(log[:, 3])
