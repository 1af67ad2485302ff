"""Shared bench helpers: local-only discovery, a fresh context (on a domain of its own) per
measurement, executors, medians, the paper's design."""

import os
import statistics

import numpy as np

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


def cpu_seconds(pid=None):
    """User + system CPU seconds of a process (``None``: this one; with its waited-for
    children) so far, from /proc/<pid>/stat."""
    with open(f'/proc/{pid or os.getpid()}/stat') as fh:
        f = fh.read().rsplit(')', 1)[1].split()
    tick = os.sysconf('SC_CLK_TCK')
    return (int(f[11]) + int(f[12]) + int(f[13]) + int(f[14])) / tick


def paper_design():
    """``design_all`` of config/paper.yaml (every law, the plant, the analysis model)."""
    from rgpc_ros.core.config import load_yaml, validate
    from rgpc_ros.core.design import design_all
    from rgpc_ros.paths import config_path
    return design_all(validate(load_yaml(config_path('paper.yaml'))))


def columns(rows):
    """Per-run result tuples → one float array per field."""
    return tuple(np.array(c, float) for c in zip(*rows))


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = os.path.join(ROOT, 'config', 'paper.yaml')


def _ros_value(v):
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_ros_value(x) for x in v) + ']'
    return str(v)


def node_env(domain=None, **extra):
    """The environment of a node process a bench starts: this one's, the package on
    PYTHONPATH, ``domain`` as ROS_DOMAIN_ID (None: this process's), ``extra`` over it."""
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''),
               **extra)
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
    return env


class NodeProcesses:
    """Loop nodes as separate processes (``python -m rgpc_ros.nodes.<name>``, as a user
    starts them) on ``domain``, with the paper's parameter file and ``params`` (-p name:=value,
    to every node); stopped with SIGINT at exit (then SIGKILL)."""

    def __init__(self, names, domain, params):
        self.names, self.domain, self.params = names, domain, params
        self.procs = []

    def __enter__(self):
        import subprocess
        import sys
        env = node_env(self.domain)
        args = ['--ros-args', '--params-file', PAPER]
        for k, v in self.params.items():
            args += ['-p', f'{k}:={_ros_value(v)}']
        for name in self.names:
            self.procs.append(subprocess.Popen(
                [sys.executable, '-m', f'rgpc_ros.nodes.{name}'] + args, env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        return self

    def __exit__(self, *exc):
        import signal
        import subprocess
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
