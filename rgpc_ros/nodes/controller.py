"""controller_node: runs the primary GPC, a robustified GPC or the H∞ law.

The law is chosen by the parameter ``law`` and loaded only from the design service
(/rgpc/get_law) — at start, and again whenever the design server announces a design whose
identity (``design_id``: content hash and the server's start time) differs from the one it
runs, whatever the version counter says (a restarted server counts from 1 again).
Switching through the standard set_parameters service is **bumpless** in the output: every
served law runs all the time, conditioned on the applied command (observer form), and a switch
blends the command from the old law to the new over a short window
(:class:`rgpc_ros.core.switching.LawSwitcher`); a reloaded design, leaving the safe output and a
restart mid-run are the same transfer.  An unknown law, or one the server does not provide, is
refused with the reason and the loop goes on with the law it had.

The controller subscribes to the measurement only once its law is loaded (the plant starts
only when it is there both ways, so no run begins open loop while the design is fetched).
Per sample: measurement k in → u(k) = law(y(k), w(k + lead)) → command k out (JointState:
position = reference w(k), effort = u(k)).  Reference and limits come from the shared
parameters (``scenario.reference.*``, ``limits.*``).

Each measurement is checked first (:class:`rgpc_ros.intake.MeasurementIntake`, with
:mod:`rgpc_ros.validation`'s checks).  Wrong joint names or lengths, or a stamp that is not
the sample to answer now (``mode`` lock_step: exactly the next one; real_time: after the last
answered and at most REAL_TIME_WINDOW ahead; a sample answered before never again), are
refused, counted by reason, logged (throttled) and not answered.  A non-finite or
out-of-bounds value (``limits.y_abs_max``) at the expected sample holds the last command, is
counted, and the law resumes on the next good sample.  When no measurement was answered for
RESYNC_AFTER s, well-formed stamps that went back — k = 0, or advancing one by one — are a
new run (a restarted plant: every law starts anew, at rest), and stamps that advance one by
one beyond the window are followed whatever their value.

Real time answers the newest sample, never a backlog (doc/multi-host.md): the measurement is
read best effort keep-last (:func:`rgpc_ros.nodes.qos.loop_qos`), and each callback first takes
every measurement still waiting and answers only the newest acceptable one (the others are
counted as ``stale_measurements``; every law still learns their y and the command held, nothing
is sent for them).  After a silence — a partition, a frozen controller — the
window ahead grows by the samples the plant's clock ran through meanwhile, so the current
sample is answered at once; the laws learn the command the plant reports it held and advance
through the gap, or, after more than GAP_MAX samples, start anew at the operating point
(:class:`rgpc_ros.core.controller.Controller`).  ``measurement_timeout`` defaults to
REAL_TIME_SILENCE_PERIODS·Te in real time (off in lock-step).

**Profiles** (``interface``): ``rgpc`` (the above, the default) or ``ros2_control``: a rig's
JointState in, Float64MultiArray command out, the reference on ``~/reference``, one sample per
state message or on a timer at Te (:mod:`rgpc_ros.nodes.rig_io`, doc/ros2-control.md).

**A managed node** (``rclpy.lifecycle``, the standard ``~/get_state``, ``~/change_state``,
``~/get_available_transitions`` services, as ros2_control controllers are): *configure*
fetches the laws from the design service and logs the active law's verdict and margins (disk
margin included) when they arrive; *activate* starts commanding — after a deactivate, through
the same blend as leaving the safe output (bumpless from the held command the state carries,
or the last one sent); *deactivate* stops commanding at once; while inactive every law
follows the plant sample by sample in observer form, with the command held applied (the last
one sent, or ``safe_output``, sent once, with ``deactivate_safe_output``), so that an activate
after any time, whatever the plant did meanwhile, starts from the plant's present, not from
the memory of the deactivate (:meth:`rgpc_ros.core.controller.Controller.track`); *cleanup*
forgets the laws; *shutdown* from any state.
``autostart`` (default true) configures and activates at start: ``ros2 run`` as before;
``autostart: false`` waits in *unconfigured*.

One commander per actuator (doc/faults.md): every command carries the controller's identity
(:mod:`rgpc_ros.nodes.commander`; :class:`~rgpc_ros.nodes.commander.CommanderWatch` decides
when it may join).  A controller that finds another publisher on its command
topic when its law is ready does not join the loop: it names it (log and diagnostics, WARN)
and waits until it has gone — or, with ``take_over`` true, commands anyway (the plant hands
the actuator over once the holder is silent or gone).  A controller already commanding goes
on and names the newcomer.

Announcements on /rgpc/design are read defensively and every fetch of the design service is
bounded (:class:`rgpc_ros.nodes.design_client.DesignClient`): a refused announcement is
counted (``refused.design.<reason>``) and logged; a design_id the service does not serve is
fetched at most DESIGN_FETCH_TRIES times, then ignored until another one is announced, and
fetches after a failed one back off (up to ``retry_max``), so a flood of forged
announcements cannot make the controller hammer the service.
"""

import math
import time
from collections import deque

import numpy as np

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rcl_interfaces.msg import SetParametersResult
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from ..core.controller import HISTORY_DEFAULT, Controller
from ..core.simulate import limits_from, scenario_from
from ..core.laws import LAW_NAMES
from ..intake import MeasurementIntake
from ..rig import HeldReference
from .. import interface, validation
from ..interface import COMMAND, DIAGNOSTICS, GET_LAW, MEASUREMENT
from . import parameters, runtime, wire
from .commander import CommanderWatch, commander_identity
from .design_client import DesignClient
from .graph import wait_matched
from .qos import LOOP_QOS, loop_qos
from .rig_io import RigIO, declare_profile

__all__ = ['ControllerNode', 'main']

_SHARED = ['plant.te'] + parameters.fields_with_prefix('scenario.', 'limits.')
#: wall seconds the first command waits for every subscriber of the command (the plant, a
#: recorder) to match its writer: a sample written before a match never reaches that reader,
#: and on a loaded machine matching has taken more than 2 s (a recording missed 1429 commands)
FIRST_COMMAND_MATCH_TIMEOUT = 10.0
#: wall seconds between checks for a design to fetch and for a silent plant
POLL_PERIOD = 0.05
#: how many compute times the diagnostics summarize
COMPUTE_WINDOW = 1000
#: real time: default ``measurement_timeout`` in sample periods
REAL_TIME_SILENCE_PERIODS = 20
#: wall seconds between the diagnostics of a controller waiting for another commander to go
WAITING_DIAGNOSTICS = 1.0


class ControllerNode(LifecycleNode):
    """See module docstring: the ROS adapter (parameters, topics, lifecycle, diagnostics) of
    :class:`rgpc_ros.core.controller.Controller`, which holds the laws; which measurement is
    answered is :class:`~rgpc_ros.intake.MeasurementIntake`'s, the design service
    :class:`~rgpc_ros.nodes.design_client.DesignClient`'s, who may command
    :class:`~rgpc_ros.nodes.commander.CommanderWatch`'s.  Constructor kwargs go to ``Node``."""

    def __init__(self, name='controller', **kwargs):
        super().__init__(name, **kwargs)
        p = parameters.shared_params(self, _SHARED)
        law_name, history, retry_max, take_over = self._declare_parameters(p)
        self.refusals = validation.Refusals()
        self.intake = MeasurementIntake(self.te, self.mode, self.y_abs_max, self.refusals,
                                        self.get_logger().warning, self._new_run)
        self.scenario = scenario_from(p)
        self.rig = None
        if self.profile == 'ros2_control':
            # the reference: the scenario's until one arrives on ~/reference, then held
            self.scenario = HeldReference(self.scenario)
            self.rig = RigIO(self, self.te, self.y_abs_max, self.refusals, self._on_rig_sample,
                             reference=self.scenario, stale_after=self.timeout)
        self._limits, self._history_samples = limits_from(p), history
        self.core = Controller(self.scenario, self.te, self._limits, history)
        self.core.law_name = law_name
        self._configured = self._active = False
        #: the command the actuator holds while inactive (the last sent, or safe_output)
        self._held = 0.0
        self._cmd_matched = False
        self._counts = {'samples': 0, 'switches': 0, 'reloads': 0, 'rejected_switches': 0,
                        'plant_silent': 0, 'stale_measurements': 0}
        self.compute = deque(maxlen=COMPUTE_WINDOW)     # compute times of the last samples [s]
        self.plant_silent = False
        self._last_poll = time.monotonic()
        #: the plant's silence is timed from the later of the last measurement and the end of a
        #: stall of this process (frozen, starved: the silence was this controller's own)
        self._silence_from = self._last_poll
        self.switch_log = []           # (first sample run by the new law, old, new)
        self._create_endpoints(take_over, retry_max)
        if self.autostart:
            self.trigger_configure()
            self.trigger_activate()

    def _declare_parameters(self, p):
        """The node's parameters (and the shared ones, ``p``) into attributes; returns those
        used only to build its parts: (law, history_samples, retry_max, take_over)."""
        param = parameters.node_param
        law_name = param(self, 'law', 'robustified', 'control law to run', LAW_NAMES,
                         read_only=False)
        history = int(param(self, 'history_samples', HISTORY_DEFAULT,
                            'samples of u, y kept to seed a law at a switch'))
        self.timeout = float(param(
            self, 'measurement_timeout', -1.0, 'wall seconds without a measurement before '
            'going to safe_output (0 = off; −1 = lock-step off, real time '
            f'{REAL_TIME_SILENCE_PERIODS} periods)'))
        self.safe_output = float(param(self, 'safe_output', 0.0,
                                       'command sent while the plant is silent'))
        self.diag_period = parameters.diagnostics_period(self, p['plant.te'])
        retry_max = float(param(self, 'retry_max', 5.0,
                                'longest wait between design-service retries [s]'))
        self.mode = param(self, 'mode', 'lock_step', 'the plant\'s mode: which measurement '
                          'stamps are expected (lock_step: exactly the next sample)',
                          ('lock_step', 'real_time'))
        self.realtime_priority = parameters.realtime_priority(self)
        take_over = bool(param(self, 'take_over', False, 'command even while another '
                               'publisher is on the command topic (doc/faults.md)'))
        self.te = p['plant.te']
        if self.timeout < 0:
            self.timeout = REAL_TIME_SILENCE_PERIODS * self.te if self.mode == 'real_time' \
                else 0.0
        self.y_abs_max = p['limits.y_abs_max']
        self.profile = declare_profile(self)
        self.autostart = bool(param(self, 'autostart', True, 'configure and activate at '
                                    'start (false: wait in unconfigured for a lifecycle '
                                    'transition)'))
        self.deactivate_safe_output = bool(param(
            self, 'deactivate_safe_output', False, 'on deactivate, send safe_output once '
            '(else the rig keeps the last command)'))
        return law_name, history, retry_max, take_over

    def _create_endpoints(self, take_over, retry_max):
        """Parameter callbacks, the command and diagnostics publishers, the commander watch,
        the design service's client, the poll timer (the measurement is subscribed to once a
        law runs: :meth:`_join_loop`)."""
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.pub_cmd = self.create_publisher(JointState, COMMAND,
                                             loop_qos(self.mode, reader=False))
        self.identity = commander_identity(self)   #: carried in every command's frame_id
        self._cmd_layout = wire.command_layout(self.identity)
        self.commanders = CommanderWatch(self, self.identity, COMMAND, MEASUREMENT, take_over)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS,
                                 self.commanders.on_plant_report, LOOP_QOS)
        self._waiting_diag_at = -math.inf
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, LOOP_QOS)
        self.sub_meas = None           # the measurement subscription, once a law can answer
        self.design = DesignClient(self, self.refusals, lambda: bool(self.specs),
                                   self._on_laws, retry_max)
        self.create_timer(POLL_PERIOD, self._poll)

    @property
    def law_name(self):
        """The law asked for (``law``), running once it is served."""
        return self.core.law_name

    @property
    def specs(self):
        """Law → runtime spec, as loaded from the design service."""
        return self.core.specs

    @property
    def law(self):
        """The RuntimeLaw driving the actuator, or None before a law runs."""
        return self.core.law

    @property
    def version(self):
        """Version counter of the loaded design (as the design server numbers them)."""
        return self.design.version

    @property
    def design_id(self):
        """Identity of the loaded design ('' before one is loaded)."""
        return self.design.design_id

    @property
    def counts(self):
        """Every count the diagnostics carry: the node's and the laws' (core)."""
        return {**self._counts, 'design_fetches': self.design.fetches, **self.core.counts}

    # -- laws from the design service, the plant's silence ------------------------------------
    def _poll(self):
        now = time.monotonic()
        self._watch_commanders(now)
        # the controller itself did not run (frozen, starved): not a silence of the plant's
        if now - self._last_poll > max(self.timeout, 4 * POLL_PERIOD):
            self._silence_from = now
        self._last_poll = now
        msg = self.intake.follow()
        if msg is not None:
            self._on_measurement(msg)
        self.design.poll(now)
        if self.timeout > 0 and self.core.last_k >= 0 and self._active and \
                now - max(self.intake.last_wall, self._silence_from) > self.timeout:
            if not self.plant_silent:
                self.plant_silent = True
                self._counts['plant_silent'] += 1
                self.get_logger().warning(f'no measurement for {self.timeout} s: plant silent,'
                                          f' commanding safe output {self.safe_output}')
                # the laws remember what the actuator was told (conditioned on it)
                self.core.silent(self.safe_output)
            self._publish_command(self.core.last_k + 1, self.safe_output, math.nan)

    def _on_laws(self, specs):
        """A design fetched (:class:`DesignClient`): its laws loaded, the loop joined."""
        self.design.log_verdict(self.law_name)
        old = self.specs.get(self.law_name)
        if self.core.running and self.law_name in specs and specs[self.law_name] != old:
            self._counts['reloads'] += 1
        if self.core.load(specs):
            self._join_loop()
            if self.mode == 'real_time':
                note = runtime.prepare_real_time(self.realtime_priority)
                if note:
                    self.get_logger().info(note)

    def _join_loop(self):
        """Subscribe to the measurement, once: when a law first runs (the one asked for at
        start, or, when the server did not serve it, the first one switched to) and no other
        commander is there (:class:`CommanderWatch`).  The plant sends sample 0 (both modes)
        only when the controller is matched both ways, so a real-time run does not begin open
        loop while the laws are still being fetched."""
        if self.rig is not None:
            self.rig.start()
        elif self.sub_meas is None and self.commanders.may_command():
            self.sub_meas = self.create_subscription(
                JointState, MEASUREMENT,
                self._on_loop_message, loop_qos(self.mode, reader=True), raw=True)
            self.get_logger().info(f'answering {MEASUREMENT} with {self.law_name}')
        # once now, before the first sample: the first report's one-time costs (numpy's
        # percentile, the message types) took more than a period inside the loop, and the
        # measurement of k = 100 went unanswered in every real-time run
        self.publish_diagnostics()

    def _watch_commanders(self, now):
        """A controller waiting to join (for discovery, the plant's report, or another
        commander to go) looks every JOIN_CHECK s and joins once it may (saying on diagnostics
        every WAITING_DIAGNOSTICS s that it waits); one commanding names a newcomer."""
        waiting = self.sub_meas is None and self.core.running
        if not self.commanders.due(waiting):
            return
        if not waiting:
            self.commanders.look(commanding=self.sub_meas is not None)
        elif self.commanders.may_command():
            self._join_loop()
        elif now - self._waiting_diag_at >= WAITING_DIAGNOSTICS:
            self._waiting_diag_at = now
            self.publish_diagnostics()

    # -- switching ------------------------------------------------------------------------------
    def _on_set(self, params):
        for prm in params:
            if prm.name != 'law':
                continue
            v = prm.value
            if v not in LAW_NAMES:
                self._counts['rejected_switches'] += 1
                return SetParametersResult(successful=False, reason=(
                    f'law = {v!r} is not a law; choices: {", ".join(LAW_NAMES)}'))
            if v not in self.specs:
                self._counts['rejected_switches'] += 1
                return SetParametersResult(successful=False, reason=(
                    f'law {v!r} is not available from {GET_LAW} (design version '
                    f'{self.version}); still running {self.law_name!r}'))
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        for prm in params:
            if prm.name == 'law' and prm.value != self.law_name:
                self._counts['switches'] += 1
                self.switch_log.append((self.core.last_k + 1, self.law_name, prm.value))
                self.core.switch(prm.value)
                self._join_loop()
                self.design.log_verdict(prm.value)
                self.get_logger().info(f'switched to {prm.value}')

    # -- one sample -------------------------------------------------------------------------------
    def _new_run(self):
        """The plant's stamps went back (:class:`MeasurementIntake`): a restarted plant."""
        self.core.new_run()

    def _waiting(self):
        """Real time: the measurements the middleware holds untaken, oldest first (taken here,
        so the executor finds none of them; rclpy's executors take the same way)."""
        sub = self.sub_meas
        if self.mode != 'real_time' or sub is None:
            return
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            msg = self._decoded(taken[0])
            if msg is not None:
                yield msg

    def _decoded(self, data):
        """A serialized /rgpc/measurement as a JointState, or None: bytes that are no JointState
        at all are refused and counted (``malformed``), never raised."""
        msg = wire.joint_state(data, wire.MEASUREMENT_LAYOUT)
        if msg is None:
            line = self.refusals.refuse('measurement', validation.Refused(
                'malformed', f'{len(data)} bytes that are no sensor_msgs/JointState'))
            if line:
                self.get_logger().warning(line)
        return msg

    def _on_measurement(self, msg):
        intake = self.intake
        checked = intake.checked(msg)
        behind = []                         # real time: taken, learnt from, not answered
        for newer in self._waiting():       # real time: only the newest is answered
            if checked is not None:
                intake.gate.answered(checked[0])   # (a copy of it behind is refused)
            later = intake.checked(newer)
            if later is not None:
                if checked is not None:
                    behind.append(checked)
                checked = later
        if checked is None:
            return
        intake.answered(checked[0])
        if self.plant_silent:
            self.plant_silent = False
            self.get_logger().info('plant back: resuming')
        # the samples behind the newest: every law takes their y and the command the plant
        # held (as if answered, nothing sent), so its memory is the plant's, not a guess
        for k_behind, y_behind, u_behind in behind:
            self.core.answer(k_behind, y_behind, u_behind)
        self._counts['stale_measurements'] += len(behind)
        self._answer(*checked)

    def _on_loop_message(self, data):
        """A serialized /rgpc/measurement: answered while active; while inactive only the
        plant's liveness is noted (no command, and no silence declared).  Bytes that are no
        JointState at all are refused and counted (``malformed``), never raised."""
        msg = self._decoded(data)
        if not self._active:
            self.intake.heard()
            checked = self.intake.checked(msg) if msg is not None and self.core.running \
                else None
            if checked is not None:            # the laws follow the plant, nothing sent
                k, y, u_held = checked
                self.intake.gate.answered(k)
                self.core.track(k, y, u_held if math.isfinite(u_held) else self._held)
            return
        if msg is not None:
            self._on_measurement(msg)

    def _on_rig_sample(self, y, step=1):
        """One sample of the ros2_control profile (:class:`RigIO`), ``step`` samples after
        the last (lost ones are advanced through with the held command), the held command
        unknown (the laws take the one they sent)."""
        self.intake.heard()
        if not self.core.running:
            return
        if not self._active:                   # the laws follow the rig, nothing sent
            self.core.track(self.core.last_k + step, y, self._held)
            return
        if self.plant_silent:
            self.plant_silent = False
            self.get_logger().info('rig back: resuming')
        self._answer(self.core.last_k + step, y, math.nan)

    def _answer(self, k, y, u_held):
        """u(k) from the laws, sent; the counters and the periodic diagnostics."""
        t0 = time.perf_counter()
        u = self.core.answer(k, y, u_held)
        self.compute.append(time.perf_counter() - t0)
        self._publish_command(k, u, self.scenario.reference_preview(k, self.te, 0))
        if self.core.swapped_in:
            self.get_logger().info(f'design {self.version} running from sample {k + 1}: '
                                   f'{", ".join(self.core.swapped_in)}')
        self._counts['samples'] += 1
        if self._counts['samples'] % self.diag_period == 0:
            self.publish_diagnostics()

    def _publish_command(self, k, u, w, force=False):
        if not (self._active or force):
            return
        if self.rig is not None:
            self.rig.publish(u)
            return
        sec, nanosec = interface.stamp_parts(k, self.te)
        if not self._cmd_matched:      # the first command: every subscriber gets it
            if not wait_matched(self, self.pub_cmd, COMMAND, peers_of=MEASUREMENT,
                                listeners_of=MEASUREMENT, timeout=FIRST_COMMAND_MATCH_TIMEOUT):
                self.get_logger().warning(
                    f'first command sent after {FIRST_COMMAND_MATCH_TIMEOUT:g} s without every '
                    f'subscriber of {COMMAND} matched: a late one misses the first commands')
            self._cmd_matched = True
        self.pub_cmd.publish(self._cmd_layout.pack(sec, nanosec, position=(w,), effort=(u,)))

    def publish_diagnostics(self):
        c = np.asarray(self.compute) * 1e6 if self.compute else np.zeros(1)
        law = self.law
        mismatch = self.rig is not None and self.rig.period.mismatch
        others = ', '.join(self.commanders.others)
        if others and self.sub_meas is None:
            message = f'not commanding: another commander on {COMMAND}: {others}'
        else:
            message = f'running {self.law_name}' if law else 'no law'
            if others:
                message += f'; another commander on {COMMAND}: {others}'
        if mismatch:
            message += (f'; sampling period {self.rig.period.period * 1e3:.3g} ms ≠ plant.te '
                        f'{self.te * 1e3:.3g} ms')
        st = DiagnosticStatus(level=DiagnosticStatus.WARN if self.plant_silent or mismatch or others
                              else DiagnosticStatus.OK,
                              name='rgpc/controller', hardware_id='actuator', message=message)
        vals = {'law': self.law_name, 'design_version': self.version,
                'commanding': self.sub_meas is not None, 'other_commanders': others,
                'design_id': self.design_id,
                'compute_us_last': f'{c[-1]:.2f}', 'compute_us_median': f'{np.median(c):.2f}',
                'compute_us_p99': f'{np.percentile(c, 99):.2f}',
                'saturated': bool(law.saturated) if law else False,
                'lifecycle': self._lifecycle_label(),
                **self.design.verdict_values(self.law_name),
                **(self.rig.diagnostics() if self.rig else {}),
                **self.counts, **self.refusals.as_dict()}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = interface.stamp_of(max(self.core.last_k, 0), self.te)
        self.pub_diag.publish(arr)

    # -- lifecycle ---------------------------------------------------------------------------
    def _lifecycle_label(self):
        return 'active' if self._active else 'inactive' if self._configured else 'unconfigured'

    def on_configure(self, state):
        """Fetch the laws (and keep fetching new designs); their verdict is logged on load."""
        self._configured = True
        self.design.start()
        self.get_logger().info(f'configured: fetching the laws from {GET_LAW} '
                               f'(law {self.law_name}, interface {self.profile})')
        self.design.log_verdict(self.law_name)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        """Command from the next sample on (after a deactivate: bumpless, through the blend
        from the held command)."""
        self._active = True
        self.get_logger().info(f'active: commanding with {self.law_name}'
                               if self.core.running else 'active: commanding once a law is '
                               'loaded')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """Stop commanding at once; from now the laws follow the plant with the command held
        applied (:meth:`Controller.track`, at every sample while inactive)."""
        self._active = False
        if self.core.running and self.core.last_k >= 0:
            held = self.safe_output if self.deactivate_safe_output else self.law.last_u
            self._held = held
            self.core.silent(held)
            if self.deactivate_safe_output:
                self._publish_command(self.core.last_k + 1, held, math.nan, force=True)
        self.get_logger().info('inactive: no commands' + (
            f' (safe output {self.safe_output} sent)' if self.deactivate_safe_output else ''))
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        """Back to unconfigured: the laws and the loop's history are forgotten."""
        self._configured = False
        self.core = Controller(self.scenario, self.te, self._limits, self._history_samples)
        self.core.law_name = self.get_parameter('law').value
        self.design.reset()
        self.intake.reset()
        self.get_logger().info('cleaned up: no laws')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        if self._active:
            self.on_deactivate(state)
        self._configured = False
        return TransitionCallbackReturn.SUCCESS


def main(args=None):
    return runtime.run([ControllerNode], args)


if __name__ == '__main__':
    raise SystemExit(main())
