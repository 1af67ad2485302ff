"""The paper's plant and weights at Te = 1, 2, 5 and 10 ms (issue 13, goal 3: the numerics).

N2 is scaled to keep the paper's horizon N2·Te = 60 ms.  At every Te all four laws must be
served, each verified as served by the design (stable; hinf and robustified within 1 % of γ;
robustified_integral meeting |W1·Sd| < 1 and |W3·Sc| < 1), and the figures must agree with a
**second route computed here, independently of the design's numerics**:

* γ_opt of the H∞ problem and of the Eq. (22) stable-Q problem are recomputed by our own
  γ-bisection on the Glover–Doyle conditions (Zhou, Doyle & Glover, *Robust and Optimal
  Control*, §17: X∞, Y∞ ≥ 0 from the stable invariant subspaces of the two Hamiltonians, found
  with scipy's ordered Schur form, ρ(X∞Y∞) < γ², and the D11 condition) — not slycot sb10ad —
  on a differently built and scaled realization: the plant sampled by ``control.sample_system``
  (matrix exponential of the physical states, no polynomials), the Eq. (22) fictitious plant
  built as a cascade of first/second-order sections of Pc/Δ′, both mapped by the normalized
  Möbius map ŵ = (z − 1)/(z + 1) (frequency scaled by Te/2, weights likewise).
  The design's γ_opt and the achieved peak of the served hinf and robustified laws must be
  within 2 % of that γ_opt; the stable-Q law's γ within 2 % of its own second-route optimum.
* The achieved peaks of every served law are re-gridded from the served runtime form on
  ``control.sample_system(G)`` (law_checks.independent_check) and must match the
  verdicts within 0.2 %.
"""

import warnings

import numpy as np
import pytest
from scipy import linalg

import control as ct

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all
from rgpc_ros.paths import config_path

from law_checks import independent_check

TES = (0.001, 0.002, 0.005, 0.01)
HORIZON = 0.06                      # N2·Te of the paper: 6 × 10 ms
SECOND_ROUTE_RTOL = 0.02            # the 2 %

_CACHE = {}


def design_at(te):
    if te not in _CACHE:
        flat = load_yaml(config_path('paper.yaml'))
        flat.update({'plant.te': te, 'gpc.n2': int(round(HORIZON / te))})
        p = validate(flat)
        _CACHE[te] = (p, design_all(p))
    return _CACHE[te]


# -- second route: Glover–Doyle γ-bisection with scipy (no slycot) -----------------------------

def _ric(h, n):
    """Stabilizing solution of the Riccati equation of the Hamiltonian h, or None."""
    ev = np.linalg.eigvals(h)
    if np.min(np.abs(ev.real)) <= 1e-9 * max(1.0, np.max(np.abs(ev))):
        return None                                     # eigenvalue on the imaginary axis
    _, u, sdim = linalg.schur(h, output='real', sort='lhp')
    if sdim != n or np.linalg.cond(u[:n, :n]) > 1e12:
        return None
    x = np.linalg.solve(u[:n, :n].T, u[n:, :n].T).T
    return 0.5 * (x + x.T)


def _psd(x):
    return np.min(np.linalg.eigvalsh(x)) >= -1e-9 * max(1.0, np.max(np.abs(x)))


def gd_feasible(P, gamma):
    """Is there a stabilizing K with ‖Tzw‖∞ < γ (one measurement, one control)?"""
    a, b, c, d = P
    n, m1, p1 = a.shape[0], b.shape[1] - 1, c.shape[0] - 1
    b1, c1 = b[:, :m1], c[:p1]
    d11, d12, d21 = d[:p1, :m1], d[:p1, m1:], d[p1:, :m1]
    # D11 condition: the parts of D11 no controller can touch
    u_perp = linalg.svd(d12)[0][:, 1:]
    v_perp = linalg.svd(d21)[2][1:, :].T
    lim = max([0.0] + [np.linalg.norm(x, 2) for x in (u_perp.T @ d11, d11 @ v_perp) if x.size])
    if gamma <= lim:
        return False
    d1_ = np.hstack([d11, d12])
    r = d1_.T @ d1_ - np.diag(np.r_[np.full(m1, gamma ** 2), 0.0])
    h = (np.block([[a, np.zeros((n, n))], [-c1.T @ c1, -a.T]])
         - np.vstack([b, -c1.T @ d1_]) @ np.linalg.solve(r, np.hstack([d1_.T @ c1, b.T])))
    d_1 = np.vstack([d11, d21])
    rt = d_1 @ d_1.T - np.diag(np.r_[np.full(p1, gamma ** 2), 0.0])
    j = (np.block([[a.T, np.zeros((n, n))], [-b1 @ b1.T, -a]])
         - np.vstack([c.T, -b1 @ d_1.T]) @ np.linalg.solve(rt, np.hstack([d_1 @ b1.T, c])))
    x = _ric(h, n)
    y = None if x is None else _ric(j, n)
    if y is None or not (_psd(x) and _psd(y)):
        return False
    return np.max(np.abs(np.linalg.eigvals(x @ y))) < gamma ** 2


def gd_gamma_opt(P, rtol=1e-6):
    hi = 1.0
    while not gd_feasible(P, hi):
        hi *= 2.0
        assert hi < 1e6, 'second route: no feasible γ'
    lo = 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        hi, lo = (mid, lo) if gd_feasible(P, mid) else (hi, mid)
    return hi


def normalized_wplane(sysd):
    """ŵ = (z − 1)/(z + 1) = w·Te/2 image of a discrete state space (Gramian-preserving)."""
    a, b, c, d = (np.asarray(x, float) for x in (sysd.A, sysd.B, sysd.C, sysd.D))
    n = a.shape[0]
    inv = np.linalg.inv(a + np.eye(n))
    return ct.ss(inv @ (a - np.eye(n)), np.sqrt(2) * inv @ b, np.sqrt(2) * c @ inv,
                 d - c @ inv @ b)


def scaled_weight(w, te):
    """W(w) read at w = 2ŵ/Te, as a state space in ŵ."""
    s = ct.ss(ct.tf(w.num, w.den))
    k = te / 2
    return ct.ss(np.asarray(s.A) * k, np.asarray(s.B) * k, s.C, s.D)


def second_route_gamma(gz, weights, te):
    """γ_opt of the mixed-sensitivity problem of the discrete plant ``gz`` (W1, W3)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        p = ct.augw(normalized_wplane(gz), scaled_weight(weights.w1, te), None,
                    scaled_weight(weights.w3, te))
    return gd_gamma_opt(tuple(np.asarray(x, float) for x in (p.A, p.B, p.C, p.D)))


def sampled_plant(plant, te):
    return ct.ss(ct.sample_system(ct.ss(ct.tf(plant.num, plant.den)), te, 'zoh'))


def cascade_fir_over(poly_asc, rho, te):
    """Pc(q⁻¹)/(1 − ρq⁻¹) as a cascade of first- and second-order sections of Pc's roots."""
    lead = poly_asc[0]
    r = np.roots(np.asarray(poly_asc, float) / lead)      # ascending q⁻¹ ≡ descending z
    sys = ct.ss([[rho]], [[1.0]], [[rho]], [[1.0]], te)     # z / (z − ρ)
    done = np.zeros(len(r), bool)
    for i, ri in enumerate(r):
        if done[i]:
            continue
        done[i] = True
        if abs(ri.imag) < 1e-12:
            sec = ct.tf([1.0, -ri.real], [1.0, 0.0], te)
        else:
            j = np.flatnonzero(~done & (np.abs(r - ri.conjugate()) < 1e-9 * max(1, abs(ri))))[0]
            done[j] = True
            sec = ct.tf([1.0, -2 * ri.real, abs(ri) ** 2], [1.0, 0.0, 0.0], te)
        sys = sys * ct.ss(sec)
    return sys * lead


def fictitious_plant(design, rho):
    """Gf = G_zoh · Pc/Δ′ of Eq. (22) (youla.q_mixed_sensitivity), rebuilt here from the
    primary law and the independently sampled plant."""
    te = design.te
    gz = sampled_plant(design.plant, te)
    tfz = ct.tf(gz)
    den = np.asarray(tfz.den[0][0], float)
    num = np.asarray(tfz.num[0][0], float)
    a_asc = den / den[0]
    qb_asc = np.r_[np.zeros(len(den) - len(num)), num] / den[0]
    prim = design.laws['primary']
    pc = _add_asc(np.polymul(np.polymul(a_asc, [1.0, -1.0]), prim.S), np.polymul(qb_asc, prim.R))
    return gz * cascade_fir_over(pc, rho, te)


def _add_asc(p, q):
    n = max(len(p), len(q))
    return np.pad(p, (0, n - len(p))) + np.pad(q, (0, n - len(q)))


# -- the tests ------------------------------------------------------------------------------------

@pytest.mark.timeout(120)
@pytest.mark.parametrize('te', TES)
def test_all_four_laws_served_and_verified_as_served(te):
    p, d = design_at(te)
    assert not d.failures, d.failures
    assert set(d.laws) == {'primary', 'hinf', 'robustified', 'robustified_integral'}
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        for name, law in d.laws.items():
            v = law.info['verdict']
            assert v['stable'] and v['spec_met'], (name, v)
            rad, peak, w1sd, w3sc = independent_check(d, name, p['plant.num'],
                                                      p['plant.den'], te)
            assert rad < 1.0, (name, rad)
            if name in ('hinf', 'robustified'):
                assert v['gamma_met'] and peak <= 1.01 * law.info['gamma'], (name, peak)
            if name == 'robustified_integral':
                assert v['bounds_met'] and w1sd < 1 and w3sc < 1, (w1sd, w3sc)
            if name != 'primary':
                assert v['mixed_peak'] == pytest.approx(peak, rel=2e-3), name
                assert v['w1sd_peak'] == pytest.approx(w1sd, rel=2e-3), name
                assert v['w3sc_peak'] == pytest.approx(w3sc, rel=2e-3), name


@pytest.mark.timeout(120)
@pytest.mark.parametrize('te', TES)
def test_gamma_and_peaks_match_an_independent_second_route(te):
    p, d = design_at(te)
    gamma2 = second_route_gamma(sampled_plant(d.plant, te), d.weights, te)
    h = d.laws['hinf'].info
    assert h['gamma_opt'] == pytest.approx(gamma2, rel=SECOND_ROUTE_RTOL)
    for name in ('hinf', 'robustified'):
        peak = d.laws[name].info['verdict']['mixed_peak']
        assert peak == pytest.approx(gamma2, rel=SECOND_ROUTE_RTOL), (name, peak, gamma2)
    # Eq. (22) over stable Q: its γ (reported at γ_opt·(1 + youla.gamma_margin))
    rep = d.q_report
    gf = fictitious_plant(d, rep['rho'])
    gamma2_q = second_route_gamma(gf, d.weights, te)
    gamma_q_opt = rep['gamma'] / (1 + p['youla.gamma_margin'])
    assert gamma_q_opt == pytest.approx(gamma2_q, rel=SECOND_ROUTE_RTOL), (gamma_q_opt, gamma2_q)


def test_paper_gamma_at_ten_ms_unchanged():
    # Reference: design notes §2 — the w-plane problem gives γ = 0.7133 without W2.
    _, d = design_at(0.01)
    assert d.laws['hinf'].info['gamma_opt'] == pytest.approx(0.7133, abs=5e-4)
