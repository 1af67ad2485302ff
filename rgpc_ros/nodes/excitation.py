"""excitation_node: the open-loop identification experiment — it takes the controller's
place and commands the excitation itself.

Per sample: measurement k in → command k out with effort u(k) = the excitation at k
(``scenario.excitation.*``, :mod:`rgpc_ros.core.excitation`, clipped to ``limits.*``) and
position (reference) 0.  It runs in lock-step and in real time like the controller, and a
recorder records it like any run.  With ``scenario.excitation.target: reference`` the
experiment is closed loop and the controller applies the excitation to the reference: this
node then refuses to start, saying so.

**Profiles** (``interface``, as the controller's): ``rgpc`` (the above, the default) or
``ros2_control``: the experiment on a rig — one sample per ``state_topic`` JointState (or on
this node's timer at Te: ``trigger``), counted by the state stamps as the controller counts
them, and the excitation written to ``command_topic`` as the rig's command (Float64MultiArray
with u at ``joint``'s place in ``command_joints``, or a JointState: ``command_type``) —
the same parameters and the same packing as the controller's profile
(:class:`rgpc_ros.nodes.rig_io.RigIO`, doc/ros2-control.md).  Sample k = 0 is the first state
received, so ``scenario.excitation.start`` counts from it.
"""

import math

from rclpy.node import Node
from sensor_msgs.msg import JointState

from .. import interface, validation
from ..core.excitation import excitation_from
from ..interface import ACTUATOR, COMMAND, MEASUREMENT
from . import parameters, runtime
from .commander import commander_identity
from .qos import LOOP_QOS
from .rig_io import RigIO, declare_profile

__all__ = ['ExcitationNode', 'main']

_SHARED = ['plant.te'] + parameters.fields_with_prefix('scenario.', 'limits.')


class ExcitationNode(Node):
    """See module docstring.  Constructor kwargs go to ``Node``."""

    def __init__(self, name='excitation', **kwargs):
        super().__init__(name, **kwargs)
        p = parameters.shared_params(self, _SHARED)
        self.te = p['plant.te']
        self.exc = excitation_from(p)
        if self.exc.target != 'command' or not self.exc.active:
            raise ValueError('excitation_node: scenario.excitation must have target: command '
                             'and a shape and amplitude (got target '
                             f'{self.exc.target!r}, shape {self.exc.shape!r}, amplitude '
                             f'{self.exc.amplitude}); a reference excitation is applied by '
                             'controller_node')
        self.u_min, self.u_max = p['limits.u_min'], p['limits.u_max']
        self.samples = 0
        self.profile = declare_profile(self)
        self.rig = None
        if self.profile == 'ros2_control':
            self.refusals = validation.Refusals()
            self._k = -1                       # the rig's sample, from its first state
            self.rig = RigIO(self, self.te, p['limits.y_abs_max'], self.refusals,
                             self._on_rig_sample)
            self.rig.start()
        else:
            self.pub_cmd = self.create_publisher(JointState, COMMAND, LOOP_QOS)
            self.create_subscription(JointState, MEASUREMENT, self._on_measurement, LOOP_QOS)
            self._cmd = JointState(name=[ACTUATOR])
            self._cmd.header.frame_id = commander_identity(self)  # one commander per actuator
        self.get_logger().info(f'open-loop {self.exc.shape} excitation: amplitude '
                               f'{self.exc.amplitude}, {self.exc.n} samples from '
                               f'{self.exc.start} s, seed {self.exc.seed}')

    def _command_at(self, k):
        """The excitation at sample k, clipped to the limits (0 where it is not finite)."""
        u = min(max(self.exc.at(k), self.u_min), self.u_max)
        self.samples += 1
        return float(u) if math.isfinite(u) else 0.0

    def _on_measurement(self, msg):
        u = self._command_at(interface.sample_of(msg.header.stamp, self.te))
        self._cmd.header.stamp = msg.header.stamp
        self._cmd.position = [0.0]
        self._cmd.effort = [u]
        self.pub_cmd.publish(self._cmd)

    def _on_rig_sample(self, y, step=1):
        """One sample of the rig (``step`` after the last: lost state messages are samples
        whose command was never sent; the rig held the previous one)."""
        self._k += step
        self.rig.publish(self._command_at(self._k))

    def publish_diagnostics(self):
        """Nothing to report beyond the commands (the recorder has them)."""


def main(args=None):
    return runtime.run([ExcitationNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
