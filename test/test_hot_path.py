"""The loop's hot path (issue 13) keeps the behaviour it replaces: the accepted-message fast
checks take exactly what the full checks accept, a disturbance window is validated like its
samples one by one, and a reload conditioned a slice per sample ends bit for bit where
RuntimeLaw.condition over the whole history ends — with bounded work per sample."""

import math
from collections import deque

import numpy as np
import pytest

from rgpc_ros import validation as v
from rgpc_ros.core.rst import RuntimeLaw
from rgpc_ros.interface import ACTUATOR, D_NAME, ETA_NAME, Y_MEASURED, Y_TRUE
from rgpc_ros.core.controller import CONDITION_PER_SAMPLE, Conditioning

MEAS = [Y_MEASURED, Y_TRUE]
VALUES = [0.0, 1.5, -1e6, 1e6 + 1, 1e300, math.nan, math.inf, -math.inf]


def _full(check):
    try:
        return check()
    except v.Refused:
        return None


@pytest.mark.parametrize('names', [MEAS, [Y_TRUE, Y_MEASURED], ['a'], MEAS + ['x']])
@pytest.mark.parametrize('y', VALUES)
@pytest.mark.parametrize('u', [0.5, math.nan, math.inf])
def test_fast_measurement_check_accepts_what_the_full_one_accepts(names, y, u):
    pos, eff = [y, 0.0], [u, u]
    full = _full(lambda: (v.measurement(names, pos, eff),
                          v.measurement_values(y, u, 1e6))[0][0])
    assert v.accepted_measurement(names, pos, eff, 1e6) == full
    assert v.accepted_measurement(names, pos[:1], eff, 1e6) is None


@pytest.mark.parametrize('names', [[ACTUATOR], ['other'], [ACTUATOR, ACTUATOR]])
@pytest.mark.parametrize('u', VALUES + [-3.0, 12.0])
def test_fast_command_check_accepts_what_the_full_one_accepts(names, u):
    bounds = (-2.0, 10.0, 1e6)
    full = _full(lambda: v.command(names, [1.0], [u], *bounds))
    assert v.accepted_command(names, [1.0], [u], *bounds) == full
    assert v.accepted_command(names, [], [u], *bounds) is None


def test_disturbance_window_is_its_samples():
    pairs = [(0.35, 0.01), (0.35, -0.02), (0.0, 0.0)]
    flat = [x for p in pairs for x in p]
    assert v.disturbance_window([D_NAME, ETA_NAME] * 3, flat, 1.0) == pairs
    assert v.disturbance_window([D_NAME, ETA_NAME], [0.35, 0.01], 1.0) == [(0.35, 0.01)]

    def reason(names, pos):
        with pytest.raises(v.Refused) as exc:
            v.disturbance_window(names, pos, 1.0)
        return exc.value.reason
    assert reason([D_NAME, ETA_NAME] * 2 + [D_NAME], flat[:5]) == 'names'
    assert reason([], []) == 'names'
    assert reason([D_NAME, ETA_NAME, ETA_NAME, D_NAME], flat[:4]) == 'names'
    assert reason([D_NAME, ETA_NAME] * 3, flat[:5]) == 'lengths'
    for bad, why in ((math.nan, 'non_finite'), (math.inf, 'non_finite'),
                     (2.0, 'out_of_bounds')):
        assert reason([D_NAME, ETA_NAME] * 3, flat[:3] + [bad] + flat[4:]) == why


@pytest.fixture(scope='module')
def specs(paper_design):
    return {n: law.runtime_spec() for n, law in paper_design.laws.items()}


def test_reload_conditioned_over_samples_equals_condition_at_once(specs, paper_design,
                                                                  paper_params):
    from rgpc_ros.core.design import scenario_from
    sc, te = scenario_from(paper_params), paper_design.te
    rng = np.random.default_rng(3)
    hist = deque(maxlen=100_000)
    for k in range(1500):
        hist.append((k, float(rng.normal()), float(rng.normal())))
    cond = Conditioning({n: RuntimeLaw.from_spec(s) for n, s in specs.items()}, hist, sc, te)
    k, steps = 1500, []
    while True:
        before = {n: _calls(rt) for n, rt in cond.laws.items()}
        done = cond.advance(hist)
        steps.append(sum(_calls(rt) - before[n] for n, rt in cond.laws.items()))
        if done:
            break
        hist.append((k, float(rng.normal()), float(rng.normal())))
        k += 1
    # bounded work per sample: the budget plus one new sample per law that has caught up
    assert max(steps) <= CONDITION_PER_SAMPLE + len(specs)
    h = list(hist)
    for n, s in specs.items():
        ref = RuntimeLaw.from_spec(s)
        ref.condition([x[1] for x in h], [x[2] for x in h],
                      sc.reference_preview(np.array([x[0] for x in h]), te, ref.lead))
        a = cond.laws[n]
        assert (a._u, a._y, a._w, a._e) == (ref._u, ref._y, ref._w, ref._e), n
        if a.q is not None:
            np.testing.assert_array_equal(a.q.x, ref.q.x)
        assert a.step(0.3, 1.0) == ref.step(0.3, 1.0)


def _calls(rt):
    """Samples a RuntimeLaw has stepped (its step counter, added on first use)."""
    return getattr(rt, '_bench_steps', 0)


@pytest.fixture(autouse=True)
def _count_steps(monkeypatch):
    orig = RuntimeLaw.step

    def counted(self, y, w):
        self._bench_steps = getattr(self, '_bench_steps', 0) + 1
        return orig(self, y, w)
    monkeypatch.setattr(RuntimeLaw, 'step', counted)
