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

A controller holds a :class:`CommanderWatch`: it joins the loop only when no other commander is
there (or with ``take_over``), and names one that comes while it commands.
"""

import math
import secrets
import time

from ..interface import PLANT_HOLDER_KEY, PLANT_STATUS
from .graph import full_name

__all__ = ['IDENTITY_SEP', 'ANONYMOUS', 'CLAIM_TIMEOUT', 'commander_identity', 'node_of',
           'CommandClaim', 'CommanderWatch']

#: separates the node name from the token in an identity
IDENTITY_SEP = '#'
#: how the log names a command without an identity
ANONYMOUS = '(no identity)'
#: default wall seconds of silence after which the holder's claim lapses
CLAIM_TIMEOUT = 0.5
#: wall seconds between two graph queries of the claim (a flood of foreign commands asks once)
_GRAPH_EVERY = 0.2
#: wall seconds between looks at the other publishers of the command topic (a commanding
#: controller; one waiting to join looks every JOIN_CHECK s)
COMMANDER_CHECK, JOIN_CHECK = 0.5, 0.1
#: wall seconds a controller lets discovery run before it trusts the graph to show every other
#: commander (it also waits until the graph shows the plant, and for the plant's report of who
#: holds the actuator: a running loop's commander is named there even before discovery shows
#: its publisher; 1.5 s before, which with the 0.5 s look held every loop start 1.6 s after
#: its laws were loaded)
DISCOVERY_SETTLE = 0.5
#: wall seconds a controller that sees the plant waits for its diagnostics (which name the
#: commander holding the actuator) before it takes the silence for a loop not running yet
PLANT_REPORT_WAIT = 2.5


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


class CommanderWatch:
    """A controller's side of one commander per actuator: whether it may join the loop, and
    the other commanders it sees (:attr:`others`, the last look).

    ``node``: the controller (graph queries, its name and logger); ``identity``: the one its
    commands carry; ``command_topic``, ``plant_topic``: the command topic and a topic the plant
    publishes (it is in the graph once that has a publisher); ``take_over``: command whoever
    is there."""

    def __init__(self, node, identity, command_topic, plant_topic, take_over=False,
                 clock=time.monotonic):
        self._node, self.identity, self.take_over = node, identity, bool(take_over)
        self._command, self._plant, self._clock = command_topic, plant_topic, clock
        self._born = clock()
        self._plant_seen_at = None
        self._plant_holder = None     # (identity the plant's diagnostics name, when)
        self.others = []              #: other publishers of the command topic, last look
        self._looked_at = -math.inf

    def on_plant_report(self, msg):
        """A DiagnosticArray on /rgpc/diagnostics: the plant's names the commander holding
        the actuator — a running loop's commander is known from it even before discovery
        shows its publisher."""
        for st in msg.status:
            if st.name == PLANT_STATUS:
                holder = next((kv.value for kv in st.values if kv.key == PLANT_HOLDER_KEY), '')
                self._plant_holder = (holder, self._clock())

    def other_publishers(self):
        """Full names of the other nodes publishing on the command topic.  A publisher under
        this node's own name is not counted: node names are unique in a ROS graph, so it is
        this controller's previous process — killed with its host, its DDS participant still
        in the graph until its lease ends (≈ 20 s) — and a restarted controller must take over
        from it; a live twin under the same name is still refused by the plant's claim (its
        identity's token differs)."""
        mine = self._node.get_fully_qualified_name()
        names = {full_name(i) for i in self._node.get_publishers_info_by_topic(self._command)}
        return sorted(names - {mine})

    def due(self, waiting):
        """Whether it is time for another look (every JOIN_CHECK s while ``waiting`` to join,
        else every COMMANDER_CHECK s)."""
        return self._clock() - self._looked_at >= (JOIN_CHECK if waiting else COMMANDER_CHECK)

    def may_command(self):
        """Whether the controller may join the loop: with ``take_over`` at once; else once
        discovery has run DISCOVERY_SETTLE s and shows the plant, which names no other
        commander holding the actuator (its diagnostics, waited for PLANT_REPORT_WAIT s),
        and no other publisher is on the command topic."""
        now = self._clock()
        self._looked_at = now
        log = self._node.get_logger()
        if self.take_over:                    # commands whoever is there
            self.others = self.other_publishers()
            log.warning(f'take_over is true: commanding (other commanders on {self._command}: '
                        f'{", ".join(self.others) or "none seen yet"}; the plant hands the '
                        'actuator over once its holder is silent or gone)')
            return True
        if now - self._born < DISCOVERY_SETTLE or \
                not self._node.get_publishers_info_by_topic(self._plant):
            return False
        if self._plant_seen_at is None:
            self._plant_seen_at = now
        others = self.other_publishers()
        holder, at = self._plant_holder or ('', -math.inf)
        holder_node = node_of(holder)
        if holder and holder != self.identity and now - at < 2 * PLANT_REPORT_WAIT and \
                holder_node != self._node.get_fully_qualified_name():   # (not a previous self)
            others = sorted(set(others) | {holder_node})
        if not others and self._plant_holder is None and \
                now - self._plant_seen_at < PLANT_REPORT_WAIT:
            return False                      # a running plant reports within a second
        self.others = others
        if not others:
            return True
        log.warning(f'another commander on {self._command}: {", ".join(others)}; not '
                    'commanding while it is there (take_over:=true to command anyway)',
                    throttle_duration_sec=5.0)
        return False

    def look(self, commanding):
        """Look at the command topic's publishers again; a newcomer is named in the log when
        this controller is ``commanding`` (it holds the actuator and goes on)."""
        before = self.others
        self.others = self.other_publishers()
        self._looked_at = self._clock()
        new = [n for n in self.others if n not in before]
        if new and commanding:
            self._node.get_logger().warning(
                f'another commander on {self._command}: {", ".join(new)}; this controller '
                'holds the actuator and goes on')
