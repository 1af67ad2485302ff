"""Bounded state in the plant and the pure parts of issue 26's defences: the commander claim,
the JSON depth scan and the announcement check (doc/faults.md)."""

import pytest

from rgpc_ros.nodes.commander import CommandClaim, node_of
from rgpc_ros.validation import (DESIGN_MAX_DEPTH, Refused, design_announcement, json_depth)


@pytest.mark.timeout(60)
def test_plant_that_runs_for_ever_keeps_windows_not_the_run():
    from rgpc_ros.core.config import load_yaml
    from rgpc_ros.nodes.plant import LOG_WINDOW, PlantNode
    from rgpc_ros.paths import config_path
    from ros_helpers import new_context, overrides
    ctx = new_context()
    try:
        flat = load_yaml(config_path('paper.yaml'))
        forever = PlantNode(context=ctx, parameter_overrides=overrides(flat, steps=-1))
        finite = PlantNode('plant2', context=ctx, parameter_overrides=overrides(flat))
        assert forever.log.maxlen == LOG_WINDOW == forever.stats['periods'].maxlen
        assert finite.log.maxlen == finite.n_steps == 501       # the whole run it was asked
        for k in range(3 * LOG_WINDOW):
            forever.log.append((k, 0.0, 0.0, 0.0))
        assert len(forever.log) == LOG_WINDOW and forever.log[0][0] == 2 * LOG_WINDOW
    finally:
        ctx.try_shutdown()


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_claim_refuses_a_second_commander_until_the_holder_goes_silent():
    clock, graph = _Clock(), ['/controller', '/controller2']
    claim = CommandClaim(lambda: graph, timeout=0.5, clock=clock)
    assert claim.check('/controller#aa')[0]
    ok, note = claim.check('/controller2#bb')
    assert not ok and 'second commander /controller2' in note
    assert claim.check('/controller2#bb') == (False, None)          # named once
    clock.t = 0.4
    assert claim.check('/controller#aa')[0] and not claim.check('/controller2#bb')[0]
    clock.t = 1.0                                                     # holder silent 0.6 s
    ok, note = claim.check('/controller2#bb')
    assert ok and 'commands from /controller2' in note and claim.holder == '/controller2#bb'
    assert claim.second_commanders() == []


def test_claim_passes_when_the_holder_leaves_the_graph():
    clock, graph = _Clock(), ['/controller', '/c2']
    claim = CommandClaim(lambda: graph, timeout=10.0, clock=clock)
    claim.check('/controller#aa')
    assert not claim.check('/c2#bb')[0]
    graph.remove('/controller')
    clock.t = 0.3                                                     # graph asked again
    assert claim.check('/c2#bb')[0]
    assert node_of('') == '(no identity)' and node_of('/a#b') == '/a'


@pytest.mark.parametrize('text, depth', [('[]', 1), ('{"a": [1, {"b": []}]}', 4),
                                         ('"[[[["', 0), ('"\\"[["', 0), ('[' * 100_000, 100_000),
                                         ('not json', 0)])
def test_json_depth_scans_without_recursion(text, depth):
    assert json_depth(text) == depth


@pytest.mark.parametrize('text, reason', [
    ('x' * 70_000, 'too_large'), ('[' * (DESIGN_MAX_DEPTH + 1) + ']' * (DESIGN_MAX_DEPTH + 1),
                                  'too_deep'),
    ('{"design_id": "a"', 'not_json'), ('[1]', 'schema'), ('{"design_id": 5}', 'schema'),
    ('{"design_id": ""}', 'schema'), ('{"design_id": "' + 'a' * 300 + '"}', 'schema')])
def test_announcement_refused_with_its_reason(text, reason):
    with pytest.raises(Refused) as exc:
        design_announcement(text)
    assert exc.value.reason == reason


def test_announcement_of_the_design_server_is_read():
    assert design_announcement('{"version": 1, "design_id": "ab@1", "laws": ["primary"], '
                               '"failures": {}, "gamma": {"hinf": 0.7}}') == 'ab@1'
