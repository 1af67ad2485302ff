"""Shared bench helpers: local-only discovery, a fresh context (on a domain of its own) per
measurement, executors, medians."""

import os
import statistics

from rgpc_ros.nodes.runtime import claimed_context as context  # noqa: F401 (shared name)

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def executor(kind, ctx):
    from rgpc_ros.nodes.runtime import make_executor
    return make_executor('single_threaded' if kind == 'single' else kind, ctx)


def loop_run(flat, **kwargs):
    """A LoopRun of the package on a context of its own."""
    from rgpc_ros.nodes.loop import LoopRun
    return LoopRun(flat, context=context(), **kwargs)


def median(xs):
    return statistics.median(xs)
