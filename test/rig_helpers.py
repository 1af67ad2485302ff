"""The stand-in ros2_control rig (test/rig_node.py) as a process, and what a user does from a
shell around it (``ros2 lifecycle set``, ``ros2 topic pub`` on the controller's reference),
shared by the tests of the controller's ros2_control profile and of the whole workflow on a
rig."""

import os
import subprocess
import sys
import time

import numpy as np
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from std_msgs.msg import Float64MultiArray

from process_helpers import ROOT, node_env

RIG = os.path.join(ROOT, 'test', 'rig_node.py')


class Rig:
    """test/rig_node.py as a process; its event lines parsed."""

    def __init__(self, path, ns, *args):
        self.path = str(path)
        self._fh = open(self.path, 'w')
        self.proc = subprocess.Popen([sys.executable, RIG, '--ns', ns, *args], cwd=ROOT,
                                     env=node_env(), stdout=self._fh, stderr=subprocess.STDOUT)

    def events(self, kind):
        with open(self.path) as fh:
            # (a last line the rig is still writing is left out)
            rows = [ln.split()[1:] for ln in fh if ln.startswith(kind + ' ') and
                    ln.endswith('\n')]
        return np.array([[float(v) for v in r[:3]] for r in rows
                         if len(r) >= 3]).reshape(-1, 3)

    def commands(self):
        return self.events('cmd')          # rows: monotonic, u held, data[0] (gripper)

    def states(self):
        return self.events('state')        # rows: monotonic, y published, y true

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(2)
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self._fh.close()


class Operator:
    """What a user does from a shell (``ros2 lifecycle set``, ``ros2 topic pub``): the
    standard lifecycle services and the reference topic, from an rclpy node of the test."""

    def __init__(self, controller):
        self.ctx = rclpy.Context()
        self.ctx.init(domain_id=int(os.environ['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node('operator', context=self.ctx)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.get = self.node.create_client(GetState, f'{controller}/get_state')
        self.change = self.node.create_client(ChangeState, f'{controller}/change_state')
        self.avail = self.node.create_client(GetAvailableTransitions,
                                             f'{controller}/get_available_transitions')
        self.ref = self.node.create_publisher(Float64MultiArray, f'{controller}/reference', 10)

    def call(self, client, request, timeout=60):
        assert client.wait_for_service(timeout_sec=timeout), client.srv_name
        fut = client.call_async(request)
        self.ex.spin_until_future_complete(fut, timeout_sec=timeout)
        assert fut.done(), client.srv_name
        return fut.result()

    def state(self):
        return self.call(self.get, GetState.Request()).current_state.label

    def transition(self, tid):
        t0 = time.monotonic()
        ok = self.call(self.change, ChangeState.Request(transition=Transition(id=tid))).success
        return ok, t0, time.monotonic()

    def transitions(self):
        res = self.call(self.avail, GetAvailableTransitions.Request())
        return sorted(t.transition.label for t in res.available_transitions)

    def reference(self, w):
        self.ref.publish(Float64MultiArray(data=[float(w)]))

    def close(self):
        self.node.destroy_node()
        self.ctx.try_shutdown()


def wait(cond, timeout, step=0.1):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(step)
    return cond()


def y_after(rig, t0, t1):
    """The rig's y over monotonic times [t0, t1)."""
    s = rig.states()
    return s[(s[:, 0] >= t0) & (s[:, 0] < t1), 1]
