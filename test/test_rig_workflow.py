"""The whole workflow on a ros2_control rig, end to end, as a user runs it: experiment →
record → identify → design → run, every node a separate process, on a rig the package was
not configured for.

The rig (test/rig_node.py, written from the ros2_control conventions only: /joint_states with
the controlled joint second of three, ROS-time stamps; Float64MultiArray commands for the
effort controller's joints [gripper, boom_cylinder]) simulates under ZOH at 100 Hz (scipy)

    G_rig(s) = 9000 / ((s + 2.5)(s² + 21 s + 900)) = 9000 / (s³ + 23.5 s² + 952.5 s + 2250)

— a valve-driven actuator with a slow pole at 2.5 rad/s and a hydraulic mode at 30 rad/s,
ζ = 0.35; DC gain 4 — where config/paper.yaml has 9000 / (s³ + 30 s² + 700 s + 1000) (poles
1.52 rad/s and 25.6 rad/s at ζ = 0.56, DC gain 9).  The rig reports the effort it holds in
its JointState (the command applied over the tick); a command answering the state of tick k
is applied from tick k + 1 (read, publish, then the command that came in), so the loop the
controller closes is z⁻¹·ZOH(G_rig).  The true plants, by python-control from G_rig:
ZOH(G_rig) from the applied effort to the position (what is identified), z⁻¹·ZOH(G_rig) for
the law.

1. excitation_node, ``interface: ros2_control``: the PRBS of config/identify_experiment.yaml
   (amplitude 0.5, band 60 rad/s) on the rig's command topic, open loop;
2. recorder_node, ``interface: ros2_control``: the rig's /joint_states and command topic;
3. ``rgpc identify`` on the MCAP with ``--measurement /joint_states:boom_cylinder
   --command /joint_states:boom_cylinder --te 0.01 --open-loop --auto`` (u: the effort the rig
   reports it applied), the weights and tuning of config/paper.yaml (``--params``).  The
   command topic (``--command /effort_controller/commands:1``) was the first try: on the
   shared 2-core machine 10 % of the commands reached the rig after its next tick (241 of
   2677; the rig's own period up to 120 ms), so the command recorded for a sample is not
   always the one the rig applied, and identify refused the run (``lost samples: 130 of
   2627``: a late command lands on the next sample);
4. ``rgpc design --params identified.yaml --set plant.delay=D --set model.extra_delay=0`` and
   design_server on the same file with the same ``-p``, D = the identified dead time + 1: the
   loop's one tick of transport delay (the command route over topics), which the applied
   effort does not show, is part of the plant's dead time for the design (doc/your-plant.md:
   ``plant.delay``, the computation or transport delay of the real loop), and the GPC is
   designed on that plant (the consistent design of config/default.yaml); without it the
   primary GPC on the paper's two-delay model was refused (pole radius 1.037, with the hint
   ``model.extra_delay = 0``).  W3 is the paper's, which covers the W3
   identify proposes at every frequency (checked): the proposed one (≈ 0.1, the data's model
   error) knows nothing of the loop's timing on a loaded machine, and the law designed on it
   (GM 7.9 dB, PM 32°, u swinging ±2 on a sensor noise of 0.005) did not settle a step on the
   rig (bursts of ±0.4 in y when the loop's delay grew under load);
5. controller_node, ``interface: ros2_control``, law robustified, on the rig; a unit step on
   its ``~/reference``: it settles into 5 % no later than SETTLE_SLACK after what the served
   law does on the true loop plant offline (python-control's z⁻¹·ZOH(G_rig), noise-free, the
   law stepped by RuntimeLaw from the served coefficients: ≈ 1.36 s, 34 % overshoot — the
   primary GPC's tracking response on this rig, which the robustified law keeps), and is on
   the reference 3–4 s after it.
"""

import json
import math
import os
import subprocess
import sys
import time

import control as ct
import numpy as np
import pytest
import rclpy
import yaml
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from law_checks import served_bounds, served_step, true_plant_z
from process_helpers import PAPER, ROOT, LoopProcesses, node_env
from rig_helpers import Operator, Rig, wait
from ros_helpers import executor_for, new_context, overrides, wait_for
from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.laws import spec_names, specs_from_values
from rgpc_ros.nodes.excitation import ExcitationNode
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(400)

TE = 0.01
RIG_NUM, RIG_DEN = [9000.0], [1.0, 23.5, 952.5, 2250.0]
#: the rig's loop delay: a command is applied from the tick after the state it answers
RIG_DELAY = 1
EXPERIMENT = config_path('identify_experiment.yaml')
#: the experiment: 3 s at rest (the recorder finds the command topic), then 20 s of PRBS
EXC_START, EXC_SECONDS = 3.0, 20.0
#: the identified response within this relative error of the true one up to BANDWIDTH
MODEL_TOLERANCE, BANDWIDTH = 0.10, 30.0
LAW = 'robustified'
#: W3 of config/paper.yaml, (1 + s/10)/(3.16 (1 + s/300)): the design's
W3_PAPER = ([0.1, 1.0], [0.010533333333333334, 3.16])
#: the rig's sensor noise on the published position [same unit as y], σ of white noise
NOISE = 0.005
#: the band a settled step stays in (of the unit step)
SETTLE_BAND = 0.05
#: how much later than the served law's noise-free step on the true loop plant (offline,
#: python-control) the rig's step may settle into SETTLE_BAND: the rig's sensor noise and a
#: command now and then a tick late
SETTLE_SLACK = 0.3


def rgpc(*args):
    """The ``rgpc`` command as a user types it; its stdout (exit code 0 asserted)."""
    res = subprocess.run([sys.executable, '-m', 'rgpc_ros.cli', *args], cwd=ROOT,
                         env=node_env(), capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    return res.stdout


def served_specs(op, service):
    """The runtime specs the design service serves now (what a controller fetches)."""
    cli = op.node.create_client(GetParameters, service)
    names = spec_names()
    res = op.call(cli, GetParameters.Request(names=names))
    return specs_from_values(dict(zip(names, [parameter_value_to_python(v)
                                              for v in res.values])))


def response(num_q, den_q, w):
    """A discrete transfer function in ascending q⁻¹ at z = e^{jωTe}."""
    zi = np.exp(-1j * np.outer(w * TE, np.arange(max(len(num_q), len(den_q)))))
    return zi[:, :len(num_q)] @ np.asarray(num_q) / (zi[:, :len(den_q)] @ np.asarray(den_q))


def settling(t, y, w, band):
    """Seconds after the step at t = 0 from which |y − w| stays within ``band``."""
    out = np.flatnonzero(np.abs(y - w) > band)
    if out.size and out[-1] + 1 >= len(t):
        return math.inf
    return float(t[out[-1] + 1]) if out.size else 0.0


def test_experiment_record_identify_design_run_on_a_rig(tmp_path):
    prefix = f'rwf{os.getpid()}x{time.monotonic_ns() % 100000}'
    ns = f'/{prefix}'
    state, command = f'{ns}/joint_states', f'{ns}/effort_controller/commands'
    rig_params = ['interface:=ros2_control', 'joint:=boom_cylinder', f'state_topic:={state}',
                  f'command_topic:={command}', 'command_joints:=[gripper, boom_cylinder]',
                  'command_hold:=[0.25]']
    bag = tmp_path / 'rig.mcap'
    rig = Rig(tmp_path / 'rig.log', ns, '--num', *map(str, RIG_NUM),
              '--den', *map(str, RIG_DEN), '--noise', str(NOISE), '--seed', '3')
    op = None
    try:
        with LoopProcesses(str(tmp_path), prefix=prefix) as procs:
            assert wait(lambda: 'rig ready' in open(rig.path).read(), 30)
            # 1 + 2: the recorder on the rig's topics, then the open-loop experiment
            rec = procs.start('recorder', 'interface:=ros2_control', f'path:={bag}',
                              f'topics:=[{state}, {command}]', 'drain_timeout:=2.0')
            assert rec.wait_log('recording to', 60), rec.log
            exc = procs.start('excitation', *rig_params, f'scenario.excitation.start:={EXC_START}',
                              f'scenario.duration:={EXC_START + EXC_SECONDS}',
                              f'scenario.excitation.length:={EXC_SECONDS}',
                              param_files=(PAPER, EXPERIMENT))
            n_exp = int((EXC_START + EXC_SECONDS) / TE) + 100
            assert wait(lambda: len(rig.commands()) > n_exp, 120), exc.log
            assert procs.stop('recorder') == 0, rec.log
            assert procs.stop('excitation') == 0, exc.log
            assert 'messages lost: 0' in rec.log, rec.log
            cmd = rig.commands()
            assert np.all(cmd[:, 2] == 0.25)           # the gripper at its hold value
            # 3: identify from the MCAP alone, the rig's topics mapped
            ident_yaml = tmp_path / 'identified.yaml'
            doc = json.loads(rgpc('identify', str(bag), '--measurement',
                                  f'{state}:boom_cylinder', '--command', f'{state}:boom_cylinder',
                                  '--te', str(TE), '--open-loop', '--auto', '--params', PAPER,
                                  '--out', str(ident_yaml), '--json'))
            assert not doc['closed_loop'] and not doc['recorded_plant']
            assert doc['samples'] > EXC_SECONDS / TE
            # against the true plant, ZOH(G_rig) by python-control, up to 30 rad/s
            gz = ct.sample_system(ct.tf(RIG_NUM, RIG_DEN), TE, 'zoh')
            w = np.geomspace(0.1, BANDWIDTH, 60)
            g_true = gz(np.exp(1j * w * TE))
            A, B = doc['discrete']['A'], doc['discrete']['B']
            g_id = response(np.r_[0.0, B], A, w)
            model_err = float(np.max(np.abs(g_id / g_true - 1)))
            dc_id = float(np.sum(B) / np.sum(A))
            # 4: the design from the identified model, by the CLI and by the design server
            flat = yaml.safe_load(ident_yaml.read_text())['/**']['ros__parameters']
            w1 = (flat['hinf']['w1']['num'], flat['hinf']['w1']['den'])
            w3_id = (flat['hinf']['w3']['num'], flat['hinf']['w3']['den'])
            w3 = W3_PAPER
            # the loop's tick on top of the identified dead time; the GPC on that plant
            delay = int(flat['plant'].get('delay', 0)) + RIG_DELAY
            w3_set = [f'hinf.w3.num={W3_PAPER[0]}', f'hinf.w3.den={W3_PAPER[1]}',
                      f'plant.delay={delay}', 'model.extra_delay=0']
            nu = np.geomspace(0.01, 2 / TE * np.tan(np.pi / 2 * 0.999), 400)
            assert np.all(np.abs(np.polyval(w3[0], 1j * nu) / np.polyval(w3[1], 1j * nu))
                          >= np.abs(np.polyval(w3_id[0], 1j * nu)
                                    / np.polyval(w3_id[1], 1j * nu)))
            server = procs.start('design_server', *[a.replace('=', ':=', 1) for a in w3_set],
                                 param_files=(str(ident_yaml),))
            sets = [x for a in w3_set for x in ('--set', a)]
            des = json.loads(rgpc('design', '--params', str(ident_yaml), *sets, '--json'))
            assert LAW in des['laws'], des.get('failures')
            assert server.wait_log('served in', 180), server.log
            # 5: the designed law on the rig, the reference on the controller's ~/reference
            ctl = procs.start('controller', *rig_params, f'law:={LAW}',
                              'scenario.reference.amplitude:=0.0',
                              ros_args=['-r', f'__ns:={ns}'], param_files=(str(ident_yaml),))
            op = Operator(f'{ns}/controller')
            assert ctl.wait_log(f'verdict of {LAW}: spec met', 180), ctl.log
            specs = served_specs(op, f'/{prefix}/rgpc/get_law')
            g_loop = true_plant_z(RIG_NUM, RIG_DEN, TE, RIG_DELAY)
            rad, peak, w1sd, w3sc = served_bounds(specs[LAW], w1, w3, g_loop, TE)
            # what the served law does on the true loop plant: the step the rig should show
            t_off, y_off, u_off = served_step(specs[LAW], g_loop, TE, 4.0)
            settle_off = settling(t_off, y_off, 1.0, SETTLE_BAND)
            assert des['laws'][LAW]['verdict']['spec_met']
            t_ctl = time.monotonic()
            assert wait(lambda: np.count_nonzero(rig.commands()[:, 0] > t_ctl) > 100, 30), \
                ctl.log
            op.reference(1.0)
            t_step = time.monotonic()
            time.sleep(4.0)
            st = rig.states()                    # the rig's true output (column 2)
            after = st[st[:, 0] >= t_step]
            y_end = after[after[:, 0] >= t_step + 3.0, 2]
            settle = settling(after[:, 0] - t_step, after[:, 2], 1.0, SETTLE_BAND)
            e_ss = float(np.max(np.abs(y_end - 1.0)))
            e_mean = float(abs(np.mean(y_end) - 1.0))
            print(f'identified order {doc["order"]}, fit {doc["validation"]["fit_pct"]:.1f} %; '
                  f'max |Ĝ/G − 1| up to {BANDWIDTH:g} rad/s {model_err:.4f}, DC gain '
                  f'{dc_id:.4f} (true 4); W3 proposed num {w3_id[0]} den {w3_id[1]}; {LAW} '
                  f'on the true plant: pole radius {rad:.5f}, mixed peak {peak:.4f}, max |W1·Sd| '
                  f'{w1sd:.4f}, max |W3·Sc| {w3sc:.4f}; step: settled within '
                  f'{SETTLE_BAND:.0%} after {settle:.3f} s (offline, noise-free: '
                  f'{settle_off:.3f} s, overshoot {np.max(y_off) - 1:.3f}, max |u| '
                  f'{np.max(np.abs(u_off)):.2f}; rig overshoot {np.max(after[:, 2]) - 1:.3f}), '
                  f'true y 3–4 s after: max |y − w| {e_ss:.2e}, |mean − w| {e_mean:.2e}')
            assert model_err < MODEL_TOLERANCE
            assert rad < 1 and w1sd < 1 and w3sc < 1
            assert y_end.size > 50 and e_ss < 0.02 and e_mean < 0.005
            assert settle <= settle_off + SETTLE_SLACK, (settle, settle_off)
    finally:
        if op is not None:
            op.close()
        rig.stop()


@pytest.mark.timeout(120)
def test_excitation_profile_packs_and_counts_samples_as_the_controller():
    """excitation_node in the ros2_control profile, message by message: one command per
    state, u at boom_cylinder's place in [gripper, boom_cylinder] and the gripper's hold
    value; the samples counted by the state stamps (ROS time, a lost state is a sample
    skipped), the first state being k = 0."""
    flat = load_yaml(PAPER)
    flat.update(load_yaml(EXPERIMENT))
    flat['scenario.excitation.start'] = 0.0
    ns = f'/exc{os.getpid()}'
    text = Parameter.Type.STRING
    ov = overrides(flat) + [
        Parameter('interface', text, 'ros2_control'), Parameter('joint', text, 'boom_cylinder'),
        Parameter('state_topic', text, f'{ns}/joint_states'),
        Parameter('command_topic', text, f'{ns}/effort_controller/commands'),
        Parameter('command_joints', Parameter.Type.STRING_ARRAY, ['gripper', 'boom_cylinder']),
        Parameter('command_hold', Parameter.Type.DOUBLE_ARRAY, [0.25])]
    ctx = new_context()
    try:
        exc = ExcitationNode(context=ctx, parameter_overrides=ov)
        probe = rclpy.create_node('probe', context=ctx)
        got = []
        probe.create_subscription(Float64MultiArray, f'{ns}/effort_controller/commands',
                                  lambda m: got.append(list(m.data)), 10)
        pub = probe.create_publisher(JointState, f'{ns}/joint_states', 10)
        ex = executor_for(ctx, [exc, probe])
        assert wait_for(ex, lambda: pub.get_subscription_count() > 0, 20)
        t0 = 1_750_000_000 * 10**9
        ks = [0, 1, 2, 3, 4, 15, 16, 17]            # the states of 5–14 lost on the way
        for i, k in enumerate(ks):
            msg = JointState(name=['base_joint', 'boom_cylinder', 'gripper'],
                             position=[0.3, 0.01 * k, -0.1])
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0 + k * 10_000_000,
                                                                    10**9)
            pub.publish(msg)
            assert wait_for(ex, lambda: len(got) > i, 10), (k, got)
        p = validate(flat)
        assert p['plant.te'] == TE
        want = [[0.25, float(np.clip(exc.exc.at(k), p['limits.u_min'], p['limits.u_max']))]
                for k in ks]
        assert got == want
        # (counted by messages instead of stamps, the commands would differ)
        assert want != [[0.25, float(exc.exc.at(i))] for i in range(len(ks))]
    finally:
        ctx.try_shutdown()
