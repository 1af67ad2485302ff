"""controller_node: runs the primary GPC, a robustified GPC or the H∞ law.

The law is chosen by the parameter ``law`` and loaded only from the design service
(/rgpc/get_law) — at start, and again whenever the design server announces a new design.
Switching through the standard set_parameters service is **bumpless**: the new law's memory is
seeded from the recorded history of applied u, measured y and the reference, so the command
does not jump.  An unknown law, or one the server does not provide, is refused with the reason
and the loop goes on with the law it had.

Per sample: measurement k in → u(k) = law(y(k), w(k + lead)) → command k out (JointState:
position = reference w(k), effort = u(k)).  Reference and limits come from the shared
parameters (``scenario.reference.*``, ``limits.*``).  A NaN/inf measurement holds the last
command, is counted, and the law resumes on the next good sample.
"""

import json
import math
import time
from collections import deque

import numpy as np

from . import common
from .common import (COMMAND, DESIGN, DIAGNOSTICS, GET_LAW, LATCHED_QOS, LOOP_QOS,
                     MEASUREMENT, ACTUATOR, Y_MEASURED)

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import parameter_value_to_python  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from ..core.config import validate  # noqa: E402
from ..core.design import limits_from, scenario_from  # noqa: E402
from ..core.laws import LAW_NAMES  # noqa: E402
from ..core.rst import RuntimeLaw  # noqa: E402
from ..core.simulate import seed_at_rest  # noqa: E402

__all__ = ['ControllerNode', 'main']

_SHARED = ['plant.te'] + common.fields_with_prefix('scenario.', 'limits.')
SPEC_KEYS = ('kind', 'lead', 'te', 'S', 'R', 'T', 'A', 'B', 'q_n', 'q_a', 'q_b', 'q_c', 'q_d',
             'q_drive')


class ControllerNode(Node):
    """See module docstring.  Constructor kwargs go to ``Node``."""

    def __init__(self, name='controller', **kwargs):
        super().__init__(name, **kwargs)
        common.declare_fields(self, _SHARED, read_only=True)
        param = common.node_param
        self.law_name = param(self, 'law', 'robustified', 'control law to run', LAW_NAMES,
                              read_only=False)
        self.history = deque(maxlen=max(16, int(param(
            self, 'history_samples', 1000, 'samples of u, y kept to seed a law at a switch'))))
        self.timeout = float(param(self, 'measurement_timeout', 0.0, 'wall seconds without a '
                                   'measurement before going to safe_output (0 = off)'))
        self.safe_output = float(param(self, 'safe_output', 0.0,
                                       'command sent while the plant is silent'))
        self.diag_period = max(1, int(param(self, 'diagnostics_period', 100,
                                            'samples between diagnostics messages')))
        self.retry_max = float(param(self, 'retry_max', 5.0,
                                     'longest wait between design-service retries [s]'))
        p = validate(common.flat_params(self, _SHARED), strict=False)
        self.te = p['plant.te']
        self.scenario = scenario_from(p)
        self.limits = limits_from(p)

        self.specs = {}                # law → runtime spec (from the design service)
        self.version = 0
        self.rt = None                 # active RuntimeLaw
        self.pending = None            # measurement that arrived before a law was loaded
        self._cmd_matched = False
        self.counts = {'samples': 0, 'bad_measurements': 0, 'switches': 0, 'reloads': 0,
                       'rejected_switches': 0, 'plant_silent': 0}
        self.compute = deque(maxlen=1000)     # compute times of the last samples [s]
        self.plant_silent = False
        self._last_meas_wall = time.monotonic()
        self._last_k = -1
        self.switch_log = []           # (first sample run by the new law, old, new)

        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.cli = self.create_client(GetParameters, GET_LAW)
        self.pub_cmd = self.create_publisher(JointState, COMMAND, LOOP_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, LOOP_QOS)
        self.create_subscription(JointState, MEASUREMENT, self._on_measurement, LOOP_QOS)
        self.create_subscription(String, DESIGN, self._on_design, LATCHED_QOS)
        self._retry = 0.1
        self._fetching = False
        self._next_fetch = 0.0
        self._wanted_version = 1
        self.create_timer(0.05, self._poll)
        self._cmd = JointState(name=[ACTUATOR])

    # -- laws from the design service ---------------------------------------------------------
    def _poll(self):
        now = time.monotonic()
        if self.version < self._wanted_version and not self._fetching and now >= self._next_fetch:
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
            self._publish_command(self._last_k + 1, self.safe_output, math.nan)

    def _fetch(self):
        names = ['version'] + [f'{law}.{k}' for law in LAW_NAMES for k in SPEC_KEYS]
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
        old = self.specs.get(self.law_name)
        self.specs, self.version = specs, int(version)
        self._retry = 0.1
        self.get_logger().info(f'loaded design {self.version}: {", ".join(specs)}')
        if self.law_name in specs and (self.rt is None or specs[self.law_name] != old):
            if self.rt is not None:
                self.counts['reloads'] += 1
            self._activate(self.law_name)
        if self.pending is not None and self.rt is not None:
            msg, self.pending = self.pending, None
            self._on_measurement(msg)

    def _on_design(self, msg):
        try:
            v = int(json.loads(msg.data)['version'])
        except (ValueError, KeyError, TypeError):
            return
        self._wanted_version = max(self._wanted_version, v)
        if v > self.version:
            self._next_fetch = 0.0

    # -- laws at run time ----------------------------------------------------------------------
    def _build(self, name):
        return RuntimeLaw.from_spec(self.specs[name], name=name, **self.limits)

    def _activate(self, name):
        """Make ``name`` the running law, its memory seeded from the history (bumpless)."""
        rt = self._build(name)
        if self.history:
            ks = [h[0] for h in self.history]
            k_next = ks[-1] + 1
            n = len(ks)
            w_hist = self.scenario.reference_preview(np.arange(k_next - n, k_next), self.te,
                                                     rt.lead)
            rt.seed([h[1] for h in self.history], [h[2] for h in self.history], w_hist)
        else:
            seed_at_rest(rt, self.scenario, self.te, rt.lead)
        self.rt = rt
        self.law_name = name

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
    def _on_measurement(self, msg):
        self._last_meas_wall = time.monotonic()
        if self.plant_silent:
            self.plant_silent = False
            self.get_logger().info('plant back: resuming')
        k = common.sample_of(msg.header.stamp, self.te)
        if self.rt is None:
            self.pending = msg
            return
        try:
            i = msg.name.index(Y_MEASURED)
        except ValueError:
            i = 0
        y = float(msg.position[i]) if len(msg.position) > i else math.nan
        if not self.history and k > 0:
            # (re)started mid-run: assume the operating point is steady
            u_prev = float(msg.effort[0]) if len(msg.effort) else 0.0
            if math.isfinite(y):
                for j in range(min(64, self.history.maxlen)):
                    self.history.append((k - 64 + j, u_prev, y))
                self._activate(self.law_name)
        rt = self.rt
        w = self.scenario.reference_preview(k, self.te, rt.lead)
        t0 = time.perf_counter()
        if math.isfinite(y):
            u = rt.step(y, w)
        else:
            self.counts['bad_measurements'] += 1
            u = rt.hold(rt.last_u)
            y = rt.last_y
        self.compute.append(time.perf_counter() - t0)
        self.history.append((k, u, y))
        self._last_k = k
        self._publish_command(k, u, self.scenario.reference_preview(k, self.te, 0))
        self.counts['samples'] += 1
        if self.counts['samples'] % self.diag_period == 0:
            self.publish_diagnostics()

    def _publish_command(self, k, u, w):
        cmd = self._cmd
        cmd.header.stamp = common.stamp_of(k, self.te)
        cmd.position = [w]
        cmd.effort = [u]
        if not self._cmd_matched:      # the first command: every subscriber gets it
            common.wait_matched(self, self.pub_cmd, COMMAND, peers_of=MEASUREMENT)
            self._cmd_matched = True
        self.pub_cmd.publish(cmd)

    def publish_diagnostics(self):
        c = np.asarray(self.compute) * 1e6 if self.compute else np.zeros(1)
        st = DiagnosticStatus(level=DiagnosticStatus.OK if not self.plant_silent
                              else DiagnosticStatus.WARN,
                              name='rgpc/controller', hardware_id='actuator',
                              message=f'running {self.law_name}' if self.rt else 'no law')
        vals = {'law': self.law_name, 'design_version': self.version,
                'compute_us_last': f'{c[-1]:.2f}', 'compute_us_median': f'{np.median(c):.2f}',
                'compute_us_p99': f'{np.percentile(c, 99):.2f}',
                'saturated': bool(self.rt.saturated) if self.rt else False,
                **self.counts}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = common.stamp_of(max(self._last_k, 0), self.te)
        self.pub_diag.publish(arr)


def main(args=None):
    common.run([ControllerNode], args)


if __name__ == '__main__':
    main()
