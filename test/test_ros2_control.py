"""The controller in the ros2_control profile, as separate processes, around a rig written in
the test from the ros2_control conventions only (test/rig_node.py: /joint_states with the
controlled joint not first, ROS-time stamps, Float64MultiArray commands ordered as the effort
controller's joints), and its lifecycle through the standard services; and plant_node in
the same profile, the whole loop in a rig's conventions.

The rig simulates the paper's plant G(s) = 9000/(s³ + 30 s² + 700 s + 1000) under ZOH at its
own rate (scipy, not this package); the laws come from the design server on
config/paper.yaml (Te = 0.01 s).  Every name is under a namespace of this test's own."""

import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from lifecycle_msgs.msg import State, Transition
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from rgpc_ros.cdr import decode_joint_state
from rgpc_ros.io.recording import read_messages

from process_helpers import PAPER, ROOT, LoopProcesses, NodeProcess, node_env, remaps
from rig_helpers import Operator, Rig, wait, y_after

pytestmark = pytest.mark.timeout(400)
TE = 0.01


@pytest.fixture
def rig_loop(tmp_path):
    """``start(rig_args, **controller_params)`` → (rig, controller process, operator):
    design server, controller (``interface: ros2_control``) and rig under namespace /ns."""
    prefix = f'r2c{os.getpid()}x{time.monotonic_ns() % 100000}'
    ns = f'/{prefix}'
    made = []

    def start(rig_args=(), **params):
        server = NodeProcess('design_server', tmp_path / 'design_server.log', prefix=prefix)
        made.append(server)
        base = {'interface': 'ros2_control', 'joint': 'boom_cylinder', 'law': 'robustified',
                'state_topic': f'{ns}/joint_states',
                'command_topic': f'{ns}/effort_controller/commands',
                'command_joints': '[gripper, boom_cylinder]', 'command_hold': '[0.25]'}
        base.update(params)
        args = [sys.executable, '-m', 'rgpc_ros.nodes.controller', '--ros-args', '-r',
                f'__ns:={ns}'] + remaps(prefix) + ['--params-file', PAPER]
        for k, v in base.items():
            args += ['-p', f'{k}:={v}']
        log = open(tmp_path / 'controller.log', 'w')
        ctl = subprocess.Popen(args, cwd=ROOT, env=node_env(), stdout=log,
                               stderr=subprocess.STDOUT)
        ctl.log_path = tmp_path / 'controller.log'
        made.append(ctl)
        rig = Rig(tmp_path / 'rig.log', ns, *rig_args)
        made.append(rig)
        op = Operator(f'{ns}/controller')
        made.append(op)
        return rig, ctl, op

    yield start
    for m in reversed(made):
        if isinstance(m, Operator):
            m.close()
        elif isinstance(m, Rig):
            m.stop()
        elif isinstance(m, NodeProcess):
            m.stop()
        else:
            if m.poll() is None:
                m.send_signal(2)
            try:
                m.wait(timeout=15)
            except subprocess.TimeoutExpired:
                m.kill()


def ctl_log(ctl):
    return open(ctl.log_path).read()


@pytest.mark.parametrize('trigger', ['measurement', 'timer'])
def test_tracks_a_reference_step_and_deactivate_activate(rig_loop, trigger):
    rig, ctl, op = rig_loop(trigger=trigger)
    assert wait(lambda: 'verdict of robustified: spec met' in ctl_log(ctl), 150), ctl_log(ctl)
    assert 'disk margin α 1.131' in ctl_log(ctl)
    assert wait(lambda: len(rig.commands()) > 100, 30), ctl_log(ctl)
    assert op.state() == 'active'
    # the command: Float64MultiArray [gripper, boom_cylinder], the hold value for the gripper
    cmd = rig.commands()
    assert np.all(cmd[:, 2] == 0.25)
    op.reference(1.0)
    t_step = time.monotonic()
    time.sleep(3.0)
    y = y_after(rig, t_step + 2.0, t_step + 3.0)
    assert y.size > 50 and np.max(np.abs(y - 1.0)) < 0.02, (y.min(), y.max())
    # periods answered: commands per state message over the step's 3 s.  The state is read
    # best effort, keep last 1: under load a late sample is replaced by the newest (the laws
    # advance through the lost ones by the stamps), so not every state is answered
    st, cm = rig.states(), rig.commands()
    n_state = np.count_nonzero((st[:, 0] > t_step) & (st[:, 0] < t_step + 3))
    n_cmd = np.count_nonzero((cm[:, 0] > t_step) & (cm[:, 0] < t_step + 3))
    assert 0.8 < n_cmd / n_state < 1.02, (n_cmd, n_state)
    u_before = cm[-1, 1]
    # the ordinary sample-to-sample change of u and error of y just before (timer mode:
    # the rig's and the controller's clocks beat; a tick before the rig's state of the same
    # instant takes that state when it comes — test_rig_io: before, it took the previous one
    # again, and after the activate u swung by 0.36–0.77 per sample, in 2 of 6 runs at load)
    du_ordinary = np.max(np.abs(np.diff(cm[-100:, 1])))
    e_ordinary = np.max(np.abs(y_after(rig, cm[-1, 0] - 1.0, cm[-1, 0]) - 1.0))
    ok, t_req, t_done = op.transition(Transition.TRANSITION_DEACTIVATE)
    assert ok and op.state() == 'inactive'
    time.sleep(1.0)
    cm = rig.commands()
    late = cm[cm[:, 0] > t_done + TE, 0]
    assert late.size == 0, late - t_done          # stopped within one period
    after_req = cm[cm[:, 0] > t_req, 0]
    print(f'{trigger}: answered {n_cmd}/{n_state}, max |y − w| 2–3 s after the step '
          f'{np.max(np.abs(y - 1)):.2e}, deactivate: service answered in '
          f'{(t_done - t_req) * 1e3:.1f} ms, {after_req.size} command(s) after the request'
          + (f', the last {(after_req[-1] - t_req) * 1e3:.1f} ms after it' if after_req.size
             else ''))
    ok, t_act, _ = op.transition(Transition.TRANSITION_ACTIVATE)
    assert ok and op.state() == 'active'
    assert wait(lambda: np.count_nonzero(rig.commands()[:, 0] > t_act) > 50, 10)
    cm = rig.commands()
    after = cm[cm[:, 0] > t_act, 1]
    # bumpless: the first commands change no more than u did sample to sample before
    bound = max(0.01, 1.5 * du_ordinary)
    assert abs(after[0] - u_before) < bound, (after[0], u_before, bound)
    assert np.max(np.abs(np.diff(after[:50]))) < bound
    # and no bump in y: it moves no further from w than the inactive second left it (the rig
    # held the last command meanwhile: from a u still settling y drifted, 0.12 in 1 s once)
    y = y_after(rig, t_act, t_act + 0.5)
    assert np.max(np.abs(y - 1.0)) < abs(y[0] - 1.0) + max(0.02, 1.5 * e_ordinary), \
        (y[0], y.min(), y.max(), after[:60].tolist(), ctl_log(ctl)[-3000:])


def test_activate_after_the_rig_moved_resumes_from_its_present(rig_loop):
    """Deactivated with the safe output 0.0 sent: the rig falls from y = 1 towards 0 for 1 s
    (to ≈ 0.2); the activate then starts from the held 0.0 and from the rig's present — the
    laws followed it while inactive.  Measured on this rig: laws that saw nothing while
    inactive (the node before) swung u by up to 0.68 per sample over the 50 samples after the
    activate, down to −0.64 while y had to rise, and y overshot to 1.34; having followed:
    0.125 per sample, down to −0.26, y to 1.20."""
    rig, ctl, op = rig_loop(deactivate_safe_output='true', safe_output=0.0)
    assert wait(lambda: 'verdict of robustified: spec met' in ctl_log(ctl), 150), ctl_log(ctl)
    assert wait(lambda: len(rig.commands()) > 300, 30), ctl_log(ctl)
    assert np.max(np.abs(y_after(rig, time.monotonic() - 0.5, time.monotonic()) - 1)) < 0.02
    assert op.transition(Transition.TRANSITION_DEACTIVATE)[0]
    time.sleep(1.0)
    assert rig.commands()[-1, 1] == 0.0                   # the safe output, held
    y_act = rig.states()[-1, 1]
    assert y_act < 0.5                                    # the rig moved
    ok, t_act, _ = op.transition(Transition.TRANSITION_ACTIVATE)
    assert ok
    assert wait(lambda: np.count_nonzero(rig.commands()[:, 0] > t_act) > 150, 10)
    cm = rig.commands()
    t_after, after = cm[cm[:, 0] > t_act, 0], cm[cm[:, 0] > t_act, 1]
    y = y_after(rig, t_act, t_act + 2.0)
    # the resume is judged up to the first stall of the loaded machine (a command more than
    # 2.5 periods after the last: seen, 40 ms — the samples lost then swing u by themselves)
    stalls = np.flatnonzero(np.diff(t_after) > 2.5 * TE)
    n = min(50, int(stalls[0]) + 1 if stalls.size else 50)
    assert n >= 10, t_after[:12] - t_act
    du = float(np.max(np.abs(np.diff(np.r_[0.0, after[:n]]))))
    print(f'activate at y = {y_act:.3f}: first command {after[0]:.4f}, max |Δu| over {n} '
          f'samples {du:.3f}, u from {after[:150].min():.3f} to {after[:150].max():.3f}, '
          f'y up to {y.max():.3f}')
    assert abs(after[0]) < 0.02                           # from the held command
    assert du < 0.3 and after[:n].min() > -0.45
    assert y.max() < 1.27


def test_te_mismatch_is_warned(rig_loop):
    rig, ctl, op = rig_loop(['--rate', '50'])          # the rig runs at 20 ms, Te = 10 ms
    assert wait(lambda: 'sampling period' in ctl_log(ctl), 180), ctl_log(ctl)
    line = [ln for ln in ctl_log(ctl).splitlines() if 'sampling period' in ln][0]
    m = re.search(r'sampling period ([0-9.]+) ms differs from plant.te = 10 ms by', line)
    assert '[WARN]' in line and m and float(m.group(1)) > 16, line      # the rig's 20 ms


def test_missing_joint_nan_and_silence(rig_loop):
    rig, ctl, op = rig_loop(['--drop-joint', '300:305', '--nan', '400:403',
                             '--silent', '500:600'], measurement_timeout=0.3,
                            safe_output=-0.5)
    nan = 'refused measurement: state boom_cylinder.position = nan'
    # the scripted silence (ticks 500–600) comes after the NaN: the rig back after that one
    # (a rig stalled by load may be silent once more, earlier)
    assert wait(lambda: 'rig back: resuming' in ctl_log(ctl).partition(nan)[2], 200), \
        ctl_log(ctl)
    log = ctl_log(ctl)
    assert "refused measurement: joint 'boom_cylinder' not in the state message" in log
    assert 'no measurement for 0.3 s: plant silent, commanding safe output -0.5' in \
        log.partition(nan)[2]
    cm = rig.commands()
    assert np.count_nonzero(cm[:, 1] == -0.5) >= 5         # the safe output while silent
    assert np.all(np.isfinite(cm[:, 1]))


def test_lifecycle_through_the_standard_services(rig_loop):
    rig, ctl, op = rig_loop(autostart='false')
    assert op.state() == 'unconfigured'
    assert op.transitions() == ['configure', 'shutdown']
    time.sleep(2.0)
    assert len(rig.commands()) == 0 and 'loaded design' not in ctl_log(ctl)
    assert op.transition(Transition.TRANSITION_CONFIGURE)[0] and op.state() == 'inactive'
    assert wait(lambda: 'verdict of robustified' in ctl_log(ctl), 150), ctl_log(ctl)
    time.sleep(1.0)
    assert len(rig.commands()) == 0                        # configured: not commanding
    assert 'activate' in op.transitions()
    assert op.transition(Transition.TRANSITION_ACTIVATE)[0] and op.state() == 'active'
    assert wait(lambda: len(rig.commands()) > 20, 20)
    assert op.transition(Transition.TRANSITION_DEACTIVATE)[0]
    assert op.transition(Transition.TRANSITION_CLEANUP)[0] and op.state() == 'unconfigured'
    assert op.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)[0]
    assert op.state() == 'finalized'
    assert State.PRIMARY_STATE_FINALIZED == 4


def test_plant_node_in_the_rig_conventions_closes_the_loop(tmp_path):
    """plant_node with ``interface: ros2_control`` — the whole demo in a rig's conventions:
    it publishes its joint on a JointState topic stamped in ROS time and takes the
    Float64MultiArray commands of an effort controller of two joints; the controller in the
    same profile closes the paper's scenario around it (real time, 5 s), and the recorder in
    that profile has every state and command.  Judged from the recording: the state's layout
    and stamps (ROS time, exactly Te apart), the command's (u at the joint's place, the other
    joint's hold value), and y on the scenario's reference before the load step and after it
    is rejected."""
    prefix = f'r2cplant{os.getpid()}'
    state, command = f'/{prefix}/joint_states', f'/{prefix}/effort_controller/commands'
    profile = ['interface:=ros2_control', 'joint:=boom_cylinder', f'state_topic:={state}',
               f'command_topic:={command}', 'command_joints:=[gripper, boom_cylinder]']
    path = tmp_path / 'rig.mcap'
    with LoopProcesses(tmp_path, prefix=prefix) as procs:
        procs.start('recorder', 'interface:=ros2_control', f'path:={path}',
                    f'topics:=[{state}, {command}, /rgpc/diagnostics]')
        procs.start('design_server')
        procs.start('controller', *profile, 'command_hold:=[0.25]')
        procs.start('disturbance')
        plant = procs.start('plant', *profile, 'wait_for_nodes:=[recorder]',
                            'start_timeout:=120.0')
        done = plant.wait_log('run complete:', timeout=180)
        procs['recorder'].wait_exit(30)
        logs = procs.logs()
        assert done, '\n'.join(f'--- {n}\n{log[-2000:]}' for n, log in logs.items())
    res = read_messages(str(path))
    assert res.complete, res.note
    states = [decode_joint_state(m[4]) for m in res.messages if m[0] == state]
    cmds = [deserialize_message(bytes(m[4]), Float64MultiArray)
            for m in res.messages if m[0] == command]
    n = int(re.search(r'run complete: (\d+) samples', logs['plant']).group(1))
    assert n == 501 and len(states) == n, (n, len(states))
    assert all(list(s.name) == ['boom_cylinder'] for s in states)
    ns = np.array([s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec
                   for s in states])
    assert abs(ns[0] / 1e9 - time.time()) < 600, ns[0]           # ROS time, not k·Te from 0
    assert np.all(np.diff(ns) == 10_000_000)
    data = np.array([list(c.data) for c in cmds])
    assert data.shape[1] == 2 and np.all(data[:, 0] == 0.25)
    y = np.array([s.position[0] for s in states])
    held = np.array([s.effort[0] for s in states])
    late = int(re.search(r'late_commands (\d+)', logs['plant']).group(1))
    before, after = np.max(np.abs(y[80:150] - 1)), np.max(np.abs(y[220:250] - 1))
    print(f'plant_node ros2_control: {n} samples, {len(cmds)} commands, late {late}; '
          f'max |y − w| 0.8–1.5 s {before:.4f}, 2.2–2.5 s {after:.4f}')
    assert set(np.round(held[1:], 12)) <= set(np.round(data[:, 1], 12)) | {0.0}
    assert before < 0.05 and after < 0.05, (before, after)
    assert late <= 0.05 * n, logs['plant'][-1500:]


def test_plant_node_in_the_rig_conventions_refuses_lock_step():
    """A rig does not wait for its commands: lock-step in that profile is refused with the
    reason, exit 2, before any topic exists."""
    out = subprocess.run([sys.executable, '-m', 'rgpc_ros.nodes.plant', '--ros-args',
                          '--params-file', PAPER, '-p', 'interface:=ros2_control', '-p',
                          'mode:=lock_step'], cwd=ROOT, env=node_env(), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2, out.stderr[-2000:]
    assert 'a rig does not wait for its commands' in out.stderr, out.stderr[-2000:]
