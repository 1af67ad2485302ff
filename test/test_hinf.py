"""H∞ synthesis: peers' γ, sampled-problem optimum, singular problems refused fast."""

import time

import numpy as np
import pytest

from rgpc_ros.core.config import validate
from rgpc_ros.core.design import design_all
from rgpc_ros.core.errors import ConfigError, SingularProblemError
from rgpc_ros.core.hinf import (Weights, check_assumptions, check_weight, design_hinf,
                                generalized_plant, hinfsyn_bounded)
from rgpc_ros.core.plant import ContinuousPlant, discretize
from rgpc_ros.core.statespace import from_wplane, to_wplane

pytestmark = pytest.mark.timeout(60)

G = ContinuousPlant.from_lists([9000], [1, 30, 700, 1000])
W1 = ContinuousPlant.from_lists([1 / 900, 0, 1], [0.01, 0.02, 0.01])
W3 = ContinuousPlant.from_lists([0.1, 1], [3.16 / 300, 3.16])


def _w2(c):
    return ContinuousPlant.from_lists([c], [1.0])


@pytest.fixture(scope='module')
def w2_design():
    return design_all(validate({'model.extra_delay': 1, 'hinf.w2.num': [0.1],
                                'hinf.w2.den': [1.0]}))


def test_bilinear_map_round_trip():
    rng = np.random.default_rng(0)
    a = np.diag(rng.uniform(0.1, 0.9, 4)) + 0.05 * rng.normal(size=(4, 4))
    b, c, d = rng.normal(size=(4, 1)), rng.normal(size=(1, 4)), rng.normal(size=(1, 1))
    aw, bw, cw, dw = to_wplane(a, b, c, d, 0.01)
    a2, b2, c2, d2 = from_wplane(aw, bw, cw, dw, 0.01)
    w = np.array([0.3, 3.0, 30.0, 300.0])
    z = np.exp(1j * w * 0.01)
    nu = 2 / 0.01 * np.tan(w * 0.01 / 2)
    hz = [complex((c @ np.linalg.solve(zz * np.eye(4) - a, b) + d)[0, 0]) for zz in z]
    hw = [complex((cw @ np.linalg.solve(1j * v * np.eye(4) - aw, bw) + dw)[0, 0]) for v in nu]
    np.testing.assert_allclose(hw, hz, rtol=1e-10)
    np.testing.assert_allclose(a2, a, atol=1e-12)


@pytest.mark.parametrize('eps, peer', [(0.1, 0.8078), (0.01, 0.6859)])
def test_continuous_gamma_matches_peers(eps, peer):
    # Reference: python-control 0.10.2 mixsyn / Octave mixsyn (design notes §2).
    model = discretize(G, 0.01)
    h = design_hinf(G, model, Weights(w1=W1, w3=W3, w2=_w2(eps)), domain='continuous')
    assert h.gamma <= 1.005 * peer
    assert h.gamma >= 0.99 * peer            # not better than the true optimum
    assert h.removed_modes and abs(h.removed_modes[0]) > 1e6   # the spurious fast pole


def test_sampled_problem_without_w2_is_regular():
    # Reference: design notes §2 — the w-plane problem gives γ = 0.7133 without W2.
    model = discretize(G, 0.01)
    h = design_hinf(G, model, Weights(w1=W1, w3=W3), domain='sampled')
    assert h.gamma == pytest.approx(0.7133, abs=5e-4)
    assert 'singular' in h.continuous_note and 'W2' in h.continuous_note


def test_w2_hinf_law_reaches_sampled_optimum(w2_design):
    # Reference: design notes §2 — sampled-loop optimum ≈ 0.847 with W2 = 0.1; computed here
    # independently from the discrete frequency responses of the served law.
    an = w2_design.analysis()['hinf']
    assert an['mixed_peak'] == pytest.approx(0.847, rel=0.01)
    h = w2_design.laws['hinf'].info
    assert h['continuous_gamma'] <= 1.005 * 0.8078
    assert an['law_pole_radius'] <= 0.996   # served at γ_opt·(1 + 1e-4), verified (issue 16)


def test_mixsyn_sign_convention():
    # u = K (w − y): the served K stabilizes feedback(G K, 1) with negative feedback.
    d = design_all(validate({'model.extra_delay': 1}))
    law = d.laws['hinf']
    from rgpc_ros.core.analysis import closed_loop_poles
    assert np.max(np.abs(closed_loop_poles(law, d.sampled_plant))) < 1
    s, r, t = law.implemented
    np.testing.assert_allclose(r, t)      # one degree of freedom: T = R


def test_singular_continuous_problem_fails_fast_with_reason():
    model = discretize(G, 0.01)
    t0 = time.perf_counter()
    with pytest.raises(SingularProblemError, match=r'D12 .* not full column rank.*W2'):
        design_hinf(G, model, Weights(w1=W1, w3=W3), domain='continuous')
    assert time.perf_counter() - t0 < 3.0


def test_regularized_continuous_problem_reports_epsilon():
    model = discretize(G, 0.01)
    h = design_hinf(G, model, Weights(w1=W1, w3=W3), domain='continuous', regularize=1e-3)
    assert h.regularization == 1e-3
    assert 0.5 < h.gamma < 0.8


def test_integral_weight_refused_with_hint():
    with pytest.raises(ConfigError, match=r'hinf.w1: pole at s = 0.*weight_pole_shift'):
        check_weight('w1', ContinuousPlant.from_lists([100.0], [1.0, 0.0]))


def test_integral_weight_shifted_when_asked():
    w = check_weight('w1', ContinuousPlant.from_lists([100.0], [1.0, 0.0]), 1e-3)
    assert np.all(w.poles().real < 0)


def test_unstable_weight_caught_by_assumption_check():
    # bypass check_weight: the generalized-plant check must still name assumption A1
    w1 = ContinuousPlant(np.array([100.0]), np.array([1.0, 0.0]))
    p = generalized_plant(__import__('scipy').signal.tf2ss(G.num, G.den),
                          Weights(w1=w1, w3=W3, w2=_w2(0.1)))
    with pytest.raises(SingularProblemError, match='A1'):
        check_assumptions(*p)


def test_bisection_is_bounded_in_time():
    # a budget of 0 s must raise at once instead of running
    from scipy import signal
    p = generalized_plant(signal.tf2ss(G.num, G.den), Weights(w1=W1, w3=W3, w2=_w2(0.1)))
    from rgpc_ros.core.errors import SolverTimeoutError
    with pytest.raises(SolverTimeoutError, match='time_budget'):
        hinfsyn_bounded(*p, time_budget=0.0)
