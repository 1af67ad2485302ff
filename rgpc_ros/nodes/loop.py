"""rgpc_loop: the whole loop in one process and one executor (plant, disturbance, design
server, controller, and the recorder when it is asked for), and :class:`LoopRun`, the one way
this package runs a loop in-process (the demo, the tests and the benchmarks use it).

``rgpc_loop --ros-args --params-file config/paper.yaml`` runs the paper's experiment in
lock-step and exits when the plant has run ``scenario.duration``;
``--ros-args -p mode:=real_time`` samples on the wall clock instead (doc/ros-interface.md,
"Two loop modes").  The recorder joins when the environment has RGPC_LOOP_RECORD=1, a live
view (:mod:`rgpc_ros.nodes.live_view`, doc/live-view.md) with RGPC_LOOP_LIVE=PORT.
"""

import os
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future

from ..core.errors import RgpcError
from ..domains import ensure_local_discovery, exit_if_security_unavailable
from ..interface import COMMAND
from .parameters import overrides_from_flat, warn_unknown_overrides
from .runtime import SPIN_SLICE, make_executor, shutdown, spin_until, spin_while_ok, \
    stop_on_signals, ignore_signals_while_leaving

__all__ = ['NODE_NAMES', 'build_loop', 'loop_overrides', 'LoopRun', 'main']

#: the loop's nodes, in the order they are built
NODE_NAMES = ('design_server', 'disturbance', 'controller', 'plant')
#: wall seconds the recorder gets after a run to take the last samples off the wire
DRAIN_TIMEOUT = 5.0


def build_loop(context=None, overrides=None, recorder=None, open_loop=False, watchers=()):
    """The four loop nodes (and a recorder when ``recorder`` is a dict of its options);
    ``overrides`` maps node name → rclpy ``Parameter`` list; ``watchers``: names of nodes
    outside the loop (a live view) that the plant waits for as for the recorder, so that they
    too get every sample from k = 0.

    ``open_loop``: the identification experiment with the excitation on the command —
    excitation_node (key ``excitation``) replaces the design server and the controller."""
    from .controller import ControllerNode
    from .design_server import DesignServer
    from .disturbance import DisturbanceNode
    from .excitation import ExcitationNode
    from .plant import PlantNode
    kw = {'context': context} if context is not None else {}
    ov = dict(overrides or {})
    wait_for = ([recorder.get('name', 'recorder')] if recorder is not None else []) + \
        list(watchers)
    if wait_for:
        # the plant starts only when the recorder subscribes (and is matched): k = 0 is in the file
        from rclpy.parameter import Parameter
        plant_ov = list(ov.get('plant', []))
        if not any(p.name == 'wait_for_nodes' for p in plant_ov):
            plant_ov.append(Parameter('wait_for_nodes', value=wait_for))
        ov['plant'] = plant_ov
    classes = {'design_server': DesignServer, 'disturbance': DisturbanceNode,
               'controller': ControllerNode, 'plant': PlantNode}
    if open_loop:
        del classes['design_server'], classes['controller']
        classes['excitation'] = ExcitationNode
    nodes = {name: cls(parameter_overrides=ov.get(name, []), **kw)
             for name, cls in classes.items()}
    if recorder is not None:
        from .recorder import RecorderNode
        # in one process the loop ends the recording (LoopRun.drain_recorder, then close)
        nodes['recorder'] = RecorderNode(parameter_overrides=ov.get('recorder', []), **kw,
                                         **dict({'stop_after_run': False}, **recorder))
    return nodes


def loop_overrides(flat, law=None, mode=None, **per_node):
    """Overrides of every loop node from one flat parameter dict (as ``load_yaml`` gives it):
    ``law`` goes to the controller, ``mode`` to the plant and the controller, ``per_node``
    maps a node name to a dict of further values for that node alone."""
    extra = {name: {} for name in NODE_NAMES + ('excitation', 'recorder')}
    if law is not None:
        extra['controller']['law'] = law
    if mode is not None:
        extra['plant']['mode'] = extra['controller']['mode'] = mode
    for name, values in per_node.items():
        extra[name].update(values)
    return {name: overrides_from_flat(dict(flat, **values)) for name, values in extra.items()}


class LoopRun:
    """One run of the loop in this process: build the nodes on a context of their own, spin
    until the plant has run its samples, drain the recorder, shut everything down.

    >>> with LoopRun(flat, law='hinf', recorder={'path': 'run.mcap'}) as run:  # doctest: +SKIP
    ...     run.run(timeout=60)
    ...     run.log.shape            # (samples, 4): k, y_measured, y, u

    ``context``: an initialised rclpy context to use (and shut down at exit); by default a new
    one on the environment's ROS_DOMAIN_ID.  ``overrides`` (node name → Parameter list)
    replaces those built from ``flat``/``law``/``mode``/``per_node``.

    The design server spins on an executor and thread of its own (:attr:`side_executor`):
    a parameter write it answers (it may wait up to ANSWER_WAIT for a design) never holds up
    a sample; the design itself runs on its worker process.
    """

    def __init__(self, flat=None, law=None, mode=None, recorder=None, context=None,
                 executor='events', overrides=None, open_loop=False, watchers=(), **per_node):
        if overrides is None and flat is not None:
            overrides = loop_overrides(flat, law, mode, **per_node)
        self._overrides, self._recorder, self._open_loop = overrides, recorder, open_loop
        self._watchers = tuple(watchers)
        self._executor_kind, self.context = executor, context
        self.nodes, self.executor, self.wall = {}, None, None
        self.side_executor, self._side_thread = None, None
        self._side_stop = threading.Event()

    def __enter__(self):
        if self.context is None:
            ensure_local_discovery()
            self.context = rclpy.Context()
            self.context.init()
        try:
            self.nodes = build_loop(self.context, self._overrides, self._recorder,
                                    self._open_loop, self._watchers)
            self.executor = make_executor(self._executor_kind, self.context)
            for name, n in self.nodes.items():
                if name != 'design_server':
                    self.executor.add_node(n)
            if 'design_server' in self.nodes:
                self.side_executor = make_executor(self._executor_kind, self.context)
                self.side_executor.add_node(self.nodes['design_server'])
                self._side_thread = threading.Thread(
                    target=spin_while_ok, name='design_server',
                    args=(self.side_executor, self._side_stop.is_set, self.context),
                    daemon=True)
                self._side_thread.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Destroy the nodes (the recorder finishes its file) and shut the context down."""
        self._side_stop.set()
        if self._side_thread is not None:
            self._side_thread.join(timeout=5)
        if self.side_executor is not None:
            self.side_executor.shutdown()
        self.side_executor, self._side_thread = None, None
        shutdown(self.nodes.values(), self.executor)
        self.nodes, self.executor = {}, None
        self.context.try_shutdown()

    def __getitem__(self, name):
        return self.nodes[name]

    def spin(self, timeout=None, until=None):
        """Spin until the plant has finished (True), or ``timeout`` s / a shutdown / ``until()``
        (False)."""
        t0 = time.monotonic()
        plant = self.nodes['plant']
        end, timer = plant.finished, None
        if until is not None:
            # the EventsExecutor keeps a busy loop inside spin_until_future_complete past its
            # timeout: a timer in the loop itself ends the wait when ``until()`` turns true
            end = Future()
            plant.finished.add_done_callback(lambda _f: end.done() or end.set_result(True))

            def check():
                if until() and not end.done():
                    end.set_result(False)
            timer = plant.create_timer(5 * SPIN_SLICE, check)
        spin_until(self.executor, end, self.context, timeout, until)
        if timer is not None:
            plant.destroy_timer(timer)
        done = plant.finished.done()
        self.wall = time.monotonic() - t0
        return done

    def run(self, timeout=120.0):
        """Spin to the end of the run and drain the recorder; RgpcError when the loop does
        not finish within ``timeout`` wall seconds."""
        if not self.spin(timeout):
            if not self.context.ok():
                return self
            raise RgpcError(f'the loop did not finish within {timeout} s '
                            f'(sample {self.nodes["plant"].k})')
        if 'recorder' in self.nodes:
            self.drain_recorder()
        return self

    def drain_recorder(self, timeout=DRAIN_TIMEOUT):
        """Spin until the recorder has every command sample (or ``timeout`` s), then send a
        last diagnostics message so the log ends with the final counts."""
        rec, n = self.nodes['recorder'], len(self.nodes['plant'].log)
        t_end = time.monotonic() + timeout
        while rec.counts.get(COMMAND, 0) < n and time.monotonic() < t_end:
            self.executor.spin_once(timeout_sec=0.02)
        self.commander.publish_diagnostics()
        self.executor.spin_once(timeout_sec=0.05)

    @property
    def commander(self):
        """The node that sends the commands: the controller, or the excitation node of an
        open-loop experiment."""
        return self.nodes.get('controller') or self.nodes['excitation']

    @property
    def log(self):
        """The plant's log as an array: rows (k, y_measured, y, u)."""
        return np.array(self.nodes['plant'].log)

    @property
    def stats(self):
        """The plant's counters (late/missed/bad commands, sampling periods)."""
        return dict(self.nodes['plant'].stats)


def main(args=None):
    """Entry point: ``rgpc_loop [--ros-args …]``; the exit code: 0, 2 when a node refuses to
    start (one line on stderr, as :func:`rgpc_ros.nodes.runtime.run`)."""
    from rclpy.exceptions import ParameterException
    from rclpy.signals import SignalHandlerOptions
    exit_if_security_unavailable()
    ensure_local_discovery()
    rclpy.init(args=args if args is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()      # Ctrl-C/SIGTERM end the spin; the close runs after it
    record = os.environ.get('RGPC_LOOP_RECORD') == '1'
    try:
        with LoopRun(recorder={} if record else None, open_loop=_open_loop(),
                     context=rclpy.get_default_context()) as run:
            try:
                warn_unknown_overrides(list(run.nodes.values()),
                                       sys.argv if args is None else args)
                _add_live_view(run, os.environ.get('RGPC_LOOP_LIVE'))
                run.spin(until=lambda: bool(stop))
                if run.context.ok():
                    if record:
                        run.drain_recorder()
                    else:
                        run.commander.publish_diagnostics()
            finally:
                ignore_signals_while_leaving()    # the close below is never cut short
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RgpcError, ValueError, ParameterException) as exc:
        print(f'rgpc_loop: error: {exc}', file=sys.stderr)     # a node refused to start
        return 2
    finally:
        rclpy.try_shutdown()
    return 0



def _add_live_view(run, port):
    """RGPC_LOOP_LIVE=PORT: live_view_node in the loop's process and executor."""
    if not port:
        return
    from .live_view import LiveViewNode
    try:
        node = LiveViewNode(port=int(port), context=run.context)
    except (ValueError, RgpcError) as exc:
        print(f'rgpc_loop: error: RGPC_LOOP_LIVE={port}: {exc}', file=sys.stderr)
        raise SystemExit(2) from None
    run.nodes['live_view'] = node
    run.executor.add_node(node)


def _open_loop():
    """True when the parameters ask for an open-loop experiment (excitation on the command):
    read through a probe node, so the --params-file/-p rules are rclpy's own."""
    from rclpy.node import Node
    probe = Node('rgpc_loop_probe')
    try:
        shape = probe.declare_parameter('scenario.excitation.shape', 'none').value
        target = probe.declare_parameter('scenario.excitation.target', 'reference').value
    finally:
        probe.destroy_node()
    return shape != 'none' and target == 'command'


if __name__ == '__main__':
    raise SystemExit(main())
