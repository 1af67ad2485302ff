"""Which measurement the controller answers, and as which sample — without rclpy.

The controller node (:mod:`rgpc_ros.nodes.controller`) is the ROS adapter of this rule; its
docstring states it for users.  Per /rgpc/measurement (a JointState, or anything with its
``name``, ``position``, ``effort`` and ``header.stamp``), :meth:`MeasurementIntake.checked`
returns ``(k, y, u_held)`` to answer, or None:

- the layout and values are those of :func:`rgpc_ros.validation.measurement` and
  :func:`~rgpc_ros.validation.measurement_values` (the fast check
  :func:`~rgpc_ros.validation.accepted_measurement` first, the full one only when it does
  not take the message); a refused value at the expected sample is answered with
  y = NaN (the laws hold their last command), the held command u(k − 1) of a refused
  message is not trusted (NaN);
- the stamp is the sample to answer now (:class:`rgpc_ros.validation.SampleGate`):
  lock-step exactly the next one; real time after the last answered and at most
  ``REAL_TIME_WINDOW`` ahead, plus every sample the plant's clock ran through since the
  last answer (after a partition or a frozen controller the current sample is answered at
  once, an absurd stamp still is not);
- **following the plant again**: when no measurement was answered for
  ``RESYNC_AFTER`` s, well-formed stamps that went back — k = 0, or advancing one by one —
  are a new run (a restarted plant: ``on_new_run`` is called, every law starts anew), and
  stamps that advance one by one beyond the window are followed whatever their value; copies
  of one sample (a flood of duplicates) never are.

Times are wall seconds of ``clock`` (monotonic); Te in seconds; sample k is stamped k·Te.
"""

import math
import time

from . import interface, validation

__all__ = ['MeasurementIntake', 'RESYNC_RUN']

#: successive refused stamps, each one sample on, before the controller follows them
RESYNC_RUN = 2


class MeasurementIntake:
    """The sample gate of one controller and what it answers (module docstring).

    ``refusals``: the node's :class:`rgpc_ros.validation.Refusals` (counted under
    ``measurement``); ``warn(line)``: how a refusal or a resync is said (the node's logger);
    ``on_new_run()``: called when the plant's stamps went back (a restarted plant)."""

    def __init__(self, te, mode, y_abs_max, refusals, warn, on_new_run, clock=time.monotonic):
        self.te = te
        self.real_time = mode == 'real_time'
        self.y_abs_max = y_abs_max
        self.refusals = refusals
        self._warn = warn
        self._on_new_run = on_new_run
        self._clock = clock
        self._k_max = validation.k_max(te)
        self.gate = validation.SampleGate(validation.REAL_TIME_WINDOW if self.real_time
                                          else 1)
        #: wall time of the last measurement answered (while inactive: seen) — the plant's
        #: liveness, from which its silence is timed
        self.last_wall = clock()
        #: a well-formed measurement refused for its stamp, how many such stamps advanced by
        #: one sample in a row up to it, and whether it went back (a new run); or None
        self._candidate = None

    def reset(self):
        """Forget the samples answered (a cleaned-up controller starts from any sample)."""
        self.gate = validation.SampleGate(self.gate.window)

    def heard(self):
        """The plant is alive (a measurement seen, answered or not)."""
        self.last_wall = self._clock()

    def answered(self, k):
        """Sample ``k`` is answered: the gate moves on, the plant is alive, no resync is due."""
        self.gate.answered(k)
        self.last_wall = self._clock()
        self._candidate = None

    def window(self):
        """How far ahead of the last answered sample a measurement may be now (module
        docstring)."""
        if not self.real_time:
            return self.gate.window
        return self.gate.window + int((self._clock() - self.last_wall) / self.te)

    def checked(self, msg):
        """``(k, y, u_held)`` of a measurement to answer, or None when it is not answered
        (refused: counted, said through ``warn``)."""
        y = validation.accepted_measurement(msg.name, msg.position, msg.effort, self.y_abs_max)
        k = self._fast_sample(msg) if y is not None else None
        if k is not None:
            return k, y, float(msg.effort[0])
        y, k, refusal, expected = validation.verdict(
            lambda: self._values(msg), lambda: self._sample(msg))
        if refusal is None:                  # (the layout is checked: two efforts)
            return k, y, float(msg.effort[0])
        line = self.refusals.refuse('measurement', refusal)
        if line:
            self._warn(line)
        if expected:
            return k, math.nan, math.nan
        if y is not None and refusal.reason in ('stale', 'not_expected'):
            self._keep_candidate(msg, refusal.reason)
            if self.follow() is not None:
                return self.checked(msg)
        return None

    def follow(self):
        """The kept candidate to answer now, once RESYNC_AFTER s passed with no measurement
        answered (None: keep waiting): the gate starts again from it, and a stamp that went
        back starts a new run (``on_new_run``)."""
        if self._candidate is None or self._clock() - self.last_wall <= validation.RESYNC_AFTER:
            return None
        msg, run, went_back = self._candidate
        k = interface.sample_of(msg.header.stamp, self.te)
        if not (run >= RESYNC_RUN or (went_back and k == 0)):
            return None
        self._candidate = None
        if went_back:
            self._warn(f'sample {k} after {validation.RESYNC_AFTER} s with no measurement '
                       f'answered (last answered {self.gate.last}): the plant restarted, a new '
                       'run')
            self._on_new_run()
        else:
            self._warn(f'no measurement answered for {validation.RESYNC_AFTER} s: following '
                       'the plant\'s stamps again')
        self.gate.resync()
        return msg

    # -- the checks ------------------------------------------------------------------------
    def _fast_sample(self, msg):
        """The hot path: the sample index of a measurement the gate takes now, or None (then
        the full check runs)."""
        last = self.gate.last
        if last is None:
            return None
        k = interface.sample_of(msg.header.stamp, self.te)
        return k if last < k <= min(last + self.gate.window, self._k_max) else None

    def _values(self, msg):
        y, u_prev = validation.measurement(msg.name, msg.position, msg.effort)
        validation.measurement_values(y, u_prev, self.y_abs_max)
        return y

    def _sample(self, msg):
        k = validation.sample_index(msg.header.stamp.sec, msg.header.stamp.nanosec, self.te)
        self.gate.check(k, self.window())
        return k

    def _keep_candidate(self, msg, reason):
        """Keep a well-formed measurement refused for its stamp as the sample to follow after
        RESYNC_AFTER s of silence (module docstring)."""
        k = interface.sample_of(msg.header.stamp, self.te)
        prev = self._candidate
        advancing = prev is not None and k == interface.sample_of(prev[0].header.stamp,
                                                                  self.te) + 1
        self._candidate = (msg, prev[1] + 1 if advancing else 0, reason == 'stale')
