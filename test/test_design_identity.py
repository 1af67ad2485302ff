"""Design identity and the design server's writes: a restarted server with a changed design
is picked up by a running controller whatever the version counter says; a write that changes
no design field designs nothing; a slow design does not block the server; an unexpected
error in a design is a refused write with its reason, not a dead node."""

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rcl_interfaces.srv import GetParameters

from rgpc_ros.interface import GET_LAW
from rgpc_ros.nodes import design_server as design_server_module
from rgpc_ros.nodes.controller import ControllerNode
from rgpc_ros.nodes.design_server import DesignServer

from process_helpers import PAPER_FLAT
from ros_helpers import executor_for, new_context, overrides, process_env, wait_for

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CFG = os.path.join(ROOT, 'config', 'paper.yaml')
def _server_process(env, lam, logdir):
    log = open(logdir / f'design_server_{lam}.log', 'w')
    return subprocess.Popen([sys.executable, '-m', 'rgpc_ros.nodes.design_server', '--ros-args',
                             '--params-file', CFG, '-p', f'gpc.lambda:={lam}'],
                            env=env, stdout=log, stderr=subprocess.STDOUT)


@pytest.mark.timeout(120)
def test_restarted_server_with_a_changed_design_is_picked_up(tmp_path):
    env = process_env()
    ctx = rclpy.Context()
    ctx.init(domain_id=int(env['ROS_DOMAIN_ID']))
    ctrl = ControllerNode(context=ctx, parameter_overrides=overrides(PAPER_FLAT, law='primary',
                                                                     retry_max=0.2))
    ex = executor_for(ctx, [ctrl])
    first = _server_process(env, 0.05, tmp_path)
    second = None
    try:
        assert wait_for(ex, lambda: ctrl.version == 1, 60)
        id_a, r_a = ctrl.design_id, list(ctrl.specs['primary']['R'])
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
        second = _server_process(env, 0.1, tmp_path)
        # the new server counts from 1 again: only the identity tells the designs apart
        assert wait_for(ex, lambda: ctrl.design_id not in ('', id_a), 60), ctrl.design_id
        assert ctrl.version == 1
        assert list(ctrl.specs['primary']['R']) != r_a
        assert ctrl.counts['reloads'] == 1 and ctrl.law_name == 'primary'
        print(f'\nR0 before {r_a[0]:.4f} ({id_a}), after {ctrl.specs["primary"]["R"][0]:.4f} '
              f'({ctrl.design_id})')
    finally:
        for p in (first, second):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                p.wait(timeout=15)
        ctrl.destroy_node()
        ex.shutdown()
        ctx.try_shutdown()


@pytest.fixture
def server():
    ctx = new_context()
    ds = DesignServer(context=ctx, parameter_overrides=overrides(PAPER_FLAT))
    client = Node('client', context=ctx)
    ex = executor_for(ctx, [ds, client])
    pc = AsyncParameterClient(client, 'design_server')
    assert wait_for(ex, pc.services_are_ready, 10)

    def set_(**values):
        fut = pc.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        t0 = time.monotonic()
        assert wait_for(ex, fut.done, 30)
        return fut.result().results[0], time.monotonic() - t0
    yield ds, ex, client, set_
    for n in (client, ds):
        n.destroy_node()
    ex.shutdown()
    ctx.try_shutdown()


@pytest.mark.timeout(120)
def test_a_write_that_changes_nothing_designs_nothing(server):
    ds, ex, _, set_ = server
    runs, version, design_id = ds.designs_run, ds.version, ds.design_id
    for values in ({'use_sim_time': True}, {'gpc.n2': 6}, {'gpc.lambda': 0.04}):
        res, _ = set_(**values)
        assert res.successful, res.reason
        assert (ds.designs_run, ds.version, ds.design_id) == (runs, version, design_id), values
    res, _ = set_(**{'gpc.lambda': 0.1})
    assert res.successful, res.reason
    assert wait_for(ex, lambda: ds.version == version + 1, 30)
    assert ds.designs_run == runs + 1 and ds.design_id != design_id


@pytest.mark.timeout(180)
def test_a_slow_design_does_not_block_the_server(server):
    ds, ex, client, set_ = server
    version, lead = ds.version, ds.values['primary.lead']
    waited = []                 # the server's own time answering the write (README: ≤ 0.3 s)
    start = ds._start

    def timed_start(flat):
        t0 = time.monotonic()
        try:
            return start(flat)
        finally:
            waited.append(time.monotonic() - t0)
    ds._start = timed_start
    # N2 = 60: a design of seconds on 2 cores (≫ the 0.3 s the write waits: robustified_integral
    # is tried on every route and refused), not minutes
    res, took = set_(**{'gpc.n2': 60})
    assert res.successful, res.reason
    # the write waits ANSWER_WAIT = 0.3 s for the design (+ 0.1 s for a thread woken on a
    # loaded machine); the parameter client's round trip around it, < 2 s
    assert len(waited) == 1 and waited[0] <= design_server_module.ANSWER_WAIT + 0.1, waited
    assert took < 2.0, took
    assert ds.version == version                         # not served yet
    cli = client.create_client(GetParameters, GET_LAW)
    assert wait_for(ex, cli.service_is_ready, 5)
    t0 = time.monotonic()
    fut = cli.call_async(GetParameters.Request(names=['version', 'primary.lead']))
    assert wait_for(ex, fut.done, 2)
    answered_in = time.monotonic() - t0
    got = [v.integer_value for v in fut.result().values]
    print(f'\nset answered in {took:.3f} s (server {waited[0]:.3f} s), get_law during the '
          f'design in {answered_in:.3f} s')
    assert ds._job is not None and ds.version == version     # still designing, and meanwhile
    assert got == [version, lead]                            # the current laws are served
    assert wait_for(ex, lambda: ds.version == version + 1, 120)
    assert ds.values['primary.lead'] == 60


@pytest.mark.timeout(60)
def test_an_unexpected_error_in_a_design_is_a_refusal(server, monkeypatch):
    ds, ex, _, set_ = server
    version, served = ds.version, dict(ds.values)

    def broken(p):
        raise ZeroDivisionError('float division by zero')
    # the patch exists in this process only: this test designs on a worker thread
    monkeypatch.setattr(ds, '_worker', design_server_module._make_worker('thread'))
    monkeypatch.setattr(design_server_module, 'design_all', broken)
    res, _ = set_(**{'gpc.lambda': 0.2})
    assert not res.successful
    assert res.reason == 'unexpected ZeroDivisionError in the design: float division by zero'
    assert ds.version == version and ds.values == served
    assert ds.get_parameter('gpc.lambda').value == 0.04
    monkeypatch.undo()
    res, _ = set_(**{'gpc.lambda': 0.2})                 # the node is alive and designs again
    assert res.successful and wait_for(ex, lambda: ds.version == version + 1, 30)
