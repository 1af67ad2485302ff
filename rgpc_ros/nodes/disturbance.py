"""disturbance_node: the load disturbance d(t) and measurement noise η(t), deterministic.

d has a shape (step — the paper's —, none, ramp, sine) with amplitude and start time; η is
Gaussian with the given variance from ``scenario.noise.start`` on, drawn from
``numpy.random.default_rng(seed)`` exactly as ``rgpc simulate`` draws it.  The node runs in
step with the plant's sample clock (/rgpc/tick): on tick k it publishes every sample up to
k + window that it has not published yet, so the plant seldom waits for it.
"""

import math

from . import common
from .common import DISTURBANCE, LOOP_QOS, TICK, WINDOW_QOS, D_NAME, ETA_NAME

from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from ..core.config import validate  # noqa: E402
from ..core.design import scenario_from  # noqa: E402
from ..core.simulate import NoiseStream  # noqa: E402

__all__ = ['DisturbanceNode', 'disturbance_value', 'main']

_SHARED = ['plant.te'] + common.fields_with_prefix('scenario.')
SHAPES = ('step', 'none', 'ramp', 'sine')


def disturbance_value(shape, amplitude, start, t, frequency=1.0):
    """d(t): step A·1(t ≥ t0); ramp A·(t − t0) for t ≥ t0 (A per second); sine
    A·sin(2πf(t − t0)) for t ≥ t0; none 0."""
    if shape == 'none' or t < start - 1e-12:
        return 0.0
    if shape == 'step':
        return float(amplitude)
    if shape == 'ramp':
        return float(amplitude * (t - start))
    return float(amplitude * math.sin(2 * math.pi * frequency * (t - start)))


class DisturbanceNode(Node):
    """Publishes d and η ahead of the loop; see module docstring."""

    def __init__(self, name='disturbance', **kwargs):
        super().__init__(name, **kwargs)
        common.declare_fields(self, _SHARED, read_only=True)
        param = common.node_param
        self.shape = param(self, 'shape', 'step', 'load disturbance shape', SHAPES)
        self.freq = param(self, 'frequency', 1.0, 'sine frequency in Hz')
        self.window = max(1, int(param(self, 'window', 200,
                                       'samples published ahead of the plant')))
        self.nan_samples = {int(k) for k in param(
            self, 'nan_samples', [-1], 'fault injection: samples whose measurement noise is '
            'NaN') if k >= 0}
        p = validate(common.flat_params(self, _SHARED), strict=False)
        self.te = p['plant.te']
        self.scenario = scenario_from(p)
        self.noise = NoiseStream(self.scenario, self.te)
        self.next_k = 0
        self.pub = self.create_publisher(JointState, DISTURBANCE, WINDOW_QOS)
        self._msg = JointState(name=[D_NAME, ETA_NAME])
        self.create_subscription(Header, TICK, self._on_tick, LOOP_QOS)

    def sample(self, k, eta):
        t = k * self.te
        d = disturbance_value(self.shape, self.scenario.disturbance_amplitude,
                              self.scenario.disturbance_time, t, self.freq)
        msg = self._msg
        msg.header.stamp = common.stamp_of(k, self.te)
        msg.position = [d, math.nan if k in self.nan_samples else float(eta)]
        return msg

    def _on_tick(self, msg):
        k = common.sample_of(msg.stamp, self.te)
        n = k + self.window - self.next_k + 1
        if n <= 0:
            return
        if self.next_k == 0:           # the first window: every subscriber gets it
            common.wait_matched(self, self.pub, DISTURBANCE, peers_of=TICK)
        for i, eta in enumerate(self.noise.take(n)):
            self.pub.publish(self.sample(self.next_k + i, eta))
        self.next_k += n


def main(args=None):
    common.run([DisturbanceNode], args)


if __name__ == '__main__':
    main()
