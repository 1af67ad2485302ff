"""rgpc_loop: the whole loop in one process and one executor (plant, disturbance, design
server, controller, and the recorder when it is asked for).

``rgpc_loop --ros-args --params-file config/paper.yaml`` runs the paper's experiment in
lock-step and exits when the plant has run ``scenario.duration``; ``-p plant.mode:=real_time``
… see the README.
"""

import sys

from . import common

import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402

__all__ = ['build_loop', 'spin_until_done', 'drain_recorder', 'main']


def build_loop(context=None, overrides=None, recorder=None):
    """The four loop nodes (and a recorder when ``recorder`` is a dict of its options)."""
    from .controller import ControllerNode
    from .design_server import DesignServer
    from .disturbance import DisturbanceNode
    from .plant import PlantNode
    kw = {'context': context} if context is not None else {}
    ov = dict(overrides or {})
    if recorder is not None:
        # the plant starts only when the recorder subscribes (and is matched): k = 0 is in the file
        from rclpy.parameter import Parameter
        plant_ov = list(ov.get('plant', []))
        if not any(p.name == 'wait_for_nodes' for p in plant_ov):
            plant_ov.append(Parameter('wait_for_nodes', value=[recorder.get('name', 'recorder')]))
        ov['plant'] = plant_ov
    nodes = {'design_server': DesignServer(parameter_overrides=ov.get('design_server', []), **kw),
             'disturbance': DisturbanceNode(parameter_overrides=ov.get('disturbance', []), **kw),
             'controller': ControllerNode(parameter_overrides=ov.get('controller', []), **kw),
             'plant': PlantNode(parameter_overrides=ov.get('plant', []), **kw)}
    if recorder is not None:
        from .recorder import RecorderNode
        nodes['recorder'] = RecorderNode(parameter_overrides=ov.get('recorder', []), **kw,
                                         **recorder)
    return nodes


def spin_until_done(executor, nodes, timeout=None):
    """Spin until the plant has finished its run (or ``timeout`` wall seconds)."""
    plant = nodes['plant']
    # spin_until_future_complete keeps the EventsExecutor in its own loop (no return to
    # Python per event): several times the rate of a spin_once loop
    executor.spin_until_future_complete(plant.finished, timeout_sec=timeout)
    return plant.done


def drain_recorder(executor, nodes, timeout=5.0):
    """After a run: spin until the recorder has every command sample (or ``timeout`` s), then
    send a last diagnostics message so the log ends with the final counts."""
    import time
    rec, n = nodes['recorder'], len(nodes['plant'].log)
    t_end = time.monotonic() + timeout
    while rec.counts.get('/rgpc/command', 0) < n and time.monotonic() < t_end:
        executor.spin_once(timeout_sec=0.02)
    nodes['controller'].publish_diagnostics()
    executor.spin_once(timeout_sec=0.05)


def main(args=None):
    """Entry point; the recorder joins when RGPC_LOOP_RECORD=1 is set."""
    import os
    from rclpy.signals import SignalHandlerOptions
    from .recorder import stop_on_signals
    rclpy.init(args=args if args is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()      # Ctrl-C/SIGTERM end the spin; the close runs after it
    nodes = {}
    ex = None
    try:
        record = os.environ.get('RGPC_LOOP_RECORD') == '1'
        nodes = build_loop(recorder={} if record else None)
        ex = common.make_executor()
        for n in nodes.values():
            ex.add_node(n)
        plant = nodes['plant']
        common.spin_while_ok(ex, until=lambda: plant.done or bool(stop))
        if rclpy.ok():
            nodes['controller'].publish_diagnostics()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        common.shutdown(nodes.values(), ex)
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
