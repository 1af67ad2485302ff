"""Youla robustification of the primary RST law (paper §4, Eq. 12 and 22).

For the plant q⁻¹B/A and a stabilizing primary law (R0, S0, T0), every stabilizing law that
keeps the reference-to-output response is::

    R1 = R0 + Δ Q A,      S1 = S0 − q⁻¹ Q B,      T1 = T0              (Eq. 12)

with Q stable (or, for the inversion route, Q = Q′/Δ with Q′ stable).  The characteristic
polynomial AΔS1 + q⁻¹BR1 = AΔS0 + q⁻¹BR0 for every Q.  All polynomials ascend in q⁻¹.

Two ways to choose Q, served as two laws:

* :func:`q_from_controller` — "robustified": the Q for which R1/(ΔS1) equals a given
  controller K (the paper's result; Q has a pole at z = 1, so feedback loses integral action).
* :func:`q_mixed_sensitivity` — "robustified_integral": Eq. (22) solved over stable Q, which
  keeps the integral action of the primary law.

Q is kept as a discrete state-space filter in (discrete) balanced coordinates (well
conditioned even at order 30+, unlike expanded polynomials) and run that way.
"""

from dataclasses import dataclass, field

import numpy as np

from .errors import DesignError
from .polynomials import DELTA, pmul, pshift, psub, padd
from .config import SOLVER_TIME_BUDGET
from .statespace import balanced_realization, ss_freqresp, ss_to_qpoly

__all__ = ['QParameter', 'q_from_controller', 'q_mixed_sensitivity', 'youla_polynomials']


@dataclass
class QParameter:
    """Youla parameter run as v(t) = Qf(q⁻¹)·x(t), Qf a discrete state-space filter.

    ``drive`` says what Qf is driven by: ``'delta_eps'`` (Q = Qf, stable, driven by Δε) or
    ``'eps'`` (Q = Qf/Δ, driven by ε = A y − q⁻¹B u).  ``ss`` = (a, b, c, d) of Qf with
    sample time ``te``.
    """

    ss: tuple
    drive: str
    te: float
    order_full: int = 0
    reduction: dict = field(default_factory=dict)

    @property
    def poles(self):
        return np.linalg.eigvals(self.ss[0]) if self.ss[0].size else np.array([], complex)

    @property
    def zeros(self):
        import control as ct
        if not self.ss[0].size:
            return np.array([], complex)
        z = np.asarray(ct.ss(*self.ss, self.te).zeros(), dtype=complex)
        return z[np.isfinite(z)]

    @property
    def order(self):
        return self.ss[0].shape[0] + (1 if self.drive == 'eps' else 0)

    def filter_polys(self):
        """Qf as (num, den) ascending in q⁻¹ (for inspection: expanded polynomials of high
        order lose digits; the law runs the state-space form)."""
        return ss_to_qpoly(*self.ss)

    def polys(self):
        """Q itself as (num, den): for drive 'eps' the den carries the factor Δ."""
        num, den = self.filter_polys()
        if self.drive == 'eps':
            den = pmul(den, DELTA)
        return num, den

    def freqresp_filter(self, z):
        return ss_freqresp(*self.ss, np.asarray(z, dtype=complex))

    def freqresp(self, z):
        """Q(z)."""
        h = self.freqresp_filter(z)
        if self.drive == 'eps':
            h = h / (1 - 1.0 / np.asarray(z, dtype=complex))
        return h

    def pole_radius(self):
        p = self.poles
        return float(np.max(np.abs(p))) if p.size else 0.0


def _qpoly_ss(num, den, te):
    """Discrete num/den (ascending q⁻¹) → python-control state space (minimal)."""
    import control as ct
    n = max(len(num), len(den))   # equal lengths: ascending q⁻¹ ≡ descending z
    return ct.ss(ct.tf(np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den))), te))


def _stable_ss(num, den, te, what):
    """Discrete num/den (ascending q⁻¹) → minimal state space; DesignError if unstable."""
    sysd = _qpoly_ss(num, den, te)
    a, b, c, d = (np.asarray(x, float) for x in (sysd.A, sysd.B, sysd.C, sysd.D))
    rad = np.max(np.abs(np.linalg.eigvals(a))) if a.size else 0.0
    if rad >= 1.0:
        raise DesignError(f'{what} is unstable (pole radius {rad:.6f} ≥ 1)')
    return a, b, c, d


def _balance(ss, te, order=0):
    """Balanced realization of a stable discrete filter, truncated to ``order`` (0 = all).

    Discrete-time square-root balanced truncation (slycot ab09ad, dico 'D') on the filter
    itself.  (Balancing its w-plane image instead gave ill-conditioned Gramians — time scales
    from 1 s to the Nyquist frequency — and, for some ρ, an unstable truncation.)  An order
    above the minimal one is lowered to the minimal one.
    """
    import slycot
    a, b, c, d = ss
    if not a.size:
        return ss
    full = a.shape[0]
    target = full if not order or order >= full else order
    import warnings
    with warnings.catch_warnings():
        # slycot lowers an order above the minimal one by itself (and says so): expected
        warnings.filterwarnings('ignore', message='(?s).*greater.*minimal realization')
        nr, ar, br, cr, _ = slycot.ab09ad('D', 'B', 'N', full, b.shape[1], c.shape[0],
                                          a.copy(), b.copy(), c.copy(), nr=target, tol=0.0)
    return (np.array(ar[:nr, :nr], float), np.array(br[:nr, :], float),
            np.array(cr[:, :nr], float), np.array(d, float))


def q_from_controller(R0, S0, A, B, Kn, Kd, te):
    """Q such that (R0 + ΔQA)/(Δ(S0 − q⁻¹QB)) = Kn/Kd, plant q⁻¹B/A.

    Q = (KΔS0 − R0)/(Δ(A + q⁻¹BK)) = Qn/(Δ·Pk), Qn = KnΔS0 − R0Kd, Pk = AKd + q⁻¹BKn.
    Pk is the characteristic polynomial of the loop under K, so Qf = Qn/Pk is stable iff K
    stabilizes the plant; the law runs Qf on ε (drive 'eps').
    """
    Qn = psub(pmul(Kn, DELTA, S0), pmul(R0, Kd))
    Pk = padd(pmul(A, Kd), pshift(pmul(B, Kn), 1))
    ss = _stable_ss(Qn, Pk, te, 'robustified: Q′ = QΔ (the H∞ controller does not '
                    'stabilize the plant)')
    ss = _balance(ss, te)
    return QParameter(ss=ss, drive='eps', te=te, order_full=ss[0].shape[0] + 1)


def youla_polynomials(R0, S0, T0, A, B, q):
    """Expanded (R1, S1, T1) with Q = Qn/Qd multiplied through by Qd (paper convention)."""
    Qn, Qd = q.polys()
    R1 = padd(pmul(R0, Qd), pmul(DELTA, Qn, A))
    S1 = psub(pmul(S0, Qd), pshift(pmul(Qn, B), 1))
    T1 = pmul(T0, Qd)
    return R1, S1, T1


def q_mixed_sensitivity(R0, S0, A, B, weights, te, rho=0.999, order=12,
                        time_budget=SOLVER_TIME_BUDGET,
                        margin=0.01, axis_shift=0.0):
    """Solve Eq. (22) over stable Q; return (QParameter, report dict).

    Parameters
    ----------
    R0, S0 : array_like
        The primary law's polynomials, ascending in q⁻¹ (S0 without Δ).
    A, B : array_like
        The sampled model q⁻¹B/A, ascending in q⁻¹.
    weights : Weights
        W1, W3 (continuous, read on the Tustin-warped axis).
    te : float
        Sample time [s].
    rho : float
        Δ′ = 1 − ρq⁻¹ stands for Δ inside the problem (the design's integral time:
        ρ = exp(−Te/τ)).
    order : int
        Order Q is reduced to (balanced truncation in discrete time; 0 = keep it whole).
    time_budget : float
        Seconds each bisection may take.
    margin : float
        Relative γ margin the controller is taken at (conditioning).
    axis_shift : float
        Plant poles on the imaginary axis move to Re = −axis_shift inside the problem only.

    Returns
    -------
    (QParameter, dict)
        Q (stable, driven by the model residual) and a report: ``gamma``, ``rho``,
        ``order``, ``order_full``, ``q_full`` and the reduction's figures.

    Raises
    ------
    DesignError
        An assumption fails, no γ is feasible or the time budget runs out (one line each).

    With Pc = AΔS0 + q⁻¹BR0 and M = q⁻¹ABΔ/Pc, Eq. (17)/(19) give Sd1 = Sd0 − MQ and
    Sc1 = Sc0 + MQ, so Eq. (22) is min over stable Q of ‖[W1(Sd0 − MQ); W3(Sc0 + MQ)]‖∞
    (Eq. 22 as printed: a W2 given for the H∞ law is not part of it).  Inside the design
    only, Δ in M is replaced by
    Δ′ = 1 − ρq⁻¹: Δ's zero at z = 1 lies on the unit circle, which the Riccati solution
    rejects.  The law keeps the exact Δ, and any stable Q keeps the loop stable.

    Solved as it stands, this model-matching problem has P21 = 1, P22 = 0 and sb10ad fails on
    it erratically (info 12 at feasible γ).  It is solved instead as the *equivalent* standard
    mixed-sensitivity problem of a fictitious plant whose Youla parametrization is exactly
    {Sd0 − M′Q}: with the coprime factors over RH∞ ::

        Nf = q⁻¹B,  Df = AΔ′/Pc,  Xf = R0/Pc,  Yf = ΔS0/Δ′,   Df·Yf + Nf·Xf = 1

    the plant Gf = Nf/Df = q⁻¹B·Pc/(AΔ′) has, for Kf = (Xf + DfQ)/(Yf − NfQ),
    Sd = DfYf − DfNfQ = Sd0 − M′Q.  Kf comes
    from the sampled w-plane design, and Q = (KfYf − Xf)/(Df + NfKf) =
    (Kn·ΔS0·Pc − R0·Kd·Δ′) / (Δ′·(AΔ′Kd + q⁻¹B·Pc·Kn)) is stable because Kf stabilizes Gf.
    Q is reduced by balanced truncation to ``order`` states (0 = keep all).  Poles of the
    fictitious plant on the unit circle (an integrating plant's A) are shifted inside the
    w-plane problem by ``axis_shift`` (see :func:`rgpc_ros.core.hinf.shift_axis_poles`).
    """
    from .hinf import Weights, sampled_mixsyn
    dl = np.array([1.0, -rho])
    Pc = padd(pmul(A, DELTA, S0), pshift(pmul(B, R0), 1))
    wts = Weights(w1=weights.w1, w3=weights.w3)   # Eq. (22) as printed: W1 and W3
    kd, res, removed = sampled_mixsyn(pshift(pmul(B, Pc), 1), pmul(A, dl), te, wts,
                                      time_budget,
                                      context='robustified_integral (Eq. 22, w-plane)',
                                      margin=margin, axis_shift=axis_shift)
    ss = _q_from_fictitious(balanced_realization(*kd, dico='D'), R0, S0, A, B, Pc, dl, te)
    full = ss[0].shape[0]
    report = {'gamma': float(res.gamma), 'order_full': int(full), 'rho': rho,
              'w2_ignored': weights.w2 is not None,
              'removed_modes': [[float(x.real), float(x.imag)] for x in removed],
              'solver_calls': res.calls, 'solver_seconds': res.seconds}
    report['q_full'] = QParameter(ss=_balance(ss, te), drive='delta_eps', te=te,
                                  order_full=full)
    ss = _balance(ss, te, order)
    if np.max(np.abs(np.linalg.eigvals(ss[0]))) >= 1.0:
        raise DesignError('robustified_integral: Q reduced to order '
                          f'{ss[0].shape[0]} is unstable; raise youla.q_order')
    q = QParameter(ss=ss, drive='delta_eps', te=te, order_full=full)
    report['order'] = int(ss[0].shape[0])
    q.reduction = report
    return q, report


def _q_from_fictitious(kd, R0, S0, A, B, Pc, dl, te):
    """Q = (Kf·Yf − Xf)·(Df + Nf·Kf)⁻¹ in state space (see :func:`q_mixed_sensitivity`)."""
    import control as ct
    kf = ct.ss(*kd, te)
    yf = _qpoly_ss(pmul(DELTA, S0), dl, te)
    xf = _qpoly_ss(R0, Pc, te)
    df = _qpoly_ss(pmul(A, dl), Pc, te)
    nf = _qpoly_ss(pshift(B, 1), [1.0], te)
    num = kf * yf - xf
    den = df + nf * kf
    a, b, c, d = (np.asarray(x, float) for x in (den.A, den.B, den.C, den.D))
    dinv = 1.0 / d[0, 0]
    inv = ct.ss(a - b @ c * dinv, b * dinv, -c * dinv, [[dinv]], te)
    q = ct.minreal(num * inv, tol=1e-9, verbose=False)
    qa, qb, qc, qd = (np.asarray(x, float) for x in (q.A, q.B, q.C, q.D))
    rad = np.max(np.abs(np.linalg.eigvals(qa))) if qa.size else 0.0
    if rad >= 1.0:
        raise DesignError('robustified_integral: the realization of Q has a mode with radius '
                          f'{rad:.6f} ≥ 1 (the fictitious-plant controller is unstable); '
                          'try another youla.integral_time')
    return qa, qb, qc, qd
