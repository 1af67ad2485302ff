"""GPC → RST against the paper's printed numbers and an independent formulation."""

import numpy as np
import pytest

from rgpc_ros.core.errors import ConfigError
from rgpc_ros.core.gpc import GPCTuning, design_gpc
from rgpc_ros.core.plant import ContinuousPlant, discretize
from rgpc_ros.core.polynomials import DELTA, padd, pmul, pshift, series_division


def test_zoh_model_matches_design_notes():
    # Reference: design notes §1 (Octave c2d(G, 0.01, 'zoh')).
    m = discretize(ContinuousPlant.from_lists([9000], [1, 30, 700, 1000]), 0.01)
    np.testing.assert_allclose(m.A, [1, -2.68024, 2.42192, -0.740818], atol=5e-6)
    np.testing.assert_allclose(m.B, [0.00138917, 0.00514556, 0.00119554], rtol=1e-5)


def test_paper_rst_to_printed_digits(paper_design):
    # Reference: the paper, §5 (R0, S0, T0 as printed).
    law = paper_design.laws['primary']
    np.testing.assert_allclose(np.round(law.R, 1)[:3], [155.9, -365.5, 295.3])
    assert round(law.R[3], 2) == -81.73
    np.testing.assert_allclose(np.round(law.S, 4), [1, 0.5774, 0.6543, 0.1319])
    np.testing.assert_allclose(np.round(law.T, 4)[:4], [2.022, 1.131, 0.5199, 0.1674],
                               atol=6e-4)
    assert round(law.T[4], 5) == 0.02267
    assert law.lead == 6


def test_one_delay_model_differs_as_design_notes_say():
    # Reference: design notes §1 — the one-delay model gives R0 = 164.59 − 384.24 q⁻¹ …
    m = discretize(ContinuousPlant.from_lists([9000], [1, 30, 700, 1000]), 0.01)
    g = design_gpc(m.A, m.B, GPCTuning(1, 6, 1, 0.04))
    np.testing.assert_allclose(g.R[:2], [164.59, -384.24], atol=0.01)
    np.testing.assert_allclose(g.S, [1, 0.6834, 0.1380], atol=1e-4)


def _independent_du(A, B, n1, n2, nu, lam, y_hist, du_hist, w_future):
    """Δu(t) from an explicit least-squares solve on predictions made by recursion.

    Model AΔ y(t) = B Δu(t−1).  The free response runs the recursion with future Δu = 0; the
    dynamic matrix comes from the response to unit pulses of Δu.  No code of the package.
    """
    AD = np.convolve(A, [1.0, -1.0])
    na, nb = len(AD) - 1, len(B)

    def predict(du_future):
        y = list(y_hist)       # oldest … y(t)
        du = list(du_hist) + list(du_future)   # oldest … Δu(t−1), Δu(t), …
        k0 = len(du_hist)      # index of Δu(t)
        out = []
        for j in range(1, n2 + 1):
            acc = 0.0
            for i in range(1, na + 1):
                acc -= AD[i] * y[len(y) - i]
            for i in range(nb):
                idx = k0 + j - 1 - i
                acc += B[i] * (du[idx] if 0 <= idx < len(du) else 0.0)
            y.append(acc / AD[0])
            out.append(acc / AD[0])
        return np.array(out)

    free = predict(np.zeros(n2))
    G = np.column_stack([predict(np.eye(n2)[i]) - free for i in range(nu)])
    rows = slice(n1 - 1, n2)
    Gm = G[rows]
    err = np.asarray(w_future)[rows] - free[rows]
    sol = np.linalg.lstsq(np.vstack([Gm, np.sqrt(lam) * np.eye(nu)]),
                          np.concatenate([err, np.zeros(nu)]), rcond=None)[0]
    return sol[0]


def _random_stable_plant(rng):
    na = rng.integers(1, 4)
    poles = rng.uniform(-0.95, 0.95, na)
    A = np.real(np.poly(poles))
    nb = rng.integers(1, 4)
    delay = rng.integers(0, 3)
    B = np.concatenate([np.zeros(delay), rng.normal(0, 1, nb)])
    return A, B


@pytest.mark.parametrize('seed', range(40))
def test_rst_equals_independent_least_squares(seed):
    rng = np.random.default_rng(seed)
    A, B = _random_stable_plant(rng)
    delay = int(np.flatnonzero(B)[0])
    n1 = int(rng.integers(1, delay + 2))
    n2 = int(rng.integers(max(n1, delay + 1), 12))
    nu = int(rng.integers(1, n2 + 1))
    lam = float(rng.choice([0.0, 0.01, 0.5, 3.0]))
    if lam == 0.0 and (nu > n2 - delay or nu > 2):
        lam = 0.1      # λ = 0 needs a well-conditioned GᵀG (the refusal is tested below)
    g = design_gpc(A, B, GPCTuning(n1, n2, nu, lam))
    hist = 30
    y_hist = rng.normal(0, 1, hist)
    du_hist = rng.normal(0, 1, hist)
    w_future = rng.normal(0, 1, n2)          # w(t+1) … w(t+N2)
    ref = _independent_du(A, B, n1, n2, nu, lam, y_hist, du_hist, w_future)
    # RST: S0 Δu(t) = T0 w(t+N2) − R0 y(t) with T0[k] on w(t+N2−k)
    acc = sum(g.T[k] * w_future[n2 - 1 - k] for k in range(len(g.T)) if n2 - 1 - k >= 0)
    acc -= sum(g.R[k] * y_hist[hist - 1 - k] for k in range(len(g.R)))
    acc -= sum(g.S[k] * du_hist[hist - k] for k in range(1, len(g.S)))
    np.testing.assert_allclose(acc / g.S[0], ref, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize('seed', range(10))
def test_diophantine_identities(seed):
    rng = np.random.default_rng(100 + seed)
    A, B = _random_stable_plant(rng)
    T = np.array([1.0, -rng.uniform(0, 0.9)])
    AD = pmul(A, DELTA)
    for j in range(1, 8):
        E, F = series_division(T, AD, j)
        np.testing.assert_allclose(padd(pmul(E, AD), pshift(F, j))[:len(T) + 20][:len(
            padd(pmul(E, AD), pshift(F, j)))], np.pad(T, (0, len(padd(pmul(E, AD),
                                                               pshift(F, j))) - len(T))),
            atol=1e-12)
        Gj, Gam = series_division(pmul(E, B), T, j)
        lhs = pmul(E, B)
        rhs = padd(pmul(Gj, T), pshift(Gam, j))
        n = max(len(lhs), len(rhs))
        np.testing.assert_allclose(np.pad(lhs, (0, n - len(lhs))),
                                   np.pad(rhs, (0, n - len(rhs))), atol=1e-12)


def test_t_filter_keeps_servo_response():
    # The T filter changes disturbance rejection, not the reference response (a GPC fact):
    # the closed-loop Gc = q⁻¹B T0/(AΔS0 + q⁻¹BR0) is the same with and without T.
    m = discretize(ContinuousPlant.from_lists([9000], [1, 30, 700, 1000]), 0.01)
    g1 = design_gpc(m.A, m.B, GPCTuning(1, 6, 2, 0.04))
    g2 = design_gpc(m.A, m.B, GPCTuning(1, 6, 2, 0.04, (1.0, -0.8)))
    z = np.exp(1j * np.linspace(0.01, 3.1, 50))

    def gc(g):
        from rgpc_ros.core.polynomials import evaluate
        pc = padd(pmul(m.A, DELTA, g.S), pshift(pmul(m.B, g.R), 1))
        return evaluate(pshift(pmul(m.B, g.T), 1), z) / evaluate(pc, z)
    np.testing.assert_allclose(gc(g1), gc(g2), rtol=1e-9)
    assert not np.allclose(g1.R, g2.R[:len(g1.R)])


@pytest.mark.parametrize('kw, match', [
    (dict(n1=0), 'need 1 ≤ n1 ≤ n2'),
    (dict(n1=7, n2=6), 'need 1 ≤ n1 ≤ n2'),
    (dict(nu=7), 'need 1 ≤ nu ≤ n2'),
    (dict(lam=-1.0), 'λ ≥ 0'),
    (dict(lam=float('nan')), 'λ ≥ 0'),
    (dict(t_filter=(1.0, -1.5)), 'must be stable'),
    (dict(n2=2.5), 'expected an integer'),
])
def test_bad_tuning_rejected(kw, match):
    base = dict(n1=1, n2=6, nu=1, lam=0.04)
    base.update(kw)
    with pytest.raises(ConfigError, match=match):
        GPCTuning(**base).validate()


def test_lambda_zero_with_blind_horizon_is_refused():
    # two-sample delay, N2 = 1: the horizon never sees the input
    with pytest.raises(ConfigError, match='singular'):
        design_gpc([1, -0.5], [0.0, 1.0], GPCTuning(1, 1, 1, 0.0))
