"""Bumpless switching offline: every ordered pair of laws, switched at instants spread over the
paper's scenario (before the load step, right after it, under noise), judged on the output.

Reference for the bound: the same runtime laws run alone on the same exact ZOH plant, with the
same d and η (seed 0) — computed here, not stored.
"""

import dataclasses
import math

import numpy as np
import pytest

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.plant import ZOHSimulator
from rgpc_ros.core.rst import RuntimeLaw
from rgpc_ros.core.simulate import seed_at_rest
from rgpc_ros.core.switching import (BLEND_SAMPLES, HistorySeeding, LawSwitcher, run_alone,
                                     simulate_switches,
                                     switch_ratios)
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(300)

WINDOW = 200            # 2 s at Te = 10 ms
# load step at k = 150, noise from k = 250: before the load, right after it, under noise
SWITCH_AT = [3, 40, 100, 140, 149, 151, 153, 160, 180, 220, 251, 262, 290, 320, 360, 400]


@pytest.fixture(scope='module')
def paper():
    p = validate(load_yaml(config_path('paper.yaml')))
    d = design_all(p)
    sc = dataclasses.replace(scenario_from(p), duration=6.0)
    return d, sc


def test_every_pair_every_instant_is_bumpless_in_the_output(paper):
    d, sc = paper
    n = sc.n_samples(d.te)
    alone = run_alone(d.laws, d.plant, d.te, sc, n)
    worst = {}
    for old in d.laws:
        runs = simulate_switches(d.laws, d.plant, d.te, sc, old, SWITCH_AT, WINDOW, n=n)
        for (new, k), run in runs.items():
            r = switch_ratios(run, alone, old, new, k, WINDOW, transfer=BLEND_SAMPLES)
            w = worst.setdefault((old, new), {key: (0.0, 0) for key in r})
            for key, v in r.items():
                if v > w[key][0]:
                    w[key] = (v, k)
    assert len(worst) == 12
    print('\nworst ratios per pair (output: ≤ 2; |Δu| at the switch: ≤ 1; '
          '|Δu| over the blend, for information)')
    for (old, new), w in worst.items():
        print(f'  {old:>20} → {new:<20} output {w["output"][0]:.3f} (k={w["output"][1]}), '
              f'Δu switch {w["du_switch"][0]:.3f}, Δu blend {w["du_transfer"][0]:.4f}')
    top = max(w['output'][0] for w in worst.values())
    print(f'  worst output ratio {top:.3f}')
    for pair, w in worst.items():
        assert w['output'][0] <= 2.0, (pair, w)
        assert w['du_switch'][0] <= 1.0, (pair, w)
        assert w['du_transfer'][0] <= 1.2, (pair, w)


def test_the_classical_history_seeding_fails_the_same_bound(paper):
    """The check can fail: seeding the new law with the old law's history (the transfer this
    replaces) throws the output far outside the bound on primary → hinf under noise."""
    d, sc = paper
    n = sc.n_samples(d.te)
    alone = run_alone(d.laws, d.plant, d.te, sc, n)
    runs = simulate_switches(d.laws, d.plant, d.te, sc, 'primary', [290, 320], WINDOW, n=n,
                             method=HistorySeeding(d.laws))
    worst = max(switch_ratios(runs[('hinf', k)], alone, 'primary', 'hinf', k, WINDOW)['output']
                for k in (290, 320))
    assert worst > 10


def test_after_the_blend_the_served_recursion_runs_exactly(paper):
    d, sc = paper
    n = sc.n_samples(d.te)
    laws = {m: law.runtime() for m, law in d.laws.items()}
    for rt in laws.values():
        seed_at_rest(rt, sc, d.te, rt.lead)
    sw = LawSwitcher(laws, 'primary')
    ref = {m: sc.reference_preview(np.arange(n), d.te, rt.lead) for m, rt in laws.items()}
    eta = sc.noise(d.te, n)
    sim = ZOHSimulator(d.plant, d.te)
    dist = sc.disturbance(np.arange(n) * d.te)
    ym, u = np.empty(n), np.empty(n)
    k_sw = 300

    def ref_at(lead, k):
        return sc.reference_preview(k, d.te, lead)
    for k in range(n):
        if k == k_sw:
            sw.switch('hinf')
        ym[k] = sim.output() + dist[k] + eta[k]
        u[k] = sw.step(ym[k], lambda lead: ref_at(lead, k))
        sim.advance(u[k])
    S, R, T = (np.asarray(v) for v in (laws['hinf'].S, laws['hinf'].R, laws['hinf'].T))
    k0 = k_sw + BLEND_SAMPLES + len(laws['hinf'].observer)
    res = [S @ u[k - np.arange(len(S))] - T @ ref['hinf'][k - np.arange(len(T))]
           + R @ ym[k - np.arange(len(R))] for k in range(k0, n)]
    assert np.max(np.abs(res)) <= 1e-9 * np.max(np.abs(u))
    res_before = [S @ u[k - np.arange(len(S))] - T @ ref['hinf'][k - np.arange(len(T))]
                  + R @ ym[k - np.arange(len(R))] for k in range(k_sw + 1, k_sw + 20)]
    assert np.max(np.abs(res_before)) > 1e-3          # during the blend it is not (yet)


def test_hold_sends_what_was_commanded_and_resumes_through_the_observer(paper):
    d, _ = paper
    for anti in (True, False):
        rt = d.laws['hinf'].runtime(anti_windup=anti)
        for _ in range(30):
            u = rt.step(0.5, 1.0)
        assert rt.hold(u) == u and rt.last_u == u
        assert rt.hold(rt.last_u) == u and rt.last_u == u     # a second hold: same value


def test_observer_form_is_the_served_law_when_it_drives():
    S, R, T = [1.0, -1.2, 0.2], [2.0, -1.0], [1.0]
    a, b = RuntimeLaw(S, R, T), RuntimeLaw(S, R, T, observer=[1.0, -0.5, 0.06])
    for k in range(50):
        y = math.sin(0.3 * k)
        assert a.step(y, 1.0) == b.step(y, 1.0)      # no mismatch: bit for bit
    with pytest.raises(ValueError, match='monic'):
        RuntimeLaw(S, R, T, observer=[2.0, 1.0])
