"""Generalized predictive control (Clarke et al.) and its RST form, paper §§2–3.

Model: A(q⁻¹) y(t) = B(q⁻¹) u(t−1) + T(q⁻¹) ζ(t)/Δ, Δ = 1 − q⁻¹, polynomials in ascending
powers of q⁻¹ (``T`` is the C/T filter, default 1).  Cost (paper Eq. 3)::

    J = Σ_{j=N1..N2} [ŷ(t+j) − w(t+j)]² + λ Σ_{i=1..Nu} [Δu(t+i−1)]²

The receding-horizon law is returned in the paper's RST form, Eq. (10)–(11)::

    S0(q⁻¹) Δu(t) = T0(q⁻¹) w(t + N2) − R0(q⁻¹) y(t)

i.e. T0 acts on the reference preview: its coefficient k is the gain on w(t + N2 − k).
"""

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .polynomials import DELTA, as_poly, pmul, padd, pshift, series_division, strip

__all__ = ['GPCTuning', 'GPCDesign', 'design_gpc', 'step_response_matrix']


@dataclass(frozen=True)
class GPCTuning:
    """GPC horizons and weight: 1 ≤ N1 ≤ N2, 1 ≤ Nu ≤ N2, λ ≥ 0."""

    n1: int = 1
    n2: int = 6
    nu: int = 1
    lam: float = 0.04
    t_filter: tuple = (1.0,)

    def validate(self):
        for field in ('n1', 'n2', 'nu'):
            v = getattr(self, field)
            if isinstance(v, bool) or int(v) != v:
                raise ConfigError(f'gpc.{field}: expected an integer, got {v!r}')
        if not 1 <= self.n1 <= self.n2:
            raise ConfigError(f'gpc.n1 = {self.n1}, gpc.n2 = {self.n2}: need 1 ≤ n1 ≤ n2')
        if not 1 <= self.nu <= self.n2:
            raise ConfigError(f'gpc.nu = {self.nu}: need 1 ≤ nu ≤ n2 = {self.n2}')
        if not (np.isfinite(self.lam) and self.lam >= 0):
            raise ConfigError(f'gpc.lambda = {self.lam!r}: need a finite λ ≥ 0')
        t = as_poly(self.t_filter, 'gpc.t_filter')
        if abs(t[0]) < 1e-12:
            raise ConfigError('gpc.t_filter: the leading coefficient must be non-zero')
        if t.size > 1 and np.any(np.abs(np.roots(t)) >= 1.0):
            raise ConfigError(f'gpc.t_filter = {t.tolist()}: the filter must be stable '
                              '(all roots of T(z⁻¹) inside the unit circle)')
        return self


@dataclass(frozen=True)
class GPCDesign:
    """The primary GPC law and the quantities it was built from."""

    R: np.ndarray      #: R0, ascending q⁻¹
    S: np.ndarray      #: S0, ascending q⁻¹ (S0 Δu = T0 w(t+N2) − R0 y)
    T: np.ndarray      #: T0, acts on w(t + N2 − k)
    lead: int          #: N2: T0 is applied to the reference N2 samples ahead
    gains: np.ndarray  #: k_j = first row of (GᵀG + λI)⁻¹Gᵀ, j = N1..N2
    G: np.ndarray      #: dynamic matrix (N2−N1+1) × Nu of step-response coefficients


def step_response_matrix(A, B, n1, n2, nu):
    """Dynamic matrix of the CARIMA model: ŷ(t+j) forced part = Σ_i G[j−N1, i] Δu(t+i)."""
    g, _ = series_division(pshift(B, 1), pmul(A, DELTA), n2 + 1)   # step response of q⁻¹B/A
    G = np.zeros((n2 - n1 + 1, nu))
    for r, j in enumerate(range(n1, n2 + 1)):
        for i in range(nu):
            if j - i >= 1:
                G[r, i] = g[j - i]
    return G


def design_gpc(A, B, tuning):
    """Design the GPC law for q⁻¹B/A with the given tuning; return :class:`GPCDesign`.

    The predictor follows from the two Diophantine equations (paper Eq. 5, with the T filter)::

        T = E_j A Δ + q⁻ʲ F_j,      E_j B = G_j T + q⁻ʲ Γ_j,     j = N1 … N2

    so ŷ(t+j) = G_j Δu(t+j−1) + Γ_j Δu_f(t−1) + F_j y_f(t), y_f = y/T, Δu_f = Δu/T.  With the
    gains k = first row of (GᵀG + λI)⁻¹Gᵀ the law is S0 Δu = T0 w(t+N2) − R0 y with
    S0 = T + q⁻¹ Σ k_j Γ_j, R0 = Σ k_j F_j and T0 = T · Σ k_j q^(j−N2).
    """
    tuning.validate()
    A = as_poly(A, 'model A')
    B = as_poly(B, 'model B')
    Tf = as_poly(tuning.t_filter, 'gpc.t_filter')
    n1, n2, nu, lam = int(tuning.n1), int(tuning.n2), int(tuning.nu), float(tuning.lam)
    AD = pmul(A, DELTA)

    G = step_response_matrix(A, B, n1, n2, nu)
    H = G.T @ G + lam * np.eye(nu)
    if np.linalg.cond(H) > 1e12:
        raise ConfigError('gpc: GᵀG + λI is singular — with λ = 0 the horizons must see the '
                          f'input (the model delay is {1 + _lead_zeros(B)} samples; raise n2 '
                          'or n1 past the delay, or use λ > 0)')
    k = np.linalg.solve(H, G.T)[0]

    R = np.zeros(1)
    gam_sum = np.zeros(1)
    T0 = np.zeros(n2 + 1)
    for r, j in enumerate(range(n1, n2 + 1)):
        E, F = series_division(Tf, AD, j)            # T = E AΔ + q⁻ʲ F
        _, Gam = series_division(pmul(E, B), Tf, j)  # E B = G_j T + q⁻ʲ Γ_j
        R = padd(R, k[r] * F)
        gam_sum = padd(gam_sum, k[r] * Gam)
        T0[n2 - j] += k[r]
    S = padd(Tf, pshift(gam_sum, 1))
    T = pmul(Tf, T0)
    return GPCDesign(R=strip(R, 1e-15), S=strip(S, 1e-15), T=strip(T, 1e-15), lead=n2,
                     gains=k, G=G)


def _lead_zeros(B):
    nz = np.flatnonzero(B)
    return int(nz[0]) if nz.size else len(B)
