"""wait_matched: a writer's first sample waits for the readers it must reach, not for readers
that can never match it (a foreign transient-local subscriber of a volatile loop topic)."""

import time

import pytest
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from rgpc_ros.interface import COMMAND, MEASUREMENT
from rgpc_ros.nodes.graph import wait_matched
from rgpc_ros.nodes.qos import LOOP_QOS

from ros_helpers import executor_for, new_context, wait_for

pytestmark = pytest.mark.timeout(60)


def _endpoints(ctx, foreign_qos):
    ctrl, plant, foreign = (Node(n, context=ctx) for n in ('ctrl', 'plantx', 'foreign'))
    pub = ctrl.create_publisher(JointState, COMMAND, LOOP_QOS)
    plant.create_publisher(JointState, MEASUREMENT, LOOP_QOS)
    plant.create_subscription(JointState, COMMAND, lambda m: None, LOOP_QOS)
    foreign.create_subscription(JointState, COMMAND, lambda m: None, foreign_qos)
    ex = executor_for(ctx, [ctrl, plant, foreign])
    assert wait_for(ex, lambda: len(ctrl.get_subscriptions_info_by_topic(COMMAND)) == 2 and
                    ctrl.get_publishers_info_by_topic(MEASUREMENT), 10)
    return ctrl, pub, (plant, foreign)       # the caller keeps the peers alive


@pytest.mark.parametrize('durability, matches', [(DurabilityPolicy.TRANSIENT_LOCAL, False),
                                                 (DurabilityPolicy.VOLATILE, True)])
def test_first_sample_waits_only_for_readers_that_can_match(durability, matches):
    ctx = new_context()
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=durability)
        ctrl, pub, _peers = _endpoints(ctx, qos)
        t0 = time.monotonic()
        ok = wait_matched(ctrl, pub, COMMAND, peers_of=MEASUREMENT, timeout=5.0)
        took = time.monotonic() - t0
        assert ok and took < 2.0, (ok, took)
        assert pub.get_subscription_count() == (2 if matches else 1)
    finally:
        ctx.try_shutdown()
