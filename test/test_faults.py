"""Reliability: bad input and faults at run time, each provoked, with nothing lost."""

import math

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

from rgpc_ros.core.config import validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.errors import DesignError
from rgpc_ros.io.recording import McapRecorder, RecordingError
from rgpc_ros.core.simulate import Scenario, simulate, table1_metrics
from rgpc_ros.nodes.controller import ControllerNode
from rgpc_ros.nodes.design_server import DesignServer
from rgpc_ros.nodes.disturbance import DisturbanceNode
from rgpc_ros.nodes.plant import PlantNode

from process_helpers import PAPER_FLAT
from ros_helpers import executor_for, new_context, overrides, wait_for

pytestmark = pytest.mark.timeout(120)

class Rig:
    """Nodes in one context and one executor; nodes can be added and removed mid-run."""

    def __init__(self):
        self.ctx = new_context()
        self.nodes = []
        self.ex = executor_for(self.ctx, [])

    def add(self, cls, flat=None, **extra):
        n = cls(context=self.ctx, parameter_overrides=overrides(flat or PAPER_FLAT, **extra))
        self.nodes.append(n)
        self.ex.add_node(n)
        return n

    def remove(self, node):
        """Stall a node: it stops being spun (a hung or killed process); destroyed at close."""
        self.ex.remove_node(node)

    def spin(self, cond, timeout=30):
        return wait_for(self.ex, cond, timeout, step=0.01)

    def parameter_client(self, target, name='client'):
        """A parameter client of node ``target`` on a client node of its own, services
        ready."""
        client = Node(name, context=self.ctx)
        self.ex.add_node(client)
        self.nodes.append(client)
        pc = AsyncParameterClient(client, target)
        assert self.spin(pc.services_are_ready, 10)
        return pc

    def close(self):
        for n in list(self.nodes):
            n.destroy_node()
        self.ex.shutdown()
        self.ctx.try_shutdown()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


# -- bad designs are caught, not served ----------------------------------------------------------

def test_gpc_that_does_not_stabilize_is_refused():
    with pytest.raises(DesignError, match='primary GPC: the law does not stabilize'):
        design_all(validate({'gpc.n2': 1, 'gpc.lambda': 0.0}))


def test_design_server_refuses_bad_values_with_reasons(rig):
    ds = rig.add(DesignServer)
    pc = rig.parameter_client('design_server')
    cases = [('gpc.nu', 9, 'gpc.nu = 9: need 1 ≤ nu ≤ n2 = 6'),
             ('plant.te', -1.0, 'plant.te'),
             ('hinf.w1.den', [0.01, 0.02, 0.0], 'hinf.w1: pole at s = '),
             ('plant.num', [1.0, 2.0, 3.0, 4.0, 5.0], 'improper'),
             ('gpc.lambda', float('nan'), 'gpc.lambda')]
    for name, value, fragment in cases:
        fut = pc.set_parameters([Parameter(name, value=value)])
        assert rig.spin(fut.done, 20)
        res = fut.result().results[0]
        assert not res.successful and fragment in res.reason, (name, res.reason)
    assert ds.version == 1 and ds.get_parameter('gpc.nu').value == 1


# -- faults at run time ----------------------------------------------------------------------------

def test_nan_measurement_held_counted_and_recovered(rig):
    rig.add(DesignServer)
    rig.add(DisturbanceNode)
    ctrl = rig.add(ControllerNode, law='robustified')
    plant = rig.add(PlantNode, nan_samples=[100, 101, 250])
    assert rig.spin(lambda: plant.done, 60)
    u = np.array(plant.log)[:, 3]
    assert ctrl.counts['bad_measurements'] == 3
    assert u[100] == u[99] and u[101] == u[99] and u[250] == u[249]
    assert np.all(np.isfinite(u)) and len(u) == 501
    assert abs(u[102] - u[99]) < 0.5          # resumes without a kick


def test_controller_waits_for_design_server_then_runs_exactly(rig):
    rig.add(DisturbanceNode)
    ctrl = rig.add(ControllerNode, law='hinf', retry_max=0.2)
    plant = rig.add(PlantNode)
    rig.spin(lambda: False, 1.5)
    # no law yet: the controller has not joined the measurement, the plant has not started
    assert ctrl.law is None and plant.k == 0 and plant.state == 'starting'
    rig.add(DesignServer)
    assert rig.spin(lambda: plant.done, 60)
    p = validate(PAPER_FLAT)
    d = design_all(p)
    sig = simulate(d.laws['hinf'], d.plant, d.te, scenario_from(p))
    assert np.max(np.abs(np.array(plant.log)[:, 3] - sig.u)) <= 1e-9


def test_law_not_served_at_start_then_switched_to_a_served_one_runs_the_loop(rig):
    # youla.integral_time 0.2 s misses the robust bounds: robustified_integral is refused
    flat = dict(PAPER_FLAT, **{'youla.integral_time': 0.2})
    rig.add(DesignServer, flat)
    rig.add(DisturbanceNode, flat)
    ctrl = rig.add(ControllerNode, flat, law='robustified_integral')
    plant = rig.add(PlantNode, flat)
    assert rig.spin(lambda: ctrl.specs, 30) and 'robustified_integral' not in ctrl.specs
    rig.spin(lambda: False, 1.0)
    assert plant.k == 0 and plant.state == 'starting'      # no law answers: the plant waits
    result = ctrl.set_parameters([Parameter('law', value='primary')])[0]
    assert result.successful, result.reason
    assert rig.spin(lambda: plant.done, 60)
    assert len(plant.log) == 501 and ctrl.law_name == 'primary'


def test_controller_restarted_mid_run_reseeds_without_a_kick(rig):
    rig.add(DesignServer)
    rig.add(DisturbanceNode)
    ctrl = rig.add(ControllerNode, law='robustified_integral')
    plant = rig.add(PlantNode, command_timeout=0.3)
    assert rig.spin(lambda: plant.k >= 230, 30)
    rig.remove(ctrl)
    k_dead = plant.k
    assert rig.spin(lambda: plant.stats['missed_commands'] >= 1, 10)
    # the stalled controller is still in the graph: its replacement takes over explicitly
    # (doc/faults.md: one commander per actuator)
    ctrl2 = rig.add(ControllerNode, law='robustified_integral', take_over=True)
    assert rig.spin(lambda: plant.done, 60)
    u = np.array(plant.log)[:, 3]
    assert ctrl2.counts['samples'] > 200
    du = np.abs(np.diff(u[k_dead - 5:k_dead + 20]))
    # the restarted law starts from the held command: no jump beyond the loop's own motion
    assert du.max() < 0.2, du
    assert plant.stats['missed_commands'] <= 3


def test_real_time_plant_holds_last_command_when_controller_goes(rig):
    rig.add(DesignServer)
    rig.add(DisturbanceNode)
    ctrl = rig.add(ControllerNode, law='robustified')
    plant = rig.add(PlantNode, mode='real_time', steps=-1, timeout_action='hold')
    assert rig.spin(lambda: plant.k >= 60, 20)
    rig.remove(ctrl)
    late0 = plant.stats['late_commands']
    assert rig.spin(lambda: plant.stats['late_commands'] >= late0 + 3, 10)   # in-flight drained
    u_last, late1 = plant.u, plant.stats['late_commands']
    assert rig.spin(lambda: plant.stats['late_commands'] >= late1 + 30, 10)
    assert plant.u == u_last                                  # held, and every miss counted
    assert all(math.isfinite(r[3]) for r in plant.log)


def test_real_time_plant_holds_the_mean_command_after_command_timeout(rig):
    # the default timeout_action (hold_mean): after command_timeout (5 periods) the actuator
    # holds the mean of the commands applied over the last second, not one noisy sample
    rig.add(DesignServer)
    rig.add(DisturbanceNode)
    ctrl = rig.add(ControllerNode, law='primary', mode='real_time')
    plant = rig.add(PlantNode, mode='real_time', steps=-1)
    assert rig.spin(lambda: plant.k >= 400, 30)
    rig.remove(ctrl)
    applied = list(plant._applied)
    assert rig.spin(lambda: plant.stats['command_timeouts'] == 1, 10)
    mean = math.fsum(applied) / len(applied)
    assert abs(plant.u - mean) <= 0.05 * max(abs(u) for u in applied), (plant.u, mean)
    assert plant.u != applied[-1]


def test_plant_silent_safe_output_then_resume(rig):
    rig.add(DesignServer)
    rig.add(DisturbanceNode)
    ctrl = rig.add(ControllerNode, law='primary', measurement_timeout=0.3, safe_output=0.25)
    got = []
    listener = Node('listener', context=rig.ctx)
    listener.create_subscription(JointState, '/rgpc/command', lambda m: got.append(m.effort[0]),
                                 100)
    rig.ex.add_node(listener)
    rig.nodes.append(listener)
    plant = rig.add(PlantNode, mode='real_time', steps=-1)
    assert rig.spin(lambda: plant.k >= 50, 20)
    rig.remove(plant)
    assert rig.spin(lambda: ctrl.plant_silent, 5)
    n0 = len(got)
    assert rig.spin(lambda: len(got) >= n0 + 2, 5)
    assert got[-1] == 0.25 and ctrl.counts['plant_silent'] == 1
    plant2 = rig.add(PlantNode, mode='real_time', steps=-1)
    s0 = ctrl.counts['samples']
    assert rig.spin(lambda: ctrl.counts['samples'] > s0 + 20, 20)
    assert not ctrl.plant_silent
    del plant2


def test_recorder_disk_full_says_so_and_loop_goes_on(loop):
    rec = McapRecorder('/dev/full')
    rec.add_topic('/x', 'std_msgs/msg/String', '')
    with pytest.raises(RecordingError, match='No space left'):
        for i in range(10000):
            rec.write('/x', b'\x00\x01\x00\x00' + b'\x00' * 64, i, i)
        rec.flush()
    run = loop(dict(PAPER_FLAT, **{'scenario.duration': 1.0}), recorder={'path': '/dev/full'})
    assert run.spin(timeout=60)
    rec = run['recorder']
    assert wait_for(run.executor, lambda: rec.failed is not None, 5)
    assert 'No space left' in rec.failed


# -- actuator limits ------------------------------------------------------------------------------

def test_saturation_recovers_without_windup_overshoot():
    d = design_all(validate({'model.extra_delay': 1}))
    sc = Scenario(duration=4.0, noise_variance=0.0, disturbance_amplitude=0.0)
    lim = {'u_min': -0.6, 'u_max': 0.6}
    law = d.laws['primary']

    def run(anti):
        rt = law.runtime(anti_windup=anti, **lim)
        from rgpc_ros.core.plant import ZOHSimulator
        from rgpc_ros.core.simulate import seed_at_rest
        sim = ZOHSimulator(d.plant, d.te)
        seed_at_rest(rt, sc, d.te, law.lead)
        ys, us = [], []
        n = sc.n_samples(d.te)
        w = sc.reference_preview(np.arange(n), d.te, law.lead)
        for k in range(n):
            y = sim.output()
            u = rt.step(y, w[k])
            sim.advance(u)
            ys.append(y)
            us.append(u)
        return np.array(ys), np.array(us)
    y_aw, u_aw = run(True)
    y_nv, u_nv = run(False)
    assert np.max(np.abs(u_aw)) <= 0.6 + 1e-12 and np.max(np.abs(u_nv)) <= 0.6 + 1e-12
    over_aw, over_nv = y_aw.max() - 1, y_nv.max() - 1
    assert over_nv > 0.2 and over_aw < 0.5 * over_nv, (over_aw, over_nv)
    assert abs(y_aw[-1] - 1) < 1e-3
    # the simulate() path honours the same limits
    m = table1_metrics(simulate(law, d.plant, d.te, sc, lim), sc)
    assert m['max_u2'] <= 0.36 + 1e-9


def test_rate_limit_respected():
    d = design_all(validate({'model.extra_delay': 1}))
    sc = Scenario(duration=2.0, noise_variance=0.0)
    sig = simulate(d.laws['primary'], d.plant, d.te, sc, {'du_max': 0.05, 'u_min': -math.inf,
                                                          'u_max': math.inf})
    assert np.max(np.abs(np.diff(sig.u))) <= 0.05 + 1e-12
    assert abs(sig.u[0]) <= 0.05 + 1e-12


# a design that serves three laws: with τ = 0.2 s the stable-Q law misses |W3·Sc| < 1
# (README, the integral-time table; Te = 1 ms, used here before, now serves all four)
FAST = dict(PAPER_FLAT, **{'youla.integral_time': 0.2})


def test_partial_design_serves_the_rest_and_refuses_the_missing_law(rig):
    d = design_all(validate(FAST))
    assert 'robustified_integral' in d.failures and set(d.laws) == {'primary', 'robustified',
                                                                     'hinf'}
    ds = rig.add(DesignServer, FAST)
    ctrl = rig.add(ControllerNode, FAST, law='primary')
    assert rig.spin(lambda: ctrl.version == 1, 20)
    pc = rig.parameter_client('controller', 'client2')
    fut = pc.set_parameters([Parameter('law', value='robustified_integral')])
    assert rig.spin(fut.done, 10)
    res = fut.result().results[0]
    assert not res.successful and 'not available' in res.reason
    assert ctrl.law_name == 'primary' and ds.version == 1


def test_unknown_starting_law_refused_with_the_choices(rig):
    with pytest.raises(ValueError, match="law = 'pid': allowed values are primary"):
        rig.add(ControllerNode, law='pid')
