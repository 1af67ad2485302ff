"""Snapshot recording: the seconds around a fault, in the recorder's format — no rclpy.

rosbag2's snapshot mode (and what rosbag2 issue 900 asks of it): the recorder keeps the last
``seconds`` of every recorded topic in memory and, when triggered, writes them plus ``after``
seconds more to a new MCAP file (:class:`rgpc_ros.io.recording.McapRecorder`: the same schemas,
channels and metadata as every other recording).  Times are the loop's (the sample stamps,
:class:`rgpc_ros.io.loop_time.LoopClock`), so the window is counted in samples whatever the
wall clock does (lock-step runs faster than real time).

:class:`FaultWatch` decides which diagnostics report is a fault: a status at WARN or worse,
or a fault counter (:data:`FAULT_COUNTERS`) that went up since that status's last report.
"""

import os
import time
from collections import deque

from ..interface import LATCHED_TOPICS
from .loop_time import LoopClock
from .recording import McapRecorder

__all__ = ['FAULT_COUNTERS', 'RETAIN_MARGIN', 'SnapshotBuffer', 'FaultWatch']

#: diagnostics counters whose increase is a fault (plant and controller, doc/faults.md)
FAULT_COUNTERS = ('bad_measurements', 'missed_measurements', 'late_commands',
                  'missed_commands', 'bad_commands', 'missing_disturbance', 'plant_silent')
#: loop seconds kept beyond ``seconds``: a fault is reported up to a diagnostics period after
#: it happened, and the window is counted back from the report's stamp
RETAIN_MARGIN = 1.0
#: loop seconds past the window's end before the file is finished (the topics of one sample
#: arrive in any order)
CLOSE_MARGIN = 0.5
_NS = 1_000_000_000
_LEVELS = {1: 'WARN', 2: 'ERROR', 3: 'STALE'}


class SnapshotBuffer:
    """The last ``seconds`` (+ :data:`RETAIN_MARGIN`) of every topic in memory; :meth:`trigger`
    writes ``[t − seconds, t + after]`` of loop time to ``directory/<time>-<n>/snapshot.mcap``.
    A latched topic's last message (the design) is written at the start of every snapshot.
    A trigger while a snapshot is being written extends it (one file per incident)."""

    def __init__(self, seconds, after, directory, metadata=None):
        if not seconds > 0 or not after >= 0:
            raise ValueError(f'snapshot window {seconds} s before, {after} s after: the time '
                             'before must be > 0 and the time after ≥ 0')
        self.seconds, self.after, self.directory = float(seconds), float(after), directory
        self.metadata = dict(metadata or {})
        self.clock = LoopClock()
        self.topics = {}               #: topic → (type name, offered QoS YAML)
        self._ring = deque()           # (loop ns, topic, cdr, log ns, publish ns)
        self._latched = {}             # latched topic → its last entry
        self._rec = None               # the file being written, with its window
        self._window = None            # (reason, trigger ns, start ns, end ns)
        self.written = []              #: paths of the finished snapshots

    def add_topic(self, topic, type_name, qos):
        self.topics[topic] = (type_name, qos)

    @property
    def writing(self):
        """Path of the snapshot being written, or None."""
        return self._rec.path if self._rec is not None else None

    def take(self, topic, data, log_ns, publish_ns):
        """One message as the recorder took it; returns the path of a snapshot this message
        completed, else None.  RecordingError when the snapshot file cannot be written."""
        tag = self.clock.tag(topic, data)
        entry = (tag if tag is not None else 0, topic, data, log_ns, publish_ns)
        if any(topic == t or topic.endswith(t) for t in LATCHED_TOPICS):
            self._latched[topic] = entry
        else:
            self._ring.append(entry)
            keep_from = (self.clock.now or 0) - int((self.seconds + RETAIN_MARGIN) * _NS)
            while self._ring and self._ring[0][0] < keep_from:
                self._ring.popleft()
        if self._rec is None:
            return None
        _, _, start, end = self._window
        if start <= entry[0] <= end or topic in self._latched:
            self._write(entry)
        if (self.clock.now or 0) > end + int(CLOSE_MARGIN * _NS):
            return self.finish()
        return None

    def trigger(self, reason, at_ns=None):
        """Start a snapshot around loop time ``at_ns`` (default: now); returns its path."""
        at = int(at_ns if at_ns is not None else (self.clock.now or 0))
        end = at + int(self.after * _NS)
        if self._rec is not None:
            r, t, start, old_end = self._window
            if end > old_end:          # what came after the old end is in memory still
                self._window = (r, t, start, end)
                for entry in self._ring:
                    if old_end < entry[0] <= end:
                        self._write(entry)
            return self._rec.path
        start = at - int(self.seconds * _NS)
        path = self._new_path()
        meta = dict(self.metadata, snapshot_reason=reason, snapshot_trigger_ns=at,
                    snapshot_start_ns=start, snapshot_end_ns=end,
                    snapshot_seconds=self.seconds, snapshot_after=self.after)
        self._rec = McapRecorder(path, metadata=meta)
        for topic, (type_name, qos) in self.topics.items():
            self._rec.add_topic(topic, type_name, qos)
        self._window = (reason, at, start, end)
        for entry in self._latched.values():
            self._write(entry)
        for entry in self._ring:
            if start <= entry[0] <= end:
                self._write(entry)
        return path

    def finish(self):
        """Finish the snapshot being written (what it has so far); its path or None."""
        rec, self._rec = self._rec, None
        if rec is None:
            return None
        rec.close()
        self.written.append(rec.path)
        return rec.path

    def _write(self, entry):
        _, topic, data, log_ns, publish_ns = entry
        if topic in self._rec.topics:
            self._rec.write(topic, data, log_ns, publish_ns)

    def _new_path(self):
        stem = time.strftime('%Y%m%d-%H%M%S')
        n = len(self.written) + 1
        while os.path.exists(os.path.join(self.directory, f'{stem}-{n}')):
            n += 1
        return os.path.join(self.directory, f'{stem}-{n}', 'snapshot.mcap')


class FaultWatch:
    """Which diagnostics statuses are faults: level ≥ WARN, or a counter of ``counters`` that
    rose since the last report of the same status name (the first report is compared with 0)."""

    def __init__(self, counters=FAULT_COUNTERS):
        self.counters = tuple(counters)
        self._last = {}                # status name → {counter: value}

    def fault(self, name, level, message, values):
        """The reason a status (name, level 0–3, message, {key: str value}) is a fault, or
        None."""
        last = self._last.setdefault(name, {})
        rose = []
        for c in self.counters:
            try:
                v = int(values[c])
            except (KeyError, ValueError, TypeError):
                continue
            if v > last.get(c, 0):
                rose.append(f'{c} {last.get(c, 0)} → {v}')
            last[c] = v
        if level in _LEVELS:
            return f'{name} {_LEVELS[level]}: {message}' + (f' ({"; ".join(rose)})'
                                                            if rose else '')
        return f'{name}: {"; ".join(rose)}' if rose else None
