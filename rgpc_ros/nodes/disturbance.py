"""disturbance_node: the load disturbance d(t) and measurement noise η(t), deterministic.

d has a shape (step — the paper's —, none, ramp, sine) with amplitude and start time; η is
Gaussian with the given variance from ``scenario.noise.start`` on, drawn from
``numpy.random.default_rng(seed)`` exactly as ``rgpc simulate`` draws it.  The node runs in
step with the plant's sample clock (/rgpc/tick): on tick k it publishes every sample up to
k + window that it has not published yet, in one message (a window: names [D_NAME, ETA_NAME]
once per sample, position [d(k0), η(k0), d(k0+1), η(k0+1), …], stamped with its first
sample k0), so the plant seldom waits for it and a sample costs no message of its own.  A tick whose
stamp is not a sample index, or lies more than ``DISTURBANCE_AHEAD_MAX`` samples beyond what
was published, is refused and counted (it would make the node publish without end); the
counts (``refused.tick.<reason>``) go out on /rgpc/diagnostics as status ``rgpc/disturbance``
with the throttled log line of a refusal and at the next accepted tick.

A tick stamped before the last one (the plant restarted: a new run begins at k = 0) starts the
node over: the noise stream from its seed, the windows from that sample, so the new run gets
the same d and η as the first (counted as ``restarts``, logged).
"""

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from ..core.simulate import scenario_from
from ..core.simulate import NoiseStream
from .. import interface, validation
from ..interface import DIAGNOSTICS, DISTURBANCE, TICK, D_NAME, ETA_NAME
from . import parameters, runtime
from .graph import wait_matched
from .qos import LOOP_QOS, WINDOW_QOS

__all__ = ['DisturbanceNode', 'disturbance_value', 'main']

_SHARED = ['plant.te'] + parameters.fields_with_prefix('scenario.')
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
        p = parameters.shared_params(self, _SHARED)
        param = parameters.node_param
        self.shape = param(self, 'shape', 'step', 'load disturbance shape', SHAPES)
        self.freq = param(self, 'frequency', 1.0, 'sine frequency in Hz')
        self.window = max(1, int(param(self, 'window', 200,
                                       'samples published ahead of the plant')))
        if self.window >= validation.DISTURBANCE_AHEAD_MAX:
            raise ValueError(f'window = {self.window}: the plant takes samples at most '
                             f'{validation.DISTURBANCE_AHEAD_MAX} ahead; choose less')
        self.refusals = validation.Refusals()
        self.te = p['plant.te']
        self.scenario = scenario_from(p)
        self.noise = NoiseStream(self.scenario, self.te)
        self.next_k = 0
        self.last_tick = None        #: sample of the last tick taken
        self.restarts = 0            #: how many times the plant's sample clock went back
        self.pub = self.create_publisher(JointState, DISTURBANCE, WINDOW_QOS)
        self._msg = JointState(name=[D_NAME, ETA_NAME])
        self.create_subscription(Header, TICK, self._on_tick, LOOP_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, LOOP_QOS)
        self._diag_sent = {}

    def sample(self, k, eta):
        """The one-sample message of sample ``k`` with noise ``eta``."""
        return self.window_message(k, [eta])

    def window_message(self, k0, etas):
        """The window message of samples k0, k0 + 1, … (one per value of ``etas``)."""
        sc, te = self.scenario, self.te
        pos = []
        for i, eta in enumerate(etas):
            pos.append(disturbance_value(self.shape, sc.disturbance_amplitude,
                                         sc.disturbance_time, (k0 + i) * te, self.freq))
            pos.append(float(eta))
        msg = self._msg
        msg.name = [D_NAME, ETA_NAME] * len(etas)
        interface.set_stamp(msg.header.stamp, k0, te)
        msg.position = pos
        return msg

    def _restart(self, k):
        """The plant's sample clock went back to ``k``: a new run.  The noise is drawn
        from its seed again, so sample j of every run carries the same η(j)."""
        self.restarts += 1
        self.get_logger().warning(f'tick for sample {k} after {self.last_tick}: the plant '
                                  f'restarted, publishing from sample 0 again (restart '
                                  f'{self.restarts})')
        self.noise = NoiseStream(self.scenario, self.te)
        self.next_k = 0

    def _tick_sample(self, msg):
        k = validation.sample_index(msg.stamp.sec, msg.stamp.nanosec, self.te)
        if k + self.window - self.next_k >= validation.DISTURBANCE_AHEAD_MAX:
            raise validation.Refused('too_far_ahead', f'tick for sample {k}, '
                                     f'{self.next_k} published so far')
        return k

    def _on_tick(self, msg):
        try:
            k = self._tick_sample(msg)
        except validation.Refused as exc:
            line = self.refusals.refuse('tick', exc)
            if line:
                self.get_logger().warning(line)
                self.publish_diagnostics()
            return
        if self.last_tick is not None and k < self.last_tick:
            self._restart(k)
        self.last_tick = k
        if self.refusals.as_dict() != self._diag_sent:
            self.publish_diagnostics()
        n = k + self.window - self.next_k + 1
        if n <= 0:
            return
        if self.next_k == 0:           # the first window: every subscriber gets it
            wait_matched(self, self.pub, DISTURBANCE, peers_of=TICK)
        self.pub.publish(self.window_message(self.next_k, self.noise.take(n)))
        self.next_k += n

    def publish_diagnostics(self):
        """rgpc/disturbance: samples published and the refused ticks by reason (WARN)."""
        counts = self.refusals.as_dict()
        self._diag_sent = counts
        st = DiagnosticStatus(level=DiagnosticStatus.WARN if counts else DiagnosticStatus.OK,
                              name='rgpc/disturbance', hardware_id='actuator',
                              message=f'{self.next_k} samples published' +
                              ('; ticks refused' if counts else ''))
        st.values = [KeyValue(key=k, value=str(v))
                     for k, v in {'published': self.next_k, **counts}.items()]
        self.pub_diag.publish(DiagnosticArray(status=[st]))


def main(args=None):
    return runtime.run([DisturbanceNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
