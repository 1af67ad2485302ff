"""design_server: computes every law from its parameters and serves them.

* Designs at start and again whenever a design field is changed through the standard
  parameter services (``ros2 param set /design_server gpc.n2 8``); a write that changes no
  design field (``use_sim_time``, a value equal to the current one) designs nothing.  The
  on-set callback validates the values and starts the design on a worker **process**
  (``design_worker``: ``process``, started once with the node, 'forkserver'; ``thread`` keeps it
  in this process), so neither the executor nor — through the GIL — a real-time loop in the same
  process waits for it (a design may take seconds: N2 = 1000 takes ≈ 30 s); the worker also
  builds everything served (values, content hash), the node only swaps the finished result
  in.  It waits up to ANSWER_WAIT s for it: a design that fails by then is refused through
  SetParametersResult with the reason.  A design that finishes later is committed and announced
  then; if it fails, the reason is logged and announced (``error``) and the design fields go
  back to the served design's values.  The laws already served stay either way.
* Each served design has an identity, ``design_id`` = ``<content hash>@<server start, ns>``:
  a restarted server (its version counter starts again at 1) announces a new identity, and
  the controller loads whatever design has an identity other than its own.
* ``/rgpc/get_law`` (rcl_interfaces/srv/GetParameters) serves the laws as typed values:
  names ``version``, ``design_id``, ``laws`` and ``<law>.<key>`` with the keys
  :data:`rgpc_ros.core.laws.SPEC_KEYS` of :meth:`~rgpc_ros.core.laws.Law.runtime_spec`
  (``kind``, ``lead``, ``te``, ``S``, ``R``, ``T``, ``A``, ``B``, ``q_n``, ``q_a`` …) plus
  ``<law>.paper.R/S/T`` (paper convention) and
  ``<law>.gamma``; the exact export ``<law>.state_space.{n,te,lead,inputs,output,A,B,C,D}``
  (inputs [w(t+lead), y(t)], output u(t); matrices row-major), ``<law>.sos.{w,y}`` and
  ``<law>.accuracy.{paper,implemented,state_space,sos}``.  Unknown names come back as
  PARAMETER_NOT_SET.
* ``/rgpc/redesign`` (std_srvs/Trigger) re-runs the design (on the worker, answered as a
  parameter write is): success and message.
* ``/rgpc/design`` (std_msgs/String, latched) announces each design: JSON with version,
  design_id, laws, γ and the design time (and ``error`` when a later design failed).
* An unexpected exception in a design is a refused request with its reason, never a dead
  node.
"""

import hashlib
import json
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from concurrent.futures import TimeoutError as FutureTimeout

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..core.config import validate
from ..core.design import design_all
from ..core.errors import RgpcError
from ..core.laws import spec_values, verdict_name
from ..interface import DESIGN, GET_LAW, REDESIGN
from . import parameters, runtime
from .qos import LATCHED_QOS

__all__ = ['DesignServer', 'to_parameter_value', 'main']

DESIGN_FIELDS = parameters.fields_with_prefix('plant.', 'model.', 'gpc.', 'hinf.', 'youla.')
#: wall seconds a parameter write (or /rgpc/redesign) waits for its design before answering:
#: the longest the executor is held; a design that fails sooner is refused with its reason
ANSWER_WAIT = 0.3
#: wall seconds between looks at a design still running on the worker
POLL_PERIOD = 0.05


def to_parameter_value(v):
    """Python value → rcl_interfaces/ParameterValue (typed arrays for lists)."""
    pv = ParameterValue()
    if isinstance(v, bool):
        pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, v
    elif isinstance(v, int):
        pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, v
    elif isinstance(v, float):
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, v
    elif isinstance(v, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, v
    elif isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v) and v:
        pv.type, pv.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, list(v)
    elif isinstance(v, (list, tuple)):
        pv.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        pv.double_array_value = [float(x) for x in v]
    return pv


def _export_values(name, exp):
    """``<law>.state_space.*`` (A, B, C, D row-major, n, te, lead, inputs, output),
    ``<law>.sos.w`` / ``<law>.sos.y`` (rows of 6, flattened) and ``<law>.accuracy.<form>``
    (max deviation of Sd, Sc, Gc from the running law) of :mod:`rgpc_ros.core.export`."""
    from ..core.export import INPUTS, OUTPUT
    pre = f'{name}.state_space.'
    out = {pre + 'n': exp.order, pre + 'te': float(exp.te), pre + 'lead': int(exp.lead),
           pre + 'inputs': list(INPUTS), pre + 'output': OUTPUT}
    for key, m in (('A', exp.a), ('B', exp.b), ('C', exp.c), ('D', exp.d)):
        out[pre + key] = [float(x) for x in np.ravel(m)]
    for key, inp in (('w', INPUTS[0]), ('y', INPUTS[1])):
        out[f'{name}.sos.{key}'] = [float(x) for x in np.ravel(exp.sos[inp])]
    for form, acc in exp.accuracy.items():
        out[f'{name}.accuracy.{form}'] = float(acc['max'])
    return out


class DesignServer(Node):
    """See module docstring.  Constructor kwargs go to ``Node``."""

    def __init__(self, name='design_server', **kwargs):
        super().__init__(name, **kwargs)
        parameters.declare_fields(self, DESIGN_FIELDS)
        self.start_ns = time.time_ns()
        self.version = 0
        self.values = {}               # name → python value served
        self.design_id = ''
        self.last_error = ''
        self.design = None
        self.designs_run = 0           #: designs computed (a write that changes nothing: none)
        self._served_flat = None       # design fields of the served design
        self.worker_kind = parameters.node_param(
            self, 'design_worker', 'process', 'where re-designs run: a worker process '
            '(off the GIL) or a thread of this process', WORKERS)
        self._worker = _make_worker(self.worker_kind)
        self._job = None               # (flat, future) of the design running on the worker
        self.pub = self.create_publisher(String, DESIGN, LATCHED_QOS)
        self.create_service(GetParameters, GET_LAW, self._on_get)
        self.create_service(Trigger, REDESIGN, self._on_redesign)
        flat = parameters.current_values(self, DESIGN_FIELDS)
        try:
            self._commit(flat, self._design(flat))
        except Exception as exc:  # noqa: BLE001 - reported, the node stays up
            self.last_error = _reason(exc)
            self.get_logger().error(f'initial design failed, nothing served: '
                                    f'{self.last_error}')
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        # on the steady clock: the server must commit a design with use_sim_time and no /clock
        self.create_timer(POLL_PERIOD, self._poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _design(self, flat):
        self.designs_run += 1
        return served_design(flat)

    def _commit(self, flat, d):
        """Serve ``d`` (a :class:`ServedDesign` of ``flat``); a design equal to the served
        one changes nothing (same identity, no announcement)."""
        values = dict(d.values)
        self._served_flat = dict(flat)
        self.last_error = ''
        design_id = f'{d.content_hash}@{self.start_ns}'
        if design_id == self.design_id:
            return False
        self.version += 1
        values['version'] = self.version
        values['design_id'] = self.design_id = design_id
        self.values = values
        self.design = d
        self.pub.publish(String(data=json.dumps(self._summary())))
        self.get_logger().info(f'design {self.version} served in '
                               f'{round(d.seconds, 4)} s (id {design_id})')
        for name, why in d.failures.items():
            self.get_logger().warning(f'{name} not served: {why}')
        return True

    def _summary(self, error=None):
        d = self.design
        out = {'version': self.version, 'design_id': self.design_id, 'laws': list(d.laws),
               'failures': d.failures, 'gamma': d.gamma, 'seconds': round(d.seconds, 4)}
        if error:
            out['error'] = error
        return out

    # -- designs on the worker -----------------------------------------------------------------
    def _start(self, flat):
        """Design ``flat`` on the worker and wait up to ANSWER_WAIT s: None while it runs (or
        done and committed), else the reason it failed."""
        self.designs_run += 1
        if self._job is not None:      # superseded: drop it if it has not started yet
            self._job[1].cancel()
        try:
            fut = self._worker.submit(served_design, dict(flat))
        except BrokenProcessPool:                 # the worker died (killed): a new one
            self._worker = _make_worker(self.worker_kind)
            fut = self._worker.submit(served_design, dict(flat))
        self._job = (dict(flat), fut)
        try:
            fut.result(timeout=ANSWER_WAIT)
        except FutureTimeout:
            self.get_logger().info(f'design running on the worker (> {ANSWER_WAIT} s); the '
                                   f'current laws are served meanwhile')
            return None
        except Exception as exc:  # noqa: BLE001 - any failure is a refusal with its reason
            self._job = None
            self.last_error = _reason(exc)
            return self.last_error
        return None

    def _poll(self):
        """Commit a design that finished on the worker; on failure, say so and put the design
        fields back to the served design's values."""
        if self._job is None or not self._job[1].done():
            return
        flat, fut = self._job
        self._job = None
        try:
            self._commit(flat, fut.result())
        except Exception as exc:  # noqa: BLE001 - reported, the served laws stay
            self.last_error = _reason(exc)
            self.get_logger().error(f'design failed, still serving design {self.version}: '
                                    f'{self.last_error}')
            if self.design is not None:
                self.pub.publish(String(data=json.dumps(self._summary(self.last_error))))
            if self._served_flat is not None:
                self.set_parameters(parameters.overrides_from_flat(
                    {k: v for k, v in self._served_flat.items()
                     if v != parameters.current_values(self, [k])[k]}))

    def _requested(self, params):
        """The design fields after ``params`` are applied, and whether any of them differs
        from what is served or being designed."""
        flat = parameters.current_values(self, DESIGN_FIELDS)
        for prm in params:
            if prm.name not in DESIGN_FIELDS:
                continue
            v = prm.value
            flat[prm.name] = [float(x) for x in v] if hasattr(v, '__len__') and \
                not isinstance(v, str) else v
        target = self._job[0] if self._job is not None else self._served_flat
        return flat, flat != target

    def _on_set(self, params):
        """Validate; start the design of a changed design field (see module docstring)."""
        flat, changed = self._requested(params)
        if not changed:
            return SetParametersResult(successful=True)
        try:
            validate(flat, strict=False)
        except RgpcError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        why = self._start(flat)
        if why is not None:
            self.get_logger().warning(f'parameter change refused: {why}')
            return SetParametersResult(successful=False, reason=why)
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        """Commit and announce the design of this write if it is ready (else :meth:`_poll`
        does when it is)."""
        if any(p.name in DESIGN_FIELDS for p in params):
            self._poll()

    def _on_get(self, request, response):
        response.values = [to_parameter_value(self.values[n]) if n in self.values
                           else ParameterValue() for n in request.names]
        return response

    def _on_redesign(self, request, response):
        flat = parameters.current_values(self, DESIGN_FIELDS)
        if self._job is not None:
            response.success, response.message = False, 'a design is running; try again'
            return response
        why = self._start(flat)
        self._poll()
        if why is not None:
            response.success, response.message = False, why
        elif self._job is not None:
            response.success, response.message = True, 'design running; announced on ' \
                f'{DESIGN} when done'
        else:
            response.success, response.message = True, f'design {self.version}'
        return response

    def destroy_node(self):
        self._worker.shutdown(wait=False, cancel_futures=True)
        # a design still running in the worker process is not waited for
        for proc in list((getattr(self._worker, '_processes', None) or {}).values()):
            proc.terminate()
        return super().destroy_node()


#: where re-designs run (parameter ``design_worker``)
WORKERS = ('process', 'thread')


def _warm_up():
    """Run once in a new worker process: the design modules imported before any design."""
    return True


def _worker_init(node_pid):
    """Worker initializer: the design runs at normal scheduling (never a real-time policy
    inherited from the node: a loop with ``realtime_priority`` preempts it; a lower nice
    value starved it on a loaded machine), and the worker ends when the node's process is
    gone (also after a SIGKILL of the node, which no shutdown handler sees)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass

    def watch():
        while True:
            time.sleep(1.0)
            try:
                os.kill(node_pid, 0)
            except ProcessLookupError:
                os._exit(0)
    threading.Thread(target=watch, name='node_watch', daemon=True).start()


def _make_worker(kind):
    """One design worker: a process ('forkserver': a clean interpreter with the design
    modules preloaded, started now and kept) or a thread."""
    if kind == 'thread':
        return ThreadPoolExecutor(max_workers=1, thread_name_prefix='design')
    ctx = multiprocessing.get_context('forkserver')
    # not this module: a worker re-runs the main module (``python -m …design_server``) as
    # __mp_main__, and runpy warns when it is in sys.modules already
    ctx.set_forkserver_preload(['rgpc_ros.core.design'])
    pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(),))
    pool.submit(_warm_up)
    return pool


class ServedDesign:
    """What the server serves of one design, built where the design ran (plain data, so a
    worker process sends it back cheaply): ``values`` (name → value, without ``version`` and
    ``design_id``), their ``content_hash``, ``laws``, ``failures`` (law → reason), ``gamma``
    (law → γ or None) and ``seconds`` (wall time of the design)."""

    def __init__(self, values, laws, failures, gamma, seconds):
        self.values, self.laws, self.failures = values, laws, failures
        self.gamma, self.seconds = gamma, seconds
        self.content_hash = content_hash(values)


def served_design(flat):
    """Design every law of ``flat`` and build what is served (:class:`ServedDesign`); runs on
    the design worker."""
    t0 = time.perf_counter()
    d = design_all(validate(flat, strict=False))
    exports = d.exports()              # the exact export too, here and not on the executor
    values = {}
    for name, law in d.laws.items():
        values.update(spec_values(name, law.runtime_spec()))
        values[f'{name}.paper.R'] = [float(x) for x in law.R]
        values[f'{name}.paper.S'] = [float(x) for x in law.S]
        values[f'{name}.paper.T'] = [float(x) for x in law.T]
        g = law.info.get('gamma')
        if g is not None:
            values[f'{name}.gamma'] = float(g)
        values.update(_export_values(name, exports[name]))
        if law.info.get('verdict'):
            values[verdict_name(name)] = json.dumps(law.info['verdict'], default=float)
    values['laws'] = list(d.laws)
    return ServedDesign(values, list(d.laws), dict(d.failures),
                        {n: law.info.get('gamma') for n, law in d.laws.items()},
                        time.perf_counter() - t0)


def content_hash(values):
    """Hash of the served laws' values (canonical JSON), the content part of a design_id."""
    text = json.dumps(values, sort_keys=True, default=float)
    return hashlib.sha256(text.encode('utf-8')).hexdigest()[:16]


def _reason(exc):
    """One line for any design failure: an RgpcError's message, else the exception type and
    message (an unexpected error, refused rather than fatal)."""
    if isinstance(exc, RgpcError):
        return str(exc)
    first = (str(exc).strip().splitlines() or [''])[0]
    return f'unexpected {type(exc).__name__} in the design: {first}'


def main(args=None):
    return runtime.run([DesignServer], args)


if __name__ == '__main__':
    raise SystemExit(main())
