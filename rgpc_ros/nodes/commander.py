"""One commander per actuator: the identity a command carries, and the plant's claim.

A commander (controller_node, excitation_node) writes its identity into the
``header.frame_id`` of every command: ``<fully qualified node name>#<token>``, the token drawn
at random when the node is built.  Two processes with one node name (a second
``controller_node`` started without a remap) therefore still differ, and no publisher carries
another's identity by accident (a player replaying a recording carries the recorded one: it
replays that commander).  A command without an identity (``frame_id`` empty: a rig's own
publisher) is the anonymous commander; two anonymous publishers cannot be told apart.

The plant holds a :class:`CommandClaim`: the first commander whose command it accepts holds the
actuator; a well-formed command from any other identity is refused (``second_commander``),
counted, and its node named in the log and on /rgpc/diagnostics.  The claim passes to another
commander only when the holder has left the graph (no publisher of the command topic belongs
to its node) or has sent no accepted command for ``claim_timeout`` wall seconds (a killed or
hung controller; a restarted one comes back under a new token).  ros2_control's controller
manager refuses a second claimant of a command interface in the same way.
"""

import math
import secrets
import time

__all__ = ['IDENTITY_SEP', 'ANONYMOUS', 'CLAIM_TIMEOUT', 'commander_identity', 'node_of',
           'CommandClaim']

#: separates the node name from the token in an identity
IDENTITY_SEP = '#'
#: how the log names a command without an identity
ANONYMOUS = '(no identity)'
#: default wall seconds of silence after which the holder's claim lapses
CLAIM_TIMEOUT = 0.5
#: wall seconds between two graph queries of the claim (a flood of foreign commands asks once)
_GRAPH_EVERY = 0.2


def commander_identity(node):
    """The identity ``node`` writes into its commands' ``header.frame_id``."""
    return f'{node.get_fully_qualified_name()}{IDENTITY_SEP}{secrets.token_hex(4)}'


def node_of(identity):
    """The node name part of an identity ('/controller'), or :data:`ANONYMOUS`."""
    return identity.split(IDENTITY_SEP, 1)[0] if identity else ANONYMOUS


class CommandClaim:
    """Who commands the actuator.  ``publishers()``: full names of the nodes that publish the
    command topic now (the graph); ``timeout``: wall seconds of silence after which the
    holder's claim lapses."""

    def __init__(self, publishers, timeout=CLAIM_TIMEOUT, clock=time.monotonic):
        self._publishers, self.timeout, self._clock = publishers, float(timeout), clock
        self.holder = None          #: identity of the commander holding the actuator
        self.refused = {}           #: identity → commands refused as a second commander
        self._last = -math.inf      # when the holder's last command was accepted
        self._graph, self._graph_at = (), -math.inf

    def _holder_gone(self, now):
        if now - self._graph_at >= _GRAPH_EVERY:
            self._graph, self._graph_at = tuple(self._publishers()), now
        node = node_of(self.holder)
        return self.holder != '' and node not in self._graph

    def lapsed(self, now=None):
        """Whether the holder has gone silent (``timeout`` s) or left the graph."""
        now = self._clock() if now is None else now
        return self.holder is None or now - self._last > self.timeout or self._holder_gone(now)

    def check(self, identity):
        """Whether a command from ``identity`` may act now.  Returns ``(accepted, note)``:
        ``note`` is a line for the log when the holder changes or a second commander is
        refused for the first time (else None)."""
        now = self._clock()
        if identity == self.holder:
            self._last = now
            return True, None
        if self.holder is None or self.lapsed(now):
            old, self.holder, self._last = self.holder, identity, now
            self.refused.pop(identity, None)
            if old is None:
                return True, f'commands from {node_of(identity)} ({identity or ANONYMOUS})'
            return True, (f'commander {node_of(old)} silent for {self.timeout:g} s or gone: '
                          f'commands from {node_of(identity)} ({identity or ANONYMOUS}) now')
        first = identity not in self.refused
        self.refused[identity] = self.refused.get(identity, 0) + 1
        if not first:
            return False, None
        return False, (f'second commander {node_of(identity)} ({identity or ANONYMOUS}) '
                       f'refused: {node_of(self.holder)} holds the actuator')

    def second_commanders(self):
        """Node names of the commanders refused so far, sorted."""
        return sorted({node_of(i) for i in self.refused})
