"""The recorder's snapshot mode (README → doc/live-view.md "Snapshots"): the node side of
:mod:`rgpc_ros.io.snapshot` — its parameters, the ``~/snapshot`` service (std_srvs/Trigger)
and the trigger on a diagnostics fault.  The recorder calls four hooks: :meth:`Snapshots.attach`,
:meth:`~Snapshots.add_topic`, :meth:`~Snapshots.take` and :meth:`~Snapshots.close`.

Parameters (of the recorder): ``snapshot_seconds`` (loop seconds kept in memory; 0 = off, the
default), ``snapshot_after`` (loop seconds written after the trigger), ``snapshot_dir`` (default
``snapshots/`` beside the recording), ``snapshot_on_fault`` (trigger on a WARN/ERROR status or
a rising fault counter on /rgpc/diagnostics), ``snapshot_counters`` (those counters).
"""

import os

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from ..io.recording import RecordingError
from ..io.snapshot import FAULT_COUNTERS, FaultWatch, SnapshotBuffer
from ..interface import DIAGNOSTICS
from . import parameters

__all__ = ['Snapshots']


class Snapshots:
    """Snapshot mode of ``node`` (a recorder with ``path``); see the module docstring."""

    @classmethod
    def attach(cls, node, metadata):
        """Declare the snapshot parameters on ``node``; a :class:`Snapshots` when
        ``snapshot_seconds`` > 0, else None.  ValueError for a bad window."""
        param = parameters.node_param
        seconds = float(param(node, 'snapshot_seconds', 0.0, 'snapshot mode: loop seconds kept '
                              'in memory and written before a trigger (0 = off)'))
        after = float(param(node, 'snapshot_after', 2.0, 'snapshot mode: loop seconds written '
                            'after the trigger'))
        directory = param(node, 'snapshot_dir', '', 'snapshot mode: directory of the snapshot '
                          'files (default: snapshots/ beside the recording)')
        on_fault = bool(param(node, 'snapshot_on_fault', True, 'snapshot mode: trigger when a '
                              'diagnostics status goes WARN/ERROR or a fault counter rises'))
        counters = param(node, 'snapshot_counters', list(FAULT_COUNTERS), 'snapshot mode: '
                         'diagnostics counters whose rise is a fault')
        if seconds == 0:
            return None
        directory = directory or os.path.join(os.path.dirname(os.path.abspath(node.path)),
                                              'snapshots')
        return cls(node, SnapshotBuffer(seconds, after, directory, metadata),
                   FaultWatch(counters) if on_fault else None)

    def __init__(self, node, buffer, watch):
        self.node, self.buffer, self.watch = node, buffer, watch
        self.failed = None
        node.create_service(Trigger, '~/snapshot', self._on_service)
        node.get_logger().info(
            f'snapshot mode: the last {buffer.seconds:g} s and {buffer.after:g} s after a '
            f'trigger (~/snapshot{", a diagnostics fault" if watch else ""}) go to '
            f'{buffer.directory}')

    def add_topic(self, topic, type_name, qos):
        self.buffer.add_topic(topic, type_name, qos)

    def take(self, topic, data, log_ns, publish_ns):
        """One message as the recorder took it (never raises)."""
        if self.failed:
            return
        try:
            done = self.buffer.take(topic, data, log_ns, publish_ns)
            if done:
                self._finished(done)
            if self.watch is not None and topic.endswith(DIAGNOSTICS):
                self._check(data)
        except RecordingError as exc:
            self.failed = str(exc)
            self.node.get_logger().error(f'{exc} — snapshots stopped, the recording goes on')

    def _check(self, data):
        try:
            arr = deserialize_message(bytes(data), DiagnosticArray)
        except Exception:  # noqa: BLE001 (a foreign message on the topic: not ours to judge)
            return
        at = arr.header.stamp.sec * 1_000_000_000 + arr.header.stamp.nanosec
        for st in arr.status:
            level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
            reason = self.watch.fault(st.name, level, st.message,
                                      {kv.key: kv.value for kv in st.values})
            if reason:
                self._started(self.buffer.trigger(reason, at), reason)

    def _on_service(self, _request, response):
        if self.failed:
            response.success, response.message = False, self.failed
            return response
        try:
            path = self.buffer.trigger('~/snapshot service')
        except RecordingError as exc:
            response.success, response.message = False, str(exc)
            return response
        self._started(path, 'asked for')
        response.success, response.message = True, path
        return response

    def _started(self, path, reason):
        self.node.get_logger().warning(f'snapshot ({reason}) → {path}',
                                       throttle_duration_sec=1.0)

    def _finished(self, path):
        self.node.get_logger().info(f'snapshot written: {path}')

    def close(self):
        """Finish a snapshot still being written (idempotent)."""
        from .recorder import closing_logger
        try:
            path = self.buffer.finish()
        except RecordingError as exc:
            closing_logger(self.node).error(str(exc))
            return
        if path:
            closing_logger(self.node).info(f'snapshot written: {path}')
