"""Domain claims (rgpc_ros.domains, runtime.claimed_context): a domain is handed out again
only once nothing of this process can still be seen on it."""

import gc

import pytest
import rclpy

from rgpc_ros import domains
from rgpc_ros.nodes.runtime import claimed_context

pytestmark = pytest.mark.timeout(60)


def test_a_shut_down_context_keeps_its_domain_while_its_node_lives():
    """Seen in the suite: a test shut its context down but its node (a publisher on
    /rgpc/command) stayed in the DDS graph until collected; the domain, given back at the
    shutdown, went to the next test's loop process, whose controller saw "another commander"
    and never commanded."""
    ctx = claimed_context()
    domain = ctx.get_domain_id()
    node = rclpy.create_node('ghost', context=ctx)
    ctx.try_shutdown()
    assert domain in domains._held
    others = [domains.claim_domain_id() for _ in range(3)]
    assert domain not in others
    for d in others:
        domains.release_domain_id(d)
    del node, ctx
    gc.collect()
    assert domain not in domains._held


def test_claims_collect_garbage_before_giving_up(monkeypatch):
    """When every ID looks held, the contexts that are garbage are collected first."""
    ctx = claimed_context()
    domain = ctx.get_domain_id()
    ctx.try_shutdown()
    cycle = [ctx]
    cycle.append(cycle)                  # reachable only through a cycle: needs the collector
    del ctx, cycle
    free = domains._claim_free
    calls = []

    def only_after_collection():
        calls.append(domain in domains._held)
        return free() if len(calls) > 1 else None
    monkeypatch.setattr(domains, '_claim_free', only_after_collection)
    got = domains.claim_domain_id()
    assert calls == [True, False] and isinstance(got, int)
    domains.release_domain_id(got)
