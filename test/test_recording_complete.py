"""Nothing lost: the five nodes as separate processes, 6000 samples in lock-step, ten runs in a
row and one with a design running in parallel on the machine — every sample k = 0 … 5999
exactly once on measurement, command and /clock in every recording, and the recorder reports
no lost message.  The recorder stops cleanly on Ctrl-C (no rosout error)."""

import json
import os
import subprocess
import sys
import time

import pytest
import yaml

from rgpc_ros.io.recording import read_messages

from process_helpers import ROOT, LoopProcesses, NodeProcess, node_env, remaps

STEPS = 6000
TE_NS = 10_000_000
TOPICS = ('/rgpc/measurement', '/rgpc/command', '/clock')
RUNS = int(os.environ.get('RGPC_COMPLETE_RUNS', '6'))
PREFIX = f'complete{os.getpid()}'      # this test's loop names (process_helpers: remaps)


def run_five_nodes(d, steps=STEPS, law='robustified', design_server=None):
    """Start recorder, design server (unless one is given: it is a long-lived service),
    controller, disturbance and plant as processes; wait for the plant's run; Ctrl-C the
    recorder, then the others.  Returns (path, logs, seconds)."""
    path = d / 'run.mcap'
    t0 = time.monotonic()
    with LoopProcesses(d, prefix=PREFIX) as procs:
        procs.start('recorder', f'path:={path}')
        if design_server is None:
            procs.start('design_server')
        procs.start('controller', f'law:={law}')
        procs.start('disturbance')
        procs.start('plant', f'steps:={steps}', 'wait_for_nodes:=[recorder]',
                    'start_timeout:=60.0')
        done = procs['plant'].wait_log(f'run complete: {steps} samples', timeout=150)
        wall = time.monotonic() - t0
        procs.stop('recorder')
        assert done, '\n'.join(f'--- {n}\n{log[-1500:]}' for n, log in procs.logs().items()) + \
            '\n--- recorded: ' + _last_samples(path)
    logs = procs.logs()
    assert procs.codes['recorder'] == 0, logs['recorder'][-2000:]
    return path, logs, wall


def _last_samples(path):
    """What a stalled run recorded: count and last k per loop topic."""
    try:
        res = read_messages(str(path))
    except Exception as exc:  # noqa: BLE001 - a diagnostic only
        return repr(exc)
    out = []
    for topic in TOPICS + ('/rgpc/disturbance', '/rgpc/tick'):
        ks = [round(m[3] / TE_NS) for m in res.messages if m[0] == topic]
        out.append(f'{topic} {len(ks)} (last k {ks[-1] if ks else None})')
    return ', '.join(out)


def samples_by_topic(path):
    res = read_messages(str(path))
    assert res.complete, res.note
    out = {t: [] for t in TOPICS}
    for topic, _schema, _log, pub_ns, _data in res.messages:
        if topic in out:
            out[topic].append(pub_ns)
    return res, out


def check_complete(path, logs, steps=STEPS):
    res, stamps = samples_by_topic(path)
    for topic in TOPICS:
        ks = [round(ns / TE_NS) for ns in stamps[topic]]
        assert ks == list(range(steps)), (
            f'{topic}: {len(ks)} samples, missing {sorted(set(range(steps)) - set(ks))[:20]}, '
            f'duplicated {len(ks) - len(set(ks))}\n--- recorder\n' + logs['recorder'][-3000:]
            + '\n--- plant\n' + logs.get('plant', '')[-1500:])
    bag = yaml.safe_load(res.metadata['rosbag2']['serialized_metadata'])
    custom = bag['rosbag2_bagfile_information']['custom_data']
    assert custom['messages_lost'] == '0', custom
    assert json.loads(custom['messages_lost_by_topic'])['/rgpc/measurement'] == 0
    rec = logs['recorder']
    assert 'messages lost: 0' in rec, rec[-2000:]
    assert 'Failed to publish log message to rosout' not in rec, rec[-2000:]
    assert 'starting: recorder subscribed to' in logs['plant'], logs['plant'][-2000:]


@pytest.fixture(scope='module')
def design_server(tmp_path_factory):
    """One design server for the ten runs, as a user keeps it running."""
    p = NodeProcess('design_server', tmp_path_factory.mktemp('ds') / 'design_server.log',
                    prefix=PREFIX)
    yield p
    assert p.stop() == 0, p.log[-2000:]
    assert 'Warning' not in p.log, p.log[-2000:]      # e.g. runpy's about the worker


@pytest.mark.timeout(240)
@pytest.mark.parametrize('run', range(RUNS))
def test_lockstep_six_thousand_samples_complete(tmp_path, run, design_server, record_property):
    path, logs, wall = run_five_nodes(tmp_path, design_server=design_server)
    record_property('seconds', wall)
    print(f'run {run}: {STEPS} samples in {wall:.1f} s (process start included)')
    check_complete(path, logs)


@pytest.mark.timeout(300)
def test_lockstep_complete_with_a_design_in_parallel(tmp_path, design_server):
    # a design pipeline running over and over on the same machine while the loop runs
    burner = subprocess.Popen(
        [sys.executable, '-c', 'from rgpc_ros.cli import main\nwhile True: '
         'main(["design", "--json"], out=open("/dev/null", "w"))'],
        env=node_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        path, logs, wall = run_five_nodes(tmp_path, design_server=design_server)
        assert burner.poll() is None, 'the parallel design stopped'
    finally:
        burner.kill()
        burner.wait(timeout=10)
    print(f'loaded run: {STEPS} samples in {wall:.1f} s')
    check_complete(path, logs)


@pytest.mark.timeout(120)
def test_rgpc_loop_ctrl_c_closes_without_rosout_errors(tmp_path):
    """rgpc_loop with its recorder, interrupted mid-run: exit 0, the file finished, no
    "Failed to publish log message to rosout" (the close is logged after the context is
    down)."""
    import signal
    path = tmp_path / 'run.mcap'
    cfg = tmp_path / 'long.yaml'
    cfg.write_text('/**:\n  ros__parameters:\n    scenario:\n      duration: 100000.0\n'
                   f'recorder:\n  ros__parameters:\n    path: {path}\n')
    log = tmp_path / 'loop.log'
    with open(log, 'w') as fh:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'rgpc_ros.nodes.loop', '--ros-args', '--params-file',
             os.path.join(ROOT, 'config', 'paper.yaml'), '--params-file', str(cfg),
             *remaps(PREFIX + 'loop')],
            env=dict(node_env(), RGPC_LOOP_RECORD='1'), cwd=ROOT, stdout=fh,
            stderr=subprocess.STDOUT)
        try:
            t_end = time.monotonic() + 60
            while not (path.exists() and path.stat().st_size > 100_000):
                assert proc.poll() is None and time.monotonic() < t_end, log.read_text()
                time.sleep(0.1)
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    out = log.read_text()
    assert code == 0, out[-2000:]
    assert 'Failed to publish log message to rosout' not in out, out[-2000:]
    assert 'closed' in out and 'messages lost: 0' in out, out[-2000:]
    assert read_messages(str(path)).complete
