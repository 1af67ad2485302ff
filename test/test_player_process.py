"""player_node as its own process, as a user runs it: it plays a recording into a subscriber
that was started before it (it waits for that subscriber to match), every recorded
measurement arrives exactly once, and the player exits by itself with code 0 saying how many
messages it played.  The loop names are remapped under a prefix of this test's own
(process_helpers), away from other loops on the same domain."""

import os
import subprocess
import sys
import time

import pytest

from rgpc_ros.core.config import load_yaml
from rgpc_ros.io.recording import read_messages
from rgpc_ros.paths import config_path

from process_helpers import ROOT, NodeProcess, node_env
from ros_helpers import loop_run

pytestmark = pytest.mark.timeout(180)
PREFIX = f'player{os.getpid()}'

SUBSCRIBER = r'''
import sys
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('user_subscriber')
def on_msg(msg):
    print(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, flush=True)
qos = QoSProfile(
    depth=10, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
print('topic', sys.argv[1], flush=True)
node.create_subscription(JointState, sys.argv[1], on_msg, qos)
print('ready', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp('play') / 'run.mcap'
    flat = dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': 2.0})
    with loop_run(flat, law='primary', recorder={'path': str(path)}) as run:
        run.run(timeout=60)
    return path


# the recording is a lock-step run: in timed mode too the player sends bursts (the recorded
# log times are ~0.3 ms apart), so the subscriber keeps all (a depth-10 one would overflow)
@pytest.mark.parametrize('mode', ['timed', 'lock_step'])
def test_player_process_plays_everything_once_and_exits(recording, tmp_path, mode):
    res = read_messages(str(recording))
    want = [m[3] for m in res.messages if m[0] == '/rgpc/measurement']
    n_played = sum(1 for m in res.messages if m[0] != '/parameter_events')
    assert len(want) == 201
    sub = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, f'/{PREFIX}/rgpc/measurement'],
                           env=node_env(), cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    player = None
    try:
        topic_line = sub.stdout.readline()
        assert topic_line.startswith('topic')
        assert sub.stdout.readline().strip() == 'ready'
        player = NodeProcess('player', tmp_path / 'player.log',
                             [f'path:={recording}', f'mode:={mode}'], param_files=(),
                             prefix=PREFIX)
        code = player.wait_exit(timeout=60)
        assert code == 0, player.log[-3000:]
        assert f'played {n_played} messages' in player.log, player.log[-2000:]
        time.sleep(0.5)
        sub.send_signal(2)
        try:
            out, _ = sub.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            # the user's plain rclpy.spin script, not a node of this package, sometimes hangs
            # in its own shutdown after Ctrl-C (seen twice in full runs, every message already
            # printed): what it received is judged, not how it exits
            sub.kill()
            out, _ = sub.communicate()
    finally:
        if player is not None:
            player.stop()
        if sub.poll() is None:
            sub.kill()
            sub.wait()
    got = [int(line) for line in out.split() if line.isdigit()]
    assert got == want, (f'{len(got)} of {len(want)} received; '
                         f'missing {sorted(set(want) - set(got))[:10]}\n{player.log[-1500:]}')
