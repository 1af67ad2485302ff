"""Law switching and re-design over the standard parameter services, mid-run, real rclpy."""

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient


from process_helpers import PAPER_FLAT
from ros_helpers import wait_for

pytestmark = pytest.mark.timeout(120)

class Loop:
    """The nodes of a :class:`LoopRun` plus a client node, in its context and executor."""

    def __init__(self, run):
        self.run = run
        self.nodes, self.ex = self.run.nodes, self.run.executor
        self.client_node = Node('test_client', context=self.run.context)
        self.ex.add_node(self.client_node)

    def set(self, node, **params):
        cli = AsyncParameterClient(self.client_node, node)
        assert wait_for(self.ex, cli.services_are_ready, 10)
        fut = cli.set_parameters([Parameter(k, value=v) for k, v in params.items()])
        assert wait_for(self.ex, fut.done, 20)
        return fut.result().results[0]

    def run_to(self, k):
        assert wait_for(self.ex, lambda: self.nodes['plant'].k >= k or self.nodes['plant'].done,
                        60)

    def finish(self):
        assert self.run.spin(timeout=60)
        return self.run.log


@pytest.fixture
def loop_factory(loop):
    """``loop_factory(law=…, duration=…, **plant)``: a :class:`Loop` on a run of conftest's
    ``loop`` fixture (shut down after the test, the client node with its context)."""
    def make(law='primary', duration=5.0, **plant):
        return Loop(loop(dict(PAPER_FLAT, **{'scenario.duration': duration}), law=law, plant=plant))
    return make


def _unswitched_u(loop_factory, law):
    lp = loop_factory(law=law)
    return lp.finish()[:, 3]


def test_bumpless_switch_primary_robustified_hinf(loop_factory):
    lp = loop_factory(law='primary')
    lp.run_to(100)
    r = lp.set('controller', law='robustified')
    assert r.successful, r.reason
    lp.run_to(300)
    r = lp.set('controller', law='hinf')
    assert r.successful, r.reason
    lp.run_to(350)
    bad = lp.set('controller', law='pid')          # not a law
    assert not bad.successful and "'pid' is not a law" in bad.reason
    k_bad = lp.nodes['plant'].k
    u = lp.finish()[:, 3]
    ctrl = lp.nodes['controller']
    assert ctrl.law_name == 'hinf'                  # the refused switch changed nothing
    assert lp.nodes['plant'].k > k_bad              # and the loop went on
    assert [s[1:] for s in ctrl.switch_log] == [('primary', 'robustified'),
                                                 ('robustified', 'hinf')]
    du = np.abs(np.diff(u))
    for k_sw, old, new in ctrl.switch_log:
        ref = np.abs(np.diff(_unswitched_u(loop_factory, old)))
        lo, hi = max(k_sw - 20, 0), k_sw + 20
        assert du[k_sw - 1] <= ref[lo:hi].max(), (old, new, du[k_sw - 1], ref[lo:hi].max())


def test_redesign_picked_up_and_failed_design_refused(loop_factory):
    lp = loop_factory(law='primary', duration=30.0)
    lp.run_to(20)
    ds, ctrl = lp.nodes['design_server'], lp.nodes['controller']
    r0 = list(ctrl.specs['primary']['R'])
    r = lp.set('design_server', **{'gpc.lambda': 0.1})
    assert r.successful, r.reason
    assert wait_for(lp.ex, lambda: ctrl.version == 2, 20)
    assert ctrl.specs['primary']['R'] != r0 and ctrl.counts['reloads'] == 1
    served = dict(ds.values)
    bad = lp.set('design_server', **{'hinf.domain': 'continuous'})
    assert not bad.successful and 'singular' in bad.reason
    assert ds.version == 2 and ds.values == served
    assert ds.get_parameter('hinf.domain').value == 'sampled'
    lp.run_to(lp.nodes['plant'].k + 20)             # the loop keeps running
    assert ctrl.version == 2
