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
measurement was answered for RESYNC_AFTER s, the next well-formed one is followed whatever its
stamp (a restarted plant).
"""

import json
import math
import time
from collections import deque

import numpy as np

from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import GetParameters
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..core.design import limits_from, scenario_from
from ..core.laws import LAW_NAMES
from ..core.rst import RuntimeLaw
from ..core.simulate import seed_at_rest
from ..core.switching import LawSwitcher
from .. import interface, validation
from ..interface import COMMAND, DESIGN, DIAGNOSTICS, GET_LAW, MEASUREMENT
from . import parameters, runtime, wire
from .graph import wait_matched
from .qos import LATCHED_QOS, LOOP_QOS

__all__ = ['ControllerNode', 'main']

_SHARED = ['plant.te'] + parameters.fields_with_prefix('scenario.', 'limits.')
SPEC_KEYS = ('kind', 'lead', 'te', 'S', 'R', 'T', 'A', 'B', 'q_n', 'q_a', 'q_b', 'q_c', 'q_d',
             'q_drive')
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
#: samples of (k, u, y) history a restart seeds, and the least history ever kept
RESTART_SEED_SAMPLES, HISTORY_MIN = 64, 16
#: default ``history_samples``, and how many compute times the diagnostics summarize
HISTORY_DEFAULT, COMPUTE_WINDOW = 1000, 1000


#: history samples a reload conditions its new laws on per loop sample (all laws together):
#: ≈ 0.3 ms of Python, so a reload never holds up a sample even at Te = 1 ms
CONDITION_PER_SAMPLE = 32


class Conditioning:
    """New runtime laws brought up to the present on the controller's history, a slice per
    sample: the same recursion as :meth:`RuntimeLaw.condition` (seeded on the oldest sample,
    then tracking the applied u and measured y of every later one), spread over samples."""

    def __init__(self, laws, history, scenario, te, per_sample=CONDITION_PER_SAMPLE):
        self.laws, self.scenario, self.te = dict(laws), scenario, te
        self.per_sample = max(1, int(per_sample))
        self._next = {n: history[0][0] for n in self.laws}   # next history sample per law
        self._seeded = set()

    def advance(self, history):
        """Condition on up to ``per_sample`` history samples (a law that has caught up takes
        each new sample besides); True once every law has seen the newest one."""
        newest, oldest = history[-1][0], history[0][0]
        budget = self.per_sample
        for name, rt in self.laws.items():
            k = max(self._next[name], oldest)          # (older samples have gone)
            lag = newest - k + 1
            n = lag if lag <= 1 else min(lag, budget)
            if n <= 0:
                continue
            if lag > 1:
                budget -= n
            first = len(history) - lag
            for i in range(first, first + n):
                kk, u, y = history[i]
                w = self.scenario.reference_preview(kk, self.te, rt.lead)
                if name in self._seeded:
                    rt.track(y, w, u)
                else:                                  # the oldest sample: at rest on it
                    rt.condition([u], [y], [w])
                    self._seeded.add(name)
            self._next[name] = k + n
        return all(k > newest for k in self._next.values())


class ControllerNode(Node):
    """See module docstring.  Constructor kwargs go to ``Node``."""

    def __init__(self, name='controller', **kwargs):
        super().__init__(name, **kwargs)
        p = parameters.shared_params(self, _SHARED)
        param = parameters.node_param
        self.law_name = param(self, 'law', 'robustified', 'control law to run', LAW_NAMES,
                              read_only=False)
        self.history = deque(maxlen=max(HISTORY_MIN, int(param(
            self, 'history_samples', HISTORY_DEFAULT,
            'samples of u, y kept to seed a law at a switch'))))
        self.timeout = float(param(self, 'measurement_timeout', 0.0, 'wall seconds without a '
                                   'measurement before going to safe_output (0 = off)'))
        self.safe_output = float(param(self, 'safe_output', 0.0,
                                       'command sent while the plant is silent'))
        self.diag_period = parameters.diagnostics_period(self, p['plant.te'])
        self.retry_max = float(param(self, 'retry_max', 5.0,
                                     'longest wait between design-service retries [s]'))
        self.mode = param(self, 'mode', 'lock_step', 'the plant\'s mode: which measurement '
                          'stamps are expected (lock_step: exactly the next sample)',
                          ('lock_step', 'real_time'))
        self.rt_priority = parameters.realtime_priority(self)
        self.te = p['plant.te']
        self._k_max = validation.k_max(self.te)
        self.y_abs_max = p['limits.y_abs_max']
        self.gate = validation.SampleGate(1 if self.mode == 'lock_step'
                                          else validation.REAL_TIME_WINDOW)
        self.refusals = validation.Refusals()
        self._resync_msg = None        # a well-formed measurement refused for its stamp
        self._resync_run = 0           # how many such stamps advanced by one sample in a row
        self.scenario = scenario_from(p)
        self.limits = limits_from(p)

        self.specs = {}                # law → runtime spec (from the design service)
        self.version = 0
        self.design_id = ''            # identity of the loaded design (survives restarts)
        self.rt = None                 # active RuntimeLaw
        self.switcher = None           # every served law, one driving (LawSwitcher)
        self._cmd_matched = False
        self.counts = {'samples': 0, 'bad_measurements': 0, 'missed_measurements': 0,
                       'applied_corrections': 0,
                       'switches': 0, 'reloads': 0,
                       'rejected_switches': 0, 'plant_silent': 0}
        self.compute = deque(maxlen=COMPUTE_WINDOW)     # compute times of the last samples [s]
        self.plant_silent = False
        self._last_meas_wall = time.monotonic()
        self._last_k = -1
        self.switch_log = []           # (first sample run by the new law, old, new)
        self.incoming = None           # reloaded laws being conditioned (Conditioning)

        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.cli = self.create_client(GetParameters, GET_LAW)
        self.pub_cmd = self.create_publisher(JointState, COMMAND, LOOP_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, LOOP_QOS)
        self.sub_meas = None           # the measurement subscription, once a law can answer
        self.create_subscription(String, DESIGN, self._on_design, LATCHED_QOS)
        self._retry = RETRY_FIRST
        self._fetching = False
        self._next_fetch = 0.0
        self._wanted_id = None         # identity last announced on /rgpc/design
        self.create_timer(POLL_PERIOD, self._poll)

    # -- laws from the design service ---------------------------------------------------------
    def _poll(self):
        now = time.monotonic()
        if self._resync_msg is not None and self._resync_run >= RESYNC_RUN and \
                now - self._last_meas_wall > validation.RESYNC_AFTER:
            msg, self._resync_msg = self._resync_msg, None
            self.get_logger().warning(f'no measurement answered for {validation.RESYNC_AFTER}'
                                      f' s: following the plant\'s stamps again')
            self.gate.resync()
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
        if self.timeout > 0 and self._last_k >= 0 and \
                now - self._last_meas_wall > self.timeout:
            if not self.plant_silent:
                self.plant_silent = True
                self.counts['plant_silent'] += 1
                self.get_logger().warning(f'no measurement for {self.timeout} s: plant silent,'
                                          f' commanding safe output {self.safe_output}')
                if self.switcher is not None:
                    # the laws remember what the actuator was told (conditioned on it)
                    self.switcher.applied(self.safe_output)
            self._publish_command(self._last_k + 1, self.safe_output, math.nan)

    def _wants_design(self):
        return not self.specs or (self._wanted_id is not None and
                                  self._wanted_id != self.design_id)

    def _fetch(self):
        names = ['version', 'design_id'] + [f'{law}.{k}' for law in LAW_NAMES for k in SPEC_KEYS]
        self._fetching = True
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
        version = got.get('version') or 0
        specs = {}
        for law in LAW_NAMES:
            spec = {k: got.get(f'{law}.{k}') for k in SPEC_KEYS}
            if isinstance(spec['kind'], str):
                specs[law] = {k: v for k, v in spec.items() if v is not None}
        if not specs:
            self.get_logger().info('design service has no laws yet', throttle_duration_sec=5.0)
            self._next_fetch = time.monotonic() + self._retry
            return
        old_specs = self.specs
        old = self.specs.get(self.law_name)
        self.specs, self.version = specs, int(version)
        self.design_id = str(got.get('design_id') or '')
        if self._wants_design():       # re-designed meanwhile: fetch again, after a pause
            self._next_fetch = time.monotonic() + self._retry
        else:
            self._retry = RETRY_FIRST
        self.get_logger().info(f'loaded design {self.version} ({self.design_id}): '
                               f'{", ".join(specs)}')
        if self.law_name in specs and self.switcher is None:
            self._activate(self.law_name)
            if self.mode == 'real_time':
                note = runtime.prepare_real_time(self.rt_priority)
                if note:
                    self.get_logger().info(note)
        elif self.switcher is not None:
            if self.law_name in specs and specs[self.law_name] != old:
                self.counts['reloads'] += 1
            self._reload(old_specs)

    def _join_loop(self):
        """Subscribe to the measurement, once: when a law first runs (the one asked for at
        start, or, when the server did not serve it, the first one switched to).  The plant sends
        sample 0 (both modes) only when the controller is matched both ways, so a real-time
        run does not begin open loop while the laws are still being fetched."""
        if self.sub_meas is None:
            self.sub_meas = self.create_subscription(
                JointState, MEASUREMENT,
                lambda data: self._on_measurement(wire.joint_state(data,
                                                                   wire.MEASUREMENT_LAYOUT)),
                LOOP_QOS, raw=True)
            self.get_logger().info(f'answering {MEASUREMENT} with {self.law_name}')

    def _on_design(self, msg):
        try:
            wanted = str(json.loads(msg.data)['design_id'])
        except (ValueError, KeyError, TypeError):
            return
        self._wanted_id = wanted
        if wanted != self.design_id:
            self._next_fetch = 0.0

    # -- laws at run time ----------------------------------------------------------------------
    def _build(self, name):
        return RuntimeLaw.from_spec(self.specs[name], name=name, **self.limits)

    def _conditioned(self, name):
        """A fresh runtime law for ``name``, its memory conditioned on the history of applied
        u and measured y (at rest when there is none)."""
        rt = self._build(name)
        if self.history:
            ks = [h[0] for h in self.history]
            k_next = ks[-1] + 1
            n = len(ks)
            w_hist = self.scenario.reference_preview(np.arange(k_next - n, k_next), self.te,
                                                     rt.lead)
            rt.condition([h[1] for h in self.history], [h[2] for h in self.history], w_hist)
        else:
            seed_at_rest(rt, self.scenario, self.te, rt.lead)
        return rt

    def _activate(self, name, transfer_from=None):
        """Make ``name`` the running law.  At the first load every law starts at rest (or on
        the history); later a switch blends between two laws that have both been running
        (bumpless, see the module doc).  ``transfer_from``: start every law anew on the
        history and blend from that command (a restart mid-run)."""
        if self.switcher is None or transfer_from is not None:
            self.switcher = LawSwitcher({n: self._conditioned(n) for n in self.specs}, name)
            if transfer_from is not None:
                self.switcher.transfer_from(transfer_from)
        else:
            self.switcher.switch(name)
        self.rt = self.switcher.law
        self.law_name = name
        self._join_loop()

    def _reload(self, old_specs):
        """New specs from the design server: the laws whose spec changed are rebuilt and
        conditioned on the history a slice per sample (:class:`Conditioning`, so a reload
        never holds up a sample); once they have caught up with the present they replace the
        old ones all at once, the running one handing over through the blend."""
        sw = self.switcher
        for n in [n for n in sw.laws if n not in self.specs and n != self.law_name]:
            del sw.laws[n]
        changed = [n for n, spec in self.specs.items()
                   if spec != old_specs.get(n) or n not in sw.laws]
        if not self.history:
            for n in changed:
                sw.replace(n, self._conditioned(n))
            self.rt = sw.law
            return
        self.incoming = Conditioning({n: self._build(n) for n in changed}, self.history,
                                     self.scenario, self.te)

    def _swap_in(self):
        """Put the conditioned new laws in place at a sample boundary, all at once."""
        for n, rt in self.incoming.laws.items():
            self.switcher.replace(n, rt)
        self.rt = self.switcher.law
        self.get_logger().info(f'design {self.version} running from sample {self._last_k + 1}'
                               f': {", ".join(self.incoming.laws)}')
        self.incoming = None

    def _on_set(self, params):
        for prm in params:
            if prm.name != 'law':
                continue
            v = prm.value
            if v not in LAW_NAMES:
                self.counts['rejected_switches'] += 1
                return SetParametersResult(successful=False, reason=(
                    f'law = {v!r} is not a law; choices: {", ".join(LAW_NAMES)}'))
            if v not in self.specs:
                self.counts['rejected_switches'] += 1
                return SetParametersResult(successful=False, reason=(
                    f'law {v!r} is not available from {GET_LAW} (design version '
                    f'{self.version}); still running {self.law_name!r}'))
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        for prm in params:
            if prm.name == 'law' and prm.value != self.law_name:
                self.counts['switches'] += 1
                self.switch_log.append((self._last_k + 1, self.law_name, prm.value))
                self._activate(prm.value)
                self.get_logger().info(f'switched to {prm.value}')

    # -- one sample -------------------------------------------------------------------------------
    def _measured(self, msg):
        y, u_prev = validation.measurement(msg.name, msg.position, msg.effort)
        validation.measurement_values(y, u_prev, self.y_abs_max)
        return y

    def _measurement_sample(self, msg):
        k = validation.sample_index(msg.header.stamp.sec, msg.header.stamp.nanosec, self.te)
        self.gate.check(k)
        return k

    def _note_resync_candidate(self, msg):
        """Keep a well-formed measurement refused for its stamp as the sample to follow after
        RESYNC_AFTER s of silence — only while such stamps advance one sample at a time (a
        restarted plant), never for copies of one sample (a flood of duplicates)."""
        k = interface.sample_of(msg.header.stamp, self.te)
        prev = self._resync_msg
        advancing = prev is not None and k == interface.sample_of(prev.header.stamp, self.te) + 1
        self._resync_run = self._resync_run + 1 if advancing else 0
        self._resync_msg = msg

    def _accepted_sample(self, msg):
        """The hot path: the sample index of a measurement the gate takes now, or None (then
        the full check runs)."""
        last = self.gate.last
        if last is None:
            return None
        st = msg.header.stamp
        k = interface.sample_of_ns(st.sec * 1_000_000_000 + st.nanosec, self.te)
        return k if last < k <= min(last + self.gate.window, self._k_max) else None

    def _on_measurement(self, msg):
        y = validation.accepted_measurement(msg.name, msg.position, msg.effort, self.y_abs_max)
        k = self._accepted_sample(msg) if y is not None else None
        if k is not None:
            refusal = None
        else:
            y, k, refusal, expected = validation.verdict(
                lambda: self._measured(msg), lambda: self._measurement_sample(msg))
        if refusal is not None:
            line = self.refusals.refuse('measurement', refusal)
            if line:
                self.get_logger().warning(line)
            if not expected:
                if y is not None and refusal.reason in ('stale', 'not_expected'):
                    self._note_resync_candidate(msg)
                return
            y = math.nan               # answered at its sample: hold the last command
        self._last_meas_wall = time.monotonic()
        resumed = self.plant_silent
        self._resync_msg, self._resync_run = None, 0
        if self.plant_silent:
            self.plant_silent = False
            self.get_logger().info('plant back: resuming')
        self.gate.answered(k)
        # the held command u(k−1) the plant reports (a refused message's is not trusted)
        u_held = float(msg.effort[0]) if refusal is None and len(msg.effort) else math.nan
        if not self.history and k > 0:
            # (re)started mid-run: the laws start at the operating point (the held command
            # u(k−1) is in the measurement) and the command blends from the held one
            u_prev = u_held if math.isfinite(u_held) else 0.0
            if math.isfinite(y):
                n = min(RESTART_SEED_SAMPLES, self.history.maxlen)
                for j in range(n):
                    self.history.append((k - n + j, u_prev, y))
                self._activate(self.law_name, transfer_from=u_prev)
        elif resumed:
            # leaving the safe output: from what the actuator holds, through the blend
            u_prev = u_held if math.isfinite(u_held) else self.safe_output
            self.switcher.applied(u_prev)
            self.switcher.transfer_from(u_prev)
        elif self._last_k >= 0:
            # real time: what the actuator really held, and the samples whose measurement was
            # lost on the way.  The laws learn the command the plant reports it held (a late
            # command is not applied) and advance through the missing samples with it, so
            # their memory and time base stay the plant's; a steady lateness would otherwise
            # act as a delay, lost samples as a faster clock, neither designed for.  In
            # lock-step neither happens (the command is exact, no sample is skipped).
            held = u_held if math.isfinite(u_held) else self.rt.last_u
            if held != self.rt.last_u:
                self.switcher.applied(held)
                self.counts['applied_corrections'] += 1
            gap = k - 1 - self._last_k
            if 0 < gap <= validation.REAL_TIME_WINDOW:
                for _ in range(gap):
                    self.switcher.hold(held)
                self.counts['missed_measurements'] += gap
        sw = self.switcher
        t0 = time.perf_counter()
        if math.isfinite(y):
            u = sw.step(y, lambda lead: self.scenario.reference_preview(k, self.te, lead))
        else:
            self.counts['bad_measurements'] += 1
            u = sw.hold(self.rt.last_u)
            y = self.rt.last_y
        self.compute.append(time.perf_counter() - t0)
        self.history.append((k, u, y))
        self._last_k = k
        self._publish_command(k, u, self.scenario.reference_preview(k, self.te, 0))
        if self.incoming is not None and self.incoming.advance(self.history):
            self._swap_in()
        self.counts['samples'] += 1
        if self.counts['samples'] % self.diag_period == 0:
            self.publish_diagnostics()

    def _publish_command(self, k, u, w):
        sec, nanosec = interface.stamp_parts(k, self.te)
        if not self._cmd_matched:      # the first command: every subscriber gets it
            if not wait_matched(self, self.pub_cmd, COMMAND, peers_of=MEASUREMENT,
                                listeners_of=MEASUREMENT, timeout=FIRST_COMMAND_MATCH_TIMEOUT):
                self.get_logger().warning(
                    f'first command sent after {FIRST_COMMAND_MATCH_TIMEOUT:g} s without every '
                    f'subscriber of {COMMAND} matched: a late one misses the first commands')
            self._cmd_matched = True
        self.pub_cmd.publish(wire.COMMAND_LAYOUT.pack(sec, nanosec, position=(w,), effort=(u,)))

    def publish_diagnostics(self):
        c = np.asarray(self.compute) * 1e6 if self.compute else np.zeros(1)
        st = DiagnosticStatus(level=DiagnosticStatus.OK if not self.plant_silent
                              else DiagnosticStatus.WARN,
                              name='rgpc/controller', hardware_id='actuator',
                              message=f'running {self.law_name}' if self.rt else 'no law')
        vals = {'law': self.law_name, 'design_version': self.version,
                'design_id': self.design_id,
                'compute_us_last': f'{c[-1]:.2f}', 'compute_us_median': f'{np.median(c):.2f}',
                'compute_us_p99': f'{np.percentile(c, 99):.2f}',
                'saturated': bool(self.rt.saturated) if self.rt else False,
                **self.counts, **self.refusals.as_dict()}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = interface.stamp_of(max(self._last_k, 0), self.te)
        self.pub_diag.publish(arr)


def main(args=None):
    runtime.run([ControllerNode], args)


if __name__ == '__main__':
    main()
