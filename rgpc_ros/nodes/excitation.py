"""excitation_node: the open-loop identification experiment — it takes the controller's
place and commands the excitation itself.

Per sample: measurement k in → command k out with effort u(k) = the excitation at k
(``scenario.excitation.*``, :mod:`rgpc_ros.core.excitation`, clipped to ``limits.*``) and
position (reference) 0.  It runs in lock-step and in real time like the controller, and a
recorder records it like any run.  With ``scenario.excitation.target: reference`` the
experiment is closed loop and the controller applies the excitation to the reference: this
node then refuses to start, saying so.
"""

import math

from rclpy.node import Node
from sensor_msgs.msg import JointState

from .. import interface
from ..core.excitation import excitation_from
from ..interface import ACTUATOR, COMMAND, MEASUREMENT
from . import parameters, runtime
from .commander import commander_identity
from .qos import LOOP_QOS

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
        self.pub_cmd = self.create_publisher(JointState, COMMAND, LOOP_QOS)
        self.create_subscription(JointState, MEASUREMENT, self._on_measurement, LOOP_QOS)
        self._cmd = JointState(name=[ACTUATOR])
        self._cmd.header.frame_id = commander_identity(self)   # one commander per actuator
        self.samples = 0
        self.get_logger().info(f'open-loop {self.exc.shape} excitation: amplitude '
                               f'{self.exc.amplitude}, {self.exc.n} samples from '
                               f'{self.exc.start} s, seed {self.exc.seed}')

    def _on_measurement(self, msg):
        k = interface.sample_of(msg.header.stamp, self.te)
        u = min(max(self.exc.at(k), self.u_min), self.u_max)
        self._cmd.header.stamp = msg.header.stamp
        self._cmd.position = [0.0]
        self._cmd.effort = [float(u) if math.isfinite(u) else 0.0]
        self.pub_cmd.publish(self._cmd)
        self.samples += 1

    def publish_diagnostics(self):
        """Nothing to report beyond the commands (the recorder has them)."""


def main(args=None):
    return runtime.run([ExcitationNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
