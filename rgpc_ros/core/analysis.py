"""Frequency-domain analysis of a law closed around the sampled plant.

Frequencies are angular, in rad/s, on (0, π/Te); the discrete responses are evaluated on the
unit circle z = e^(jωTe).  Continuous weights are read on the Tustin-warped axis
ν = (2/Te)·tan(ωTe/2), the map the sampled H∞ design uses, so ``|W1·Sd| < 1`` here is the
design's own criterion.  Loop: u = F w − K y, y = G u + d, G = q⁻¹B/A::

    Sd = 1/(1 + G K),   Sc = G K/(1 + G K),   Gc = G F/(1 + G K)
"""

import numpy as np

from .polynomials import DELTA, evaluate, padd, pmul, pshift, roots
from .statespace import warp

__all__ = ['frequency_grid', 'loop_responses', 'peak', 'analyze_law', 'margins']


def frequency_grid(te, n=2000, w_min=1e-3):
    """Log-spaced grid from w_min to just below the Nyquist frequency π/Te (rad/s)."""
    return np.logspace(np.log10(w_min), np.log10(np.pi / te * (1 - 1e-6)), n)


def _weight(w, nu):
    if w is None:
        return None
    s = 1j * nu
    return np.polyval(w.num, s) / np.polyval(w.den, s)


def loop_responses(law, model, w, weights=None):
    """Dict of complex responses on the grid w: G, K, F, Sd, Sc, Gc and weights W1, W2, W3."""
    te = model.te
    z = np.exp(1j * np.asarray(w, float) * te)
    G = evaluate(model.qB, z) / evaluate(model.A, z)
    K = law.feedback(z)
    F = law.reference(z)
    L = G * K
    out = {'w': np.asarray(w, float), 'G': G, 'K': K, 'F': F, 'Sd': 1 / (1 + L),
           'Sc': L / (1 + L), 'Gc': G * F / (1 + L)}
    if weights is not None:
        nu = warp(w, te)
        out['W1'] = _weight(weights.w1, nu)
        out['W3'] = _weight(weights.w3, nu)
        out['W2'] = _weight(weights.w2, nu)
    return out


def peak(fun, w, values=None):
    """Maximum of |fun(ω)| over the grid w, refined on a dense local grid; (value, ω).

    ``values`` may hold |fun(w)| already computed on the grid.
    """
    vals = np.abs(fun(w)) if values is None else values
    i = int(np.argmax(vals))
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    if hi > lo:
        fine = np.geomspace(lo, hi, 401)
        fv = np.abs(fun(fine))
        j = int(np.argmax(fv))
        if fv[j] > vals[i]:
            return float(fv[j]), float(fine[j])
    return float(vals[i]), float(w[i])


def margins(L, w):
    """Gain margin (ratio), phase margin (deg) and modulus margin from L(e^(jωTe)) on a grid."""
    ph = np.unwrap(np.angle(L))
    mag = np.abs(L)
    gm, w_gm = np.inf, None
    # phase crossings of −180° (mod 360)
    k = np.floor((ph + np.pi) / (2 * np.pi))
    cross = np.flatnonzero(np.diff(k) != 0)
    for i in cross:
        m = mag[i]
        if m > 0 and 1 / m < gm:
            gm, w_gm = 1 / m, w[i]
    pm, w_pm = np.inf, None
    cross = np.flatnonzero(np.diff(np.sign(mag - 1)) != 0)
    for i in cross:
        p = np.degrees(np.angle(L[i])) % 360 - 180
        if abs(p) < abs(pm):
            pm, w_pm = p, w[i]
    mm = float(np.min(np.abs(1 + L)))
    return {'gain_margin': float(gm), 'gain_margin_db': float(20 * np.log10(gm)) if np.isfinite(gm) else None,
            'gain_margin_w': w_gm, 'phase_margin_deg': float(pm) if np.isfinite(pm) else None,
            'phase_margin_w': w_pm, 'modulus_margin': mm}


def closed_loop_poles(law, model):
    """Closed-loop poles in z of the law as it runs, and their maximum radius."""
    if law.kind == 'youla':
        R0, S0, _ = law.base
        pc = padd(pmul(model.A, DELTA, S0), pshift(pmul(model.B, R0), 1))
        p = np.concatenate([roots(pc), np.asarray(law.q.poles)])
    else:
        s, r, _ = law.implemented
        p = roots(padd(pmul(model.A, s), pshift(pmul(model.B, r), 1)))
    return p


def analyze_law(law, model, weights=None, w=None, reference=None):
    """Peaks, margins, poles and hidden modes of one law; JSON-ready dict.

    ``reference`` is another law whose tracking response Gc this law should equal (the
    primary GPC for the robustified laws); the largest |Gc − Gc_ref| on the grid is reported.
    """
    te = model.te
    if w is None:
        w = frequency_grid(te)

    def curves(r):
        c = {'Sd': r['Sd'], 'Sc': r['Sc']}
        if weights is not None:
            c['W1Sd'] = r['W1'] * r['Sd']
            c['W3Sc'] = r['W3'] * r['Sc']
            tot = np.abs(c['W1Sd']) ** 2 + np.abs(c['W3Sc']) ** 2
            if r['W2'] is not None:
                tot = tot + np.abs(r['W2'] * r['K'] * r['Sd']) ** 2
            c['mixed'] = np.sqrt(tot)
        return c

    r = loop_responses(law, model, w, weights)
    grid = curves(r)

    def fun(key):
        return lambda ww: curves(loop_responses(law, model, ww, weights))[key]

    out = {}
    for key, name in (('Sd', 'sd'), ('Sc', 'sc')):
        v, wp = peak(fun(key), w, np.abs(grid[key]))
        out[f'{name}_peak'] = v
        out[f'{name}_peak_w'] = wp
        out[f'{name}_peak_w_warped'] = float(warp(wp, te))
    if weights is not None:
        for key, name in (('W1Sd', 'w1sd'), ('W3Sc', 'w3sc'), ('mixed', 'mixed')):
            v, wp = peak(fun(key), w, np.abs(grid[key]))
            out[f'{name}_peak'] = v
            out[f'{name}_peak_w'] = wp
        out['w1sd_below_1_everywhere'] = bool(np.all(np.abs(grid['W1Sd']) < 1))
        out['w3sc_below_1_everywhere'] = bool(np.all(np.abs(grid['W3Sc']) < 1))
    out.update(margins(r['G'] * r['K'], w))
    poles = closed_loop_poles(law, model)
    out['closed_loop_pole_radius'] = float(np.max(np.abs(poles))) if poles.size else 0.0
    out['stable'] = bool(out['closed_loop_pole_radius'] < 1.0)
    rt = law.runtime_poles()
    out['law_pole_radius'] = float(np.max(np.abs(rt))) if rt.size else 0.0
    out['law_integrators'] = int(np.sum(np.abs(rt - 1.0) < 1e-6))
    out['hidden_modes'] = [{'root': [float(c.real), float(c.imag)], 'radius': float(abs(c))}
                           for c in (law.cancelled if law.cancelled is not None else [])]
    out['sd_at_w_min'] = float(abs(r['Sd'][0]))
    if reference is not None:
        r0 = loop_responses(reference, model, w)
        out['max_tracking_difference'] = float(np.max(np.abs(r['Gc'] - r0['Gc'])))
    return out
