"""core.controller.Controller without ROS: the controller node's logic, sample by sample.

References: ``simulate(..., method='exact')`` (one RuntimeLaw on the exact ZOH plant) and the
lock-step property that a lost sample is one the laws are advanced through with the command
the plant held.
"""

import math

import numpy as np
import pytest

from rgpc_ros.core.controller import Controller
from rgpc_ros.core.design import limits_from, scenario_from
from rgpc_ros.core.plant import ZOHSimulator
from rgpc_ros.core.simulate import simulate

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope='module')
def setup(paper_params, paper_design):
    specs = {n: law.runtime_spec() for n, law in paper_design.laws.items()}
    return specs, scenario_from(paper_params), limits_from(paper_params), paper_design


def _run(ctl, d, sc, n, lose=(), nan_at=()):
    """Close the loop on the exact ZOH plant for n samples; ``lose``: samples whose
    measurement never reaches the controller (the plant holds its command)."""
    sim = ZOHSimulator(d.plant, d.te)
    t = np.arange(n) * d.te
    dist, eta = sc.disturbance(t), sc.noise(d.te, n)
    u_held, us = 0.0, []
    for k in range(n):
        y = sim.output() + dist[k] + eta[k]
        if k not in lose:
            u_held = ctl.answer(k, math.nan if k in nan_at else y, u_held)
        us.append(u_held)
        sim.advance(u_held)
    return np.array(us)


@pytest.mark.parametrize('law', ['primary', 'robustified_integral', 'hinf'])
def test_answers_equal_the_exact_simulation_bit_for_bit(law, setup):
    specs, sc, limits, d = setup
    ctl = Controller(sc, d.te, limits)
    assert ctl.load(specs, law) and ctl.running and ctl.law_name == law
    n = sc.n_samples(d.te)
    u = _run(ctl, d, sc, n)
    ex = simulate(d.laws[law], d.plant, d.te, sc, method='exact')
    np.testing.assert_array_equal(u, ex.u)
    assert ctl.counts == {'bad_measurements': 0, 'missed_measurements': 0,
                          'applied_corrections': 0, 'restarts': 0, 'new_runs': 0}


def test_lost_samples_are_advanced_through_with_the_held_command(setup):
    specs, sc, limits, d = setup
    lose = set(range(300, 310))
    n = sc.n_samples(d.te)
    ctl = Controller(sc, d.te, limits)
    ctl.load(specs, 'hinf')
    u = _run(ctl, d, sc, n, lose=lose)
    assert ctl.counts['missed_measurements'] == len(lose)
    ref = simulate(d.laws['hinf'], d.plant, d.te, sc, method='exact').u
    assert np.max(np.abs(u[:300] - ref[:300])) == 0.0
    # the loop stays stable after it and the gap's effect decays (measured: 0.93 at 1 s
    # after, 0.62 at the end, against |u| up to 10.6 in the noise)
    late = np.abs(u[410:] - ref[410:])
    assert late[-20:].max() < 0.8 * late[:20].max() < 0.1 * np.max(np.abs(ref[300:320]))


def test_a_bad_sample_holds_the_last_command(setup):
    specs, sc, limits, d = setup
    ctl = Controller(sc, d.te, limits)
    ctl.load(specs, 'primary')
    u = _run(ctl, d, sc, 300, nan_at={200})
    assert u[200] == u[199] and ctl.counts['bad_measurements'] == 1


def test_a_controller_started_mid_run_starts_at_the_operating_point(setup):
    specs, sc, limits, d = setup
    ctl = Controller(sc, d.te, limits)
    ctl.load(specs, 'robustified_integral')
    # the first measurement is sample 1000 of a loop at rest at y = 1 holding u = 0.12
    u0 = ctl.answer(1000, 1.0, 0.12)
    assert ctl.counts['restarts'] == 1
    assert u0 == pytest.approx(0.12)          # the blend starts from the held command


def test_a_law_not_served_waits_and_a_switch_starts_it(setup):
    specs, sc, limits, d = setup
    ctl = Controller(sc, d.te, limits)
    served = {n: s for n, s in specs.items() if n != 'hinf'}
    assert not ctl.load(served, 'hinf') and not ctl.running
    ctl.switch('primary')
    assert ctl.running and ctl.law_name == 'primary'


def _inactive_run(ctl, d, inactive, follow, load_at=500, load=0.3, n=1100):
    """The loop on the exact ZOH plant (w = 1 from the scenario), the controller inactive over
    ``inactive`` (the actuator holds the last command; ``follow``: the laws follow the plant
    with :meth:`Controller.track`, else they see nothing — what the node did before) and a
    load step on the output at ``load_at``, while inactive."""
    sim = ZOHSimulator(d.plant, d.te)
    u, us, ys = 0.0, [], []
    for k in range(n):
        y = sim.output() + (load if k >= load_at else 0.0)
        if k == inactive.start:
            ctl.silent(u)
        if k in inactive:
            if follow:
                ctl.track(k, y, u)
        else:
            u = ctl.answer(k if follow else ctl.last_k + 1, y, math.nan)
        us.append(u)
        ys.append(y)
        sim.advance(u)
    return np.array(us), np.array(ys)


@pytest.mark.parametrize('law', ['primary', 'robustified', 'robustified_integral', 'hinf'])
def test_inactive_laws_follow_the_plant_and_resume_bumplessly(law, setup):
    """Deactivated 3 s, a load step of 0.3 meanwhile: the laws that followed the plant resume
    from the held command as from the plant's present; the laws that saw nothing (the node
    before) answered the step of y they had missed.  Measured max |Δu| over the 50 samples
    after the activate, followed / not: primary 0.040 / 0.50, robustified 0.099 / 0.23,
    robustified_integral 0.040 / 0.20, hinf 0.0009 / 0.20 (its command goes straight from the
    held 1/9 to the new steady (1 − 0.3)/9, where the other swung to 0.009 and 0.21)."""
    specs, sc, limits, d = setup
    inactive = range(400, 700)
    out = {}
    for follow in (True, False):
        ctl = Controller(sc, d.te, limits)
        ctl.load(specs, law)
        out[follow] = _inactive_run(ctl, d, inactive, follow)
    a = inactive.stop
    du = {f: np.max(np.abs(np.diff(u[a - 1:a + 50]))) for f, (u, _y) in out.items()}
    u, y = out[True]
    assert u[a] == u[a - 1]                                 # from the held command
    assert du[True] < 0.12 and du[True] < 0.5 * du[False], du
    assert abs(y[-1] - 1.0) < 0.01 and np.all(np.isfinite(u))
    if law == 'hinf':
        held, steady = u[a - 1], (1.0 - 0.3) / 9.0
        assert np.all((u[a:a + 300] <= held + 1e-3) & (u[a:a + 300] >= steady - 0.01))


def test_a_reload_joins_prepared_and_runs_on(setup):
    """A design reloaded mid-run (every spec changed: the same laws with T scaled by 1 + 1e-9):
    the new laws are conditioned a slice per sample, then their tracking maps are built one
    law per sample, and only then put in — the sample they join builds nothing; the loop runs
    on within 1e-3 of the run without the reload."""
    from rgpc_ros.core.switching import observer_polynomial
    specs, sc, limits, d = setup
    n = 900
    ref = Controller(sc, d.te, limits)
    ref.load(specs, 'robustified')
    u_ref = _run(ref, d, sc, n)
    ctl = Controller(sc, d.te, limits)
    ctl.load(specs, 'robustified')
    sim = ZOHSimulator(d.plant, d.te)
    t = np.arange(n) * d.te
    dist, eta = sc.disturbance(t), sc.noise(d.te, n)
    new = {name: dict(spec, T=[v * (1 + 1e-9) for v in spec['T']]) for name, spec in specs.items()}
    u_held, us, joined = 0.0, [], None
    for k in range(n):
        if k == 300:
            ctl.load(new)
            reloaded = ctl.incoming
            assert reloaded is not None
        incoming = ctl.incoming
        prepared = incoming is not None and all(
            tuple(observer_polynomial(rt.S, ctl.switcher.radius)) in rt._maps
            for rt in incoming.laws.values())
        u_held = ctl.answer(k, sim.output() + dist[k] + eta[k], u_held)
        if ctl.swapped_in:
            joined = (k, set(ctl.swapped_in), prepared)
        us.append(u_held)
        sim.advance(u_held)
    assert joined is not None, 'the reload never joined'
    k_join, names, prepared = joined
    assert names == set(specs) and prepared, joined      # every map built before the join
    assert 300 < k_join < 400
    assert all(ctl.switcher.laws[m] is rt for m, rt in reloaded.laws.items())
    # the new laws' memory comes from conditioning on the history, not from the run itself:
    # measured 2.1e-4 at most against commands of up to 14.6
    assert np.max(np.abs(np.array(us) - u_ref)) < 1e-3
