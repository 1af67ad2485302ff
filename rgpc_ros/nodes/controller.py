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

from ..core.controller import HISTORY_DEFAULT, Controller
from ..core.simulate import limits_from, scenario_from
from ..core.laws import LAW_NAMES, spec_names, specs_from_values
from .. import interface, validation
from ..interface import COMMAND, DESIGN, DIAGNOSTICS, GET_LAW, MEASUREMENT
from . import parameters, runtime, wire
from .graph import wait_matched
from .qos import LATCHED_QOS, LOOP_QOS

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


class ControllerNode(Node):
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
        self.core = Controller(self.scenario, self.te, limits_from(p), history)
        self.core.law_name = law_name

        self.version = 0
        self.design_id = ''            # identity of the loaded design (survives restarts)
        self._cmd_matched = False
        self._counts = {'samples': 0, 'switches': 0, 'reloads': 0, 'rejected_switches': 0,
                        'plant_silent': 0}
        self.compute = deque(maxlen=COMPUTE_WINDOW)     # compute times of the last samples [s]
        self.plant_silent = False
        self._last_meas_wall = time.monotonic()
        self.switch_log = []           # (first sample run by the new law, old, new)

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
        if self.timeout > 0 and self.core.last_k >= 0 and \
                now - self._last_meas_wall > self.timeout:
            if not self.plant_silent:
                self.plant_silent = True
                self._counts['plant_silent'] += 1
                self.get_logger().warning(f'no measurement for {self.timeout} s: plant silent,'
                                          f' commanding safe output {self.safe_output}')
                # the laws remember what the actuator was told (conditioned on it)
                self.core.silent(self.safe_output)
            self._publish_command(self.core.last_k + 1, self.safe_output, math.nan)

    def _wants_design(self):
        return not self.specs or (self._wanted_id is not None and
                                  self._wanted_id != self.design_id)

    def _fetch(self):
        names = ['version', 'design_id'] + spec_names()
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
        specs = specs_from_values(got)
        if not specs:
            self.get_logger().info('design service has no laws yet', throttle_duration_sec=5.0)
            self._next_fetch = time.monotonic() + self._retry
            return
        old = self.specs.get(self.law_name)
        self.version = int(got.get('version') or 0)
        self.design_id = str(got.get('design_id') or '')
        if self._wants_design():       # re-designed meanwhile: fetch again, after a pause
            self._next_fetch = time.monotonic() + self._retry
        else:
            self._retry = RETRY_FIRST
        self.get_logger().info(f'loaded design {self.version} ({self.design_id}): '
                               f'{", ".join(specs)}')
        running = self.core.running
        if running and self.law_name in specs and specs[self.law_name] != old:
            self._counts['reloads'] += 1
        if self.core.load(specs):
            self._join_loop()
            if self.mode == 'real_time':
                note = runtime.prepare_real_time(self.rt_priority)
                if note:
                    self.get_logger().info(note)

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
        k = interface.sample_of(msg.header.stamp, self.te)
        return k if last < k <= min(last + self.gate.window, self._k_max) else None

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
            self._note_resync_candidate(msg)
        return None

    def _on_measurement(self, msg):
        checked = self._checked(msg)
        if checked is None:
            return
        k, y, u_held = checked
        self._last_meas_wall = time.monotonic()
        self._resync_msg, self._resync_run = None, 0
        if self.plant_silent:
            self.plant_silent = False
            self.get_logger().info('plant back: resuming')
        self.gate.answered(k)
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
        rt = self.rt
        st = DiagnosticStatus(level=DiagnosticStatus.OK if not self.plant_silent
                              else DiagnosticStatus.WARN,
                              name='rgpc/controller', hardware_id='actuator',
                              message=f'running {self.law_name}' if rt else 'no law')
        vals = {'law': self.law_name, 'design_version': self.version,
                'design_id': self.design_id,
                'compute_us_last': f'{c[-1]:.2f}', 'compute_us_median': f'{np.median(c):.2f}',
                'compute_us_p99': f'{np.percentile(c, 99):.2f}',
                'saturated': bool(rt.saturated) if rt else False,
                **self.counts, **self.refusals.as_dict()}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = interface.stamp_of(max(self.core.last_k, 0), self.te)
        self.pub_diag.publish(arr)


def main(args=None):
    runtime.run([ControllerNode], args)


if __name__ == '__main__':
    main()
