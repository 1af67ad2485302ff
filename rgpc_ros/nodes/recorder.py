"""recorder_node: records the loop's topics to MCAP (see :mod:`rgpc_ros.core.recording`).

Messages are taken serialized (raw CDR) and written as they are: log time = receive time
(wall clock, ns), publish time = the sample stamp carried by the message.  Default topics:
every rgpc topic, /clock, the controller diagnostics and /parameter_events (so a switch of law
is visible in the log).  The file is closed cleanly on shutdown, Ctrl-C and SIGTERM; the
Python buffer is pushed to the OS every ``flush_period`` so that after a SIGKILL everything
up to the last complete chunk can be read back.

Nothing is overwritten unread: the subscriptions keep all samples (reliable, keep-all, like
the loop's publishers: a lagging recorder slows a lock-step loop instead of losing samples).
Every ``message_lost`` event the middleware reports is counted per topic, logged at once and
written into the rosbag2 metadata (``custom_data: messages_lost…``) and the closing log line.
As its own process (``recorder_node``) the first Ctrl-C/SIGTERM stops recording only after
what has already arrived is written (at most ``drain_timeout`` s); a second one stops at once.
"""

import importlib
import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from ..core.config import FIELD_BY_NAME
from ..core.recording import McapRecorder, RecordingError, qos_yaml, run_metadata
from ..core.recording import stamp_ns_of_cdr
from ..interface import LATCHED_TOPICS, STAMPED_TYPES, TOPIC_TYPES
from . import parameters, runtime
from .qos import qos_for

__all__ = ['RecorderNode', 'DEFAULT_TOPICS', 'main', 'msg_class', 'closing_logger']

#: topics recorded by default: everything the loop publishes
DEFAULT_TOPICS = TOPIC_TYPES


def msg_class(type_name):
    """'pkg/msg/Type' → the generated Python class."""
    pkg, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def closing_logger(node):
    """The node's logger while its context is up; after Ctrl-C/SIGTERM has shut the context
    down, a child logger that rcl does not forward to /rosout (the node's own one would print
    "Failed to publish log message to rosout: publisher's context is invalid")."""
    if node.context.ok():
        return node.get_logger()
    import rclpy.logging
    return rclpy.logging.get_logger(f'{node.get_name()}.shutdown')


class RecorderNode(Node):
    """See module docstring.  ``path`` and ``topics`` may be given as keyword arguments (they
    are the defaults of the parameters of the same name)."""

    def __init__(self, name='recorder', path='', topics=None, metadata=None, **kwargs):
        super().__init__(name, **kwargs)
        param = parameters.node_param
        self.path = param(self, 'path', path or time.strftime('runs/%Y%m%d-%H%M%S/run.mcap'),
                          'output MCAP file')
        topics = param(self, 'topics', list(topics or DEFAULT_TOPICS), 'topics to record')
        flush_period = float(param(self, 'flush_period', 0.5,
                                   'seconds between pushes of buffered data to the OS'))
        self.drain_timeout = float(param(self, 'drain_timeout', 3.0, 'on Ctrl-C/SIGTERM: wall '
                                         'seconds at most to write what has already arrived'))
        self.lost = {}               #: topic → messages the middleware reported lost
        shared = list(FIELD_BY_NAME)
        parameters.declare_fields(self, shared, read_only=True)
        meta = run_metadata(parameters.flat_params(self, shared), law='', mode='',
                            extra=metadata or {})
        self.rec = McapRecorder(self.path, metadata=meta)   # fails at once: RecordingError
        self.failed = None
        self._pending = {}
        for topic in topics:
            type_name = DEFAULT_TOPICS.get(topic)
            if type_name is None:
                self._pending[topic] = None
                continue
            self._subscribe(topic, type_name)
        if self._pending:
            self.create_timer(0.5, self._discover)
        self.create_timer(flush_period, self._flush)
        self.get_logger().info(f'recording to {self.path}')

    def _subscribe(self, topic, type_name):
        latched = topic in LATCHED_TOPICS
        qos = qos_for(topic)
        self.rec.add_topic(topic, type_name, qos_yaml(True, latched, qos.depth,
                                                      keep_all=not latched))
        stamped = type_name in STAMPED_TYPES
        self.lost.setdefault(topic, 0)
        events = SubscriptionEventCallbacks(
            message_lost=lambda info, t=topic: self._on_lost(t, info))
        self.create_subscription(msg_class(type_name), topic,
                                 lambda data, t=topic, s=stamped: self._on_msg(t, s, data),
                                 qos, raw=True, event_callbacks=events)

    def _on_lost(self, topic, info):
        n = int(info.total_count_change)
        self.lost[topic] = self.lost.get(topic, 0) + n
        self.rec.lost[topic] = self.lost[topic]
        self.get_logger().error(f'{topic}: the middleware lost {n} message(s) before the '
                                f'recorder took them ({self.lost[topic]} on this topic so far)')

    def _discover(self):
        known = dict(self.get_topic_names_and_types())
        for topic in [t for t in self._pending if t in known]:
            self._subscribe(topic, known[topic][0])
            del self._pending[topic]

    def _on_msg(self, topic, stamped, data):
        if self.failed:
            return
        now = time.time_ns()
        pub = stamp_ns_of_cdr(data) if stamped else None
        try:
            self.rec.write(topic, data, now, pub if pub is not None else now)
        except RecordingError as exc:
            self._fail(exc)

    def _flush(self):
        if self.failed:
            return
        try:
            self.rec.flush()
        except RecordingError as exc:
            self._fail(exc)

    def _fail(self, exc):
        self.failed = str(exc)
        closing_logger(self).error(f'{exc} — recording stopped, the loop goes on')

    @property
    def counts(self):
        return {t: v.count for t, v in self.rec.topics.items()}

    @property
    def total(self):
        return sum(self.counts.values())

    def drain(self, executor):
        """Spin until nothing new has arrived for 0.3 s (at most ``drain_timeout`` s)."""
        t_end = time.monotonic() + self.drain_timeout
        last, quiet_since = self.total, time.monotonic()
        while time.monotonic() < t_end and time.monotonic() - quiet_since < 0.3:
            executor.spin_once(timeout_sec=0.05)
            if self.total != last:
                last, quiet_since = self.total, time.monotonic()

    def close(self):
        """Finish the file (idempotent) and say what is in it."""
        if self.rec.closed:
            return
        try:
            self.rec.close()
            lost = sum(self.lost.values())
            counts = ', '.join(f'{t} {n}' for t, n in self.counts.items() if n)
            log = closing_logger(self)
            (log.error if lost else log.info)(
                f'closed {self.path}: {self.total} messages ({counts}); messages lost: {lost}'
                + (' (' + ', '.join(f'{t} {n}' for t, n in self.lost.items() if n) + ')'
                   if lost else ''))
        except RecordingError as exc:
            self._fail(exc)


def main(args=None):
    """recorder_node: the first Ctrl-C/SIGTERM drains what has arrived, then closes."""
    runtime.run([RecorderNode], args)

if __name__ == '__main__':
    main()
