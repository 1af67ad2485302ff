"""The recorder as its own process: SIGTERM closes the file cleanly; after SIGKILL the
complete chunks are recovered and the reader says so."""

import os
import signal
import subprocess
import sys
import time

import pytest

from rgpc_ros.core.recording import read_messages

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
