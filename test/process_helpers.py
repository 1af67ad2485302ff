"""Nodes as separate processes, the way a user starts them (``python -m rgpc_ros.nodes.X
--ros-args --params-file config/paper.yaml -p …``), each logging into a file; bounded waits on
their log lines; stopped by signal, by process id.

Other test runs on this machine may run a loop on the same ROS domain (the in-process tests
take the domains after their own): a test gives its processes a ``prefix`` and every loop name
is remapped under it (``-r /rgpc/measurement:=/<prefix>/rgpc/measurement`` …), as a user runs
two loops on one domain; the nodes and the names in the recording are unchanged."""

import os
import signal
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = os.path.join(ROOT, 'config', 'paper.yaml')


#: every name the loop uses (topics and services)
LOOP_NAMES = ('/rgpc/measurement', '/rgpc/command', '/rgpc/disturbance', '/rgpc/tick',
              '/rgpc/diagnostics', '/rgpc/design', '/rgpc/get_law', '/rgpc/redesign', '/clock')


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
    """One node process; ``log`` is its combined stdout/stderr so far."""

    def __init__(self, module, log_path, params=(), param_files=(PAPER,), prefix=None):
        self.module, self.log_path = module, str(log_path)
        args = [sys.executable, '-m', f'rgpc_ros.nodes.{module}', '--ros-args']
        if prefix:
            args += remaps(prefix)
        for f in param_files:
            args += ['--params-file', str(f)]
        for p in params:
            args += ['-p', p]
        self._fh = open(self.log_path, 'w')
        self.proc = subprocess.Popen(args, env=node_env(), stdout=self._fh,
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

    def stop(self, sig=signal.SIGINT, timeout=15):
        """Signal the process and wait; SIGKILL if it does not end.  Returns its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            if self.wait_exit(timeout) is None:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._fh.close()
        return self.proc.returncode
