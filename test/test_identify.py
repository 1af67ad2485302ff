"""Identification on seeded simulated experiments (η noise), paper plant and second plant,
open and closed loop.  References are the TRUE plants of config/paper.yaml and
config/cylinder.yaml, sampled by exact ZOH (an independent computation of the truth)."""

import numpy as np
import pytest

from rgpc_ros.core.analysis import analyze_law, frequency_grid
from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.simulate import simulate_open_loop
from rgpc_ros.core.identify import (IdData, IdentificationError, continuous_error, identify,
                                    w3_magnitude)
from rgpc_ros.core.plant import ContinuousPlant, discretize
from rgpc_ros.core.polynomials import evaluate
from rgpc_ros.core.simulate import simulate
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(180)

CASES = [('paper.yaml', 'command'), ('paper.yaml', 'reference'),
         ('cylinder.yaml', 'command'), ('cylinder.yaml', 'reference')]


def experiment(cfg, target, **extra):
    flat = load_yaml(config_path(cfg))
    flat.update(load_yaml(config_path('identify_experiment.yaml')))
    flat['scenario.excitation.target'] = target
    flat.update(extra)
    p = validate(flat)
    plant = ContinuousPlant.from_params(p)
    sc = scenario_from(p)
    if target == 'command':
        s = simulate_open_loop(plant, p['plant.te'], sc)
        return p, IdData(u=s.u, y=s.ym, te=p['plant.te'])
    d = design_all(p)            # closed loop under the H∞ law designed on the true plant
    s = simulate(d.laws['hinf'], d.plant, p['plant.te'], sc)
    return p, IdData(u=s.u, y=s.ym, te=p['plant.te'], r=s.w)


def true_response(p, w):
    m = discretize(ContinuousPlant.from_params(p), p['plant.te'])
    z = np.exp(1j * w * p['plant.te'])
    return evaluate(m.qB, z) / evaluate(m.A, z), m


def identified_params(p, ident):
    flat = dict(p)
    flat.update(ident.plant_params())
    flat.update({'hinf.w3.num': list(ident.w3_num), 'hinf.w3.den': list(ident.w3_den),
                 'scenario.excitation.shape': 'none'})
    return validate(flat)


@pytest.fixture(scope='module', params=CASES, ids=lambda c: f'{c[0][:-5]}-{c[1]}')
def case(request):
    cfg, target = request.param
    p, data = experiment(cfg, target)
    ident = identify(data)
    return cfg, target, p, data, ident


def test_validation_passes_and_frequency_response_within_5pct(case):
    cfg, target, p, data, ident = case
    assert ident.validation['passed'], ident.validation
    assert ident.validation['fit_pct'] > 75      # noise-limited: η is 3–10 % of y here
    # closed-loop bandwidth: where |Sc| of the H∞ law (on the true plant) falls below 1/√2
    d = design_all(p)
    w = frequency_grid(p['plant.te'], 800)
    g0, m0 = true_response(p, w)
    from rgpc_ros.core.analysis import loop_responses
    sc = np.abs(loop_responses(d.laws['hinf'], m0, w)['Sc'])
    w_bw = w[np.flatnonzero(sc < 1 / np.sqrt(2))[0]]
    rel = np.abs(ident.model.freqresp(w) - g0) / np.abs(g0)
    assert np.max(rel[w <= w_bw]) < 0.05, (w_bw, np.max(rel[w <= w_bw]))
    # the true plant inside the reported 99 % band up to Nyquist
    band = ident.model.band(w)
    assert np.all(rel <= band), float(np.max(rel / band))


def test_proposed_w3_covers_the_true_relative_error(case):
    cfg, target, p, data, ident = case
    w = frequency_grid(p['plant.te'], 800)
    g0, _ = true_response(p, w)
    # the design's plant
    _, gc = continuous_error(ident.model, ident.num, ident.den, w, ident.delay)
    true_rel = np.abs(g0 - gc) / np.abs(gc)
    assert np.all(w3_magnitude(ident.w3_num, ident.w3_den, w, p['plant.te']) >= true_rel)


def test_laws_from_identified_model_meet_bounds_on_true_plant(case):
    """The claim W3 makes: the laws designed from the identified model — the three H∞-derived
    ones all meet |W1·Sd| < 1 and |W3·Sc| < 1 on it (since every served law is verified as
    served, issue 16) — meet them closed around the TRUE plant."""
    cfg, target, p, data, ident = case
    q = identified_params(p, ident)
    d = design_all(q)
    _, m0 = true_response(p, frequency_grid(p['plant.te'], 10))
    ok_nominal = []
    for name, law in d.laws.items():
        nom = analyze_law(law, d.sampled_plant, d.weights)
        if not (nom['w1sd_peak'] < 1 and nom['w3sc_peak'] < 1):
            continue
        ok_nominal.append(name)
        a = analyze_law(law, m0, d.weights)
        assert a['stable'], name
        assert a['w1sd_peak'] < 1 and a['w3sc_peak'] < 1, (name, a['w1sd_peak'],
                                                             a['w3sc_peak'])
    assert 'robustified_integral' in ok_nominal, ok_nominal
    assert set(ok_nominal) >= {'hinf', 'robustified', 'robustified_integral'}, ok_nominal


def test_validation_flags_a_wrong_order():
    p, data = experiment('paper.yaml', 'command')
    bad = identify(data, order=(1, 1, 1))
    assert not bad.validation['passed']
    assert not bad.validation['whiteness']['passed']
    wrong_delay = identify(data, order=(3, 3, 4))
    assert not wrong_delay.validation['passed']


def _data(n=3000, seed=0):
    p, data = experiment('paper.yaml', 'command')
    return data


@pytest.mark.parametrize('mutate, match', [
    (lambda d: IdData(u=np.zeros_like(d.u), y=d.y, te=d.te), 'no excitation'),
    (lambda d: IdData(u=d.u, y=d.y, te=d.te, r=np.ones_like(d.u)), 'no excitation'),
    (lambda d: IdData(u=d.u[:150], y=d.y[:150], te=d.te), 'too short'),
    (lambda d: IdData(u=d.u, y=d.y, te=d.te, limits=(-0.5, 0.5)), 'saturated'),
    (lambda d: IdData(u=d.u, y=np.where(np.arange(len(d.y)) == 50, np.nan, d.y), te=d.te),
     'lost'),
])
def test_bad_data_one_clear_error(mutate, match):
    with pytest.raises(IdentificationError, match=match):
        identify(mutate(_data()))


def test_order_the_data_cannot_support():
    d = _data()
    short = IdData(u=d.u[:600], y=d.y[:600], te=d.te)
    with pytest.raises(IdentificationError, match='order the data cannot support'):
        identify(short, order=(30, 30, 1))


def test_dead_time_identified_as_plant_delay():
    """A lag 200/(s + 20) with a dead time of two samples (plant.delay = 2): the automatic order
    finds nk = 3 and the continuous plant carries the two samples as plant.delay (exact, no
    Padé), so the written parameters rebuild the true delayed plant."""
    import yaml
    from rgpc_ros.core.identify import parameter_yaml
    p, data = experiment('paper.yaml', 'command', **{'plant.num': [200.0],
                                                     'plant.den': [1.0, 20.0], 'plant.delay': 2})
    ident = identify(data)
    assert ident.model.nk == 3 and ident.delay == 2
    assert np.max(ident.cont_error) < 1e-6          # the inverse ZOH is exact
    doc = yaml.safe_load(parameter_yaml(ident, p))
    assert doc['/**']['ros__parameters']['plant']['delay'] == 2
    assert doc['plant']['ros__parameters']['plant']['delay'] == 2       # the rig's own
    w = frequency_grid(p['plant.te'], 400)
    g0, _ = true_response(p, w)
    _, gc = continuous_error(ident.model, ident.num, ident.den, w, ident.delay)
    low = w <= 30.0
    assert np.max(np.abs(gc[low] - g0[low]) / np.abs(g0[low])) < 0.05


@pytest.mark.parametrize('plant, order', [
    ({'plant.num': [200.0], 'plant.den': [1.0, 20.0], 'plant.delay': 2}, (1, 1, 3)),
    ({'plant.num': [800.0], 'plant.den': [1.0, 12.0, 80.0]}, (2, 2, 1)),
], ids=['lag-dead-time-2', 'second-order'])
def test_automatic_order_is_the_true_plant_order(plant, order):
    """Seeded open-loop experiments (config/identify_experiment.yaml) on plants whose ZOH
    model has as many B as A coefficients: the automatic order is the true one, (na, nb, nk)
    of the exact ZOH model (a lag with two samples of dead time: 1, 1, 3; a second-order
    plant: 2, 2, 1).  A search that skips nb = na cannot find it."""
    p, data = experiment('paper.yaml', 'command', **plant)
    m = identify(data).model
    assert (m.na, m.nb, m.nk) == order, m.order_str()


# -- the order search, item by item (issue 27: what a mutation probe of identify() found) -----

SECOND_ORDER = {'plant.num': [800.0], 'plant.den': [1.0, 12.0, 80.0]}


def _estimation_samples(n):
    """The documented split (config/identify_experiment.yaml): the first 2/3 of n samples
    estimate, the last 1/3 validate."""
    return int(round(n * (1 - 1 / 3)))


def test_the_order_search_table_is_every_stable_candidate_recomputed():
    """The candidate table ``rgpc identify --auto`` prints: every (na, nb) with 1 ≤ nb ≤ na ≤
    na_max whose output-error fit on the first n_sel estimation samples is stable and has a
    continuous equivalent, each with
    its delay, parameter count and AIC = n·ln σ² + 2p, SSR = σ²·(n − p) and validation fit,
    recomputed here from fits made in this test; the chosen model is one of them."""
    from rgpc_ros.core.identify import ORDER_SAMPLES, continuous_equivalent, fit_pem, \
        validate_model
    p, data = experiment('paper.yaml', 'command', **SECOND_ORDER)
    ident = identify(data, na_max=4)
    u, y = np.asarray(data.u, float), np.asarray(data.y, float)
    n_est = _estimation_samples(len(y))
    n_sel = min(n_est, ORDER_SAMPLES)
    nk = ident.model.nk
    table = {(c['na'], c['nb']): c for c in ident.candidates}
    expected = {}
    for na in range(1, 5):
        for nb in range(1, na + 1):
            m = fit_pem(u, y, na, nb, nk, data.te, n_sel)
            try:
                continuous_equivalent(m)           # a candidate must have one
            except IdentificationError:
                continue
            if np.all(np.abs(m.poles()) < 1.0):
                expected[(na, nb)] = m
    assert len(expected) >= 6 and set(table) == set(expected), (sorted(table), sorted(expected))
    for key, m in expected.items():
        c, npar = table[key], sum(key)
        assert (c['nk'], c['parameters']) == (nk, npar), c
        assert c['aic'] == pytest.approx(n_sel * np.log(m.sigma2) + 2 * npar, rel=1e-9)
        assert c['ssr'] == pytest.approx(m.sigma2 * (n_sel - npar), rel=1e-9)
        assert c['fit_pct'] == pytest.approx(
            validate_model(m, u, y, n_est)['fit_pct'], rel=1e-9)
    assert (ident.model.na, ident.model.nb) in table
    assert ident.method == 'PEM, output-error noise model, open loop'
    # the chosen model's validation is on the last third, the samples no fit saw
    assert ident.validation['fit_pct'] == pytest.approx(
        validate_model(ident.model, u, y, n_est)['fit_pct'], rel=1e-12)
    assert ident.validation['fit_pct'] != pytest.approx(
        validate_model(ident.model, u, y, 0)['fit_pct'], rel=1e-6)


def test_a_long_record_chooses_on_its_start_and_fits_on_all_of_it():
    """A record whose estimation part is longer than ORDER_SAMPLES: the order is chosen on
    the first ORDER_SAMPLES samples, and the model given is the fit of that order on the
    whole estimation part (not the shorter fit of the search)."""
    from rgpc_ros.core.identify import ORDER_SAMPLES, fit_pem
    p, data = experiment('paper.yaml', 'command', **SECOND_ORDER,
                         **{'scenario.duration': 1.5 * ORDER_SAMPLES * 0.01 * 1.05})
    n_est = _estimation_samples(len(data.y))
    assert n_est > ORDER_SAMPLES
    ident = identify(data)
    m = ident.model
    assert (m.na, m.nb, m.nk) == (2, 2, 1), m.order_str()
    whole = fit_pem(data.u, data.y, 2, 2, 1, data.te, n_est)
    start = fit_pem(data.u, data.y, 2, 2, 1, data.te, ORDER_SAMPLES)
    assert np.array_equal(m.A, whole.A) and np.array_equal(m.Bq, whole.Bq)
    assert not np.allclose(m.Bq, start.Bq, rtol=1e-9, atol=0)   # (the two fits differ)
    assert ident.n_est == n_est


@pytest.mark.parametrize('order, ok', [((1, 1, 1), True), ((2, 2, 1), True), ((1, 1, 3), True),
                                       ((0, 1, 1), False), ((1, 2, 1), False),
                                       ((1, 0, 1), False), ((1, 1, 0), False),
                                       ((-1, 1, 1), False)])
def test_an_explicit_order_is_checked_in_words(order, ok):
    """``--order na nb nk``: 1 ≤ nb ≤ na (a model with nb > na, FIR included, has no
    continuous equivalent under ZOH) and nk ≥ 1, each refused alone with the rule before any
    fit; an accepted order is the model given."""
    import re
    from rgpc_ros.core.identify import fit_pem
    p, data = experiment('paper.yaml', 'command', **SECOND_ORDER)
    if ok:
        m = identify(data, order=order).model
        assert (m.na, m.nb, m.nk) == order
        # fitted on the estimation part (the first 2/3), the rest kept for the validation
        est = fit_pem(data.u, data.y, *order, data.te, _estimation_samples(len(data.y)))
        assert np.array_equal(m.A, est.A) and np.array_equal(m.Bq, est.Bq)
    else:
        na, nb, nk = order
        with pytest.raises(IdentificationError, match=re.escape(
                f'--order {na} {nb} {nk}: need 1 ≤ nb ≤ na and nk ≥ 1 (nb > na has no '
                'continuous equivalent under ZOH)')):
            identify(data, order=order)


def test_the_method_says_which_noise_model_and_which_loop():
    """The report's method line: output error or Box–Jenkins of its order, open loop or
    closed loop (direct)."""
    p, data = experiment('paper.yaml', 'command', **SECOND_ORDER)
    bj = identify(data, order=(2, 2, 1), noise_order=1)
    assert bj.method == 'PEM, Box–Jenkins noise model of order 1, open loop'
    assert len(bj.model.C) == len(bj.model.D) == 2          # the noise model is of order 1
    closed = IdData(u=data.u, y=data.y, te=data.te, r=data.u)
    assert identify(closed, order=(2, 2, 1)).method == \
        'PEM, output-error noise model, closed loop (direct)'
