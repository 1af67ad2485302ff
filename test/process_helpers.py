"""Nodes as separate processes, the way a user starts them (``python -m rgpc_ros.nodes.X
--ros-args --params-file config/paper.yaml -p …``), each logging into a file; bounded waits on
their log lines; stopped by signal, by process id.

Other test runs on this machine may run a loop on the same ROS domain (the in-process tests
take the domains after their own): a test gives its processes a ``prefix`` and every loop name
is remapped under it (``-r /rgpc/measurement:=/<prefix>/rgpc/measurement`` …), as a user runs
two loops on one domain; the nodes and the names in the recording are unchanged.

:class:`LoopProcesses` is a set of such nodes, one test's loop: started one by one (in the order
the test needs), all stopped when it ends, whatever happened, their exit codes kept."""

import os
import signal
import subprocess
import sys
import time
import types

from rgpc_ros import interface
from rgpc_ros.core.config import load_yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = os.path.join(ROOT, 'config', 'paper.yaml')
#: config/paper.yaml as flat {name: value}, read-only (``dict(PAPER_FLAT, **changes)``)
PAPER_FLAT = types.MappingProxyType(load_yaml(PAPER))


#: every name the loop uses (topics and services)
LOOP_NAMES = (interface.MEASUREMENT, interface.COMMAND, interface.DISTURBANCE, interface.TICK,
              interface.DIAGNOSTICS, interface.DESIGN, interface.GET_LAW, interface.REDESIGN,
              interface.CLOCK)


def remaps(prefix):
    """--ros-args remapping rules putting the loop's names under ``/prefix``."""
    out = []
    for name in LOOP_NAMES:
        out += ['-r', f'{name}:=/{prefix}{name}']
    return out


def node_env():
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                RCUTILS_LOGGING_BUFFERED_STREAM='0')


class NodeProcess:
    """One node process; ``log`` is its combined stdout/stderr so far.  ``env``: the process
    variables over :func:`node_env` (default: none, this process's domain); ``wrap``: a command
    prefix the node runs under (e.g. ``ip netns exec <ns>``: test/netns_helpers.py);
    ``ros_args``: further --ros-args rules (e.g. ``['-r', '__node:=controller2']``)."""

    def __init__(self, module, log_path, params=(), param_files=(PAPER,), prefix=None,
                 env=None, wrap=(), ros_args=()):
        self.module, self.log_path = module, str(log_path)
        args = list(wrap) + [sys.executable, '-m', f'rgpc_ros.nodes.{module}', '--ros-args',
                             *ros_args]
        if prefix:
            args += remaps(prefix)
        for f in param_files:
            args += ['--params-file', str(f)]
        for p in params:
            args += ['-p', p]
        self._fh = open(self.log_path, 'w')    # a pipe nobody reads would block the node
        self.proc = subprocess.Popen(args, env=dict(node_env(), **(env or {})), stdout=self._fh,
                                     stderr=subprocess.STDOUT, cwd=ROOT)

    @property
    def log(self):
        with open(self.log_path, errors='replace') as fh:
            return fh.read()

    def wait_log(self, text, timeout):
        """Wait until ``text`` is in the log (False on timeout or when the process ended)."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if text in self.log:
                return True
            if self.proc.poll() is not None:
                return text in self.log
            time.sleep(0.05)
        return False

    def wait_exit(self, timeout):
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def interrupt(self, sig=signal.SIGINT):
        """Send ``sig`` unless the process has ended already."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def finish(self, timeout=15):
        """Wait ``timeout`` s for the end, then SIGKILL; closes the log.  Returns the exit
        code."""
        if self.wait_exit(timeout) is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self._fh.close()
        return self.proc.returncode

    def stop(self, sig=signal.SIGINT, timeout=15):
        """Signal the process and wait; SIGKILL if it does not end.  Returns its exit code."""
        self.interrupt(sig)
        return self.finish(timeout)


class LoopProcesses:
    """Loop nodes as separate processes, one test's set, as a context manager.

    Every node gets ``param_files`` (default config/paper.yaml), then ``params`` (``-p``
    rules for every node), then its own ``-p`` rules given to :meth:`start`; its names are
    remapped under ``prefix`` if one is given (:func:`remaps`); it logs into
    ``logdir/<name>.log``; ``env``: environment variables over :func:`node_env`; ``wrap``: a
    command prefix for every node (:class:`NodeProcess`).
    On exit every node still running gets SIGINT (all at once, the last started first), then
    SIGKILL after ``timeout`` s.  ``codes[module]`` is each node's exit code once stopped."""

    def __init__(self, logdir, params=(), param_files=(PAPER,), prefix=None, env=None,
                 timeout=20, wrap=()):
        self.logdir, self.params, self.param_files = logdir, list(params), param_files
        self.prefix, self.env, self.timeout, self.wrap = prefix, env, timeout, list(wrap)
        self.procs, self.codes = {}, {}

    def start(self, module, *params, name=None, node_name=None, ros_args=(),
              param_files=None):
        """Start node ``module`` with its own ``-p`` rules; returns its :class:`NodeProcess`,
        kept (and logged) as ``name`` (default: ``node_name``, else the module; another name
        for a second process of one module, e.g. a restarted controller); ``node_name``: the
        node runs under that name (``-r __node:=``, a second node of one module);
        ``ros_args``: further --ros-args rules (e.g. ``['-r', '__ns:=/rig']``);
        ``param_files``: this node's instead of the set's."""
        key = name or node_name or module
        assert key not in self.procs, key
        rules = list(ros_args) + (['-r', f'__node:={node_name}'] if node_name else [])
        self.procs[key] = NodeProcess(
            module, os.path.join(self.logdir, f'{key}.log'), self.params + list(params),
            self.param_files if param_files is None else param_files, self.prefix, self.env,
            self.wrap, ros_args=rules)
        return self.procs[key]

    def __getitem__(self, module):
        return self.procs[module]

    def ended(self):
        """The nodes that have ended by themselves so far: {module: exit code}."""
        return {m: p.proc.returncode for m, p in self.procs.items()
                if m not in self.codes and p.proc.poll() is not None}

    def logs(self):
        return {m: p.log for m, p in self.procs.items()}

    def stop(self, module):
        """SIGINT to ``module``, wait for its end (SIGKILL after ``timeout`` s); its exit
        code."""
        return self._stop([module])[module]

    def stop_all(self):
        """SIGINT to every node not stopped yet (the last started first), then wait for each
        (SIGKILL after ``timeout`` s); ``codes``."""
        return self._stop(reversed(list(self.procs)))

    def _stop(self, modules):
        todo = [m for m in modules if m not in self.codes]
        for m in todo:
            self.procs[m].interrupt()
        for m in todo:
            self.codes[m] = self.procs[m].finish(self.timeout)
        return self.codes

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop_all()


def rgpc_process(argv):
    """``rgpc argv`` as a process of its own, as a user runs it: (exit code, peak RSS [MB] of
    that process (``os.wait4``), wall time [s], stderr)."""
    t0 = time.monotonic()
    p = subprocess.Popen([sys.executable, '-m', 'rgpc_ros.cli', *argv],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _pid, status, usage = os.wait4(p.pid, 0)
    wall = time.monotonic() - t0
    err = p.stderr.read().decode()
    p.stderr.close()
    return os.waitstatus_to_exitcode(status), usage.ru_maxrss / 1024.0, wall, err
