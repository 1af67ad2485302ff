"""Shared bench helpers: local-only discovery, a fresh context per measurement, medians."""

import os
import statistics
import sys

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(200 + os.getpid() % 30))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

_next = [int(os.environ['ROS_DOMAIN_ID'])]


def context():
    import rclpy
    ctx = rclpy.Context()
    _next[0] = (_next[0] + 1) % 230
    ctx.init(domain_id=_next[0])
    return ctx


def executor(kind, ctx):
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=ctx)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=ctx)


def median(xs):
    return statistics.median(xs)
