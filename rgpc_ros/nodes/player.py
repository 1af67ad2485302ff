"""player_node: republishes a recording on its original topics.

``mode: timed`` keeps the recording's timing (log-time gaps, scaled by 1/``rate``, starting
``start_offset`` s into the file, optionally looping); ``mode: lock_step`` replays sample by
sample in stamp order as fast as the middleware takes it, with the recorded /clock.  Messages
go out exactly as recorded (serialized CDR).  /parameter_events is never replayed.
"""

import time

from rclpy.node import Node

from .. import interface
from ..core.recording import read_messages
from ..interface import PARAMETER_EVENTS
from . import parameters, runtime
from .qos import offered_is_latched, qos_for
from .recorder import msg_class

__all__ = ['PlayerNode', 'main']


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
        self.wait_subs = int(param(self, 'wait_for_subscribers', 0, 'publish only once this '
                                   'many subscribers see the measurement topic'))
        res = read_messages(path)
        if res.note:
            self.get_logger().warning(res.note)
        msgs = [m for m in res.messages if m[0] != PARAMETER_EVENTS]
        if self.mode == 'lock_step':
            msgs.sort(key=lambda m: (m[3], m[2]))
        t0 = msgs[0][2] if msgs else 0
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
        self.done = not self.messages
        self._start = None
        self.create_timer(0.001, self._tick)

    def _ready(self):
        if self.wait_subs <= 0:
            return True
        pub = self.pubs.get(interface.MEASUREMENT)
        return pub is not None and pub.get_subscription_count() >= self.wait_subs

    def _tick(self):
        if self.done or not self._ready():
            return
        if self._start is None:
            self._start = time.monotonic()
        if self.mode == 'lock_step':
            end = min(self.i + 200, len(self.messages))
        else:
            elapsed = (time.monotonic() - self._start) * self.rate * 1e9
            end = self.i
            while end < len(self.messages) and \
                    self.messages[end][2] - self.t_first <= elapsed:
                end += 1
        for topic, _s, _log, _pub, data in self.messages[self.i:end]:
            self.pubs[topic].publish(data)
            self.published += 1
        self.i = end
        if self.i >= len(self.messages):
            if self.loop and self.mode == 'timed':
                self.i, self._start = 0, time.monotonic()
            else:
                self.done = True
                self.get_logger().info(f'played {self.published} messages')


def main(args=None):
    runtime.run([PlayerNode], args)


if __name__ == '__main__':
    main()
