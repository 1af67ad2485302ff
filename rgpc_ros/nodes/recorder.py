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
what was already sent is written (:meth:`RecorderNode.drain`, at most ``drain_timeout`` s); a
second one stops at once.

Why a drain waits for the tails: a reliable reader delivers in order, so when the middleware
drops one sample on the way to a busy recorder (a full transport buffer) every later sample of
that writer is held back until the writer repairs it, which Fast DDS does on its heartbeat
(3 s by default).  A recording stopped within that window would miss the whole tail of one
topic (seen: /rgpc/command 5623…5999 of 6000 while /rgpc/measurement was complete).
"""

import importlib
import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from ..core.config import FIELD_BY_NAME
from ..core.recording import McapRecorder, RecordingError, qos_yaml, run_metadata
from ..core.recording import stamp_ns_of_cdr
from ..core.loop_time import CLOCK_TOPICS
from ..interface import LATCHED_TOPICS, STAMPED_TYPES, TOPIC_TYPES
from . import parameters, runtime
from .qos import qos_for
from .snapshot import Snapshots

__all__ = ['RecorderNode', 'DEFAULT_TOPICS', 'main', 'msg_class', 'closing_logger']

#: topics recorded by default: everything the loop publishes
DEFAULT_TOPICS = TOPIC_TYPES
#: topics with one message per loop sample (or every few, /clock), stamped with it: a drain
#: waits until each has reached the last sample any of them had when it began
PER_SAMPLE_TOPICS = CLOCK_TOPICS       # measurement, command, /clock
#: seconds without a new per-sample message after which a drain of a finished run stops: more
#: than Fast DDS's default heartbeat period (3 s), by which a held-back tail is repaired
REPAIR_QUIET = 3.5
#: seconds without any message after which a drain of a recording with no per-sample topic
#: stops
QUIET = 0.3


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
        self.drain_timeout = float(param(self, 'drain_timeout', 10.0, 'on Ctrl-C/SIGTERM: wall '
                                         'seconds at most to write what was already sent'))
        self.lost = {}               #: topic → messages the middleware reported lost
        shared = list(FIELD_BY_NAME)
        parameters.declare_fields(self, shared, read_only=True)
        meta = run_metadata(parameters.current_values(self, shared), law='', mode='',
                            extra=metadata or {})
        self.rec = McapRecorder(self.path, metadata=meta)   # fails at once: RecordingError
        self.snapshots = Snapshots.attach(self, meta)        # snapshot mode, or None
        self.failed = None
        #: per-sample topic → (last stamp, the step between its last two stamps) in ns
        self.tails = {}
        self._tail_at = {}           #: per-sample topic → when its last message came (monotonic)
        self._pending = {}
        self._subs = {}              #: topic → its subscription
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
        offered = qos_yaml(True, latched, qos.depth, keep_all=not latched)
        self.rec.add_topic(topic, type_name, offered)
        if self.snapshots:
            self.snapshots.add_topic(topic, type_name, offered)
        stamped = type_name in STAMPED_TYPES
        self.lost.setdefault(topic, 0)
        events = SubscriptionEventCallbacks(
            message_lost=lambda info, t=topic: self._on_lost(t, info))
        self._subs[topic] = self.create_subscription(
            msg_class(type_name), topic, lambda data, t=topic, s=stamped: self._on_msg(t, s, data),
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
        if pub is not None and topic in PER_SAMPLE_TOPICS:
            last = self.tails.get(topic)
            self.tails[topic] = (pub, pub - last[0] if last and pub > last[0] else
                                 (last[1] if last else 0))
            self._tail_at[topic] = time.monotonic()
        if self.snapshots:
            self.snapshots.take(topic, data, now, pub if pub is not None else now)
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

    def tails_reach(self, stamp_ns, now=None):
        """Whether every per-sample topic recorded so far has reached ``stamp_ns`` (a topic
        published every few samples: its next message would lie beyond it), leaving out a
        topic silent for :data:`REPAIR_QUIET` s (its writer is gone), and no per-sample topic
        with a matched publisher has delivered nothing yet (its first sample may be the one
        held back: then the whole stream is)."""
        now = time.monotonic() if now is None else now
        if any(t not in self.tails and sub.get_publisher_count() > 0
               for t, sub in self._subs.items() if t in PER_SAMPLE_TOPICS):
            return False
        return all(last + step > stamp_ns if step else last >= stamp_ns
                   for t, (last, step) in self.tails.items()
                   if now - self._tail_at[t] < REPAIR_QUIET)

    def drain(self, executor):
        """Spin until what was sent before the call is written, at most ``drain_timeout`` s.

        With per-sample topics: until each has reached the newest sample any of them had at
        the start, while the loop still runs (a topic silent for :data:`REPAIR_QUIET` s is
        not waited for); once nothing new arrives on them (a finished run) only after
        :data:`REPAIR_QUIET` s of silence, so that a tail the middleware holds back for a
        repair is in the file.  Without: until nothing arrives for :data:`QUIET` s."""
        def newest():
            return max((stamp for stamp, _ in self.tails.values()), default=None)

        t_end = time.monotonic() + self.drain_timeout
        target = newest()
        last, quiet_since = self.total, time.monotonic()
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if self.total != last:
                last, quiet_since = self.total, now
            if target is None:
                target = newest()
                if target is None and now - quiet_since >= QUIET:
                    return
                continue
            silent = now - max(self._tail_at.values())
            if silent >= REPAIR_QUIET:
                return
            if silent < QUIET and self.tails_reach(target, now):
                return

    def close(self):
        """Finish the file (idempotent) and say what is in it."""
        if self.snapshots:
            self.snapshots.close()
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
    """recorder_node: the first Ctrl-C/SIGTERM drains what was already sent, then closes."""
    runtime.run([RecorderNode], args)

if __name__ == '__main__':
    main()
