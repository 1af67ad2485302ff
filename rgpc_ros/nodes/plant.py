"""plant_node: the hydraulic actuator, simulated exactly under zero-order hold at Te.

Lock-step (default): sample k is published only when the command for sample k − 1 has been
applied, and the loop's time goes out on /clock every ``clock_every`` samples; the run is
deterministic and equals ``rgpc simulate`` sample for sample.  Real-time: a wall-clock timer at
Te samples the plant; a command that has not arrived by the next sample instant is counted late
(a missed deadline) and the actuator holds what ``timeout_action`` says (``hold_mean``: the
operating point of the last second's commands, their Hann-weighted mean, from the first late
sample; ``hold``, ``safe_output``: the last command until ``command_timeout``); samples before
the first command ever arrives are counted apart, as ``open_loop_samples`` (the controller
joins only with its law loaded, so they are rare).  When no command has been on time for
``command_timeout`` s (real-time default REAL_TIME_TIMEOUT_PERIODS·Te: a partition, a frozen or
dead controller) the plant says so once (``command_timeouts``) and ``timeout_action`` decides
what the actuator holds until the next on-time command: ``hold_mean`` (real-time default) the
operating point of the commands applied over the last second
(:func:`rgpc_ros.core.plant.operating_point` — the last command of a noisy law is one sample of
its noise: held for 2 s, one drove y from 1 to 2.2; their plain mean lets the noise through),
``hold`` the last command, ``safe_output`` the ``safe_output`` parameter.  The measurement
always reports the command held, so the controller resumes from it.  The counts end the ``run
complete`` log line.

Every command and disturbance sample is checked first (:mod:`rgpc_ros.validation`: joint
names, lengths, finite and bounded values, the expected sample, once); a refused one is
counted by reason, logged (throttled) and the loop goes on with the last good value.  The
counts go out on /rgpc/diagnostics every ``diagnostics_period`` samples (default: one second
of the loop's time), in both modes.  Disturbance samples come in windows (one message per
/rgpc/tick, every ``tick_every`` samples): per sample only the measurement goes out and the
command comes in.

``interface: ros2_control`` (doc/ros2-control.md): the plant is a rig's end — its state on
``state_topic`` as a ``joint_state_broadcaster`` gives it (the joint alone, stamped in ROS
time), commands from an effort ``forward_command_controller``'s Float64MultiArray
(:class:`~rgpc_ros.nodes.rig_io.RigEnd`); real time only, a command answering the state
published last.

Start: sample 0 goes out only when the controller (and the disturbance node) are there, matched
both ways, every subscriber seen on the plant's own topics is matched, and every node named in
``wait_for_nodes`` (e.g. the recorder) subscribes to every topic of ``wait_for_topics`` — all of
it for ``start_settle`` s on end.  Until then a log line every 2 s names who is missing; after
``start_timeout`` s (0 = wait for ever) the plant gives up without running.
"""

import math
import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rcl_interfaces.msg import ParameterDescriptor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from .. import interface, validation
from ..cdr import encode_clock
from ..core.plant import ContinuousPlant, ZOHSimulator, operating_point
from ..interface import CLOCK, COMMAND, DIAGNOSTICS, DISTURBANCE, MEASUREMENT, TICK
from ..validation import Refusals, Refused
from . import parameters, runtime, wire
from .commander import CLAIM_TIMEOUT, CommandClaim
from .graph import full_name
from .rig_io import RigEnd, declare_profile
from .qos import LOOP_QOS, WINDOW_QOS, loop_qos

__all__ = ['PlantNode', 'main']

#: default samples between /rgpc/tick messages (the disturbance node answers each with one
#: window message)
TICK_EVERY = 50
#: /clock goes out every sample by default: a recording then has the loop's time at every k
#: (a player or Foxglove can seek to any sample); ``clock_every`` > 1 amortizes it
CLOCK_EVERY = 1
#: wall seconds between checks whether the peers are there (start), and between the log
#: lines that say who is missing
START_POLL, WAIT_LOG_PERIOD = 0.02, 2.0
#: wall seconds between the diagnostics of a plant waiting to start (state ``starting``, no
#: commander): a controller that sees the plant learns from them that nobody holds the
#: actuator, instead of waiting PLANT_REPORT_WAIT for a running plant's report
START_REPORT_PERIOD = 0.25
#: real time: default ``command_timeout`` in sample periods
REAL_TIME_TIMEOUT_PERIODS = 5
#: what the actuator holds after ``command_timeout`` in real time (module docstring)
TIMEOUT_ACTIONS = ('hold_mean', 'hold', 'safe_output')
#: seconds of applied commands whose operating point (Hann-weighted mean) ``hold_mean`` holds
HOLD_MEAN_SECONDS = 1.0

#: samples of (k, y, u) and of sampling periods kept in memory by a plant that runs for ever
#: (``steps`` −1) when ``log_window`` is 0: 100 s at Te = 10 ms, ≈ 2 MB
LOG_WINDOW = 10_000
#: wall seconds between the plant's checks of a held foreign command (lock-step)
CLAIM_POLL = 0.1
#: lock-step: wall seconds between tries of a sample the middleware refused to publish (a
#: reliable keep-all reader that takes nothing — a frozen peer, a subscriber blocked in its
#: callback — fills the writer's history, and a publish then fails after blocking 0.1 s: the
#: plant died of that; now it retries the sample until the reader takes again)
PUBLISH_RETRY = 0.05
#: wall seconds the finished plant waits for its last messages to be acknowledged
FINAL_ACK_TIMEOUT = 2.0

#: the shared parameters the plant reads: the whole true plant (dead time included), the run's
#: length and the command/measurement bounds
_SHARED = parameters.fields_with_prefix('plant.', 'limits.') + ['scenario.duration']


def _is_node(info, name):
    """Whether a graph endpoint belongs to node ``name`` ('recorder' or '/ns/recorder')."""
    return name in (info.node_name, full_name(info))


class PlantNode(Node):
    """Plant simulator; see module docstring.  Constructor kwargs go to ``Node``."""

    def __init__(self, name='plant', **kwargs):
        super().__init__(name, **kwargs)
        window = self._declare_parameters(parameters.shared_params(self, _SHARED))
        self.refusals = Refusals()
        self._create_endpoints()
        self._start_state(window)

    def _declare_parameters(self, p):
        """The node's parameters (and the shared ones, ``p``) into attributes; returns how
        many samples the log keeps."""
        param = parameters.node_param
        self.profile = declare_profile(self)
        rig_profile = self.profile == 'ros2_control'
        self.mode = param(self, 'mode', 'real_time' if rig_profile else 'lock_step',
                          'lock_step or real_time (interface ros2_control: real_time only)',
                          ('lock_step', 'real_time'))
        if rig_profile and self.mode != 'real_time':
            raise ValueError('mode lock_step with interface ros2_control: a rig does not wait '
                             'for its commands, its loop runs in real time (mode:=real_time)')
        steps = param(self, 'steps', 0,
                      'samples to run; 0 = scenario.duration/Te + 1, −1 = for ever')
        self.use_dist = param(self, 'use_disturbance', True,
                              'wait for d, η from disturbance_node (false: d = η = 0)')
        tick = int(param(self, 'tick_every', 0, 'samples between /rgpc/tick messages (keep it '
                         'below the disturbance window); 0 = 50'))
        clock = int(param(self, 'clock_every', 0, 'lock-step: samples between /clock messages '
                          '(the loop\'s time); 0 = 1 (every sample)'))
        self.command_timeout = float(param(
            self, 'command_timeout', -1.0, 'wall seconds without a command: lock-step, before '
            'holding the last one and going on; real time, before timeout_action (0 = never; '
            f'−1 = lock-step never, real time {REAL_TIME_TIMEOUT_PERIODS} periods)'))
        self.timeout_action = param(self, 'timeout_action', 'hold_mean', 'real time, after '
                                    'command_timeout: hold the operating point (Hann-weighted '
                                    'mean) of the last second\'s commands, the last command, '
                                    'or safe_output', TIMEOUT_ACTIONS)
        self.safe_output = float(param(self, 'safe_output', 0.0, 'real time: the command '
                                       'after command_timeout with timeout_action safe_output'))
        self.diag_period = parameters.diagnostics_period(self, p['plant.te'])
        self.realtime_priority = parameters.realtime_priority(self)
        self.nan_samples = {int(k) for k in param(
            self, 'nan_samples', [-1], 'fault injection: samples whose measured output is NaN '
            '(a sensor dropout)') if k >= 0}
        self.wait_nodes = self._string_array(
            'wait_for_nodes', 'nodes that must subscribe to every wait_for_topics topic before '
            'sample 0 (e.g. [recorder]: the record is complete from k = 0)')
        self.wait_topics = self._string_array(
            'wait_for_topics', 'topics each wait_for_nodes node must subscribe to (empty = '
            f'{MEASUREMENT}, {COMMAND}, /clock; interface ros2_control: state_topic, '
            'command_topic)')
        self.start_timeout = float(param(self, 'start_timeout', 0.0, 'wall seconds to wait '
                                         'for the peers before giving up (0 = wait for ever)'))
        self.start_settle = float(param(self, 'start_settle', 0.25, 'wall seconds the peers '
                                        'must be there on end before sample 0'))
        self.claim_timeout = float(param(
            self, 'claim_timeout', CLAIM_TIMEOUT, 'wall seconds without a command from the '
            'commander holding the actuator before another may take it (doc/faults.md)'))
        log_window = int(param(self, 'log_window', 0, 'samples of (k, y, u) and sampling '
                               f'periods kept in memory (0 = the whole run; {LOG_WINDOW} '
                               'when steps is −1)'))
        self.te = p['plant.te']
        if self.command_timeout < 0:
            self.command_timeout = (REAL_TIME_TIMEOUT_PERIODS * self.te
                                    if self.mode == 'real_time' else 0.0)
        self._u_bounds = (p['limits.u_min'], p['limits.u_max'], p['limits.u_abs_max'])
        self.y_abs_max = p['limits.y_abs_max']
        self.n_steps = int(round(p['scenario.duration'] / self.te)) + 1 if steps == 0 else steps
        self.tick_every = tick if tick > 0 else TICK_EVERY
        self.clock_every = clock if clock > 0 else CLOCK_EVERY
        self.sim = ZOHSimulator(ContinuousPlant.from_params(p), self.te)
        return log_window if log_window > 0 else (
            self.n_steps if self.n_steps >= 0 else LOG_WINDOW)

    def _create_endpoints(self):
        """Publishers and subscriptions of the loop's topics (``interface: ros2_control``:
        the rig's state and command, :class:`~rgpc_ros.nodes.rig_io.RigEnd`), the command
        claim."""
        self.rig = None
        if self.profile == 'ros2_control':
            self.rig = RigEnd(self, self.te, self._u_bounds, self.refusals, self._on_rig_command)
            self.pub_meas, self.sub_cmd = self.rig.pub, self.rig.sub
            self.loop_topics = (self.rig.state_topic, self.rig.command_topic)
        else:
            self.pub_meas = self.create_publisher(JointState, MEASUREMENT,
                                                  loop_qos(self.mode, reader=False))
            self.sub_cmd = self.create_subscription(
                JointState, COMMAND,
                self._on_command_data, loop_qos(self.mode, reader=True), raw=True)
            self.loop_topics = (MEASUREMENT, COMMAND)
        self.wait_topics = self.wait_topics or (
            list(self.loop_topics) + ([] if self.rig else [CLOCK]))
        self.pub_tick = self.create_publisher(Header, TICK, LOOP_QOS)
        self._tick_msg = Header()
        self.pub_clock = self.create_publisher(Clock, CLOCK, LOOP_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, LOOP_QOS)
        self._cmd_layout = wire.COMMAND_LAYOUT    # the holder's, read fastest
        self.claim = CommandClaim(self._command_publishers, self.claim_timeout)
        self._held_foreign = None    # lock-step: a second commander's answer to the sample
        self.sub_dist = self.create_subscription(JointState, DISTURBANCE, self._on_disturbance,
                                                 WINDOW_QOS)

    def _start_state(self, window):
        """The run's state before sample 0 (the log keeps ``window`` samples), its timers."""
        self.k = 0
        self.u = 0.0                 # command held by the actuator
        self.dist = {}               # sample → (d, η), at most DISTURBANCE_AHEAD_MAX ahead
        self._last_dist = (0.0, 0.0)  # last good (d, η): used when a sample is missing
        self._diag_sent = {}
        # starting | await_disturbance | await_command (lock-step) | running (real time) | done
        # | failed (a peer never came: the run did not start)
        self.state = 'starting'
        self.log = deque(maxlen=window)    # (k, y_measured, y, u), the last ``window``
        self.stats = {'late_commands': 0, 'open_loop_samples': 0, 'missed_commands': 0,
                      'command_timeouts': 0, 'bad_commands': 0, 'missing_disturbance': 0,
                      'publish_failures': 0,
                      'periods': deque(maxlen=window)}
        self._pending_y = None
        self._unsent = []            # lock-step: (publisher, message, topic) still to go out
        self._latest_cmd = None      # (k, u) received in real time
        self._last_cmd_wall = time.monotonic()
        self._timed_out = False      # real time: past command_timeout, until a command is on time
        self._applied = deque(maxlen=max(1, round(HOLD_MEAN_SECONDS / self.te)))  # (real time)
        self._held = None            # hold_mean's value while no command is on time
        self._t_prev = None
        self._start_timer = self.create_timer(START_POLL, self._try_start)
        if self.mode == 'lock_step' and self.command_timeout > 0:
            self.create_timer(min(0.1, self.command_timeout / 4), self._check_timeout)
        if self.mode == 'lock_step':
            self.create_timer(CLAIM_POLL, self._check_held_foreign)
            self.create_timer(PUBLISH_RETRY, self._maybe_measure)
        self._last_wait_log = time.monotonic()
        self._start_report_at = -math.inf
        self._wait_t0 = time.monotonic()
        self._ready_since = None
        self.start_error = None       #: why the plant gave up waiting for its peers
        self.finished = Future()       #: done when the run is complete (spin on it)

    def _string_array(self, name, description):
        value = self.declare_parameter(name, Parameter.Type.STRING_ARRAY,
                                       ParameterDescriptor(description=description,
                                                           read_only=True)).value
        return [v for v in (value or []) if v]

    # -- start ---------------------------------------------------------------------------------
    def missing_peers(self):
        """What the start still waits for, in words (empty: ready).

        Graph queries go by endpoint info (they follow topic remapping; rclpy's
        count_publishers does not).  Both directions must be matched: a sample sent on a
        volatile topic before its writer matched a reader is lost to that reader, and in
        lock-step a lost tick, disturbance or command would stall the loop."""
        missing = []
        state_topic, command_topic = self.loop_topics
        if self.sub_cmd.get_publisher_count() == 0:
            missing.append(f'a publisher of {command_topic} (controller)')
        if self.use_dist and self.sub_dist.get_publisher_count() == 0:
            missing.append(f'a publisher of {DISTURBANCE} (disturbance node)')
        # a node that answers the plant subscribes to what it sends it (a foreign publisher
        # on the answer topic that does not listen — a logger, a hostile peer — is no peer
        # and must not hold the start up)
        peers = [(command_topic, state_topic)] + ([(DISTURBANCE, TICK)] if self.use_dist else [])
        for answer, ask in peers:
            subs = self.get_subscriptions_info_by_topic(ask)
            pubs = [full_name(p) for p in self.get_publishers_info_by_topic(answer)]
            if pubs and not any(_is_node(i, name) for name in pubs for i in subs):
                missing.append(f'{" or ".join(pubs)} (subscription on {ask})')
        own = {state_topic: self.pub_meas, CLOCK: self.pub_clock, TICK: self.pub_tick}
        for topic, pub in own.items():
            seen = len(self.get_subscriptions_info_by_topic(topic))
            if pub.get_subscription_count() < seen:
                missing.append(f'{topic}: {pub.get_subscription_count()} of {seen} '
                               'subscribers matched')
        for node in self.wait_nodes:
            lacking = [t for t in self.wait_topics if not any(
                _is_node(i, node) for i in self.get_subscriptions_info_by_topic(t))]
            if lacking:
                missing.append(f'{node} (subscription on {", ".join(lacking)})')
        return missing

    def _try_start(self):
        if self.state != 'starting':
            return
        now = time.monotonic()
        if now - self._start_report_at >= START_REPORT_PERIOD:
            self._start_report_at = now
            self.publish_diagnostics()
        missing = self.missing_peers()
        if missing:
            self._ready_since = None
            if self.start_timeout > 0 and now - self._wait_t0 > self.start_timeout:
                self.start_error = (f'gave up after {self.start_timeout:g} s waiting for '
                                    + '; '.join(missing))
                self.get_logger().error(self.start_error)
                self._start_timer.cancel()
                self.state = 'failed'
                self.finished.set_result(None)
            elif now - self._last_wait_log > WAIT_LOG_PERIOD:
                self._last_wait_log = now
                self.get_logger().info('waiting for ' + '; '.join(missing))
            return
        if self._ready_since is None:
            self._ready_since = now
        if now - self._ready_since < self.start_settle:
            return
        self._start_timer.cancel()
        if self.wait_nodes:
            self.get_logger().info(f'starting: {", ".join(self.wait_nodes)} subscribed to '
                                   f'{", ".join(self.wait_topics)}')
        if self.mode == 'lock_step':
            self._begin_sample()
        else:
            note = runtime.prepare_real_time(self.realtime_priority)
            if note:
                self.get_logger().info(note)
            self._last_cmd_wall = time.monotonic()
            self.state = 'running'
            self.create_timer(self.te, self._real_time_sample)

    def _begin_sample(self):
        k = self.k
        self._unsent = []
        if k % self.clock_every == 0:
            self._unsent.append((self.pub_clock, encode_clock(*interface.stamp_parts(k, self.te)),
                                 CLOCK))
        if k % self.tick_every == 0:
            self._unsent.append((self.pub_tick, self._tick_message(), TICK))
        self.state = 'await_disturbance'
        self._maybe_measure()

    def _maybe_measure(self):
        """Lock-step: sample k's /clock and tick, then — once its disturbance is there — its
        measurement.  What the middleware refuses is tried again every PUBLISH_RETRY s (the
        retry timer), in order, so no reader misses a sample and no peer stalls the plant for
        good."""
        if self.state != 'await_disturbance':
            return
        while self._unsent:
            if not self._publish(*self._unsent[0]):
                return
            self._unsent.pop(0)
        if self.use_dist and self.k not in self.dist:
            return
        d, eta = self.dist.get(self.k, (0.0, 0.0))
        if not self._publish_measurement(d, eta):
            return
        self.dist.pop(self.k, None)
        self._sample_done()
        self.state = 'await_command'
        self._last_cmd_wall = time.monotonic()

    def _publish(self, pub, msg, topic):
        """Publish; False when the middleware refuses (counted as ``publish_failures``,
        logged throttled) — never raised: a peer that takes nothing must not kill the plant."""
        try:
            pub.publish(msg)
            return True
        except _rclpy.RCLError as exc:
            self.stats['publish_failures'] += 1
            self.get_logger().warning(
                f'could not publish {topic} for sample {self.k} ({exc}); a reliable reader '
                f'takes nothing? retrying (total {self.stats["publish_failures"]})'
                if self.mode == 'lock_step' else
                f'could not publish {topic} for sample {self.k} ({exc}): sample lost (total '
                f'{self.stats["publish_failures"]})', throttle_duration_sec=2.0)
            return False

    def _publish_measurement(self, d, eta):
        y = self.sim.output() + d
        ym = math.nan if self.k in self.nan_samples else y + eta
        self._pending_y = (ym, y)
        if self.rig is not None:          # effort: the command the actuator holds
            return self._publish(self.pub_meas, self.rig.state(self.k, ym, self.u),
                                 self.rig.state_topic)
        sec, nanosec = interface.stamp_parts(self.k, self.te)
        # effort: the command the actuator holds, u(k − 1)
        return self._publish(self.pub_meas, wire.MEASUREMENT_LAYOUT.pack(
            sec, nanosec, position=(ym, y), effort=(self.u, self.u)), MEASUREMENT)

    # -- what comes in -------------------------------------------------------------------------
    def _stamp(self, msg):
        return validation.sample_index(msg.header.stamp.sec, msg.header.stamp.nanosec,
                                       self.te)

    def _refuse(self, what, exc):
        line = self.refusals.refuse(what, exc)
        if line:
            self.get_logger().warning(line)

    def _disturbance_window(self, msg):
        """First sample index of a disturbance window if the plant still needs it: not all
        past (samples the plant has passed are dropped), its first not stored already, its
        last at most DISTURBANCE_AHEAD_MAX ahead."""
        k = self._stamp(msg)
        last = k + max(1, len(msg.name) // 2) - 1
        if last < self.k:
            raise Refused('late', f'disturbance sample {last} arrived after the plant passed '
                          f'it (sample {self.k})')
        if k in self.dist:
            raise Refused('duplicate', f'disturbance sample {k} is held already')
        if last > self.k + validation.DISTURBANCE_AHEAD_MAX:
            raise Refused('too_far_ahead', f'disturbance sample {last} is more than '
                          f'{validation.DISTURBANCE_AHEAD_MAX} samples ahead of {self.k}')
        return k

    def _on_disturbance(self, msg):
        values, k, refusal, _ = validation.verdict(
            lambda: validation.disturbance_window(msg.name, msg.position, self.y_abs_max),
            lambda: self._disturbance_window(msg))
        if refusal is not None:
            self._refuse('disturbance', refusal)
            return
        dist, first = self.dist, self.k
        for i, v in enumerate(values):
            if k + i >= first:
                dist[k + i] = v
        if self.mode == 'lock_step':
            self._maybe_measure()

    def _command_sample(self, msg):
        """Sample index of a command if it answers the last measurement, once."""
        k = self._stamp(msg)
        if self.mode == 'real_time':
            want = self.k - 1            # the measurement published last
            if self._latest_cmd is not None and self._latest_cmd[0] == k:
                raise Refused('duplicate', f'command for sample {k} was taken already')
            if k < want:
                raise Refused('stale', f'command for sample {k} after the plant passed it '
                              f'(sample {want})')
        else:
            want = self.k if self.state == 'await_command' else None
            if k < self.k:
                raise Refused('duplicate' if k == self.k - 1 else 'stale',
                              f'command for sample {k}, applied already (plant at {self.k})')
        if k != want:
            raise Refused('not_expected', f'command for sample {k}, no measurement {k} '
                          f'is waiting for one (plant at {self.k})')
        return k

    def _on_command_data(self, data):
        msg = wire.joint_state(data, self._cmd_layout)
        if msg is None:
            self._refuse('command', Refused('malformed', f'{len(data)} bytes that are no '
                                            'sensor_msgs/JointState'))
            return
        self._on_command(msg)

    def _command_publishers(self):
        return [full_name(i) for i in self.get_publishers_info_by_topic(self.sub_cmd.topic_name)]

    def _claimed(self, msg):
        """Whether ``msg`` comes from the commander holding the actuator (the first one, or
        the next once it has gone: :class:`~rgpc_ros.nodes.commander.CommandClaim`); a
        second commander's command is refused, counted and its node named."""
        identity = str(msg.header.frame_id)
        ok, note = self.claim.check(identity)
        if note and ok:
            self.get_logger().info(note)
        elif note:
            self.get_logger().warning(note)
        if ok:
            self._cmd_layout = wire.command_layout(identity)
            return True
        self._refuse('command', Refused('second_commander', f'command from '
                                        f'{identity or "(no identity)"}: '
                                        f'{self.claim.holder or "(no identity)"} holds the '
                                        'actuator'))
        return False

    def _check_held_foreign(self):
        """Lock-step: a second commander's answer to the sample the plant waits for is
        applied once the holder's claim lapses (a restarted controller answers each sample
        once; without this the plant would wait for ever)."""
        msg = self._held_foreign
        if msg is None or not self.claim.lapsed():
            return
        self._held_foreign = None
        if self.state == 'await_command' and self._stamp_or_none(msg) == self.k:
            self._on_command(msg)

    def _stamp_or_none(self, msg):
        try:
            return self._stamp(msg)
        except Refused:
            return None

    def _on_command(self, msg):
        if self.mode == 'lock_step' and self.state == 'await_command' and \
                msg.header.frame_id == self.claim.holder:
            # the hot path: the holder's expected command, well formed, within the limits
            u = validation.accepted_command(msg.name, msg.position, msg.effort, *self._u_bounds)
            st = msg.header.stamp
            if u is not None and st.sec * 1_000_000_000 + st.nanosec == \
                    interface.stamp_ns(self.k, self.te):
                self.claim.check(self.claim.holder)
                self._apply_and_advance(u)
                return
        u, k, refusal, expected = validation.verdict(
            lambda: validation.command(msg.name, msg.position, msg.effort, *self._u_bounds),
            lambda: self._command_sample(msg))
        # a command that would act, or a copy of a sample taken already, from another
        # identity than the holder's: a second commander
        acts = refusal is None or expected or (
            refusal.reason in ('duplicate', 'stale') and msg.header.frame_id != self.claim.holder)
        if acts and not self._claimed(msg):
            if self.mode == 'lock_step' and expected:
                self._held_foreign = msg
            return
        if refusal is not None:
            self._refuse('command', refusal)
            if not expected:
                return
            self.stats['bad_commands'] += 1
            u = self.u                   # answered: hold the last good command
        if self.mode == 'real_time':
            self._latest_cmd = (k, u)
            return
        self._apply_and_advance(u)

    def _on_rig_command(self, u):
        """A checked command of the ros2_control profile: no stamp, no identity (a
        forward_command_controller holds the last one) — it answers the state published
        last, and is on time when it came before the next sample."""
        self._latest_cmd = (self.k - 1, u)

    def _apply_and_advance(self, u):
        self.u = u
        ym, y = self._pending_y
        self.log.append((self.k, ym, y, u))
        self.sim.advance(u)
        self.k += 1
        if 0 <= self.n_steps <= self.k:
            self._finish()
            return
        self._begin_sample()

    def _check_timeout(self):
        if self.state == 'await_command' and \
                time.monotonic() - self._last_cmd_wall > self.command_timeout:
            self.stats['missed_commands'] += 1
            self.get_logger().warning(f'no command for sample {self.k} within '
                                      f'{self.command_timeout} s: holding u = {self.u:.4g}')
            self._apply_and_advance(self.u)

    # -- real time -----------------------------------------------------------------------------
    def _real_time_sample(self):
        now = time.monotonic()
        if self._t_prev is not None:
            self.stats['periods'].append(now - self._t_prev)
        self._t_prev = now
        if self.k > 0:
            cmd = self._latest_cmd
            if cmd is not None and cmd[0] == self.k - 1:
                self.u = cmd[1]
                self._applied.append(self.u)
                self._held = None
                self._last_cmd_wall = now
                if self._timed_out:
                    self._timed_out = False
                    self.get_logger().info(f'commands back at sample {self.k - 1}: resuming')
            elif cmd is None:
                self.stats['open_loop_samples'] += 1
            else:
                self.stats['late_commands'] += 1
                if self.timeout_action == 'hold_mean' and self._applied:
                    # from the first sample without its command, not only after the timeout:
                    # one noise sample of an aggressive law held more periods kicks the actuator
                    # (the paper's robustified law under its noise: held 4–5 periods before the
                    # mean, y went to 2.3–2.7 during a 2 s freeze; 0.035–0.42 with the operating
                    # point at once — what is left is the plant's slow mode, doc/multi-host.md)
                    self.u = self._held_mean()
                self._real_time_timeout(now)
            ym, y = self._pending_y
            self.log.append((self.k - 1, ym, y, self.u))
            self.sim.advance(self.u)
        if 0 <= self.n_steps <= self.k:
            self._finish()
            return
        if self.k % self.tick_every == 0:
            self._publish(self.pub_tick, self._tick_message(), TICK)
        d, eta = (0.0, 0.0)
        if self.use_dist:
            if self.k in self.dist:
                d, eta = self._last_dist = self.dist.pop(self.k)
            else:
                self.stats['missing_disturbance'] += 1
                d, eta = self._last_dist[0], 0.0       # last good load, no noise
        self._publish_measurement(d, eta)
        self._sample_done()
        self.k += 1

    def _held_mean(self):
        """The operating point of the commands applied on time over the last
        HOLD_MEAN_SECONDS (:func:`rgpc_ros.core.plant.operating_point`: their Hann-weighted
        mean), computed once per hold."""
        if self._held is None:
            self._held = operating_point(self._applied)
        return self._held

    def _real_time_timeout(self, now):
        """No on-time command for ``command_timeout`` s: say so once, and from then on hold
        what ``timeout_action`` says until a command is on time again."""
        if self.command_timeout <= 0 or now - self._last_cmd_wall <= self.command_timeout:
            return
        if not self._timed_out:
            self._timed_out = True
            self.stats['command_timeouts'] += 1
            if self.timeout_action == 'safe_output':
                self.u = self.safe_output
            elif self.timeout_action == 'hold_mean' and self._applied:
                self.u = self._held_mean()
            self.get_logger().warning(f'no command on time for {self.command_timeout:g} s '
                                      f'(sample {self.k - 1}): holding u = {self.u:.4g} '
                                      f'({self.timeout_action})')

    # -- what goes out -------------------------------------------------------------------------
    def _tick_message(self):
        msg = self._tick_msg
        interface.set_stamp(msg.stamp, self.k, self.te)
        msg.frame_id = str(self.k)
        return msg

    def _sample_done(self):
        if self.k % self.diag_period == 0 and self.k > 0:
            self.publish_diagnostics()

    def counts(self):
        """Counters: misses, bad commands, refusals by ``refused.<what>.<reason>``."""
        return {'samples': self.k, **{k: v for k, v in self.stats.items() if k != 'periods'},
                **self.refusals.as_dict()}

    def publish_diagnostics(self):
        """The counters on /rgpc/diagnostics (status ``rgpc/plant``): WARN when a count
        changed since the last report; ``state`` (``done`` once the run is complete: a
        recorder closes its file on it), the ``commander`` holding the actuator and the
        ``second_commanders`` refused."""
        counts = self.counts()
        changed = any(v != self._diag_sent.get(k, 0) for k, v in counts.items()
                      if k != 'samples')
        self._diag_sent = counts
        second = self.claim.second_commanders()
        if self.state == 'done':
            message = f'run complete: {self.k} samples'
        elif self.state == 'starting':
            message = f'{self.mode}, waiting for its peers to start'
        else:
            message = f'{self.mode}, sample {self.k}' + (
                ': misses or refusals since the last report' if changed else '')
        if second and changed:
            message += f'; second commander {", ".join(second)} refused'
        st = DiagnosticStatus(level=DiagnosticStatus.WARN if changed else DiagnosticStatus.OK,
                              name=interface.PLANT_STATUS, hardware_id='actuator',
                              message=message)
        extra = {'mode': self.mode, 'state': self.state,
                 interface.PLANT_HOLDER_KEY: self.claim.holder or '',
                 'second_commanders': ' '.join(second)}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in {**extra, **counts}.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = interface.stamp_of(self.k, self.te)
        self._publish(self.pub_diag, arr, DIAGNOSTICS)

    def _finish(self):
        if self.state != 'done':
            self.state = 'done'
            counts = ', '.join(f'{k} {v}' for k, v in self.stats.items() if k != 'periods')
            self.get_logger().info(f'run complete: {self.k} samples; {counts}')
            self.publish_diagnostics()
            self.finished.set_result(self.k)

    @property
    def done(self):
        return self.state == 'done'

    @property
    def exit_code(self):
        """The plant process's exit code: 0 after a complete run, 1 when it gave up
        waiting for its peers."""
        return 1 if self.state == 'failed' else 0

    def drain(self, executor):
        """Before the process ends: wait (at most FINAL_ACK_TIMEOUT s) until every reader
        has acknowledged what the plant sent (reliable samples still in the writer are lost
        when the process exits)."""
        del executor
        t_end = time.monotonic() + FINAL_ACK_TIMEOUT
        for pub in (self.pub_meas, self.pub_tick, self.pub_clock, self.pub_diag):
            left = t_end - time.monotonic()
            if left <= 0 or not pub.wait_for_all_acked(Duration(seconds=left)):
                self.get_logger().warning('not every reader acknowledged the last samples '
                                          f'within {FINAL_ACK_TIMEOUT:g} s')
                return


def _finished(nodes):
    return nodes[0].finished.done()


def main(args=None):
    """plant_node: exits when the run is complete (0; ``steps`` −1 runs for ever), when it
    gave up waiting for its peers (1) or on Ctrl-C/SIGTERM."""
    return runtime.run([PlantNode], args, until=_finished)


if __name__ == '__main__':
    raise SystemExit(main())
