"""Two hosts on one machine: network namespaces joined by veth pairs, for the multi-host tests.

:class:`TwoHosts` makes a ``rig`` host (the actuator's computer: plant, disturbance, recorder)
and a ``ctl`` host (controller, design server), each a network namespace of its own with its
loopback up.  ``routed=False``: one veth pair, both ends in 10.231.0.0/24 (rig .1, ctl .2), with
multicast — one Ethernet segment, where ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` finds the
peers.  ``routed=True``: each host on a subnet of its own (10.231.1.0/24, 10.231.2.0/24) behind
a third namespace that routes between them; Linux does not forward multicast without a
multicast router, so DDS's multicast discovery cannot cross and only ``ROS_STATIC_PEERS`` (a
unicast address per peer) finds the other host — what a user meets across a router or a VPN.

The addresses exist only inside these namespaces (the machine's own interfaces and routes are
untouched), so parallel runs can use the same ones; the namespace and interface names carry
this process's id and a counter, so they never collide.  Every node process is started inside
its host with ``ip netns exec`` (:meth:`TwoHosts.loop` gives a :class:`LoopProcesses` per host)
and gets that host's discovery variables over :func:`process_helpers.node_env` (which keeps
LOCALHOST everywhere else).  :meth:`cut` takes the link down (both hosts' ends: nothing
crosses, in either direction, as a pulled cable), :meth:`heal` brings it back with its routes.

Tear-down is always done (``with TwoHosts() as net:``, or the :func:`two_hosts` fixture): every
process still inside a namespace is killed by its id, the namespaces and links are deleted;
namespaces left by a test process that died (SIGKILL) are removed by the next run.  Needs root
(CAP_NET_ADMIN) and ``ip``; otherwise :func:`require_root` skips the test with the reason.
"""

import itertools
import os
import re
import shutil
import signal
import subprocess
import time

import pytest

from process_helpers import LoopProcesses

__all__ = ['TwoHosts', 'require_root', 'two_hosts', 'HOSTS']

#: the two hosts, in the order their namespaces are made
HOSTS = ('rig', 'ctl')
#: namespace names this module makes: rgpcnet<pid>x<n>-<host>
_NS_RE = re.compile(r'^rgpcnet(\d+)x(\d+)-(\w+)$')
_counter = itertools.count()


def _run(*args, check=True):
    """Run ``ip …`` (or another tool); raises RuntimeError with its stderr when it fails."""
    res = subprocess.run(args, capture_output=True, text=True, timeout=30)
    if check and res.returncode != 0:
        raise RuntimeError(f'{" ".join(args)}: {res.stderr.strip() or res.returncode}')
    return res


def require_root():
    """Skip the calling test, with the reason, when network namespaces cannot be made here."""
    if os.geteuid() != 0:
        pytest.skip('two-host tests need root (network namespaces and veth pairs); '
                    'run as root, as CI does')
    if shutil.which('ip') is None:
        pytest.skip('two-host tests need the ip command (iproute2)')


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sweep_stale():
    """Delete namespaces this module made in a test process that has died."""
    res = _run('ip', 'netns', 'list', check=False)
    for line in res.stdout.splitlines():
        name = line.split()[0] if line.split() else ''
        m = _NS_RE.match(name)
        if m and not _alive(int(m.group(1))):
            _kill_inside(name)
            _run('ip', 'netns', 'del', name, check=False)


def _kill_inside(ns):
    """SIGKILL every process still inside namespace ``ns`` (ones a test started there)."""
    res = _run('ip', 'netns', 'pids', ns, check=False)
    for pid in res.stdout.split():
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass


class TwoHosts:
    """Hosts ``rig`` and ``ctl`` as network namespaces (see the module docstring).

    ``addr[host]``: its address; ``ns[host]``: its namespace name."""

    def __init__(self, routed=False):
        self.routed = routed
        tag = f'{os.getpid()}x{next(_counter)}'
        self.ns = {h: f'rgpcnet{tag}-{h}' for h in HOSTS + (('router',) if routed else ())}
        # interface names (≤ 15 characters): r<pid-tag><a|b|c|d>
        short = f'r{tag}'[:13]
        if routed:
            self.addr = {'rig': '10.231.1.2', 'ctl': '10.231.2.2'}
            self._gw = {'rig': '10.231.1.1', 'ctl': '10.231.2.1'}
            self._links = {'rig': (f'{short}a', f'{short}b'), 'ctl': (f'{short}c', f'{short}d')}
        else:
            self.addr = {'rig': '10.231.0.1', 'ctl': '10.231.0.2'}
            self._links = {'rig': (f'{short}a', f'{short}b')}
        self._up = False
        self.links_up_ns = None

    # -- making and removing -------------------------------------------------------------------
    def _ip(self, host, *args):
        return _run('ip', '-n', self.ns[host], *args)

    def create(self):
        _sweep_stale()
        try:
            for ns in self.ns.values():
                _run('ip', 'netns', 'add', ns)
                _run('ip', '-n', ns, 'link', 'set', 'lo', 'up')
            if self.routed:
                self._create_routed()
            else:
                a, b = self._links['rig']
                _run('ip', 'link', 'add', a, 'type', 'veth', 'peer', 'name', b)
                _run('ip', 'link', 'set', a, 'netns', self.ns['rig'])
                _run('ip', 'link', 'set', b, 'netns', self.ns['ctl'])
                self._ip('rig', 'addr', 'add', f'{self.addr["rig"]}/24', 'dev', a)
                self._ip('ctl', 'addr', 'add', f'{self.addr["ctl"]}/24', 'dev', b)
            self._up = True
            self.heal()
        except Exception:
            self.destroy()
            raise
        return self

    def _create_routed(self):
        for host, (end, router_end) in self._links.items():
            _run('ip', 'link', 'add', end, 'type', 'veth', 'peer', 'name', router_end)
            _run('ip', 'link', 'set', end, 'netns', self.ns[host])
            _run('ip', 'link', 'set', router_end, 'netns', self.ns['router'])
            self._ip(host, 'addr', 'add', f'{self.addr[host]}/24', 'dev', end)
            self._ip('router', 'addr', 'add', f'{self._gw[host]}/24', 'dev', router_end)
            self._ip('router', 'link', 'set', router_end, 'up')
        _run('ip', 'netns', 'exec', self.ns['router'], 'sysctl', '-qw', 'net.ipv4.ip_forward=1')

    def destroy(self):
        """Kill what still runs inside, delete the namespaces (their links go with them)."""
        for ns in self.ns.values():
            _kill_inside(ns)
        for ns in self.ns.values():
            _run('ip', 'netns', 'del', ns, check=False)
        self._up = False

    def __enter__(self):
        return self.create()

    def __exit__(self, *exc):
        self.destroy()

    # -- the link ------------------------------------------------------------------------------
    def _host_links(self):
        """(host, its end of the link) for every host."""
        if self.routed:
            return [(h, self._links[h][0]) for h in HOSTS]
        a, b = self._links['rig']
        return [('rig', a), ('ctl', b)]

    def cut(self):
        """Take the link down at both hosts: nothing crosses until :meth:`heal`."""
        for host, dev in self._host_links():
            self._ip(host, 'link', 'set', dev, 'down')

    def heal(self):
        """Bring the link up at both hosts, with multicast and the routes a link-down removed
        (on one segment a multicast route; routed, the default route via the router), then
        forget the neighbours (ARP) either host tried to reach meanwhile.

        The ends come up one after the other; a packet sent in between (no carrier yet)
        leaves its neighbour entry unresolved, and the kernel asks again only after
        ``net.ipv4.neigh.*.retrans_time_ms`` (1 s): once in 16 partition runs the commands
        were back 1.01 s after the heal, not at once.  With the entries flushed once both
        ends are up, the next packet resolves its neighbour at once."""
        for host, dev in self._host_links():
            self._ip(host, 'link', 'set', dev, 'up', 'multicast', 'on')
            if self.routed:
                self._ip(host, 'route', 'replace', 'default', 'via', self._gw[host])
            else:
                self._ip(host, 'route', 'replace', '224.0.0.0/4', 'dev', dev)
        #: when the links and routes were back (time.time_ns), before the flush: what a test
        #: takes as the heal
        self.links_up_ns = time.time_ns()
        for host, dev in self._host_links():
            self._ip(host, 'neigh', 'flush', 'dev', dev)
        if self.routed:
            for _host, (_end, router_end) in self._links.items():
                self._ip('router', 'neigh', 'flush', 'dev', router_end)

    # -- processes inside ----------------------------------------------------------------------
    def wrap(self, host):
        """The command prefix that runs a program on ``host``."""
        return ['ip', 'netns', 'exec', self.ns[host]]

    def env(self, host, static_peers=False):
        """Discovery variables for a node on ``host``: SUBNET (multicast on the segment), with
        ``static_peers`` also ROS_STATIC_PEERS = the other host's address."""
        env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
        if static_peers:
            other, = (h for h in HOSTS if h != host)
            env['ROS_STATIC_PEERS'] = self.addr[other]
        return env

    def loop(self, host, logdir, static_peers=False, env=None, **kwargs):
        """A :class:`LoopProcesses` whose nodes run on ``host`` (logs in ``logdir``)."""
        return LoopProcesses(logdir, env=dict(self.env(host, static_peers), **(env or {})),
                             wrap=self.wrap(host), **kwargs)

    def run(self, host, *args, timeout=30):
        """Run a short command on ``host``; its CompletedProcess."""
        return subprocess.run(self.wrap(host) + list(args), capture_output=True, text=True,
                              timeout=timeout)


@pytest.fixture
def two_hosts():
    """``two_hosts(routed=False)`` → a created :class:`TwoHosts`; every one made is torn down
    after the test, whatever happened.  Skips when not root."""
    require_root()
    made = []

    def make(routed=False):
        net = TwoHosts(routed).create()
        made.append(net)
        return net
    try:
        yield make
    finally:
        for net in made:
            net.destroy()
