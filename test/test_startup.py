"""What every entry point says at start: a ``-p`` override no node declares (with a
did-you-mean), and secure DDS asked of a Fast DDS without security plugins (one line, exit 2).

Processes as a user starts them (``python -m …``), their logs read."""

import os
import subprocess
import sys

import pytest

from process_helpers import PAPER, ROOT, NodeProcess, node_env
from rgpc_ros.domains import security_unavailable
from rgpc_ros.nodes.parameters import command_line_overrides, unknown_override_lines

pytestmark = pytest.mark.timeout(180)

#: every entry point that starts rclpy (setup.py console scripts, and the demo)
ENTRY_POINTS = ('rgpc_ros.nodes.plant', 'rgpc_ros.nodes.controller',
                'rgpc_ros.nodes.disturbance', 'rgpc_ros.nodes.design_server',
                'rgpc_ros.nodes.recorder', 'rgpc_ros.nodes.player', 'rgpc_ros.nodes.loop',
                'rgpc_ros.nodes.excitation', 'rgpc_ros.nodes.live_view', 'rgpc_ros.cli.demo')


@pytest.mark.parametrize('module', ENTRY_POINTS)
def test_secure_dds_without_plugins_is_one_line_and_exit_2(module, tmp_path):
    # the PyPI Fast DDS has no security plugins: rclpy alone would fail with "failed to
    # initialize rcl: error not set" (Enforce) or run unsecured without a word (Permissive)
    env = dict(node_env(), ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce')
    args = [sys.executable, '-m', module] + ([] if module.endswith('demo') else
                                             ['--ros-args', '--params-file', PAPER])
    if module.endswith('demo'):
        args += ['--out', str(tmp_path)]
    r = subprocess.run(args, env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert 'ROS_SECURITY_ENABLE=true' in lines[0] and 'without security plugins' in lines[0]
    assert 'sros2' in lines[0] and '-DSECURITY=ON' in lines[0]
    assert not os.listdir(tmp_path)         # the demo stopped before making its run folder


#: a value each node entry point must refuse: out of a descriptor's range (rclpy refuses it at
#: declare), or outside what the node accepts (its own check)
REFUSED = {'rgpc_ros.nodes.player': ('rate:=-1.0', 'rate'),
           'rgpc_ros.nodes.live_view': ('port:=70000', 'port')}


@pytest.mark.parametrize('module', [m for m in ENTRY_POINTS if m != 'rgpc_ros.cli.demo'])
def test_a_refused_parameter_is_one_line_and_exit_2(module):
    # rclpy's own refusal (InvalidParameterValueException) was a 20-line traceback and exit 1;
    # python -m of four nodes and of rgpc_loop exited 0 whatever main returned; a live view on
    # port 70000 said it listened there and served nothing
    rule, name = REFUSED.get(module, ('plant.te:=-1.0', 'plant.te'))
    r = subprocess.run([sys.executable, '-m', module, '--ros-args', '--params-file', PAPER,
                        '-p', rule], env=node_env(), cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'error:' in lines[0] and name in lines[0], r.stderr[-2000:]


def test_security_is_left_to_rcl_when_not_asked_or_another_middleware():
    assert security_unavailable({}) is None
    assert security_unavailable({'ROS_SECURITY_ENABLE': 'false'}) is None
    assert security_unavailable({'ROS_SECURITY_ENABLE': 'true',
                                 'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}) is None
    assert security_unavailable({'ROS_SECURITY_ENABLE': 'true'}) is not None


@pytest.mark.parametrize('argv, node, names', [
    (['prog', '--ros-args', '-p', 'lwa:=hinf', '--param', 'law:=primary'], '/controller',
     ['lwa', 'law']),
    (['prog', '-p', 'x:=1', '--ros-args', '-r', 'a:=b', '--', '-p', 'y:=2'], '/controller',
     []),                                   # outside --ros-args: the program's own
    (['prog', '--ros-args', '-p', 'controller:joint:=boom', '-p', 'plant:noise:=1'],
     '/controller', ['joint']),             # node-qualified: only for that node
    (['prog', '--ros-args', '-p', 'plant.te:=0.01', '--ros-args', '-p', 'plant.te:=0.02'],
     '/plant', ['plant.te']),
])
def test_command_line_overrides(argv, node, names):
    assert command_line_overrides(argv, node) == names


def test_unknown_override_lines_say_the_closest_name():
    lines = unknown_override_lines(['lwa', 'law', 'qos_overrides./x.depth', 'zzz'],
                                   ['law', 'mode', 'safe_output'])
    assert lines == ["unknown parameter 'lwa' (did you mean 'law'?): the -p override does "
                     "nothing", "unknown parameter 'zzz': the -p override does nothing"]


def test_node_process_warns_once_per_unknown_override(tmp_path):
    """A controller started with a misspelled ``-p`` warns once for it, with the name it
    declares, and not for the overrides it does declare."""
    proc = NodeProcess('controller', tmp_path / 'controller.log',
                       params=['lwa:=hinf', 'law:=primary', 'plant.tee:=0.02',
                               'controller:safe_outptu:=1.0', 'plant:noise:=1'])
    try:
        assert proc.wait_log('waiting for the design service', 30), proc.log
    finally:
        proc.stop()
    log = proc.log
    assert log.count("unknown parameter 'lwa' (did you mean 'law'?)") == 1, log
    assert log.count("unknown parameter 'plant.tee' (did you mean 'plant.te'?)") == 1, log
    assert log.count("unknown parameter 'safe_outptu' (did you mean 'safe_output'?)") == 1
    assert log.count('unknown parameter') == 3, log      # not for law, nor for plant:noise
