"""The recorder as its own process: SIGTERM closes the file cleanly; after SIGKILL the
complete chunks are recovered and the reader says so; Ctrl-C while it leaves by itself after
the run does not fail its exit."""

import os
import signal
import subprocess
import sys
import time

import pytest

from rgpc_ros.io.recording import read_messages

from process_helpers import LoopProcesses
from ros_helpers import process_env

pytestmark = pytest.mark.timeout(120)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def started():
    """Processes a test started; any still running at its end is killed (a failed assertion
    would otherwise leave a 100 000 s loop running after the test)."""
    procs = []
    yield procs
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def _log(tmp_path, name):
    return (tmp_path / f'{name}.log').read_text()[-3000:]


def _start(tmp_path, name, started):
    env = process_env()
    path = tmp_path / name / 'run.mcap'
    cfg = os.path.join(ROOT, 'config', 'paper.yaml')
    # a long lock-step loop with its recorder, in one process
    code = ('import sys; from rgpc_ros.nodes.loop import main; '
            'main(sys.argv)')
    # the log is a file: the design server's forkserver outlives a killed loop and would
    # hold a pipe open
    log = open(tmp_path / f'{name}.log', 'w')
    node_cfg = tmp_path / f'{name}.yaml'
    node_cfg.write_text('/**:\n  ros__parameters:\n    scenario:\n      duration: 100000.0\n'
                        f'recorder:\n  ros__parameters:\n    path: {path}\n'
                        '    flush_period: 0.1\n')
    proc = subprocess.Popen(
        [sys.executable, '-c', code, '--ros-args', '--params-file', cfg,
         '--params-file', str(node_cfg)],
        env=dict(env, RGPC_LOOP_RECORD='1'), stdout=log, stderr=subprocess.STDOUT)
    started.append(proc)
    t0 = time.monotonic()
    while not (path.exists() and path.stat().st_size > 200_000):
        assert proc.poll() is None, _log(tmp_path, name)
        if time.monotonic() - t0 > 60:
            size = path.stat().st_size if path.exists() else None
            pytest.fail(f'recording did not grow (size {size}): {_log(tmp_path, name)}')
        time.sleep(0.1)
    return proc, path


def test_sigterm_closes_cleanly(tmp_path, started):
    proc, path = _start(tmp_path, 'term', started)
    proc.send_signal(signal.SIGTERM)
    code = proc.wait(timeout=20)
    assert code == 0, _log(tmp_path, 'term')
    res = read_messages(str(path))
    assert res.complete and not res.note
    assert (path.parent / 'metadata.yaml').is_file()
    n = sum(1 for m in res.messages if m[0] == '/rgpc/command')
    assert n > 500


def test_sigkill_recovers_complete_chunks(tmp_path, started):
    proc, path = _start(tmp_path, 'kill', started)
    time.sleep(0.5)
    proc.kill()
    proc.wait(timeout=10)
    res = read_messages(str(path))
    assert not res.complete and 'recovered' in res.note
    n = sum(1 for m in res.messages if m[0] == '/rgpc/command')
    assert n > 500


def test_ctrl_c_while_the_recorder_leaves_after_the_run(tmp_path):
    """The recorder as its own process leaves by itself once the plant reports its run
    complete (``stop_after_run``); a user's or a script's Ctrl-C that comes just then — here
    one every 5 ms from the moment the recorder says the run is complete until it has exited,
    so that some land in its drain, its close, its teardown and Python's finalization — must
    not turn a whole file into a failed exit (it gave a KeyboardInterrupt traceback, exit 1,
    or was killed by the signal, exit −2, after closing its file whole)."""
    path = tmp_path / 'run.mcap'
    with LoopProcesses(tmp_path, prefix=f'leave{os.getpid()}') as procs:
        rec = procs.start('recorder', f'path:={path}')
        procs.start('design_server')
        procs.start('controller')
        procs.start('disturbance')
        procs.start('plant', 'steps:=300', 'wait_for_nodes:=[recorder]', 'start_timeout:=60.0')
        assert rec.wait_log('the plant reports its run complete', 90), rec.log[-3000:]
        signals = 0
        t_end = time.monotonic() + 30
        while rec.proc.poll() is None and time.monotonic() < t_end:
            rec.interrupt()
            signals += 1
            time.sleep(0.005)
        code = rec.finish(5)
    log = rec.log
    print(f'{signals} SIGINTs while the recorder left; exit {code}')
    assert signals >= 2, log[-3000:]          # the storm reached the recorder's way out
    assert code == 0, log[-3000:]
    assert 'Traceback' not in log, log[-3000:]
    assert 'closed' in log, log[-3000:]
    assert read_messages(str(path)).complete
