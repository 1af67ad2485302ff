"""Nodes that misbehave (issue 26), each node a process of its own as a user starts them
(config/paper.yaml): a plant that finishes, a second controller started into a running loop,
forged design announcements (a plant killed mid-run and started again: test_recovery).
doc/faults.md is the table of these cases and what each node does."""

import json
import time

import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from rgpc_ros.io.recording import read_messages, stamp_ns_of_cdr
from rgpc_ros.interface import COMMAND, MEASUREMENT, sample_of, sample_of_ns

from process_helpers import LoopProcesses
from realtime_checks import plant_counts
from ros_helpers import process_env
from test_hostile import Observer

pytestmark = pytest.mark.timeout(600)

#: wall seconds a loop may take to start (process start-up, the design: 41 s seen under load)
START = 300

TE = 0.01


class Watcher(Observer):
    """test_hostile's foreign peer, watching only: true y by sample, every command's sender
    identity by sample, each node's last diagnostics (level and message too).

    Its measurement reader is reliable keep-all, as the recorder's: the tests compare every
    sample with the offline run, and a lock-step plant then waits for it instead of it losing
    samples (at ≈ 2000 samples/s its Python executor fell 186 of 13 014 behind a depth of
    1000)."""

    measurement_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                 reliability=ReliabilityPolicy.RELIABLE)

    def _on_cmd(self, m):
        k = sample_of(m.header.stamp, TE)
        self.commands.setdefault(k, []).append(m.header.frame_id)

    def _on_diag(self, m):
        for st in m.status:
            self.diag[st.name] = {'level': st.level, 'message': st.message,
                                  **{kv.key: kv.value for kv in st.values}}


@pytest.fixture
def watcher_env():
    env = process_env()
    watcher = Watcher(int(env['ROS_DOMAIN_ID']))
    yield watcher, env
    watcher.close()


def _meta(path):
    return read_messages(str(path))


def _count(res, topic):
    return sum(1 for m in res.messages if m[0] == topic)


def test_finished_plant_exits_and_the_recorder_closes_its_file_whole(tmp_path):
    """Issue 26 item 5: after "run complete" the plant process exits 0 and the recorder
    process closes its MCAP whole and exits 0 (on main both stayed up, the file truncated)."""
    path = tmp_path / 'rec' / 'run.mcap'
    with LoopProcesses(tmp_path, env=process_env()) as procs:
        procs.start('design_server')
        procs.start('disturbance')
        procs.start('controller', 'law:=primary')
        rec = procs.start('recorder', f'path:={path}')
        plant = procs.start('plant', 'steps:=300', 'wait_for_nodes:=[recorder]')
        assert plant.wait_log('commands from /controller', START), plant.log[-3000:]
        assert plant.wait_exit(60) == 0, plant.log[-3000:]
        assert 'run complete: 300 samples' in plant.log
        assert rec.wait_exit(30) == 0, rec.log[-3000:]
        assert procs['controller'].proc.poll() is None      # still serving a next run
    res = _meta(path)
    assert res.complete, res.note
    assert _count(res, MEASUREMENT) == 300 and _count(res, COMMAND) == 300


def _offline_y(duration, law='primary'):
    """True y of ``rgpc simulate`` of config/paper.yaml run for ``duration`` s (reference)."""
    from rgpc_ros.core.config import load_yaml, validate
    from rgpc_ros.core.design import design_all, scenario_from
    from rgpc_ros.core.simulate import simulate
    from rgpc_ros.paths import config_path
    p = validate(dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': duration}))
    d = design_all(p)
    return simulate(d.laws[law], d.plant, d.te, scenario_from(p)).y


def _deviation(watcher, y_offline):
    """max |y − y_offline| over the samples the watcher saw, and how many it saw."""
    import numpy as np
    ks = sorted(k for k in watcher.y if k < len(y_offline))
    return float(np.max(np.abs(np.array([watcher.y[k] for k in ks]) - y_offline[ks]))), len(ks)


def _primary_loop(procs, *plant_params):
    """Design server, disturbance node, a controller running the primary law, the plant."""
    procs.start('design_server')
    procs.start('disturbance')
    procs.start('controller', 'law:=primary')
    return procs.start('plant', *plant_params)


def _settled(watcher, procs):
    """Wait for the loop to pass t = 6 s (noise on from 2.5 s) with no node ended."""
    assert watcher.wait(lambda: watcher.k > 600, START), watcher.k
    assert not procs.ended(), procs.ended()


def _diag(watcher, node, key, default='0'):
    return watcher.diag.get(f'rgpc/{node}', {}).get(key, default)


def test_second_controller_is_refused_and_named(tmp_path, watcher_env):
    """Issue 26 item 1, in lock-step (deterministic whatever the machine's load): a second
    controller started into the running loop (``-r __node:=controller2 -p law:=hinf``) does
    not command — it names the one there and waits; a third one started with take_over:=true
    commands, and the plant refuses it and names it (refused.command.second_commander,
    WARN).  The run's true y equals the offline simulation of the primary law alone, sample
    for sample (on main the plant took whichever command came first: the laws raced)."""
    watcher, env = watcher_env
    duration = 600.0
    with LoopProcesses(tmp_path, [f'scenario.duration:={duration}'], env=env) as procs:
        plant = _primary_loop(procs, 'steps:=-1')
        assert watcher.wait(lambda: watcher.k > 300, START), watcher.k
        second = procs.start('controller', 'law:=hinf', node_name='controller2')
        assert second.wait_log('not commanding while it is there', START), second.log[-2000:]
        assert 'another commander on /rgpc/command: /controller' in second.log
        third = procs.start('controller', 'law:=hinf', 'take_over:=true',
                             node_name='controller3')
        assert third.wait_log('take_over is true: commanding', START), third.log[-2000:]
        assert watcher.wait(lambda: int(_diag(watcher, 'plant',
                                              'refused.command.second_commander')) >= 20, 60), \
            (watcher.k, watcher.diag.get('rgpc/plant'))
        assert '/controller3' in _diag(watcher, 'plant', 'second_commanders', '')
        # its first command did not wait for the other controller to subscribe to the commands
        # (it never does: it waited 10 s, its reader full, and the lock-step plant died)
        assert 'without every subscriber' not in third.log, third.log[-2000:]
        k_refused = watcher.k
        assert watcher.wait(lambda: watcher.k > k_refused + 300, 60), 'the loop stopped'
        assert 'second commander /controller3' in plant.log

        def third_seen():
            commands = dict(watcher.commands)  # (the watcher's thread adds to it meanwhile)
            return [k for k, fs in commands.items()
                    if any(f.startswith('/controller3#') for f in fs)]
        # the watcher publishes commands itself (test_hostile's tool), so controller3's first
        # command does not wait for its subscription: it may see controller3 only later
        assert watcher.wait(lambda: bool(third_seen()), 60), 'controller3 never seen'
        k_third = min(third_seen())
        assert procs['controller'].proc.poll() is None
    y_offline = _offline_y(duration)
    dev, seen = _deviation(watcher, y_offline)
    assert seen > 0.99 * (max(watcher.y) + 1), seen
    senders = {f.split('#')[0] for fs in watcher.commands.values() for f in fs}
    assert '/controller2' not in senders, senders           # it never commanded
    assert dev <= 1e-9, dev
    print(f'\nthird controller commanded from sample {k_third} of {len(y_offline)}, refused; '
          f'max |y − y_offline| {dev:.2g}')


NESTED_SMALL = '[' * 10_000 + ']' * 10_000         # 20 KB: under the size limit, too deep
NESTED_BIG = '[' * 100_000 + ']' * 100_000         # 200 KB: killed the controller on main


def test_forged_announcements_neither_steer_nor_kill_the_controller(tmp_path, watcher_env):
    """Issue 26 item 2: nested, malformed, 5 MB, schema-less and forged /rgpc/design
    announcements are refused and counted; the forged design_id (never served) is fetched at
    most twice in the 5 s after it, then ignored; a flood of 1000 forged ids in 5 s makes few
    fetches (on main: one 200 KB nested text killed the controller, a forged id made it fetch
    ~33 times every 5 s for ever, 200 ids 200 fetches).  In lock-step (deterministic whatever
    the machine's load) the loop runs on and its true y equals the offline simulation, sample
    for sample: nothing was steered."""
    from std_msgs.msg import String
    from rgpc_ros.nodes.qos import LATCHED_QOS
    watcher, env = watcher_env
    duration = 600.0
    with LoopProcesses(tmp_path, [f'scenario.duration:={duration}'], env=env) as procs:
        _primary_loop(procs, 'steps:=-1')
        _settled(watcher, procs)
        pub = watcher.node.create_publisher(String, '/rgpc/design', LATCHED_QOS)
        time.sleep(1.0)

        def count(key):
            return int(_diag(watcher, 'controller', key))

        for text, reason in ((NESTED_BIG, 'too_large'), (NESTED_SMALL, 'too_deep'),
                             ('{"design_id": "a", ', 'not_json'), ('x' * 5_000_000, 'too_large'),
                             ('{"design_id": 5}', 'schema')):
            before = count(f'refused.design.{reason}')
            pub.publish(String(data=text))
            assert watcher.wait(lambda: count(f'refused.design.{reason}') > before, 10), \
                (reason, watcher.diag.get('rgpc/controller'))
        fetches = count('design_fetches')
        pub.publish(String(data=json.dumps({'design_id': 'forged@1', 'laws': []})))
        time.sleep(5.0)
        forged_fetches = count('design_fetches') - fetches
        assert 1 <= forged_fetches <= 2, forged_fetches
        assert count('refused.design.not_served') == 1, watcher.diag.get('rgpc/controller')
        fetches = count('design_fetches')
        for i in range(1000):
            pub.publish(String(data=json.dumps({'design_id': f'forged@{i + 2}'})))
            time.sleep(0.005)
        time.sleep(0.5)
        flood_fetches = count('design_fetches') - fetches
        assert flood_fetches <= 8, flood_fetches
        k_end = watcher.k
        assert watcher.wait(lambda: watcher.k > k_end + 100, 20), 'the loop stopped'
        assert procs['controller'].proc.poll() is None, procs['controller'].log[-3000:]
        assert not procs.ended(), procs.ended()
        assert 'refused design' in procs['controller'].log
    y_offline = _offline_y(duration)
    dev, seen = _deviation(watcher, y_offline)
    assert dev <= 1e-9, dev
    print(f'\nfetches: forged id {forged_fetches} in 5 s, 1000 forged ids in 5 s '
          f'{flood_fetches}; {seen} samples, max |y − y_offline| {dev:.2g}')


_FROZEN_READER = '''
import sys, rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('frozen_reader')
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_ALL)
node.create_subscription(JointState, sys.argv[1], lambda m: None, qos)
print('ready', flush=True)
rclpy.spin(node)
'''


def test_a_frozen_reliable_reader_stalls_the_lock_step_plant_never_kills_it(tmp_path):
    """A foreign node with a reliable keep-all subscription on /rgpc/measurement that takes
    nothing (SIGSTOPped: a frozen peer, or one blocked in its callback) fills the plant's
    writer history in lock-step; the middleware then refuses the publish.  On main the plant
    died of that RCLError (seen with a take_over controller blocked 10 s in its first command:
    the loop stopped at sample 16 700).  Now it counts the refusal, retries the sample, and
    once the peer takes again the run completes with every sample in the recording."""
    import signal
    import subprocess
    import sys
    env = process_env()
    path = tmp_path / 'rec' / 'run.mcap'
    steps = 12_000
    reader = subprocess.Popen([sys.executable, '-c', _FROZEN_READER, MEASUREMENT], env=env,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert reader.stdout.readline().strip() == 'ready'
        with LoopProcesses(tmp_path, env=env) as procs:
            procs.start('design_server')
            procs.start('disturbance')
            procs.start('controller', 'law:=primary')
            rec = procs.start('recorder', f'path:={path}')
            plant = procs.start('plant', f'steps:={steps}', 'wait_for_nodes:=[recorder]')
            assert plant.wait_log('commands from /controller', START), plant.log[-3000:]
            reader.send_signal(signal.SIGSTOP)
            stalled = plant.wait_log('could not publish /rgpc/measurement', 120)
            reader.send_signal(signal.SIGCONT)
            assert stalled, plant.log[-3000:]
            assert plant.proc.poll() is None, plant.log[-3000:]
            assert plant.wait_log(f'run complete: {steps} samples', 180), plant.log[-3000:]
            assert plant.wait_exit(30) == 0, plant.log[-3000:]
            assert rec.wait_exit(30) == 0, rec.log[-3000:]
        counts = plant_counts(plant.log)
        assert counts['publish_failures'] >= 1 and counts['missed_commands'] == 0, counts
        res = _meta(path)
        assert res.complete, res.note
        ks = [sample_of_ns(stamp_ns_of_cdr(m[4]), TE) for m in res.messages
              if m[0] == MEASUREMENT]
        assert ks == list(range(steps))
    finally:
        reader.send_signal(signal.SIGCONT)
        reader.kill()
        reader.wait(10)
