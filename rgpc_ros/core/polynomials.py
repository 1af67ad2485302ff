"""Polynomials in the backward shift operator q⁻¹.

Convention used throughout ``rgpc_ros.core``: a polynomial is a 1-D float ``numpy`` array of
coefficients in **ascending powers of q⁻¹**, ``p = [p0, p1, …]`` meaning
p(q⁻¹) = p0 + p1 q⁻¹ + p2 q⁻² + …  (the opposite order of ``numpy.polyval``, python-control
and scipy.signal, which use descending powers of s or z).  Multiplying by q⁻ᵏ prepends k
zeros.  On the unit circle q⁻¹ = z⁻¹ = e^(−jωTe).
"""

import numpy as np

from .errors import ConfigError

__all__ = ['as_poly', 'padd', 'psub', 'pmul', 'pshift', 'evaluate', 'freqresp',
           'roots', 'series_division', 'strip', 'deflate_roots',
           'common_roots', 'DELTA']

#: Δ(q⁻¹) = 1 − q⁻¹, the integrator of the CARIMA model.
DELTA = np.array([1.0, -1.0])


def as_poly(p, name='polynomial'):
    """Return ``p`` as a finite 1-D float array (ascending powers of q⁻¹); raise ConfigError."""
    try:
        arr = np.atleast_1d(np.asarray(p, dtype=float))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{name}: expected a list of numbers, got {p!r}') from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(f'{name}: expected a non-empty 1-D list of numbers, got {p!r}')
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f'{name}: coefficients must be finite, got {arr.tolist()}')
    return arr


def strip(p, tol=0.0):
    """Drop trailing coefficients whose magnitude is ≤ tol·max|p| (keeps at least one)."""
    p = np.asarray(p, dtype=float)
    scale = np.max(np.abs(p)) if p.size else 0.0
    n = p.size
    while n > 1 and abs(p[n - 1]) <= tol * scale:
        n -= 1
    return p[:n].copy()


def padd(a, b):
    """a + b."""
    n = max(len(a), len(b))
    out = np.zeros(n)
    out[:len(a)] += a
    out[:len(b)] += b
    return out


def psub(a, b):
    """a − b."""
    return padd(a, -np.asarray(b, dtype=float))


def pmul(*ps):
    """Product of polynomials."""
    out = np.array([1.0])
    for p in ps:
        out = np.convolve(out, p)
    return out


def pshift(p, k):
    """q⁻ᵏ · p for k ≥ 0."""
    return np.concatenate([np.zeros(int(k)), np.asarray(p, dtype=float)])


def evaluate(p, z):
    """p(q⁻¹) at q = z (array-like, complex): Σ pᵢ z⁻ⁱ."""
    z = np.asarray(z, dtype=complex)
    return np.polyval(np.asarray(p)[::-1], 1.0 / z)


def freqresp(p, w, te):
    """p(e^(−jωTe)) for angular frequencies w in rad/s and sample time te in s."""
    return evaluate(p, np.exp(1j * np.asarray(w, dtype=float) * te))


def roots(p):
    """Roots in z of p(z⁻¹) = 0 (trailing zeros of p are poles at z = 0 and are skipped)."""
    p = strip(p)
    if p.size <= 1:
        return np.array([], dtype=complex)
    # p0 + p1 z⁻¹ + … + pn z⁻ⁿ = z⁻ⁿ (p0 zⁿ + … + pn): np.roots takes descending z powers.
    return np.roots(p)


def series_division(num, den, n):
    """First n coefficients of num/den as a power series in q⁻¹, and the remainder.

    Returns ``(g, rem)`` with num = g·den + q⁻ⁿ·rem, deg g < n.  ``den[0]`` must be non-zero.
    """
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    work = np.zeros(max(len(num), n + len(den)))
    work[:len(num)] = num
    g = np.zeros(n)
    for i in range(n):
        g[i] = work[i] / den[0]
        work[i:i + len(den)] -= g[i] * den
    return g, work[n:].copy()


def deflate_roots(p, rts):
    """Divide p by Π(1 − rᵢ q⁻¹), assuming each rᵢ is a root of p; return the quotient."""
    out = np.asarray(p, dtype=float)
    for f in _real_factors(rts):
        out = _divide_exact(out, f)
    return out


def _real_factors(rts):
    """Group roots into real first- and second-order factors in q⁻¹."""
    rts = list(np.asarray(rts, dtype=complex))
    factors = []
    used = [False] * len(rts)
    for i, r in enumerate(rts):
        if used[i]:
            continue
        used[i] = True
        if abs(r.imag) <= 1e-12 * max(1.0, abs(r)):
            factors.append(np.array([1.0, -r.real]))
            continue
        # find its conjugate
        j = min((k for k in range(len(rts)) if not used[k]),
                key=lambda k: abs(rts[k] - np.conj(r)), default=None)
        if j is not None:
            used[j] = True
        factors.append(np.array([1.0, -2 * r.real, abs(r) ** 2]))
    return factors


def _divide_exact(p, f):
    """Quotient of p by the monic factor f (ascending q⁻¹); the remainder, zero up to
    rounding when f divides p, is dropped."""
    n = len(p) - len(f) + 1
    if n <= 0:
        return p
    return series_division(p, f, n)[0]


def common_roots(polys, tol=1e-6):
    """Roots (in z) shared by every polynomial in ``polys`` within a relative tolerance.

    A root r of the first polynomial counts as common when every other polynomial has a root
    within ``tol·max(1, |r|)`` of it; multiplicities are respected.  Returns a complex array.
    """
    sets = [list(roots(p)) for p in polys]
    if not sets or any(len(s) == 0 for s in sets):
        return np.array([], dtype=complex)
    common = []
    for r in sets[0]:
        picks = []
        for other in sets[1:]:
            if not other:
                break
            k = int(np.argmin([abs(o - r) for o in other]))
            if abs(other[k] - r) <= tol * max(1.0, abs(r)):
                picks.append(k)
            else:
                break
        else:
            for other, k in zip(sets[1:], picks):
                other.pop(k)
            common.append(r)
    return np.array(common, dtype=complex)
