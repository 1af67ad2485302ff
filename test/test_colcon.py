"""`colcon build` into a temporary workspace installs what `ros2 run rgpc_ros <node>` runs."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from ros_helpers import process_env

pytestmark = pytest.mark.timeout(240)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NODES = ['plant_node', 'disturbance_node', 'design_server', 'controller_node',
         'recorder_node', 'player_node', 'rgpc_loop', 'rgpc']


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    colcon = shutil.which('colcon', path=os.path.dirname(sys.executable))
    assert colcon, 'colcon-common-extensions is part of requirements.txt'
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'rgpc_ros'
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'runs', 'build', 'install', 'log', '__pycache__', '*.egg-info',
        '.pytest_cache', '.hypothesis'))
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep
               + os.environ.get('PATH', ''))
    p = subprocess.run([colcon, 'build', '--base-paths', 'src'], cwd=ws, env=env,
                       capture_output=True, text=True, timeout=200)
    assert p.returncode == 0, p.stdout + p.stderr
    return ws


def test_install_layout(workspace):
    prefix = workspace / 'install' / 'rgpc_ros'
    for name in NODES:
        exe = prefix / 'lib' / 'rgpc_ros' / name
        assert exe.is_file() and os.access(exe, os.X_OK), name
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'rgpc_ros').is_file()
    assert (prefix / 'share' / 'rgpc_ros' / 'package.xml').is_file()
    assert (prefix / 'share' / 'rgpc_ros' / 'config' / 'paper.yaml').is_file()


def test_installed_executable_starts_the_node(workspace):
    prefix = workspace / 'install' / 'rgpc_ros'
    site = next(prefix.glob('lib/python3*/site-packages'))
    env = process_env(PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    exe = prefix / 'lib' / 'rgpc_ros' / 'design_server'
    proc = subprocess.Popen([str(exe)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out = ''
        t0 = time.monotonic()
        while 'design 1 served' not in out and time.monotonic() - t0 < 60:
            line = proc.stdout.readline()
            if not line:
                break
            out += line
        assert 'design 1 served' in out, out
        proc.send_signal(signal.SIGTERM)           # what `ros2 run` forwards on Ctrl-C
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    # the rgpc CLI from the install finds the installed config through the ament index
    rg = subprocess.run([str(prefix / 'lib' / 'rgpc_ros' / 'rgpc'), 'analyze', '--law',
                         'primary', '--json'], env=env, capture_output=True, text=True,
                        timeout=60)
    assert rg.returncode == 0, rg.stderr
