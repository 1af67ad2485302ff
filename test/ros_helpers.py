"""Helpers for tests that spin real rclpy nodes in-process (no launch_testing, no mocks)."""

import itertools
import os
import time

import rclpy
from rclpy.experimental import EventsExecutor

from rgpc_ros.nodes.params import overrides_from_flat

_domains = itertools.count(int(os.environ.get('ROS_DOMAIN_ID', '100')) % 200 + 1)


def new_context():
    """A fresh rclpy context on a domain of its own (discovery range is LOCALHOST)."""
    assert os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
    ctx = rclpy.Context()
    ctx.init(domain_id=next(_domains) % 230)
    return ctx


def wait_for(executor, condition, timeout, step=0.05):
    """Spin ``executor`` until ``condition()`` or ``timeout`` seconds (steady clock)."""
    t0 = time.monotonic()
    while not condition():
        if time.monotonic() - t0 > timeout:
            return False
        executor.spin_once(timeout_sec=step)
    return True


def executor_for(ctx, nodes):
    ex = EventsExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    return ex


def overrides(flat, **extra):
    d = dict(flat)
    d.update(extra)
    return overrides_from_flat(d)
