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


def _observer_form(law, u, y_mem, w_mem, radius=0.8):
    """A law's own command v(t) over a run, from the observer form the README states
    (written here from the equation, not from RuntimeLaw):
    S0·v(t) = T·w(t + lead …) − R·y(t …) − S1…·u(t − 1 …) − S0·(Ao − 1)·(v − u)(t − 1 …),
    Ao = S with every root beyond ``radius`` pulled in to it; u the commands applied,
    y_mem/w_mem what the law has in memory at t (a held sample repeats the last ones).
    Signals before t = 0: u, y at rest, v = u, w the references the law would have seen."""
    S, R, T = (np.asarray(c, float) for c in (law.S, law.R, law.T))
    r = np.roots(S / S[0])
    r = np.where(np.abs(r) > radius, r / np.abs(r) * radius, r)
    ao = np.real(np.poly(r))[1:]
    pad = max(len(S), len(R), len(T), len(ao) + 1)
    u, y, w = (np.concatenate([np.zeros(pad), x]) for x in (u, y_mem, w_mem[1]))
    w[:pad] = w_mem[0][-pad:]
    v = u.copy()
    for t in range(pad, len(u)):
        past = slice(t - 1, t - len(S), -1) if len(S) > 1 else slice(0, 0)
        acc = T @ w[t:t - len(T):-1] if len(T) > 1 else T[0] * w[t]
        acc -= R @ y[t - len(R) + 1:t + 1][::-1]
        acc -= S[1:] @ u[past]
        e = (v - u)[t - 1:t - 1 - len(ao):-1]
        v[t] = acc / S[0] - ao @ e
    return v[pad:]


def test_a_held_sample_conditions_every_law_and_the_switch_blends_on_a_raised_cosine(paper):
    """README: "A NaN measurement holds the last command and conditions every law on it
    (RuntimeLaw.hold)"; the switch blends "along a raised cosine over 60 samples (weight 0
    at the switch sample)".  The run: primary drives, two bad measurements in a row under
    noise (held), then a switch to hinf (latent through the holds).  Every command applied
    is checked against the observer form written in this test: primary's own v before the
    switch, (1 − λ)·v_primary + λ·v_hinf with λ_j = (1 − cos(πj/60))/2 over the blend, v_hinf
    after — to 1e-9.  A hold that does not advance the memory fails it, as does a linear
    ramp for the blend."""
    d, sc = paper
    n, te = 500, d.te
    held, k_sw = (300, 301), 310
    laws = {m: law.runtime() for m, law in d.laws.items()}
    for rt in laws.values():
        seed_at_rest(rt, sc, te, rt.lead)
    sw = LawSwitcher(laws, 'primary')
    sim, eta = ZOHSimulator(d.plant, te), sc.noise(te, n)
    dist = sc.disturbance(np.arange(n) * te)
    y, u = np.empty(n), np.empty(n)
    for k in range(n):
        if k == k_sw:
            sw.switch('hinf')
        y[k] = sim.output() + dist[k] + eta[k]
        if k in held:
            u[k] = sw.hold(u[k - 1])
        else:
            u[k] = sw.step(y[k], lambda lead: sc.reference_preview(k, te, lead))
        sim.advance(u[k])
    assert all(u[k] == u[k - 1] for k in held)             # the last command, held
    v = {}
    for m in ('primary', 'hinf'):
        lead, h = laws[m].lead, 32
        w_now = sc.reference_preview(np.arange(n), te, lead)
        y_mem, w_mem = y.copy(), w_now.copy()
        for k in held:                              # a held sample: y and w repeated
            y_mem[k], w_mem[k] = y_mem[k - 1], w_mem[k - 1]
        before = sc.reference_preview(np.arange(-h, 0), te, lead)
        v[m] = _observer_form(laws[m], u, y_mem, (before, w_mem))
    j = np.arange(BLEND_SAMPLES)
    lam = 0.5 - 0.5 * np.cos(np.pi * j / BLEND_SAMPLES)
    expect = v['hinf'].copy()
    expect[:k_sw] = v['primary'][:k_sw]
    blend = slice(k_sw, k_sw + BLEND_SAMPLES)
    expect[blend] = (1 - lam) * v['primary'][blend] + lam * v['hinf'][blend]
    for k in held:
        expect[k] = u[k - 1]
    scale = np.max(np.abs(u))
    err = np.abs(u - expect)
    assert np.max(err[:k_sw]) <= 1e-9 * scale, int(np.argmax(err[:k_sw]))
    assert np.max(err[k_sw:]) <= 1e-9 * scale, k_sw + int(np.argmax(err[k_sw:]))
