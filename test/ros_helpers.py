"""Helpers for tests that spin real rclpy nodes in-process (no launch_testing, no mocks)."""

import os
import time

from rgpc_ros.domains import claim_domain_id
from rgpc_ros.nodes.loop import LoopRun
from rgpc_ros.nodes.parameters import overrides_from_flat
from rgpc_ros.nodes.runtime import claimed_context, make_executor


def new_context():
    """A fresh rclpy context on a domain of its own, given back when the context shuts down
    (discovery range is LOCALHOST)."""
    assert os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
    return claimed_context()


def wait_for(executor, condition, timeout, step=0.05):
    """Spin ``executor`` until ``condition()`` or ``timeout`` seconds (steady clock)."""
    t0 = time.monotonic()
    while not condition():
        if time.monotonic() - t0 > timeout:
            return False
        executor.spin_once(timeout_sec=step)
    return True


def executor_for(ctx, nodes):
    ex = make_executor('events', ctx)
    for n in nodes:
        ex.add_node(n)
    return ex


def overrides(flat, **extra):
    d = dict(flat)
    d.update(extra)
    return overrides_from_flat(d)


def loop_run(flat, **kwargs):
    """A :class:`LoopRun` on a context (and domain) of its own."""
    return LoopRun(flat, context=new_context(), **kwargs)


def record(path, flat, law='robustified', timeout=60.0, **kwargs):
    """One loop run of ``flat`` under ``law`` (None: open loop) recorded into ``path`` (MCAP),
    to its end: its log and the recorder's counts."""
    with loop_run(flat, law=law, recorder={'path': str(path)}, **kwargs) as run:
        run.run(timeout=timeout)
        return run.log, dict(run['recorder'].counts)



def process_env(**extra):
    """Environment for node processes a test starts: local discovery on a domain claimed for
    them (held by this test process until it ends)."""
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                ROS_DOMAIN_ID=str(claim_domain_id()), **extra)
