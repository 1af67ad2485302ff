"""The ros2_control profile's topics for a node: state in, command out, reference in, the
sample trigger and the sampling-period check (message-free parts in :mod:`rgpc_ros.rig`).

======================================  ============================  ============================
topic (parameter, default)              type                          what
======================================  ============================  ============================
``state_topic`` (``/joint_states``)     sensor_msgs/JointState        in: ``joint``'s
                                                                      ``state_interface``
``command_topic``                       std_msgs/Float64MultiArray    out: u at ``joint``'s place
(``/effort_controller/commands``)       (or JointState:               in ``command_joints``
                                        ``command_type``)
``~/reference``                         std_msgs/Float64MultiArray    in: data[0] = w, held
======================================  ============================  ============================

QoS: the state is read best effort, keep last 1 (it matches the reliable default of
``joint_state_broadcaster`` and a best-effort sensor publisher alike, and a late sample is
replaced by the newest); the command is written reliable, keep last 10 (what
``forward_command_controller`` subscribes with, rclcpp's SystemDefaultsQoS).
"""

import math
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .. import interface, rig, validation
from ..validation import Refused
from . import parameters

__all__ = ['RIG_STATE_QOS', 'RIG_COMMAND_QOS', 'RigIO', 'RigEnd', 'declare_profile',
           'declare_topics']

#: state in: matches reliable and best-effort publishers; only the newest sample matters
RIG_STATE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                           history=HistoryPolicy.KEEP_LAST,
                           durability=DurabilityPolicy.VOLATILE)
#: command out: what a forward_command_controller subscribes with
RIG_COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST,
                             durability=DurabilityPolicy.VOLATILE)


def declare_profile(node):
    """Declare ``interface`` on ``node`` and return it (one of :data:`rgpc_ros.rig.PROFILES`)."""
    return parameters.node_param(
        node, 'interface', 'rgpc', 'I/O profile: rgpc (this package\'s /rgpc topics) or '
        'ros2_control (a rig: JointState in, Float64MultiArray out; doc/ros2-control.md)',
        rig.PROFILES)


def declare_topics(node):
    """Declare the parameters both ends of a ros2_control loop share and return them:
    ``joint``, ``state_topic``, ``command_topic``, ``command_joints`` (empty entries dropped;
    ValueError when they do not name ``joint``)."""
    param = parameters.node_param
    joint = param(node, 'joint', 'actuator', 'the controlled joint (by name)')
    state_topic = param(node, 'state_topic', rig.STATE_TOPIC,
                        'ros2_control: sensor_msgs/JointState with the joint')
    command_topic = param(node, 'command_topic', rig.COMMAND_TOPIC,
                          'ros2_control: where the command goes')
    joints = param(node, 'command_joints', [''], 'ros2_control: the downstream controller\'s '
                   'joints, in order ([\'\'] = only the controlled joint)')
    joints = [j for j in joints if j]
    if joints and joint not in joints:
        raise ValueError(f'command_joints {joints!r} do not name joint {joint!r}')
    return joint, state_topic, command_topic, joints


class RigIO:
    """The ros2_control topics of ``node`` (declares their parameters at construction).

    ``on_sample(y, step)`` is called once per sample with the controlled joint's value (NaN
    for a non-finite or out-of-bounds value: the caller holds its command) and the samples
    since the last one, by the state stamps whatever the trigger (:func:`rgpc_ros.rig.
    sample_step`: > 1 when state messages were lost); a message without the joint is refused,
    counted in ``refusals`` (:class:`rgpc_ros.validation.Refusals`) and not a sample.

    ``trigger: timer`` takes a sample only from a state newer than the last sample's: a tick
    that finds none (the rig's state due at the same instant, a rig stalled by load) takes the
    sample when that state comes — a state used twice would be a sample of y one period old,
    which the laws, designed for Te, answer with a sample-to-sample swing of u (seen: 0.77 per
    sample after a re-activation, on a 100 Hz rig under load).  ``stale_after`` > 0: no sample
    from a state older than that [s] (the caller's silence handling takes over).  Nothing is
    subscribed before :meth:`start`.
    """

    def __init__(self, node, te, y_abs_max, refusals, on_sample, reference=None,
                 stale_after=0.0):
        param = parameters.node_param
        self.node, self.te, self.y_abs_max = node, float(te), float(y_abs_max)
        self.stale_after = float(stale_after)
        self._last_stamp_ns = None
        self.refusals, self.on_sample, self.reference = refusals, on_sample, reference
        self.joint, self.state_topic, self.command_topic, self.command_joints = \
            declare_topics(node)
        self.state_interface = param(node, 'state_interface', 'position',
                                     'ros2_control: which JointState array is measured',
                                     rig.STATE_INTERFACES)
        self.command_type = param(node, 'command_type', 'float64_multi_array',
                                  'ros2_control: the command message', rig.COMMAND_TYPES)
        self.command_hold = list(param(node, 'command_hold', [0.0],
                                       'ros2_control: the value sent to each other joint of '
                                       'command_joints (same order; missing entries 0.0)'))
        self.trigger = param(node, 'trigger', 'measurement', 'ros2_control: a sample per '
                             'state message, or on this node\'s timer at Te with the newest',
                             rig.TRIGGERS)
        self.period = rig.PeriodMonitor(te)
        self.newest = None             # (monotonic receive time, y, stamp [ns]) of the newest
        self._used = None              # trigger timer: the newest when it was last sampled
        self._due = False              # trigger timer: a tick found no new state, it is due
        self.samples = 0
        self._sub = self._ref_sub = self._timer = None
        msg_type = Float64MultiArray if self.command_type == 'float64_multi_array' \
            else JointState
        self.pub = node.create_publisher(msg_type, self.command_topic, RIG_COMMAND_QOS)
        if reference is not None:
            self._ref_sub = node.create_subscription(Float64MultiArray, '~/reference',
                                                     self._on_reference, 10)

    def start(self):
        """Subscribe to the state (and start the timer of ``trigger: timer``), once."""
        if self._sub is None:
            self._sub = self.node.create_subscription(JointState, self.state_topic,
                                                      self._on_state, RIG_STATE_QOS)
            if self.trigger == 'timer':
                self._timer = self.node.create_timer(self.te, self._on_timer)
            self.node.get_logger().info(
                f'ros2_control profile: {self.state_topic} [{self.joint}.'
                f'{self.state_interface}] → {self.command_topic} ({self.command_type}), '
                f'trigger {self.trigger}')

    # -- in ---------------------------------------------------------------------------------
    def _value(self, msg):
        """y of a state message, NaN for a bad value; None (refused, counted) without the
        joint."""
        try:
            y = rig.joint_value(msg.name, {'position': msg.position,
                                           'velocity': msg.velocity, 'effort': msg.effort},
                                self.joint, self.state_interface)
            if not math.isfinite(y):
                raise Refused('non_finite', f'state {self.joint}.{self.state_interface} = {y}')
            if abs(y) > self.y_abs_max:
                raise Refused('out_of_bounds', f'state {self.joint}.{self.state_interface} = '
                              f'{y:.6g}, beyond {self.y_abs_max:g}')
        except Refused as exc:
            line = self.refusals.refuse('measurement', exc)
            if line:
                self.node.get_logger().warning(line)
            return None if exc.reason in ('names', 'lengths') else math.nan
        return y

    def _on_state(self, msg):
        try:
            y = self._value(msg)
            if y is None:
                return
            now = time.monotonic()
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.newest = (now, y, ns)
            line = self.period.add(now)        # the rig's period, whatever the trigger
            if line:
                self.node.get_logger().warning(line)
            if self.trigger == 'measurement':
                step = rig.sample_step(self._last_stamp_ns, ns, self.te)
                self._last_stamp_ns = ns
                self._sample(y, step)
            elif self._due:
                self._timer_sample()
        except Exception as exc:  # noqa: BLE001 - nothing raises out of a callback
            self.node.get_logger().error(f'state message not handled: {exc}')

    def _on_timer(self):
        if self.newest is None or 0 < self.stale_after < self.state_age:
            return
        if self.newest is self._used:          # nothing new since the last sample
            self._due = True
            return
        self._timer_sample()

    def _timer_sample(self):
        """A sample of ``trigger: timer`` from the newest state, counted by the state stamps
        since the last sample's (:func:`rgpc_ros.rig.sample_step`: the rig's clock, not this
        node's — a stall of this node, or of the rig, moves both by the same samples)."""
        _, y, ns = self.newest
        step = rig.sample_step(self._last_stamp_ns, ns, self.te)
        self._used, self._due, self._last_stamp_ns = self.newest, False, ns
        self._sample(y, step)

    def _sample(self, y, step):
        self.samples += 1
        self.on_sample(y, step)

    def _on_reference(self, msg):
        if len(msg.data) and math.isfinite(msg.data[0]):
            self.reference.value = float(msg.data[0])
        else:
            self.node.get_logger().warning(f'reference refused: data {list(msg.data)[:4]!r} '
                                           '(data[0] = w, finite)', throttle_duration_sec=2.0)

    @property
    def state_age(self):
        """Wall seconds since the newest state message (inf before the first)."""
        return math.inf if self.newest is None else time.monotonic() - self.newest[0]

    # -- out --------------------------------------------------------------------------------
    def publish(self, u):
        """Send the command u to the rig."""
        if self.command_type == 'float64_multi_array':
            self.pub.publish(Float64MultiArray(data=rig.command_vector(
                self.command_joints, self.joint, u, self.command_hold)))
        else:
            names = self.command_joints or [self.joint]
            data = rig.command_vector(self.command_joints, self.joint, u, self.command_hold)
            msg = JointState(name=names, position=data, effort=data)
            msg.header.stamp = self.node.get_clock().now().to_msg()
            self.pub.publish(msg)

    def diagnostics(self):
        """Key → value for the diagnostics: the measured period and its verdict."""
        p = self.period.period
        return {'interface': 'ros2_control', 'trigger': self.trigger,
                'sampling_period_ms': '' if math.isnan(p) else f'{p * 1e3:.3f}',
                'te_mismatch': self.period.mismatch}


class RigEnd:
    """The rig's end of the ros2_control topics (``plant_node``'s profile), as a rig's
    ``joint_state_broadcaster`` and effort ``forward_command_controller`` give them.

    :meth:`state` is the joint's state for ``state_topic`` (sensor_msgs/JointState, the
    joint alone: position = the measured y, velocity 0, effort = the command held; reliable,
    depth 10, the broadcaster's default) stamped in ROS time: the node's clock at the first
    sample + k·Te — the instant the simulated plant was sampled, as a rig's stamp says when
    it read its sensors.  Commands (std_msgs/Float64MultiArray on ``command_topic``, u at the
    joint's place in ``command_joints``) go to ``on_command(u)`` once checked against the
    actuator's ``u_bounds`` (u_min, u_max, u_abs_max); a refused one is counted in
    ``refusals`` and logged (throttled), and the rig holds the last good one.
    """

    def __init__(self, node, te, u_bounds, refusals, on_command):
        self.node, self.te, self.u_bounds = node, float(te), tuple(u_bounds)
        self.refusals, self.on_command = refusals, on_command
        self.joint, self.state_topic, self.command_topic, self.command_joints = \
            declare_topics(node)
        self.pub = node.create_publisher(JointState, self.state_topic, 10)
        self.sub = node.create_subscription(Float64MultiArray, self.command_topic,
                                            self._on_command, RIG_COMMAND_QOS)
        self._msg = JointState(name=[self.joint], position=[0.0], velocity=[0.0],
                               effort=[0.0])
        self.t0_ns = None               #: ROS time of sample 0 [ns]

    def state(self, k, y, u_held):
        """The state message of sample ``k`` (measured ``y``, the command ``u_held`` held),
        for :attr:`pub` — one message, refilled each sample."""
        if self.t0_ns is None:
            self.t0_ns = self.node.get_clock().now().nanoseconds
        msg = self._msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(
            self.t0_ns + interface.stamp_ns(k, self.te), 1_000_000_000)
        msg.position[0], msg.effort[0] = float(y), float(u_held)
        return msg

    def _on_command(self, msg):
        try:
            u = validation.command_value(
                rig.joint_command(msg.data, self.command_joints, self.joint), *self.u_bounds)
        except Refused as exc:
            line = self.refusals.refuse('command', exc)
            if line:
                self.node.get_logger().warning(line)
            return
        self.on_command(u)
