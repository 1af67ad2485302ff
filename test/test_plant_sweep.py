"""Designs a user can trust on their own plant (issue 16): a sweep over seeded plants.

35 plants of seven kinds (the paper's plant with every coefficient ±30 %, lightly damped
servos, the paper's plant with a dead time of 1–3 samples (``plant.delay``), integrating
cylinders, non-minimum-phase and open-loop-unstable plants), generated from seeds — not picked
to pass — at every Te in {1, 2, 5, 10, 20} ms with N2 scaled to the paper's horizon
N2·Te = 60 ms (plus the dead time, as the design's hint says).

Independent check of every served law, from what is served (``runtime_spec``), against the
true plant sampled by ``control.sample_system`` (ZOH) times z^−delay, not the design's own
model:
the closed loop of the served law (every internal state of its runtime form) is stable,
and an H∞ law's (hinf, robustified) mixed-sensitivity peak max √(|W1·Sd|² + |W3·Sc|²)
(weights read on the Tustin-warped axis, the design's criterion) is within 1 % of its reported
γ.  robustified_integral solves Eq. (22) with Δ′ = 1 − ρq⁻¹ for the user's integral time, so
its γ bounds that problem, not the exact-Δ law; what it claims — and what is checked — is
|W1·Sd| < 1 and |W3·Sc| < 1 on the true plant, its peak as the verdict reports.  A law that
is not served has a one-line reason; no law is both served and refused.

Set RGPC_SWEEP_TABLE=path to write the table of verdicts (markdown) the README quotes.
"""

import os
import warnings

import numpy as np
import pytest


from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all
from rgpc_ros.core.errors import RgpcError
from rgpc_ros.paths import config_path

from law_checks import independent_check

TES = (0.001, 0.002, 0.005, 0.01, 0.02)
KINDS = ('paper±30%', 'servo', 'dead time', 'integrator', 'NMP', 'unstable', 'paper±30%')
HORIZON = 0.06                      # N2·Te of the paper: 6 × 10 ms
N_CASES = 35
H_INF_LAWS = ('hinf', 'robustified')
ALL_LAWS = {'primary', 'robustified', 'robustified_integral', 'hinf'}      # README "The laws"
# What the README's sweep table says is refused (everything else is served): the whole
# design on two NMP plants whose primary GPC does not stabilize them; robustified_integral
# on open-loop-unstable plants and where its law misses a bound — never on an integrator.
DESIGN_REFUSED = {4, 11}
INTEGRAL_REFUSED = {5, 9, 14, 18, 26, 29, 33, 34}


def plant_of(seed):
    """(kind, num, den, te, delay) of case ``seed``: kind = seed mod 7, Te = seed mod 5;
    delay in samples."""
    rng = np.random.default_rng(1000 + seed)
    kind = KINDS[seed % len(KINDS)]
    te = TES[seed % len(TES)]
    f = lambda: rng.uniform(0.7, 1.3)                                   # noqa: E731
    delay = 0
    if kind == 'paper±30%':
        num, den = [9000.0 * f()], [1.0, 30.0 * f(), 700.0 * f(), 1000.0 * f()]
    elif kind == 'servo':                 # K ω² / ((s² + 2ζω s + ω²)(τ s + 1))
        w, z, tau, k = rng.uniform(15, 60), rng.uniform(0.05, 0.3), rng.uniform(0.005, 0.05), \
            rng.uniform(2, 20)
        num, den = [k * w * w], list(np.polymul([1.0, 2 * z * w, w * w], [tau, 1.0]))
    elif kind == 'dead time':             # paper plant with a dead time of 1–3 samples
        delay = int(rng.integers(1, 4))
        num, den = [9000.0 * f()], [1.0, 30.0 * f(), 700.0 * f(), 1000.0 * f()]
    elif kind == 'integrator':            # cylinder: k / (s (τ s + 1))
        k, tau = rng.uniform(5, 40), rng.uniform(0.02, 0.1)
        num, den = [k], [tau, 1.0, 0.0]
    elif kind == 'NMP':                   # k (1 − s/z) / ((s/p1 + 1)(s/p2 + 1))
        z, p1, p2, k = rng.uniform(20, 80), rng.uniform(2, 10), rng.uniform(20, 60), \
            rng.uniform(2, 10)
        num = [-k / z, k]
        den = list(np.polymul([1 / p1, 1.0], [1 / p2, 1.0]))
    else:                                 # k / ((s − a)(s + b))
        a, b, k = rng.uniform(1, 8), rng.uniform(30, 80), rng.uniform(80, 400)
        num, den = [k], list(np.polymul([1.0, -a], [1.0, b]))
    return kind, [float(x) for x in num], [float(x) for x in den], te, delay


_CACHE = {}


def case(seed):
    """Design once per case (module-level cache): (kind, num, den, te, delay, design or
    error)."""
    if seed not in _CACHE:
        kind, num, den, te, delay = plant_of(seed)
        flat = load_yaml(config_path('default.yaml'))
        flat.update({'plant.num': num, 'plant.den': den, 'plant.te': te, 'plant.delay': delay,
                     'gpc.n2': n2_of(te, delay)})
        try:
            out = design_all(validate(flat))
        except RgpcError as exc:
            out = exc
        _CACHE[seed] = (kind, num, den, te, delay, out)
    return _CACHE[seed]


def n2_of(te, delay):
    """N2 of the paper's horizon at ``te``, plus the dead time."""
    return max(2, int(round(HORIZON / te))) + delay


@pytest.mark.timeout(120)
@pytest.mark.parametrize('seed', range(N_CASES))
def test_every_served_law_meets_its_claim(seed):
    kind, num, den, te, delay, d = case(seed)
    if isinstance(d, RgpcError):                     # the whole design refused: one line
        assert str(d) and '\n' not in str(d)
        assert seed in DESIGN_REFUSED, f'{kind}: design refused: {d}'
        return
    assert not set(d.laws) & set(d.failures), 'a law is both served and refused'
    assert set(d.laws) | set(d.failures) == ALL_LAWS, 'a law neither served nor refused'
    # served at least where the README's table serves it (every integrating plant: all four)
    expected = ALL_LAWS - ({'robustified_integral'} if seed in INTEGRAL_REFUSED else set())
    assert kind != 'integrator' or expected == ALL_LAWS
    assert expected <= set(d.laws), f'{kind}: refused {d.failures}'
    for name, why in d.failures.items():
        assert why and '\n' not in why and '_full' not in why
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        for name, law in d.laws.items():
            v = law.info['verdict']
            assert v['spec_met'] and v['stable']
            rad, peak, w1sd, w3sc = independent_check(d, name, num, den, te, delay)
            assert rad < 1.0, f'{name}: closed-loop pole radius {rad} on the true plant'
            if name in H_INF_LAWS:
                gamma = law.info['gamma']
                assert peak <= 1.01 * gamma, f'{name}: peak {peak} vs γ {gamma}'
            if name == 'robustified_integral':
                assert w1sd < 1 and w3sc < 1, f'{name}: max |W1·Sd| {w1sd}, |W3·Sc| {w3sc}'
            if name != 'primary':
                assert v['mixed_peak'] == pytest.approx(peak, rel=2e-3)


def test_sweep_has_the_kinds_and_sample_times_asked_for():
    cases = [plant_of(s) for s in range(N_CASES)]
    assert len(cases) >= 30
    assert {c[0] for c in cases} == set(KINDS)
    assert {c[3] for c in cases} == set(TES)
    for kind in set(KINDS):          # every kind at every Te
        assert {c[3] for c in cases if c[0] == kind} == set(TES)
    assert {c[4] for c in cases if c[0] == 'dead time'} == {1, 2, 3}


def teardown_module(module):
    path = os.environ.get('RGPC_SWEEP_TABLE')
    if not path or len(_CACHE) < N_CASES:
        return
    rows = ['| seed | kind | Te [ms] | N2 | primary | hinf γ / peak | robustified | '
            'robustified_integral γ / peak | refused |', '|' + '---|' * 9]
    for seed in range(N_CASES):
        kind, num, den, te, delay, d = _CACHE[seed]
        if delay:
            kind = f'{kind} {delay}'
        if isinstance(d, RgpcError):
            rows.append(f'| {seed} | {kind} | {te * 1e3:g} | {n2_of(te, delay)} | '
                        f'refused | — | — | — | {str(d)[:90]} |')
            continue

        def cell(n):
            if n not in d.laws:
                return 'refused'
            v = d.laws[n].info['verdict']
            if v['gamma'] is None:
                return f'stable, GM {v["gain_margin_db"] or float("inf"):.1f} dB'
            return f'{v["gamma"]:.4f} / {v["mixed_peak"]:.4f}'
        why = '; '.join(f'{k}: {v[:70]}' for k, v in d.failures.items())
        rows.append(f'| {seed} | {kind} | {te * 1e3:g} | {n2_of(te, delay)} | '
                    f'{cell("primary")} | {cell("hinf")} | {cell("robustified")} | '
                    f'{cell("robustified_integral")} | {why or "—"} |')
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write('\n'.join(rows) + '\n')
