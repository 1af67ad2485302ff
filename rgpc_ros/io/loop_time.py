"""The loop's time as a reader of its topics sees it — no rclpy.

Every loop message is stamped with its sample (k·Te, :mod:`rgpc_ros.interface`), but not every
stamp is loop time (a /parameter_events stamp is the node's ROS clock), and some messages have
none (/rgpc/design).  :class:`LoopClock` follows the newest stamp of the per-sample topics and
tags every message with the loop time it arrived at: the timestamp the live view sends a
viewer, and the time the snapshot window of the recorder is measured in.  Integer ns.
"""

from ..interface import CLOCK, COMMAND, MEASUREMENT
from .recording import stamp_ns_of_cdr

__all__ = ['CLOCK_TOPICS', 'LoopClock']

#: topics whose stamps drive the loop clock (also under a prefix: ``/run1/rgpc/measurement``)
CLOCK_TOPICS = (MEASUREMENT, COMMAND, CLOCK)


class LoopClock:
    """The newest stamp of a :data:`CLOCK_TOPICS` message seen so far (``now``, ns; None
    before the first)."""

    def __init__(self, topics=CLOCK_TOPICS):
        self.topics = tuple(topics)
        self.now = None

    def drives(self, topic):
        """Whether ``topic`` is one of :attr:`topics`, or one under a prefix."""
        return any(topic == t or topic.endswith(t) for t in self.topics)

    def tag(self, topic, data, drives=None):
        """Loop time of a CDR message just received on ``topic``: its own stamp when the topic
        drives the clock (which it advances), else the clock's time; None while no loop time is
        known.  ``drives``: the result of :meth:`drives` when the caller has it already."""
        if drives if drives is not None else self.drives(topic):
            stamp = stamp_ns_of_cdr(data)
            if stamp is not None:
                if self.now is None or stamp > self.now:
                    self.now = stamp
                return stamp
        return self.now
