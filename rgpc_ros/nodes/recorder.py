"""recorder_node: records the loop's topics to MCAP (see :mod:`rgpc_ros.io.recording`).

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

One file per run (doc/faults.md): when the plant restarts — its sample clock goes back to
sample 0 on /rgpc/measurement, /rgpc/tick or /clock after a later sample in this file — the
file is closed whole and the next run goes to ``<stem>-2.mcap`` (then ``-3`` …) beside it.
Every file has an ``rgpc_run`` metadata record (``run``: its number, ``file``, and for a
later run ``previous_file`` and ``started_by``: what showed the restart); a file closed by a
restart ends with an ``rgpc_run_end`` record (``reason``, ``next_file``).  ``metadata.yaml``
lists every file of the directory (a split bag, read whole by rosbag2 readers).  As its own
process, with ``stop_after_run`` (default) the recorder takes the rest of the run, closes the
file and exits 0 once the plant reports its run complete (/rgpc/diagnostics ``state: done``).

Any other topic is recorded too, of the type discovery finds for it (``topics``, looked up
every 0.5 s until it appears).  ``interface: ros2_control`` (a rig, doc/ros2-control.md): the
default topics are the rig profile's (:data:`RIG_TOPICS`), and the file carries no ``rgpc``
run record — this package's parameters do not describe a rig (its plant is what is to be
identified), so ``rgpc identify`` takes Te from ``--te`` or the stamps and writes no plant.
"""

import os

import importlib
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from ..core.config import FIELD_BY_NAME
from ..io.recording import McapRecorder, RecordingError, qos_yaml, run_metadata
from ..io.recording import merge_bag_metadata, stamp_ns_of_cdr, write_bag_metadata
from ..io.loop_time import CLOCK_TOPICS
from ..interface import (CLOCK, DIAGNOSTICS, LATCHED_TOPICS, MEASUREMENT, PLANT_STATUS,
                         STAMPED_TYPES, TICK, TOPIC_TYPES)
from ..rig import COMMAND_TOPIC, STATE_TOPIC
from . import parameters, runtime
from .qos import qos_for
from .rig_io import declare_profile
from .snapshot import Snapshots
from .wire import MEASUREMENT_LAYOUT

__all__ = ['RecorderNode', 'DEFAULT_TOPICS', 'RIG_TOPICS', 'main', 'msg_class',
           'closing_logger']

#: topics recorded by default: everything the loop publishes
DEFAULT_TOPICS = TOPIC_TYPES
#: topics recorded by default with ``interface: ros2_control``: the rig profile's defaults (the
#: state, the command, the controller's reference) and the controller's diagnostics
RIG_TOPICS = (STATE_TOPIC, COMMAND_TOPIC, '/controller/reference', DIAGNOSTICS)
#: topics with one message per loop sample (or every few, /clock), stamped with it: a drain
#: waits until each has reached the last sample any of them had when it began
PER_SAMPLE_TOPICS = CLOCK_TOPICS       # measurement, command, /clock
#: seconds without a new per-sample message after which a drain of a finished run stops: more
#: than Fast DDS's default heartbeat period (3 s), by which a held-back tail is repaired
REPAIR_QUIET = 3.5
#: seconds without any message after which a drain of a recording with no per-sample topic
#: stops
QUIET = 0.3
#: the plant's sample clock: stamp 0 on one of these after a later stamp is a new run
RUN_START_TOPICS = (MEASUREMENT, TICK, CLOCK)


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


_TICK_ZERO = b'\x00\x01\x00\x00' + bytes(8) + b'\x02\x00\x00\x000\x00'


def _plant_sample_zero(topic, data):
    """Whether ``data`` is the plant's own message of sample 0 on ``topic`` (its layout byte
    for byte: a foreign or garbled message stamped 0 does not start a new run)."""
    if topic == MEASUREMENT:
        return MEASUREMENT_LAYOUT.unpack(data) is not None
    if topic == TICK:
        return bytes(data[:len(_TICK_ZERO)]) == _TICK_ZERO
    return len(data) == 12                     # /clock: encapsulation + Time


class RecorderNode(Node):
    """See module docstring.  ``path`` and ``topics`` may be given as keyword arguments (they
    are the defaults of the parameters of the same name)."""

    def __init__(self, name='recorder', path='', topics=None, metadata=None,
                 stop_after_run=True, **kwargs):
        super().__init__(name, **kwargs)
        param = parameters.node_param
        self.path = param(self, 'path', path or time.strftime('runs/%Y%m%d-%H%M%S/run.mcap'),
                          'output MCAP file')
        rig = declare_profile(self) == 'ros2_control'
        topics = param(self, 'topics', list(topics or (RIG_TOPICS if rig else DEFAULT_TOPICS)),
                       'topics to record')
        flush_period = float(param(self, 'flush_period', 0.5,
                                   'seconds between pushes of buffered data to the OS'))
        self.drain_timeout = float(param(self, 'drain_timeout', 10.0, 'on Ctrl-C/SIGTERM: wall '
                                         'seconds at most to write what was already sent'))
        self.stop_after_run = bool(param(
            self, 'stop_after_run', bool(stop_after_run), 'as its own process: close the file '
            'and exit once the plant reports its run complete'))
        self.lost = {}               #: topic → messages the middleware reported lost
        shared = list(FIELD_BY_NAME)
        parameters.declare_fields(self, shared, read_only=True)
        self._meta = None if rig else run_metadata(parameters.current_values(self, shared),
                                                   law='', mode='', extra=metadata or {})
        self.rec = McapRecorder(self.path, metadata=self._meta)  # fails at once: RecordingError
        self.rec.add_metadata('rgpc_run', {'run': 1, 'file': os.path.basename(self.path)})
        self.runs = [self.path]      #: the files of this recording, one per run
        self._closed_meta = []       # rosbag2 metadata of the files closed so far
        self._run_stamps = {}        # RUN_START_TOPICS → last stamp in this file [ns]
        #: the stamp of the plant's report that its run is complete (``state: done``, stamped
        #: with the sample after its last) [ns], None until then and in a new run
        self.run_end_ns = None
        self.snapshots = Snapshots.attach(self, self._meta)   # snapshot mode, or None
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
        if topic in RUN_START_TOPICS and pub is not None:
            if pub == 0 and self._run_stamps.get(topic, 0) > 0 and \
                    _plant_sample_zero(topic, data):
                self._new_run(f'{topic} stamp 0 after '
                              f'{self._run_stamps[topic] / 1e9:.9g} s: the plant restarted')
            self._run_stamps[topic] = pub
        elif topic == DIAGNOSTICS and self.run_end_ns is None:
            self._note_run_complete(data)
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

    def _note_run_complete(self, data):
        try:
            arr = deserialize_message(bytes(data), DiagnosticArray)
        except Exception:  # noqa: BLE001 - not a DiagnosticArray we can read: not the plant's
            return
        for st in arr.status:
            if st.name == PLANT_STATUS and any(kv.key == 'state' and kv.value == 'done'
                                               for kv in st.values):
                self.run_end_ns = arr.header.stamp.sec * 1_000_000_000 + \
                    arr.header.stamp.nanosec
                if self.stop_after_run:
                    self.get_logger().info('the plant reports its run complete: taking the '
                                           'rest, then closing the recording')

    def _run_path(self, n):
        stem, ext = os.path.splitext(self.path)
        return f'{stem}-{n}{ext or ".mcap"}'

    def _new_run(self, reason):
        """Close this run's file whole and record the next run into a file of its own."""
        n = len(self.runs) + 1
        path = self._run_path(n)
        old = self.rec
        try:
            old.add_metadata('rgpc_run_end', {'reason': reason,
                                              'next_file': os.path.basename(path)})
            old.close()
            self._closed_meta.append(old.bag_metadata())
            rec = McapRecorder(path, metadata=self._meta)
            rec.add_metadata('rgpc_run', {'run': n, 'file': os.path.basename(path),
                                          'previous_file': os.path.basename(old.path),
                                          'started_by': reason})
            for topic, t in old.topics.items():
                rec.add_topic(topic, t.type_name, t.qos)
            rec.lost = {t: 0 for t in old.lost}
        except RecordingError as exc:
            self._fail(exc)
            return
        self.rec = rec
        self.runs.append(path)
        self.tails, self._tail_at, self._run_stamps = {}, {}, {}
        self.run_end_ns = None
        self.get_logger().warning(f'{reason}: run {n - 1} closed in {old.path} '
                                  f'({sum(t.count for t in old.topics.values())} messages); '
                                  f'run {n} records to {path}')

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
    def run_complete(self):
        """Whether the plant reported this run complete."""
        return self.run_end_ns is not None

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

        Every message already waiting in the subscriptions' queues is written first
        (:meth:`take_queued`): the newest sample *written* is not the newest *sent*, a busy
        recorder is behind by what its queues hold.  Then, with per-sample topics:

        * the plant reported its run complete (:attr:`run_end_ns`): until each has reached
          the run's last sample — no wait once they have, however long the run took to end;
        * while the loop still runs: until each has reached the newest sample any of them
          had at the start (a topic silent for :data:`REPAIR_QUIET` s is not waited for);
        * a finished run whose end nobody reported: after :data:`REPAIR_QUIET` s of silence,
          so that a tail the middleware holds back for a repair is in the file.

        Without per-sample topics: until nothing arrives for :data:`QUIET` s."""
        def newest():
            return max((stamp for stamp, _ in self.tails.values()), default=None)

        t_end = time.monotonic() + self.drain_timeout
        self.take_queued(executor, t_end)
        target = newest()
        last, quiet_since = self.total, time.monotonic()
        while time.monotonic() < t_end:
            if self.run_end_ns is not None and self.tails and \
                    self.tails_reach(self.run_end_ns - 1):
                return                 # the next sample of every topic would be past the end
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
            if silent < QUIET and self.run_end_ns is None and self.tails_reach(target, now):
                self.take_queued(executor, t_end)
                return

    def take_queued(self, executor, t_end):
        """Write the messages already waiting in the subscriptions' queues (until two spins
        in a row find nothing to write: one may run a timer instead), at most until
        ``t_end`` (monotonic)."""
        idle = 0
        while idle < 2 and time.monotonic() < t_end:
            before = self.total
            executor.spin_once(timeout_sec=0)
            idle = idle + 1 if self.total == before else 0

    def close(self):
        """Finish the file (idempotent) and say what is in it."""
        if self.snapshots:
            self.snapshots.close()
        if self.rec.closed:
            return
        try:
            self.rec.close()
            if self._closed_meta:
                write_bag_metadata(self.path, merge_bag_metadata(
                    self._closed_meta + [self.rec.bag_metadata()]))
            lost = sum(self.lost.values())
            counts = ', '.join(f'{t} {n}' for t, n in self.counts.items() if n)
            log = closing_logger(self)
            (log.error if lost else log.info)(
                f'closed {self.rec.path}'
                + (f' (run {len(self.runs)} of this recording)' if len(self.runs) > 1 else '')
                + f': {self.total} messages ({counts}); messages lost: {lost}'
                + (' (' + ', '.join(f'{t} {n}' for t, n in self.lost.items() if n) + ')'
                   if lost else ''))
        except RecordingError as exc:
            self._fail(exc)


def _run_over(nodes):
    return nodes[0].stop_after_run and nodes[0].run_complete


def main(args=None):
    """recorder_node: the first Ctrl-C/SIGTERM, or the plant's run complete
    (``stop_after_run``), drains what was already sent, then closes."""
    return runtime.run([RecorderNode], args, until=_run_over)

if __name__ == '__main__':
    raise SystemExit(main())
