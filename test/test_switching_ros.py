"""Bumpless switch over ROS: the five nodes as separate processes (as a user starts them, with
config/paper.yaml), primary → hinf under noise through the controller's parameter service,
judged on the recorded signals against the two laws run alone offline (same seed; lock-step
equals the offline simulation, tested elsewhere)."""

import dataclasses
import time

import numpy as np
import pytest
import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Header

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.io.replay import load_run
from rgpc_ros.core.switching import BLEND_SAMPLES, SwitchRun, observer_polynomial, run_alone, \
    switch_ratios
from rgpc_ros.paths import config_path

from process_helpers import LoopProcesses
from ros_helpers import executor_for, process_env, wait_for

pytestmark = pytest.mark.timeout(240)

NODES = ['design_server', 'disturbance', 'controller', 'recorder', 'plant']
DURATION = 30.0
WINDOW = 200


def test_primary_to_hinf_under_noise_over_ros_is_bumpless_and_runs_the_served_law(tmp_path):
    # a domain claimed for this test: the plant, controller … processes and this node join it
    env = process_env()
    ctx = rclpy.Context()
    ctx.init(domain_id=int(env['ROS_DOMAIN_ID']))
    mcap = tmp_path / 'run' / 'run.mcap'
    params = tmp_path / 'run.yaml'
    params.write_text('/**:\n  ros__parameters:\n    scenario:\n'
                      f'      duration: {DURATION}\n'
                      'controller:\n  ros__parameters:\n    law: primary\n'
                      f'recorder:\n  ros__parameters:\n    path: {mcap}\n')
    node = Node('switch_test', context=ctx)
    ticks = []
    node.create_subscription(Header, '/rgpc/tick', lambda m: ticks.append(int(m.frame_id)), 100)
    ex = executor_for(ctx, [node])
    procs = LoopProcesses(tmp_path, param_files=(config_path('paper.yaml'), params), env=env)
    try:
        for name in NODES[:-1]:
            procs.start(name)
        # the plant goes last, once the recorder listens (nothing of the run is missed); the
        # controller subscribes once it sees the plant (one commander per actuator), and the
        # plant waits for that
        assert wait_for(ex, lambda: node.count_subscribers('/rgpc/measurement') >= 1, 60)
        # and it starts only when this node's tick reader is there too (seen: a plant that
        # had not discovered it yet ran all 3001 samples before one tick reached it)
        procs.start('plant', 'wait_for_nodes:=[recorder,switch_test]',
                    'wait_for_topics:=[/rgpc/tick]', 'start_timeout:=60.0')
        assert wait_for(ex, lambda: ticks and ticks[-1] >= 300, 60)    # noise from k = 250
        cli = AsyncParameterClient(node, 'controller')
        assert wait_for(ex, cli.services_are_ready, 10)
        fut = cli.set_parameters([Parameter('law', value='hinf')])
        assert wait_for(ex, fut.done, 20)
        assert fut.result().results[0].successful, fut.result().results[0].reason
        n = int(round(DURATION / 0.01)) + 1
        assert wait_for(ex, lambda: ticks and ticks[-1] >= n - 1 - 50, 120)
        get = node.create_client(GetParameters, '/rgpc/get_law')
        assert wait_for(ex, get.service_is_ready, 10)
        names = ['hinf.S', 'hinf.R', 'hinf.T', 'hinf.lead']
        f2 = get.call_async(GetParameters.Request(names=names))
        assert wait_for(ex, f2.done, 10)
        served = dict(zip(names, (parameter_value_to_python(v) for v in f2.result().values)))
        time.sleep(0.5)
    finally:
        procs.stop_all()
        node.destroy_node()
        ex.shutdown()
        ctx.try_shutdown()
    run = load_run(str(mcap))
    sig = run.signals
    n = len(sig.u)
    assert np.array_equal(np.rint(sig.t / 0.01).astype(int), np.arange(n)), 'samples lost'

    p = validate(load_yaml(config_path('paper.yaml')))
    d = design_all(p)
    sc = dataclasses.replace(scenario_from(p), duration=DURATION)
    alone = run_alone({m: d.laws[m] for m in ('primary', 'hinf')}, d.plant, d.te, sc, n)
    # the switch sample: the command leaves the primary law's own run (the first blended
    # sample has weight 0, so u departs one sample after the switch)
    dev = np.flatnonzero(np.abs(sig.u - alone['primary'].u) > 1e-9)
    assert dev.size, 'the law never changed'
    k_sw = int(dev[0]) - 1
    assert 250 < k_sw < n - WINDOW - 500, k_sw
    sw = SwitchRun(k_sw - 1, sig.y[k_sw - 1:k_sw + WINDOW], sig.u[k_sw - 1:k_sw + WINDOW],
                   sig.w[k_sw - 1:k_sw + WINDOW])
    r = switch_ratios(sw, alone, 'primary', 'hinf', k_sw, WINDOW, transfer=BLEND_SAMPLES)
    print(f'\nROS switch primary → hinf at k = {k_sw}: ratios {r}')
    assert r['output'] <= 2.0 and r['du_switch'] <= 1.0 and r['du_transfer'] <= 1.2, r

    # after the blend, the recorded signals obey the served H∞ recursion exactly
    S, R, T = (np.asarray(served[f'hinf.{c}'], float) for c in 'SRT')
    lead = int(served['hinf.lead'])
    w_lead = sc.reference_preview(np.arange(n), d.te, lead)
    k0 = k_sw + BLEND_SAMPLES + len(observer_polynomial(S))
    assert k0 - k_sw < 300
    res = np.array([S @ sig.u[k - np.arange(len(S))] - T @ w_lead[k - np.arange(len(T))]
                    + R @ sig.ym[k - np.arange(len(R))] for k in range(k0, n)])
    assert np.max(np.abs(res)) <= 1e-9 * max(1.0, np.max(np.abs(sig.u[k0:])))
