"""State-space helpers: the bilinear (Tustin) map both ways and fast-mode residualization.

The bilinear map used here has no pre-warping: z = (1 + w·Te/2)/(1 − w·Te/2), so the unit
circle z = e^(jωTe) maps onto the imaginary w-axis at the warped frequency
ν = (2/Te)·tan(ωTe/2).  H∞ norms are invariant under the map.
"""

import numpy as np
from scipy import linalg, signal

from .errors import DesignError
from .polynomials import strip

__all__ = ['to_wplane', 'from_wplane', 'warp', 'residualize_fast', 'ss_freqresp',
           'balanced_realization', 'ss_to_qpoly']


def warp(w, te):
    """Warped frequency ν = (2/Te)·tan(ωTe/2) in rad/s of a discrete frequency ω."""
    return 2.0 / te * np.tan(np.asarray(w, dtype=float) * te / 2.0)


def to_wplane(a, b, c, d, te):
    """Continuous (w-plane) realization of a discrete system under the bilinear map.

    Inverse of ``scipy.signal.cont2discrete(..., method='bilinear')``.  Needs no discrete pole
    at z = −1.
    """
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a, b, c, d))
    n = a.shape[0]
    api = a + np.eye(n)
    if n and np.linalg.cond(api) > 1e13:
        raise DesignError('bilinear map: the discrete system has a pole at z = −1 '
                          '(the Nyquist frequency), which has no w-plane image')
    inv = np.linalg.inv(api) if n else api
    aw = 2.0 / te * (a - np.eye(n)) @ inv
    bw = 2.0 / te * inv @ b
    cw = 2.0 * c @ inv
    dw = d - c @ inv @ b
    return aw, bw, cw, dw


def balanced_realization(a, b, c, d, dico='C'):
    """The same transfer function in balanced coordinates (no truncation): the realization an
    H∞ solver should be given.

    A companion form (``tf2ss`` of a polynomial ratio) mapped to the w-plane at short sample
    times spans many decades in its entries — at Te = 1 ms the Riccati equations of the
    mixed-sensitivity problem then have reciprocal condition numbers of 1e-17 and slycot
    sb10ad reports no stabilizing controller at any γ, or a wrong γ_opt.  Square-root
    balancing (slycot ab09md, scaling first) of the stable part, with any unstable part kept
    in Schur coordinates, makes it solvable again (see doc/performance.md, "Short sample times").
    ``dico`` is 'C' (stable = Re λ < 0) or 'D' (|λ| < 1).  States that are numerically
    uncontrollable or unobservable (Hankel singular value below n·eps·‖G‖_H) are dropped;
    the transfer function is kept.  On a slycot failure the realization is returned as given.
    """
    import warnings
    import slycot
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a, b, c, d))
    n = a.shape[0]
    if n == 0:
        return a, b, c, d
    alpha = 0.0 if dico == 'C' else 1.0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')     # "order lowered to the minimal one": expected
            nr, ar, br, cr, _, _ = slycot.ab09md(dico, 'B', 'S', n, b.shape[1], c.shape[0],
                                                 a.copy(), b.copy(), c.copy(), alpha=alpha,
                                                 nr=n, tol=0.0)
    except Exception:                           # slycot refuses (e.g. pole on the boundary)
        return a, b, c, d
    return (np.array(ar[:nr, :nr], float), np.array(br[:nr, :], float),
            np.array(cr[:, :nr], float), d.copy())


def from_wplane(a, b, c, d, te):
    """Discrete realization of a w-plane system (Tustin, no pre-warping).

    Raises DesignError when the system has a pole at w = 2/Te, whose image is z = ∞.
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = a.shape[0]
    if n and np.any(np.abs(np.linalg.eigvals(a) - 2.0 / te) < 1e-9 * 2.0 / te):
        raise DesignError('bilinear map: the w-plane system has a pole at w = 2/Te, whose '
                          'image is z = ∞; the design is numerically degenerate')
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), te, method='bilinear')
    return ad, bd, cd, dd


def residualize_fast(a, b, c, d, threshold):
    """Remove the modes with |λ| > threshold by singular perturbation (keep their DC gain).

    The state matrix is brought to ordered real Schur form (slow modes first), the fast block
    is decoupled with a Sylvester solve, and its static gain −C₂A₂₂⁻¹B₂ is folded into D.
    The realization is balanced first (diagonal similarity, LAPACK gebal): an H∞ central
    controller near γ_opt can carry entries of 1e12 and a Schur form of the raw matrix loses
    its static gain.  Returns ``(a, b, c, d, removed_eigenvalues)``.
    """
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a, b, c, d))
    eig = np.linalg.eigvals(a)
    fast = np.abs(eig) > threshold
    if not np.any(fast):
        return a, b, c, d, np.array([], dtype=complex)
    _, (sc, _) = linalg.matrix_balance(a, permute=False, separate=True)
    a, b, c = a / sc[:, None] * sc[None, :], b / sc[:, None], c * sc[None, :]
    t, u, sdim = linalg.schur(a, output='real',
                              sort=lambda re, im: abs(complex(re, im)) <= threshold)
    k = sdim
    bt, ct = u.T @ b, c @ u
    t11, t12, t22 = t[:k, :k], t[:k, k:], t[k:, k:]
    # Block-diagonalize: x = [[I, X], [0, I]] ξ with T11 X − X T22 = −T12.
    x = linalg.solve_sylvester(t11, -t22, -t12)
    b1 = bt[:k] - x @ bt[k:]
    b2 = bt[k:]
    c1 = ct[:, :k]
    c2 = ct[:, :k] @ x + ct[:, k:]
    d_new = d - c2 @ np.linalg.solve(t22, b2)
    return t11, b1, c1, d_new, eig[fast]


def ss_freqresp(a, b, c, d, s):
    """Frequency response C (sI − A)⁻¹ B + D at complex points s (SISO; returns 1-D array)."""
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a, b, c, d))
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    n = a.shape[0]
    if n == 0:
        return np.full(s.shape, d[0, 0], dtype=complex)
    lam, v = np.linalg.eig(a)
    if np.linalg.cond(v) < 1e8:
        # diagonal form: C V (sI − Λ)⁻¹ V⁻¹ B + D for every s at once
        cv = c[0] @ v
        vb = np.linalg.solve(v, b[:, 0])
        return (cv * vb) @ (1.0 / (s[None, :] - lam[:, None])) + d[0, 0]
    # otherwise Hessenberg form: a cheap, well conditioned solve per frequency
    h, q = linalg.hessenberg(a, calc_q=True)
    bh, ch = q.T @ b[:, 0], c[0] @ q
    out = np.empty(s.shape, dtype=complex)
    eye = np.eye(n)
    for i, si in enumerate(s):
        out[i] = ch @ np.linalg.solve(si * eye - h, bh) + d[0, 0]
    return out


def ss_to_qpoly(a, b, c, d):
    """Discrete SISO (a, b, c, d) → (num, den) ascending in q⁻¹ with den[0] = 1.

    The realization is balanced first: ``ss2tf`` of an H∞ controller as the solver returns it
    (entries up to 1e8 at Te = 1 ms) gives coefficients whose response is off by O(1).
    """
    a, b, c, d = balanced_realization(a, b, c, d, dico='D')
    if a.shape[0] == 0:                       # a static gain (every state was non-minimal)
        return strip(np.atleast_1d(np.asarray(d, float).ravel())), np.array([1.0])
    num, den = signal.ss2tf(a, b, c, d)
    num = np.atleast_2d(num)[0]
    k = len(den) - len(num)
    num = np.concatenate([np.zeros(max(k, 0)), num])
    return strip(num / den[0]), strip(np.asarray(den) / den[0])
