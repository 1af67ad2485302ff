"""A stand-in ros2_control rig, written from the documented conventions only (not from this
package): a hardware loop at ``--rate`` Hz simulating a continuous plant under ZOH (scipy),
one sample of the plant per cycle of the loop (a loop delayed by load delays its plant too,
and its stamps are the cycle's: ROS time at start + cycle · 1/rate),
``joint_state_broadcaster``-style ``/joint_states`` (sensor_msgs/JointState, every joint, the
controlled one not first, stamps in ROS time, default reliable QoS) and a
``forward_command_controller``-style ``~/commands`` subscription (std_msgs/Float64MultiArray
ordered as its ``joints``; the last command is held).

Prints one line per event, for the test to read:
``state <monotonic> <y published> <y true>``, ``cmd <monotonic> <u> <data…>``.
``--noise σ``: a sensor's white noise on the published position, N(0, σ²) (``--seed``).
Faults on request, in ticks counted from the first command received: ``--drop-joint A:B``
(ticks without the controlled joint), ``--nan A:B`` (NaN position), ``--silent A:B`` (no
state published).

    python rig_node.py --ns NS --rate 100 --num 9000 --den 1 30 700 1000
"""

import argparse
import math
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from scipy.signal import cont2discrete, tf2ss
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

JOINTS = ['base_joint', 'boom_cylinder', 'gripper']       # the controlled joint is second
COMMAND_JOINTS = ['gripper', 'boom_cylinder']             # the effort controller's joints


def span(text):
    a, b = (int(x) for x in text.split(':'))
    return range(a, b)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--ns', required=True)
    ap.add_argument('--rate', type=float, default=100.0)
    ap.add_argument('--num', type=float, nargs='+', default=[9000.0])
    ap.add_argument('--den', type=float, nargs='+', default=[1.0, 30.0, 700.0, 1000.0])
    ap.add_argument('--drop-joint', type=span, default=range(0))
    ap.add_argument('--nan', type=span, default=range(0))
    ap.add_argument('--silent', type=span, default=range(0))
    ap.add_argument('--noise', type=float, default=0.0)
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    dt = 1.0 / args.rate
    a, b, c, d, _ = cont2discrete(tf2ss(args.num, args.den), dt, method='zoh')
    x = np.zeros((a.shape[0], 1))
    rclpy.init()
    node = rclpy.create_node('rig', namespace=args.ns)
    pub = node.create_publisher(JointState, 'joint_states', 10)
    u = [0.0]                      # the effort held on boom_cylinder
    first = []                     # the tick of the first command

    def on_command(msg):
        if not first:
            first.append(tick[0])
        if len(msg.data) == len(COMMAND_JOINTS):
            u[0] = float(msg.data[COMMAND_JOINTS.index('boom_cylinder')])
        print('cmd', time.monotonic(), u[0], *msg.data, flush=True)

    tick = [0]
    node.create_subscription(Float64MultiArray, 'effort_controller/commands', on_command, 10)

    def on_tick():
        nonlocal x
        k = tick[0] - first[0] if first else -1
        tick[0] += 1
        y = float((c @ x)[0, 0] + d[0, 0] * u[0])
        x = a @ x + b * u[0]
        y_meas = y + float(rng.normal(0.0, args.noise)) if args.noise > 0 else y
        if k in args.silent:
            return
        msg = JointState()
        ns = t_start + int(round((tick[0] - 1) * dt * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.name = [n for n in JOINTS if not (k in args.drop_joint and n == 'boom_cylinder')]
        pos = {'base_joint': 0.3, 'boom_cylinder': math.nan if k in args.nan else y_meas,
               'gripper': -0.1}
        msg.position = [pos[n] for n in msg.name]
        msg.velocity = [0.0] * len(msg.name)
        msg.effort = [u[0] if n == 'boom_cylinder' else 0.0 for n in msg.name]
        pub.publish(msg)
        print('state', time.monotonic(), y_meas, y, flush=True)

    t_start = node.get_clock().now().nanoseconds
    node.create_timer(dt, on_tick)
    print('rig ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
