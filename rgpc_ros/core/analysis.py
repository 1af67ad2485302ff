"""Frequency-domain analysis of a law closed around the sampled plant.

Frequencies are angular, in rad/s, on (0, π/Te); the discrete responses are evaluated on the
unit circle z = e^(jωTe).  Continuous weights are read on the Tustin-warped axis
ν = (2/Te)·tan(ωTe/2), the map the sampled H∞ design uses, so ``|W1·Sd| < 1`` here is the
design's own criterion.  Loop: u = F w − K y, y = G u + d, G = q⁻¹B/A::

    Sd = 1/(1 + G K),   Sc = G K/(1 + G K),   Gc = G F/(1 + G K)
"""

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .polynomials import DELTA, evaluate, padd, pmul, pshift, roots
from .statespace import warp

__all__ = ['frequency_grid', 'loop_responses', 'peak', 'analyze_law', 'margins',
           'loop_system', 'disk_margins']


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


def margins(L, w, loop=None, w_nyquist=None):
    """Stability margins of the loop L(e^(jωTe)) as python-control's ``stability_margins``.

    ``L`` holds the loop on the grid ``w`` (rad/s, up to just below π/Te); ``loop(w)`` evaluates
    it anywhere, to refine each crossing (without it the grid values are used).  At every
    −180° crossing (Im L = 0, Re L < 0, the Nyquist frequency included) the gain margin is
    1/|L|; ``gain_margin`` is the one closest to 1 (|log GM| least, python-control's choice),
    ``gain_margin_upper`` the least one above 1 (how much the gain may grow) and
    ``gain_margin_lower`` the largest one below 1 (how much it may shrink; conditionally
    stable loops); z = −1 counts as a crossing when ``w_nyquist`` = π/Te is given and L is
    negative there, and so does z = 1 (ω = 0) when L is finite and negative there.  The
    phase margin is the one of least |PM| over the |L| = 1 crossings,
    PM = (∠L mod 360°) − 180°; the modulus (stability) margin is min |1 + L|.
    """
    w = np.asarray(w, float)
    L = np.asarray(L, complex)
    at = _evaluator(L, w, loop)
    w180, r180 = _phase_crossings(L, w, at, loop, w_nyquist)
    out = _gain_margins(w180, r180)
    pm, w_pm = _phase_margin(L, w, at)
    mm, w_mm = _modulus_margin(L, w, loop)
    out.update(gain_margin_db=_db(out['gain_margin']),
               gain_margin_upper_db=_db(out['gain_margin_upper']),
               gain_margin_lower_db=_db(out['gain_margin_lower']),
               phase_margin_deg=pm, phase_margin_w=w_pm, modulus_margin=mm,
               modulus_margin_w=w_mm)
    return out


def _evaluator(L, w, loop):
    """x [rad/s] → L at x: ``loop`` itself, or the grid values interpolated."""
    if loop is not None:
        return lambda x: complex(loop(np.array([x]))[0])
    return lambda x: complex(np.interp(x, w, L.real) + 1j * np.interp(x, w, L.imag))


def _refined(g, at, w, i):
    """The root of g(L(x)) between grid points i and i + 1 (w[i] when it does not bracket)."""
    try:
        return brentq(lambda x: g(at(x)), w[i], w[i + 1], xtol=1e-12 * w[i + 1])
    except ValueError:
        return w[i]


def _phase_crossings(L, w, at, loop, w_nyquist):
    """The −180° crossings (Im L = 0, Re L ≤ 0) refined, with z = 1 and z = −1 where L is real
    and negative there: (frequencies, L there)."""
    w180 = [_refined(lambda v: v.imag, at, w, i)
            for i in np.flatnonzero(np.diff(np.sign(L.imag)))
            if L.real[i] < 0 or L.real[i + 1] < 0]
    r180 = [at(x) for x in w180]
    keep = [k for k, v in enumerate(r180) if v.real <= 0]
    w180, r180 = [w180[k] for k in keep], [r180[k] for k in keep]
    if loop is not None:                         # z = 1 (ω = 0): L is real there
        with np.errstate(all='ignore'):
            l0 = at(0.0)
        if np.isfinite(l0) and l0.real < 0:
            w180.insert(0, 0.0)
            r180.insert(0, l0)
    if loop is not None and w_nyquist:          # z = −1: L is real there
        ln = at(w_nyquist)
        if np.isfinite(ln) and ln.real < 0 and not (w180 and w_nyquist - w180[-1] < 1e-6 *
                                                    w_nyquist):
            w180.append(float(w_nyquist))
            r180.append(ln)
    return w180, r180


def _gain_margins(w180, r180):
    """1/|L| at each −180° crossing: the one closest to 1, the least above 1 and the largest
    below 1, with their frequencies (inf / 0 and None where there is none)."""
    gms = np.array([1 / abs(v) if abs(v) > 0 else np.inf for v in r180])
    out = {'phase_crossings': [[float(x), float(g)] for x, g in zip(w180, gms)],
           'gain_margin': np.inf, 'gain_margin_w': None, 'gain_margin_upper': np.inf,
           'gain_margin_upper_w': None, 'gain_margin_lower': 0.0, 'gain_margin_lower_w': None}
    if gms.size and np.isfinite(gms).any():
        k = int(np.argmin(np.abs(np.log(gms))))
        out['gain_margin'], out['gain_margin_w'] = float(gms[k]), float(w180[k])
        up = [(g, x) for g, x in zip(gms, w180) if g > 1]
        lo = [(g, x) for g, x in zip(gms, w180) if g < 1]
        if up:
            out['gain_margin_upper'], out['gain_margin_upper_w'] = map(float, min(up))
        if lo:
            out['gain_margin_lower'], out['gain_margin_lower_w'] = map(float, max(lo))
    out['gain_margin'] = float(out['gain_margin'])
    out['gain_margin_upper'] = float(out['gain_margin_upper'])
    return out


def _phase_margin(L, w, at):
    """(PM [deg], ω) of least |PM| over the |L| = 1 crossings, PM = (∠L mod 360°) − 180°;
    (None, None) without a crossing."""
    mag = np.abs(L)
    wc = [_refined(lambda v: abs(v) - 1, at, w, i)
          for i in np.flatnonzero(np.diff(np.sign(mag - 1)))]
    pms = [np.remainder(np.degrees(np.angle(at(x))), 360) - 180 for x in wc]
    if not pms:
        return None, None
    k = int(np.argmin(np.abs(pms)))
    return float(pms[k]), float(wc[k])


def _modulus_margin(L, w, loop):
    """(min |1 + L|, ω), refined between grid points when ``loop`` is given."""
    d = np.abs(1 + L)
    i = int(np.argmin(d))
    mm, w_mm = float(d[i]), float(w[i])
    if loop is not None and 0 < i < len(w) - 1:
        r = minimize_scalar(lambda x: abs(1 + complex(loop(np.array([x]))[0])),
                            bounds=(w[i - 1], w[i + 1]), method='bounded',
                            options={'xatol': 1e-10 * w[i + 1]})
        if r.fun < mm:
            mm, w_mm = float(r.fun), float(r.x)
    return mm, w_mm


def _db(g):
    return float(20 * np.log10(g)) if 0 < g < np.inf else None


def loop_system(law, model):
    """The loop L = G·K as a python-control discrete ``StateSpace`` (sample time
    ``model.te`` s): G = q⁻¹B/A (ascending q⁻¹, read as descending powers of z once padded to
    one length) times the law's feedback part from its minimal realization
    (:func:`rgpc_ros.core.export.feedback_realization`)."""
    import control
    from .export import feedback_realization
    num, den = np.asarray(model.qB, float), np.asarray(model.A, float)
    n = max(num.size, den.size)
    G = control.tf(np.pad(num, (0, n - num.size)), np.pad(den, (0, n - den.size)), model.te)
    a, b, c, d = feedback_realization(law)
    K = control.ss(a, b, c, d, model.te) if a.size else control.ss([], [], [], d, model.te)
    return control.ss(G) * K


def disk_margins(law, model, w, L=None, n_local=61):
    """Balanced disk margin of the loop (skew σ = 0), by python-control's ``disk_margins``.

    α = min over ω of 1/|S − ½| = 2|1 + L|/|1 − L| (S = 1/(1 + L); Seiler, Packard & Gahinet,
    "An introduction to disk margins", IEEE CSM 2020): the loop stays stable for any
    simultaneous gain and phase change of L by a factor (1 + δ/2)/(1 − δ/2), |δ| < α.  The
    disk's real-axis ends give the disk gain margin (1 + α/2)/(1 − α/2) (in dB: the gain may be
    multiplied or divided by it) and the disk phase margin 2·arctan(α/2) (deg, either sign).

    ``w``: the analysis grid in rad/s below π/Te; ``L``: the loop already evaluated on it.
    python-control evaluates its ``StateSpace`` loop (:func:`loop_system`) frequency by
    frequency (≈ 0.5 ms each), so it is given the grid point of least 2|1 + L|/|1 − L| and
    ``n_local`` points between its neighbours.  Returns ``disk_margin`` (α),
    ``disk_margin_w`` (rad/s), ``disk_gain_margin_db``, ``disk_phase_margin_deg``.
    """
    import warnings
    import control
    w = np.asarray(w, float)
    L = _loop(law, model, w) if L is None else np.asarray(L, complex)
    with np.errstate(divide='ignore', invalid='ignore'):
        alpha = 2 * np.abs(1 + L) / np.abs(1 - L)
    i = int(np.nanargmin(alpha))
    local = np.unique(np.concatenate([[w[i]], np.geomspace(w[max(i - 1, 0)],
                                                           w[min(i + 1, len(w) - 1)],
                                                           n_local)]))
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)     # L = 1 exactly: α = inf
        dm, dgm, dpm = control.disk_margins(loop_system(law, model), local, skew=0.0,
                                            returnall=True)
    j = int(np.argmin(dm))
    return {'disk_margin': float(dm[j]), 'disk_margin_w': float(local[j]),
            'disk_gain_margin_db': float(dgm[j]), 'disk_phase_margin_deg': float(dpm[j])}


def _loop(law, model, w):
    z = np.exp(1j * np.asarray(w, float) * model.te)
    return evaluate(model.qB, z) / evaluate(model.A, z) * law.feedback(z)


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

    Parameters
    ----------
    law : Law
    model : SampledModel
        The analysis plant q⁻¹B/A (ascending q⁻¹, sample time ``model.te`` in s).
    weights : Weights, optional
        Adds the weighted peaks (|W1·Sd|, |W3·Sc|, the mixed peak) and their verdicts.
    w : ndarray, optional
        Frequency grid in rad/s below π/Te (default :func:`frequency_grid`).
    reference : Law, optional

    Returns
    -------
    dict
        ``sd_peak``/``sc_peak`` (and their ω in rad/s, also on the warped axis),
        ``w1sd_peak``, ``w3sc_peak``, ``mixed_peak``, margins as python-control reports them
        (``gain_margin_db``, ``phase_margin_deg``, ``modulus_margin`` …), the balanced disk
        margin (:func:`disk_margins`: ``disk_margin``, ``disk_gain_margin_db``,
        ``disk_phase_margin_deg``), ``stable``,
        ``closed_loop_pole_radius``, hidden modes.

    Examples
    --------
    >>> from rgpc_ros.core import design_all, shipped_params
    >>> d = design_all(shipped_params('paper.yaml'))
    >>> a = analyze_law(d.laws['primary'], d.sampled_plant, d.weights)
    >>> round(a['sd_peak'], 2), round(a['sc_peak'], 2)   # the paper's ‖Sd0‖∞, ‖Sc0‖∞
    (6.86, 5.93)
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
    out.update(margins(r['G'] * r['K'], w, loop=lambda ww: _loop(law, model, ww),
                       w_nyquist=np.pi / te))
    out.update(disk_margins(law, model, w, r['G'] * r['K']))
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
