"""A user re-designing a running loop from another process: every ``--every`` s a parameter
write to /design_server alternating gpc.lambda between two values (``ros2 param set`` does the
same); on SIGINT/SIGTERM prints ``writes=<successful writes> announced=<designs announced on
/rgpc/design>`` and exits.  Started by bench_redesign.py on the loop's domain."""

import argparse
import signal
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import String

from rgpc_ros.interface import DESIGN
from rgpc_ros.nodes.qos import LATCHED_QOS
from rgpc_ros.nodes.runtime import make_executor


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--domain', type=int, required=True)
    ap.add_argument('--every', type=float, default=2.0)
    ap.add_argument('--values', type=float, nargs=2, default=[0.05, 0.04])
    args = ap.parse_args()
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    ctx = rclpy.Context()
    ctx.init(domain_id=args.domain)
    node = Node('redesign_client', context=ctx)
    pc = AsyncParameterClient(node, 'design_server')
    announced = []
    node.create_subscription(String, DESIGN, lambda m: announced.append(m.data), LATCHED_QOS)
    ex = make_executor('single_threaded', ctx)
    ex.add_node(node)
    writes, i, pending = 0, 0, None
    next_t = time.monotonic() + args.every
    while not stop:
        ex.spin_once(timeout_sec=0.05)
        if pending is not None and pending.done():
            writes += bool(pending.result().results[0].successful)
            pending = None
        if pending is None and time.monotonic() >= next_t and pc.services_are_ready():
            pending = pc.set_parameters([Parameter('gpc.lambda',
                                                   value=args.values[i % 2])])
            i += 1
            next_t = time.monotonic() + args.every
    print(f'writes={writes} announced={max(0, len(announced) - 1)}', flush=True)
    node.destroy_node()
    ex.shutdown()
    ctx.try_shutdown()
    sys.exit(0)


if __name__ == '__main__':
    main()
