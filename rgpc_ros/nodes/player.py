"""player_node: republishes a recording on its original topics.

``mode: timed`` keeps the recording's timing (log-time gaps, scaled by 1/``rate``, starting
``start_offset`` s into the file, optionally looping); ``mode: lock_step`` replays sample by
sample in stamp order as fast as the middleware takes it, with the recorded /clock.  Messages
go out exactly as recorded (serialized CDR).  /parameter_events is never replayed.

Start: by default (``wait_for_subscribers: -1``) the player publishes nothing before every
subscriber it sees in the graph for the recorded topics has matched its publishers, after
``discovery_time`` s for discovery to find them (under load it takes seconds), stable for
``start_settle`` s; a log line says whom it waits for, and after ``wait_timeout`` s it plays
anyway and says who is missing.  ``wait_for_subscribers: N`` waits for N matched subscribers
of the measurement topic instead, 0 for nothing.  Publishers are reliable and keep all
samples.  When the file has been played (unless ``loop``) the player waits until its
subscribers have acknowledged every message (at most ``ack_timeout`` s), logs how many
messages it played and the process exits with code 0.
"""

import time

from rclpy.node import Node

from .. import interface
from ..io.recording import read_messages
from ..interface import PARAMETER_EVENTS
from . import parameters, runtime
from .qos import offered_is_latched, qos_for
from .recorder import msg_class

__all__ = ['PlayerNode', 'main']

#: wall seconds between the player's publishing ticks
TICK_PERIOD = 0.001
#: messages a lock-step tick publishes at most (the rest on the next tick)
LOCK_STEP_BATCH = 200
#: wall seconds between the log lines that say whom the player waits for
WAIT_LOG_PERIOD = 2.0


class PlayerNode(Node):
    """See module docstring."""

    def __init__(self, name='player', path='', **kwargs):
        super().__init__(name, **kwargs)
        param = parameters.node_param
        path = param(self, 'path', path, 'MCAP file to play')
        self.mode = param(self, 'mode', 'timed', 'timed or lock_step', ('timed', 'lock_step'))
        self.rate = float(param(self, 'rate', 1.0, 'playback speed factor (timed mode)'))
        if not self.rate > 0:
            raise ValueError(f'rate = {self.rate}: must be > 0')
        start_offset = float(param(self, 'start_offset', 0.0,
                                   'seconds into the recording to start from'))
        self.loop = bool(param(self, 'loop', False, 'start again at the end (timed mode)'))
        self.wait_subs = int(param(self, 'wait_for_subscribers', -1, 'before publishing: -1 = '
                                   'every subscriber of the recorded topics seen in the graph has '
                                   'matched, N = N subscribers of the measurement topic, 0 = none'))
        self.wait_timeout = float(param(self, 'wait_timeout', 10.0, 'seconds to wait for the '
                                        'subscribers before playing anyway'))
        self.start_settle = float(param(self, 'start_settle', 0.5, 'seconds the subscribers '
                                        'must be matched on end before the first message'))
        self.discovery_time = float(param(self, 'discovery_time', 3.5, 'wait_for_subscribers '
                                          '-1: seconds to let discovery find the subscribers '
                                          'that exist (one Fast DDS announcement period, 3 s, '
                                          'and a margin)'))
        self.ack_timeout = float(param(self, 'ack_timeout', 5.0, 'at the end: seconds to wait '
                                       'for the subscribers to acknowledge every message'))
        res = read_messages(path)
        if res.note:
            self.get_logger().warning(res.note)
        msgs = [m for m in res.messages if m[0] != PARAMETER_EVENTS]
        if self.mode == 'lock_step':
            msgs.sort(key=lambda m: (m[3], m[2]))
        t0 = min(m[2] for m in msgs) if msgs else 0     # lock-step order is by stamp
        off = int(start_offset * 1e9)
        self.messages = [m for m in msgs if m[2] - t0 >= off]
        self.t_first = self.messages[0][2] if self.messages else 0
        self.pubs = {}
        for topic, (type_name, meta) in res.channels.items():
            if topic == PARAMETER_EVENTS:
                continue
            qos = qos_for(latched=offered_is_latched(meta.get('offered_qos_profiles')))
            self.pubs[topic] = self.create_publisher(msg_class(type_name), topic, qos)
        self.i = 0
        self.published = 0
        self.by_topic = {}
        self.done = not self.messages
        self._start = None
        self._t_created = self._last_wait_log = time.monotonic()
        self._ready_since = None
        self.create_timer(TICK_PERIOD, self._tick)

    def missing_subscribers(self):
        """Recorded topics whose subscribers have not all matched yet, in words."""
        if self.wait_subs == 0:
            return []
        if self.wait_subs > 0:
            pub = self.pubs.get(interface.MEASUREMENT)
            n = pub.get_subscription_count() if pub is not None else 0
            return [] if n >= self.wait_subs else [
                f'{interface.MEASUREMENT}: {n} of {self.wait_subs} subscribers matched']
        out = []
        for topic, pub in self.pubs.items():
            seen = len(self.get_subscriptions_info_by_topic(topic))   # follows remapping
            matched = pub.get_subscription_count()
            if matched < seen:
                out.append(f'{topic}: {matched} of {seen} subscribers matched')
        return out

    def _ready(self):
        if self._start is not None:
            return True
        now = time.monotonic()
        if self.wait_subs < 0 and now - self._t_created < self.discovery_time:
            return False
        missing = self.missing_subscribers()
        if missing:
            self._ready_since = None
            if now - self._t_created > self.wait_timeout:
                self.get_logger().warning(f'playing after {self.wait_timeout:g} s without '
                                          'every subscriber: ' + '; '.join(missing))
                return True
            if now - self._last_wait_log > WAIT_LOG_PERIOD:
                self._last_wait_log = now
                self.get_logger().info('waiting for ' + '; '.join(missing))
            return False
        if self._ready_since is None:
            self._ready_since = now
        if now - self._ready_since < self.start_settle:
            return False
        subs = {t: p.get_subscription_count() for t, p in self.pubs.items()}
        self.get_logger().info(f'playing {len(self.messages)} messages; matched subscribers: '
                               + ', '.join(f'{t} {n}' for t, n in subs.items() if n))
        return True

    def _tick(self):
        if self.done or not self._ready():
            return
        if self._start is None:
            self._start = time.monotonic()
        if self.mode == 'lock_step':
            end = min(self.i + LOCK_STEP_BATCH, len(self.messages))
        else:
            elapsed = (time.monotonic() - self._start) * self.rate * 1e9
            end = self.i
            while end < len(self.messages) and \
                    self.messages[end][2] - self.t_first <= elapsed:
                end += 1
        for topic, _s, _log, _pub, data in self.messages[self.i:end]:
            self.pubs[topic].publish(data)
            self.published += 1
            self.by_topic[topic] = self.by_topic.get(topic, 0) + 1
        self.i = end
        if self.i >= len(self.messages):
            if self.loop and self.mode == 'timed':
                self.i, self._start = 0, time.monotonic()
            else:
                self.done = True

    def wait_acked(self):
        """Wait until every subscriber has acknowledged what was published (reliable)."""
        from rclpy.duration import Duration
        t_end = time.monotonic() + self.ack_timeout
        for topic, pub in self.pubs.items():
            left = max(0.0, t_end - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                self.get_logger().warning(f'{topic}: not every subscriber acknowledged the '
                                          f'last messages within {self.ack_timeout:g} s')

    def summary(self):
        return (f'played {self.published} messages ('
                + ', '.join(f'{t} {n}' for t, n in self.by_topic.items()) + ')')

    def drain(self, executor):
        """At the end of a playback: wait for the acknowledgements, then say what was played."""
        if self.done:
            self.wait_acked()
            self.get_logger().info(self.summary())


def main(args=None):
    """player_node: plays the file and exits 0 when it has been played (unless ``loop``);
    2 when the file cannot be read."""
    return runtime.run([PlayerNode], args, until=lambda nodes: nodes[0].done)

if __name__ == '__main__':
    raise SystemExit(main())
