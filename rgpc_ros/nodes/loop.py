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


def build_loop(context=None, overrides=None, recorder=None, open_loop=False):
    """The four loop nodes (and a recorder when ``recorder`` is a dict of its options).

    ``open_loop``: the identification experiment with the excitation on the command —
    excitation_node (key ``excitation``) replaces the design server and the controller."""
    from .controller import ControllerNode
    from .design_server import DesignServer
    from .disturbance import DisturbanceNode
    from .plant import PlantNode
    kw = {'context': context} if context is not None else {}
    ov = overrides or {}
    if open_loop:
        from .excitation import ExcitationNode
        nodes = {'excitation': ExcitationNode(parameter_overrides=ov.get('excitation', []),
                                              **kw)}
    else:
        nodes = {'design_server': DesignServer(parameter_overrides=ov.get('design_server', []),
                                               **kw),
                 'controller': ControllerNode(parameter_overrides=ov.get('controller', []), **kw)}
    nodes.update(
        {'disturbance': DisturbanceNode(parameter_overrides=ov.get('disturbance', []), **kw),
         'plant': PlantNode(parameter_overrides=ov.get('plant', []), **kw)})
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
    nodes.get('controller', nodes.get('excitation')).publish_diagnostics()
    executor.spin_once(timeout_sec=0.05)


def main(args=None):
    """Entry point; the recorder joins when RGPC_LOOP_RECORD=1 is set."""
    import os
    rclpy.init(args=args if args is not None else sys.argv)
    nodes = {}
    ex = None
    try:
        record = os.environ.get('RGPC_LOOP_RECORD') == '1'
        nodes = build_loop(recorder={} if record else None, open_loop=_open_loop())
        ex = common.make_executor()
        for n in nodes.values():
            ex.add_node(n)
        plant = nodes['plant']
        common.spin_while_ok(ex, until=lambda: plant.done)
        if rclpy.ok() and 'controller' in nodes:
            nodes['controller'].publish_diagnostics()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        common.shutdown(nodes.values(), ex)
        rclpy.try_shutdown()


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
    main()
