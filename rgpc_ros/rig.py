"""A ros2_control rig's conventions, without rclpy: joint picking, command packing, the held
reference and the sampling-period check (the controller's ``interface: ros2_control``
profile; doc/ros2-control.md).

ros2_control (ros2_controllers, Jazzy): ``joint_state_broadcaster`` publishes
``/joint_states`` (sensor_msgs/JointState: every joint, in the hardware's order, position /
velocity / effort, stamped in ROS time); ``forward_command_controller`` and the
``JointGroup{Effort,Position}Controller`` read ``~/commands`` (std_msgs/Float64MultiArray, one
entry per joint of their ``joints`` parameter, in that order);
``topic_based_hardware_interfaces`` reads a JointState instead.  Nothing here assumes a
stamp of ours: a rig's samples are counted as they come (``trigger: measurement``) or taken
on the controller's own timer at Te (``trigger: timer``).
"""

import math
from collections import deque

import numpy as np

from .validation import Refused

__all__ = ['PROFILES', 'STATE_TOPIC', 'COMMAND_TOPIC', 'STATE_INTERFACES', 'COMMAND_TYPES',
           'TRIGGERS', 'TE_MISMATCH',
           'PERIOD_WINDOW', 'GAP_MAX', 'joint_value', 'command_vector', 'joint_command',
           'sample_step',
           'PeriodMonitor', 'HeldReference']

#: the controller's I/O profiles: this package's own topics, or a ros2_control rig's
PROFILES = ('rgpc', 'ros2_control')
#: a rig's topics by default: joint_state_broadcaster's state, an effort
#: forward_command_controller's command
STATE_TOPIC, COMMAND_TOPIC = '/joint_states', '/effort_controller/commands'
#: which JointState array the controlled joint's measurement is read from
STATE_INTERFACES = ('position', 'velocity', 'effort')
#: what the command is written as: a forward_command_controller's Float64MultiArray, or a
#: JointState (topic_based_hardware_interfaces; u in ``effort`` and ``position``)
COMMAND_TYPES = ('float64_multi_array', 'joint_state')
#: when a sample is taken: at each state message, or on the controller's timer at Te
TRIGGERS = ('measurement', 'timer')
#: relative difference between the measured sampling period and plant.te that is warned
TE_MISMATCH = 0.20
#: sampling intervals whose median is compared with plant.te
PERIOD_WINDOW = 50
#: the longest gap between two state stamps [samples] counted as lost samples; a longer one
#: (a rig restarted, its clock set) counts as one sample
GAP_MAX = 50


def joint_value(names, arrays, joint, interface):
    """The measurement of ``joint`` from a JointState's ``names`` and ``arrays``
    ({'position': …, 'velocity': …, 'effort': …}), read from ``arrays[interface]``.

    Raises :class:`~rgpc_ros.validation.Refused` (reason ``names``) when the joint is not in
    the message, (``lengths``) when the interface's array does not reach it.  The value is
    returned as it is (NaN included): the caller decides what a bad value means.
    """
    try:
        i = list(names).index(joint)
    except ValueError:
        raise Refused('names', f'joint {joint!r} not in the state message '
                      f'(joints {list(names)[:8]!r})') from None
    values = arrays[interface]
    if len(values) <= i:
        raise Refused('lengths', f'state {interface} has {len(values)} entries, joint '
                      f'{joint!r} is entry {i}')
    return float(values[i])


def command_vector(command_joints, joint, u, hold):
    """The ``data`` of a Float64MultiArray command: u at the place of ``joint`` in
    ``command_joints`` (the downstream controller's ``joints``, in order), every other joint
    at its entry of ``hold`` (the configured hold values, same order; a joint without one
    gets 0.0).  ``command_joints`` empty: ``[u]``."""
    if not command_joints:
        return [float(u)]
    out = [float(hold[i]) if i < len(hold) else 0.0 for i in range(len(command_joints))]
    out[list(command_joints).index(joint)] = float(u)
    return out


def joint_command(data, command_joints, joint):
    """u from the ``data`` of a Float64MultiArray command, as a forward_command_controller of
    ``command_joints`` (its ``joints``, in order; empty: ``joint`` alone) reads it: the entry
    at ``joint``'s place.  Raises :class:`~rgpc_ros.validation.Refused` (reason ``lengths``)
    when ``data`` has not one entry per joint (the controller refuses such a command too).
    The value is returned as it is: the caller checks it against the actuator's limits."""
    joints = list(command_joints) or [joint]
    if len(data) != len(joints):
        raise Refused('lengths', f'command data has {len(data)} entries, the joints '
                      f'{joints!r} need {len(joints)}')
    return float(data[joints.index(joint)])


def sample_step(prev_ns, ns, te):
    """Samples from the state stamped ``prev_ns`` to the one stamped ``ns`` (ROS time,
    integer nanoseconds): round((ns − prev_ns)/Te), at least 1 — a state message is always a
    new sample — and 1 for a gap beyond :data:`GAP_MAX` samples or without a previous stamp.
    A step above 1 says samples were lost on the way (best-effort delivery under load)."""
    if prev_ns is None:
        return 1
    step = int(round((ns - prev_ns) / (te * 1e9)))
    return step if 1 <= step <= GAP_MAX else 1


class PeriodMonitor:
    """The sampling period a rig delivers, against the design's Te.

    ``add(t)`` takes the time [s] of one sample (the controller's monotonic receive time);
    after ``window`` intervals, the median interval is :attr:`period` and :attr:`mismatch`
    says whether it differs from ``te`` by more than ``tolerance`` (relative).  ``add``
    returns a one-line warning the first time a mismatch is seen (and again after the period
    came back within the tolerance), else None.
    """

    def __init__(self, te, tolerance=TE_MISMATCH, window=PERIOD_WINDOW):
        self.te, self.tolerance = float(te), float(tolerance)
        self._dt = deque(maxlen=int(window))
        self._last = None
        self.period = math.nan
        self.mismatch = False

    def add(self, t):
        if self._last is not None:
            self._dt.append(t - self._last)
        self._last = t
        if len(self._dt) < self._dt.maxlen:
            return None
        self.period = float(np.median(self._dt))
        was, self.mismatch = self.mismatch, abs(self.period / self.te - 1) > self.tolerance
        if self.mismatch and not was:
            return (f'sampling period {self.period * 1e3:.3g} ms differs from plant.te = '
                    f'{self.te * 1e3:.3g} ms by {abs(self.period / self.te - 1) * 100:.0f} % '
                    f'(> {self.tolerance * 100:.0f} %): the laws are designed for Te')
        return None


class HeldReference:
    """The reference as the laws see it: the scenario's (``scenario.reference_preview``) until
    a reference arrives, then the last value received, held (no preview: w(k + lead) = w)."""

    def __init__(self, scenario):
        self.scenario = scenario
        self.value = None              # the held reference, once one arrived

    def reference_preview(self, k, te, lead):
        if self.value is None:
            return self.scenario.reference_preview(k, te, lead)
        if isinstance(k, (int, np.integer)):
            return self.value
        return np.full(np.shape(k), self.value)

    def __getattr__(self, name):       # everything else is the scenario's
        return getattr(self.scenario, name)
