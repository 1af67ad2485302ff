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

Each measurement is checked first (:mod:`rgpc_ros.validation`).  Wrong joint names or
lengths, or a stamp that is not the sample to answer now (``mode`` lock_step: exactly the
next one; real_time: after the last answered and at most REAL_TIME_WINDOW ahead; a sample
answered before never again), are refused, counted by reason, logged (throttled) and not
answered.  A non-finite or out-of-bounds value (``limits.y_abs_max``) at the expected sample
holds the last command, is counted, and the law resumes on the next good sample.  When no
measurement was answered for RESYNC_AFTER s, well-formed stamps that went back — k = 0, or
advancing one by one — are a new run (a restarted plant: every law starts anew, at rest), and
stamps that advance one by one beyond the window are followed whatever their value.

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
(:mod:`rgpc_ros.nodes.commander`).  A controller that finds another publisher on its command
topic when its law is ready does not join the loop: it names it (log and diagnostics, WARN)
and waits until it has gone — or, with ``take_over`` true, commands anyway (the plant hands
the actuator over once the holder is silent or gone).  A controller already commanding goes
on and names the newcomer.

Announcements on /rgpc/design are read defensively (:func:`rgpc_ros.validation.
design_announcement`: size, nesting depth, schema); a refused one is counted
(``refused.design.<reason>``) and logged.  A design_id the design service does not serve is
fetched at most DESIGN_FETCH_TRIES times, DESIGN_RECHECK s apart, then ignored until another
one is announced; fetches after a failed one wait twice as long each time (up to
``retry_max``), so a flood of forged announcements cannot make the controller hammer the
service.
"""

import json
import math
import time
from collections import deque

import numpy as np

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import parameter_value_to_python
from rclpy.serialization import deserialize_message
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import GetParameters
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..core.controller import HISTORY_DEFAULT, Controller
from ..core.design import limits_from, scenario_from
from ..core.laws import LAW_NAMES, spec_names, specs_from_values, verdict_name
from ..core.verify import verdict_text
from ..rig import HeldReference
from .. import interface, validation
from ..interface import COMMAND, DESIGN, DIAGNOSTICS, GET_LAW, MEASUREMENT
from . import parameters, runtime, wire
from .commander import commander_identity
from .graph import full_name, wait_matched
from .qos import LATCHED_QOS, LOOP_QOS, loop_qos
from .rig_io import RigIO, declare_profile

__all__ = ['ControllerNode', 'main']

_SHARED = ['plant.te'] + parameters.fields_with_prefix('scenario.', 'limits.')
#: successive refused stamps, each one sample on, before the controller follows them
RESYNC_RUN = 2
#: wall seconds the first command waits for every subscriber of the command (the plant, a
#: recorder) to match its writer: a sample written before a match never reaches that reader,
#: and on a loaded machine matching has taken more than 2 s (a recording missed 1429 commands)
FIRST_COMMAND_MATCH_TIMEOUT = 10.0
#: wall seconds between checks for a design to fetch and for a silent plant
POLL_PERIOD = 0.05
#: first wait [s] before retrying the design service (doubles up to ``retry_max``)
RETRY_FIRST = 0.1
#: how many compute times the diagnostics summarize
COMPUTE_WINDOW = 1000
#: real time: default ``measurement_timeout`` in sample periods
REAL_TIME_SILENCE_PERIODS = 20
#: fetches of an announced design_id the service does not serve before it is ignored, and the
#: wall seconds between them (a genuine announcement may run ahead of the service)
DESIGN_FETCH_TRIES, DESIGN_RECHECK = 2, 1.0
#: wall seconds between looks at the other publishers of the command topic, and between the
#: diagnostics of a controller waiting for another commander to go
COMMANDER_CHECK, WAITING_DIAGNOSTICS = 0.5, 1.0
#: wall seconds a controller lets discovery run before it trusts the graph to show every other
#: commander (it also waits until the graph shows the plant)
DISCOVERY_SETTLE = 1.5
#: wall seconds a controller that sees the plant waits for its diagnostics (which name the
#: commander holding the actuator) before it takes the silence for a loop not running yet
PLANT_REPORT_WAIT = 2.5


class ControllerNode(LifecycleNode):
    """See module docstring: the ROS side (parameters, validation, design fetch, topics,
    diagnostics) of :class:`rgpc_ros.core.controller.Controller`, which holds the laws.
    Constructor kwargs go to ``Node``."""

    def __init__(self, name='controller', **kwargs):
        super().__init__(name, **kwargs)
        p = parameters.shared_params(self, _SHARED)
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
        self.retry_max = float(param(self, 'retry_max', 5.0,
                                     'longest wait between design-service retries [s]'))
        self.mode = param(self, 'mode', 'lock_step', 'the plant\'s mode: which measurement '
                          'stamps are expected (lock_step: exactly the next sample)',
                          ('lock_step', 'real_time'))
        self.rt_priority = parameters.realtime_priority(self)
        self.take_over = bool(param(self, 'take_over', False, 'command even while another '
                                    'publisher is on the command topic (doc/faults.md)'))
        self.te = p['plant.te']
        if self.timeout < 0:
            self.timeout = REAL_TIME_SILENCE_PERIODS * self.te if self.mode == 'real_time' \
                else 0.0
        self._k_max = validation.k_max(self.te)
        self.y_abs_max = p['limits.y_abs_max']
        self.gate = validation.SampleGate(1 if self.mode == 'lock_step'
                                          else validation.REAL_TIME_WINDOW)
        self.refusals = validation.Refusals()
        self._resync_msg = None        # a well-formed measurement refused for its stamp
        self._resync_run = 0           # how many such stamps advanced by one sample in a row
        self._resync_back = False      # whether that stamp went back (a new run)
        self.scenario = scenario_from(p)
        self.profile = declare_profile(self)
        self.autostart = bool(param(self, 'autostart', True, 'configure and activate at '
                                    'start (false: wait in unconfigured for a lifecycle '
                                    'transition)'))
        self.deactivate_safe_output = bool(param(
            self, 'deactivate_safe_output', False, 'on deactivate, send safe_output once '
            '(else the rig keeps the last command)'))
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
        self.verdicts = {}             # law → verdict served with the design (JSON-decoded)
        self._verdict_logged = None    # (design_id, law) whose verdict was logged

        self.version = 0
        self.design_id = ''            # identity of the loaded design (survives restarts)
        self._cmd_matched = False
        self._counts = {'samples': 0, 'switches': 0, 'reloads': 0, 'rejected_switches': 0,
                        'plant_silent': 0, 'stale_measurements': 0, 'design_fetches': 0}
        self.compute = deque(maxlen=COMPUTE_WINDOW)     # compute times of the last samples [s]
        self.plant_silent = False
        self._last_meas_wall = time.monotonic()
        self._last_poll = time.monotonic()
        #: the plant's silence is timed from the later of the last measurement and the end of a
        #: stall of this process (frozen, starved: the silence was this controller's own)
        self._silence_from = self._last_poll
        self.switch_log = []           # (first sample run by the new law, old, new)

        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.cli = self.create_client(GetParameters, GET_LAW)
        self.pub_cmd = self.create_publisher(JointState, COMMAND,
                                             loop_qos(self.mode, reader=False))
        self.identity = commander_identity(self)   #: carried in every command's frame_id
        self._cmd_layout = wire.command_layout(self.identity)
        self._born = time.monotonic()
        self._plant_seen_at = None
        self._plant_commander = None   # (identity the plant's diagnostics name, when)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on_report, LOOP_QOS)
        self.other_commanders = []     #: other publishers of the command topic, last look
        self._commanders_at = -math.inf
        self._waiting_diag_at = -math.inf
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, LOOP_QOS)
        self.sub_meas = None           # the measurement subscription, once a law can answer
        self.create_subscription(String, DESIGN, self._on_design, LATCHED_QOS, raw=True)
        self._retry = RETRY_FIRST
        self._fetching = False
        self._next_fetch = 0.0
        self._last_fetch = -math.inf
        self._wanted_id = None         # identity last announced on /rgpc/design
        self._wanted_tries = 0         # fetches that did not get it
        self._ignored_id = None        # an announced identity the service did not serve
        self.create_timer(POLL_PERIOD, self._poll)
        if self.autostart:
            self.trigger_configure()
            self.trigger_activate()

    @property
    def law_name(self):
        """The law asked for (``law``), running once it is served."""
        return self.core.law_name

    @property
    def specs(self):
        """Law → runtime spec, as loaded from the design service."""
        return self.core.specs

    @property
    def rt(self):
        """The RuntimeLaw driving the actuator, or None before a law runs."""
        return self.core.law

    @property
    def counts(self):
        """Every count the diagnostics carry: the node's and the laws' (core)."""
        return {**self._counts, **self.core.counts}

    # -- laws from the design service ---------------------------------------------------------
    def _poll(self):
        now = time.monotonic()
        self._watch_commanders(now)
        # the controller itself did not run (frozen, starved): not a silence of the plant's
        if now - self._last_poll > max(self.timeout, 4 * POLL_PERIOD):
            self._silence_from = now
        self._last_poll = now
        msg = self._follow_candidate(now)
        if msg is not None:
            self._on_measurement(msg)
        if self._wants_design() and not self._fetching and now >= self._next_fetch:
            if not self.cli.service_is_ready():
                self.get_logger().info(f'waiting for the design service {GET_LAW} '
                                       f'(retry in {self._retry:.1f} s)',
                                       throttle_duration_sec=5.0)
                self._next_fetch = now + self._retry
                self._retry = min(self.retry_max, self._retry * 2)
                return
            self._fetch()
        if self.timeout > 0 and self.core.last_k >= 0 and self._active and \
                now - max(self._last_meas_wall, self._silence_from) > self.timeout:
            if not self.plant_silent:
                self.plant_silent = True
                self._counts['plant_silent'] += 1
                self.get_logger().warning(f'no measurement for {self.timeout} s: plant silent,'
                                          f' commanding safe output {self.safe_output}')
                # the laws remember what the actuator was told (conditioned on it)
                self.core.silent(self.safe_output)
            self._publish_command(self.core.last_k + 1, self.safe_output, math.nan)

    def _wants_design(self):
        return self._configured and (not self.specs or (
            self._wanted_id is not None and
            self._wanted_id not in (self.design_id, self._ignored_id)))

    def _fetch(self):
        names = ['version', 'design_id'] + spec_names() + [verdict_name(n) for n in LAW_NAMES]
        self._fetching = True
        self._last_fetch = time.monotonic()
        self._counts['design_fetches'] += 1
        fut = self.cli.call_async(GetParameters.Request(names=names))
        fut.add_done_callback(lambda f: self._on_laws(names, f))

    def _on_laws(self, names, fut):
        self._fetching = False
        try:
            values = [parameter_value_to_python(v) for v in fut.result().values]
        except Exception as exc:  # noqa: BLE001 - service died mid-call
            self.get_logger().warning(f'design service call failed: {exc}')
            self._next_fetch = time.monotonic() + self._retry
            return
        got = dict(zip(names, values))
        specs = specs_from_values(got)
        if not specs:
            self.get_logger().info('design service has no laws yet', throttle_duration_sec=5.0)
            self._next_fetch = time.monotonic() + self._retry
            return
        old = self.specs.get(self.law_name)
        self.version = int(got.get('version') or 0)
        self.design_id = str(got.get('design_id') or '')
        self.get_logger().info(f'loaded design {self.version} ({self.design_id}): '
                               f'{", ".join(specs)}')
        self._keep_verdicts(got)
        running = self.core.running
        if running and self.law_name in specs and specs[self.law_name] != old:
            self._counts['reloads'] += 1
        if self.core.load(specs):
            self._join_loop()
            if self.mode == 'real_time':
                note = runtime.prepare_real_time(self.rt_priority)
                if note:
                    self.get_logger().info(note)
        self._after_fetch()

    def _join_loop(self):
        """Subscribe to the measurement, once: when a law first runs (the one asked for at
        start, or, when the server did not serve it, the first one switched to).  The plant sends
        sample 0 (both modes) only when the controller is matched both ways, so a real-time
        run does not begin open loop while the laws are still being fetched."""
        if self.rig is not None:
            self.rig.start()
        elif self.sub_meas is None and self._may_command():
            self.sub_meas = self.create_subscription(
                JointState, MEASUREMENT,
                self._on_loop_message, loop_qos(self.mode, reader=True), raw=True)
            self.get_logger().info(f'answering {MEASUREMENT} with {self.law_name}')

    def _after_fetch(self):
        """After a fetch that loaded laws: done when it got the announced design; else one
        more try DESIGN_RECHECK s later (re-designed meanwhile), then the announced id is
        ignored until another one comes (one the service does not serve: a forged or stale
        announcement).  A fetch that did not get what was announced doubles the wait before
        any next fetch (up to ``retry_max``)."""
        if not self._wants_design():
            self._retry, self._wanted_tries = RETRY_FIRST, 0
            return
        self._wanted_tries += 1
        self._retry = min(self.retry_max, self._retry * 2)
        if self._wanted_tries < DESIGN_FETCH_TRIES:
            wait = max(DESIGN_RECHECK, self._retry)
            self._next_fetch = time.monotonic() + wait
            self.get_logger().info(f'design {self._wanted_id} announced, {GET_LAW} serves '
                                   f'{self.design_id}: fetching again in {wait:.1f} s')
            return
        self._ignored_id = self._wanted_id
        self._refused_design(validation.Refused(
            'not_served', f'design {self._wanted_id} was announced but {GET_LAW} serves '
            f'{self.design_id} ({DESIGN_FETCH_TRIES} fetches): ignored until another '
            'announcement'))

    def _refused_design(self, exc):
        line = self.refusals.refuse('design', exc)
        if line:
            self.get_logger().warning(line)

    def _on_design(self, data):
        """An announcement on /rgpc/design (raw CDR of a std_msgs/String): read defensively
        (size before decoding, then depth and schema), refused ones counted and logged."""
        try:
            if len(data) > validation.DESIGN_MAX_BYTES + 16:
                raise validation.Refused('too_large', f'announcement of {len(data)} bytes, '
                                         f'more than {validation.DESIGN_MAX_BYTES}')
            try:
                text = deserialize_message(bytes(data), String).data
            except Exception:  # noqa: BLE001 - not a String's CDR
                raise validation.Refused('not_json', f'announcement of {len(data)} bytes is '
                                         'not a std_msgs/String') from None
            wanted = validation.design_announcement(text)
        except validation.Refused as exc:
            self._refused_design(exc)
            return
        if wanted == self._wanted_id:
            return                     # said again (a latched copy, a second server)
        self._wanted_id, self._wanted_tries = wanted, 0
        if self._wants_design():       # fetch now, or after the backoff of a failed fetch
            self._next_fetch = max(time.monotonic(), self._last_fetch + self._retry) \
                if self._retry > RETRY_FIRST else 0.0

    # -- one commander per actuator -------------------------------------------------------
    def _other_command_publishers(self):
        """Full names of the other nodes publishing on the command topic.  A publisher under
        this node's own name is not counted: node names are unique in a ROS graph, so it is
        this controller's previous process — killed with its host, its DDS participant still
        in the graph until its lease ends (≈ 20 s) — and a restarted controller must take over
        from it; a live twin under the same name is still refused by the plant's claim (its
        identity's token differs)."""
        mine = self.get_fully_qualified_name()
        names = {full_name(i) for i in self.get_publishers_info_by_topic(
            self.pub_cmd.topic_name)}
        return sorted(names - {mine})

    def _on_report(self, msg):
        """The plant's diagnostics name the commander holding the actuator: a running loop's
        commander is known from them even before discovery shows its publisher."""
        for st in msg.status:
            if st.name == 'rgpc/plant':
                holder = next((kv.value for kv in st.values if kv.key == 'commander'), '')
                self._plant_commander = (holder, time.monotonic())

    def _may_command(self):
        """Whether this controller may join the loop: with ``take_over`` at once; else once
        discovery has run DISCOVERY_SETTLE s and shows the plant, which names no other
        commander holding the actuator (its diagnostics, waited for PLANT_REPORT_WAIT s),
        and no other publisher is on the command topic."""
        now = time.monotonic()
        self._commanders_at = now
        if self.take_over:                    # commands whoever is there
            self.other_commanders = self._other_command_publishers()
            self.get_logger().warning(
                f'take_over is true: commanding (other commanders on {COMMAND}: '
                f'{", ".join(self.other_commanders) or "none seen yet"}; the plant hands the '
                'actuator over once its holder is silent or gone)')
            return True
        if now - self._born < DISCOVERY_SETTLE or \
                not self.get_publishers_info_by_topic(MEASUREMENT):
            return False
        if self._plant_seen_at is None:
            self._plant_seen_at = now
        others = self._other_command_publishers()
        holder, at = self._plant_commander or ('', -math.inf)
        holder_node = holder.split('#', 1)[0]
        if holder and holder != self.identity and now - at < 2 * PLANT_REPORT_WAIT and \
                holder_node != self.get_fully_qualified_name():   # (not a previous self)
            others = sorted(set(others) | {holder_node})
        if not others and self._plant_commander is None and \
                now - self._plant_seen_at < PLANT_REPORT_WAIT:
            return False                      # a running plant reports within a second
        self.other_commanders = others
        if not others:
            return True
        self.get_logger().warning(
            f'another commander on {COMMAND}: {", ".join(self.other_commanders)}; not '
            'commanding while it is there (take_over:=true to command anyway)',
            throttle_duration_sec=5.0)
        return False

    def _watch_commanders(self, now):
        """Every COMMANDER_CHECK s: a controller waiting for another commander joins once it
        has gone (and says on diagnostics that it waits); one commanding names a newcomer."""
        if now - self._commanders_at < COMMANDER_CHECK:
            return
        waiting = self.sub_meas is None and self.core.running
        if waiting:
            if self._may_command():
                self._join_loop()
            elif now - self._waiting_diag_at >= WAITING_DIAGNOSTICS:
                self._waiting_diag_at = now
                self.publish_diagnostics()
            return
        before = self.other_commanders
        self.other_commanders = self._other_command_publishers()
        self._commanders_at = now
        new = [n for n in self.other_commanders if n not in before]
        if new and self.sub_meas is not None:
            self.get_logger().warning(f'another commander on {COMMAND}: {", ".join(new)}; '
                                      'this controller holds the actuator and goes on')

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
                self._log_verdict()
                self.get_logger().info(f'switched to {prm.value}')

    # -- one sample -------------------------------------------------------------------------------
    def _measured(self, msg):
        y, u_prev = validation.measurement(msg.name, msg.position, msg.effort)
        validation.measurement_values(y, u_prev, self.y_abs_max)
        return y

    def _window(self):
        """How far ahead of the last answered sample a measurement may be now: the gate's
        window, and in real time also every sample the plant's clock has run through since
        the last answer (a partition, a frozen controller: the current sample is answered at
        once, an absurd stamp still is not)."""
        if self.mode != 'real_time':
            return self.gate.window
        return self.gate.window + int((time.monotonic() - self._last_meas_wall) / self.te)

    def _measurement_sample(self, msg):
        k = validation.sample_index(msg.header.stamp.sec, msg.header.stamp.nanosec, self.te)
        self.gate.check(k, self._window())
        return k

    def _note_resync_candidate(self, msg, reason):
        """Keep a well-formed measurement refused for its stamp as the sample to follow after
        RESYNC_AFTER s of silence: stamps that advance one sample at a time (beyond the window,
        or gone back: a restarted plant, a new run), or k = 0 (a restarted lock-step plant
        sends only that one) — never copies of one sample (a flood of duplicates)."""
        k = interface.sample_of(msg.header.stamp, self.te)
        prev = self._resync_msg
        advancing = prev is not None and k == interface.sample_of(prev.header.stamp, self.te) + 1
        self._resync_run = self._resync_run + 1 if advancing else 0
        self._resync_msg, self._resync_back = msg, reason == 'stale'

    def _follow_candidate(self, now):
        """The kept candidate to answer now, once RESYNC_AFTER s passed with no measurement
        answered (None: keep waiting): the gate starts again from it, and a stamp that went
        back starts a new run (:meth:`Controller.new_run`)."""
        msg = self._resync_msg
        if msg is None or now - self._last_meas_wall <= validation.RESYNC_AFTER:
            return None
        k = interface.sample_of(msg.header.stamp, self.te)
        if not (self._resync_run >= RESYNC_RUN or (self._resync_back and k == 0)):
            return None
        self._resync_msg = None
        if self._resync_back:
            self.get_logger().warning(
                f'sample {k} after {validation.RESYNC_AFTER} s with no measurement answered '
                f'(last answered {self.gate.last}): the plant restarted, a new run')
            self.core.new_run()
        else:
            self.get_logger().warning(f'no measurement answered for {validation.RESYNC_AFTER}'
                                      f' s: following the plant\'s stamps again')
        self.gate.resync()
        return msg

    def _accepted_sample(self, msg):
        """The hot path: the sample index of a measurement the gate takes now, or None (then
        the full check runs)."""
        last = self.gate.last
        if last is None:
            return None
        k = interface.sample_of(msg.header.stamp, self.te)
        return k if last < k <= min(last + self.gate.window, self._k_max) else None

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

    def _checked(self, msg):
        """(k, y, u_held) of a measurement to answer, or None when it is not answered.
        A refused value at the expected sample is answered with y = NaN (the last command
        held); the held command u(k−1) of a refused message is not trusted (NaN)."""
        y = validation.accepted_measurement(msg.name, msg.position, msg.effort, self.y_abs_max)
        k = self._accepted_sample(msg) if y is not None else None
        if k is not None:
            return k, y, float(msg.effort[0])
        y, k, refusal, expected = validation.verdict(
            lambda: self._measured(msg), lambda: self._measurement_sample(msg))
        if refusal is None:
            return k, y, float(msg.effort[0]) if len(msg.effort) else math.nan
        line = self.refusals.refuse('measurement', refusal)
        if line:
            self.get_logger().warning(line)
        if expected:
            return k, math.nan, math.nan
        if y is not None and refusal.reason in ('stale', 'not_expected'):
            self._note_resync_candidate(msg, refusal.reason)
            if self._follow_candidate(time.monotonic()) is not None:
                return self._checked(msg)
        return None

    def _on_measurement(self, msg):
        checked = self._checked(msg)
        behind = []                         # real time: taken, learnt from, not answered
        for newer in self._waiting():       # real time: only the newest is answered
            if checked is not None:
                self.gate.answered(checked[0])   # (a copy of it behind is refused)
            later = self._checked(newer)
            if later is not None:
                if checked is not None:
                    behind.append(checked)
                checked = later
        if checked is None:
            return
        self._last_meas_wall = time.monotonic()
        self._resync_msg, self._resync_run = None, 0
        if self.plant_silent:
            self.plant_silent = False
            self.get_logger().info('plant back: resuming')
        # the samples behind the newest: every law takes their y and the command the plant
        # held (as if answered, nothing sent), so its memory is the plant's, not a guess
        for k, y, u_held in behind:
            self.core.answer(k, y, u_held)
        self._counts['stale_measurements'] += len(behind)
        k, y, u_held = checked
        self.gate.answered(k)
        self._answer(k, y, u_held)

    def _on_loop_message(self, data):
        """A serialized /rgpc/measurement: answered while active; while inactive only the
        plant's liveness is noted (no command, and no silence declared).  Bytes that are no
        JointState at all are refused and counted (``malformed``), never raised."""
        msg = self._decoded(data)
        if not self._active:
            self._last_meas_wall = time.monotonic()
            checked = self._checked(msg) if msg is not None and self.core.running else None
            if checked is not None:            # the laws follow the plant, nothing sent
                k, y, u_held = checked
                self.gate.answered(k)
                self.core.track(k, y, u_held if math.isfinite(u_held) else self._held)
            return
        if msg is not None:
            self._on_measurement(msg)

    def _on_rig_sample(self, y, step=1):
        """One sample of the ros2_control profile (:class:`RigIO`), ``step`` samples after
        the last (lost ones are advanced through with the held command), the held command
        unknown (the laws take the one they sent)."""
        self._last_meas_wall = time.monotonic()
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
        rt = self.rt
        mismatch = self.rig is not None and self.rig.period.mismatch
        others = ', '.join(self.other_commanders)
        if others and self.sub_meas is None:
            message = f'not commanding: another commander on {COMMAND}: {others}'
        else:
            message = f'running {self.law_name}' if rt else 'no law'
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
                'saturated': bool(rt.saturated) if rt else False,
                'lifecycle': self._lifecycle_label(),
                **self._verdict_values(), **(self.rig.diagnostics() if self.rig else {}),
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
        self._next_fetch = 0.0
        self.get_logger().info(f'configured: fetching the laws from {GET_LAW} '
                               f'(law {self.law_name}, interface {self.profile})')
        self._log_verdict()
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
            held = self.safe_output if self.deactivate_safe_output else self.rt.last_u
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
        self.design_id, self.version, self.verdicts = '', 0, {}
        self._verdict_logged = None
        self.gate = validation.SampleGate(self.gate.window)
        self.get_logger().info('cleaned up: no laws')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        if self._active:
            self.on_deactivate(state)
        self._configured = False
        return TransitionCallbackReturn.SUCCESS

    def _keep_verdicts(self, got):
        """The verdicts served with a design (JSON text per law), then the log line."""
        self.verdicts = {}
        for n in LAW_NAMES:
            text = got.get(verdict_name(n))
            if isinstance(text, str):
                try:
                    self.verdicts[n] = json.loads(text)
                except ValueError:
                    pass
        self._log_verdict()

    def _log_verdict(self):
        """Log the running law's verdict once per design and law (what an engineer checks
        before activating a law on a rig)."""
        v = self.verdicts.get(self.law_name)
        key = (self.design_id, self.law_name)
        if v is None or not self._configured or key == self._verdict_logged:
            return
        self._verdict_logged = key
        log = self.get_logger().info if v.get('spec_met') else self.get_logger().warning
        log(f'verdict of {self.law_name}: {verdict_text(v)}')
        for w in v.get('warnings', []):
            self.get_logger().warning(f'verdict of {self.law_name}: {w}')

    def _verdict_values(self):
        v = self.verdicts.get(self.law_name)
        if not v:
            return {}
        keys = ('spec_met', 'mixed_peak', 'gain_margin_db', 'phase_margin_deg',
                'modulus_margin', 'disk_margin', 'disk_gain_margin_db', 'disk_phase_margin_deg')
        return {f'verdict.{k}': v.get(k) for k in keys}


def main(args=None):
    return runtime.run([ControllerNode], args)


if __name__ == '__main__':
    main()
