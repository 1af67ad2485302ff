"""Verification of every law as it will be served: the verdict a user can trust.

A law is served only when, on the analysis plant (the true plant sampled exactly under ZOH),

* its closed loop is stable (every pole strictly inside the unit circle, the law's own
  runtime form: minimal RST polynomials, or the primary RST plus Q for the Youla laws), and
* for an H∞-derived law, the mixed-sensitivity peak ‖[W1·Sd; (W2·K·Sd); W3·Sc]‖∞ of the loop
  it closes is within :data:`GAMMA_RTOL` of the γ the design reports.

:func:`verify_law` returns the verdict (JSON-ready): ``spec_met``, the achieved peak, the
bounds |W1·Sd| < 1 and |W3·Sc| < 1, the margins, and one-line ``warnings`` (γ ≥ 1, a bound
that fails, a likely ascending/descending coefficient slip, a near-marginal loop).
"""

import numpy as np


__all__ = ['GAMMA_RTOL', 'verify_law', 'failure_reason', 'hinf_acceptor', 'slow_loop_check',
           'weight_slip_hint', 'VERDICT_KEYS']

#: An H∞-derived law is served when its achieved peak ≤ (1 + GAMMA_RTOL)·γ reported.
GAMMA_RTOL = 0.01

#: Primary loops whose slowest closed-loop mode has a time constant above this many
#: prediction horizons (N2·Te) are refused as near-marginal.
SLOW_HORIZONS = 1e3

#: Keys of the analysis copied into a verdict.
VERDICT_KEYS = ('mixed_peak', 'mixed_peak_w', 'w1sd_peak', 'w3sc_peak',
                'w1sd_below_1_everywhere', 'w3sc_below_1_everywhere', 'closed_loop_pole_radius',
                'gain_margin', 'gain_margin_db', 'gain_margin_w', 'gain_margin_upper',
                'gain_margin_upper_db', 'gain_margin_lower', 'gain_margin_lower_db',
                'phase_margin_deg', 'phase_margin_w', 'modulus_margin', 'modulus_margin_w')


def _grid(te):
    from .analysis import frequency_grid   # (python-control: imported where it is used)
    return frequency_grid(te, 1200)


def verify_law(law, model, weights, gamma=None, w=None, gamma_label='γ'):
    """Verdict of one law as served (see module docstring); ``gamma`` None = no γ claimed."""
    from .analysis import analyze_law
    an = analyze_law(law, model, weights, _grid(model.te) if w is None else w)
    v = {k: an.get(k) for k in VERDICT_KEYS}
    v['stable'] = bool(an['stable'])
    v['gamma'] = None if gamma is None else float(gamma)
    v['gamma_met'] = None if gamma is None else bool(
        an['mixed_peak'] <= (1 + GAMMA_RTOL) * gamma)
    v['bounds_met'] = bool(an.get('w1sd_below_1_everywhere', True)
                           and an.get('w3sc_below_1_everywhere', True))
    v['spec_met'] = bool(v['stable'] and v['gamma_met'] is not False)
    warn = []
    if gamma is not None and gamma >= 1:
        warn.append(f'{gamma_label} = {gamma:.4g} ≥ 1: the weights ask for more than any law '
                    'can give this plant; |W1·Sd| < 1 and |W3·Sc| < 1 cannot both hold')
    if gamma is not None and v['stable'] and not v['bounds_met']:
        which = [n for n, k in (('|W1·Sd| < 1', 'w1sd_below_1_everywhere'),
                                ('|W3·Sc| < 1', 'w3sc_below_1_everywhere')) if not an.get(k)]
        warn.append(f'bound not met: {" and ".join(which)} fails (max |W1·Sd| = '
                    f'{an["w1sd_peak"]:.4g}, max |W3·Sc| = {an["w3sc_peak"]:.4g})')
    v['warnings'] = warn
    return v


def failure_reason(verdict, label):
    """One line saying why a verdict refuses its law, or None when it is met."""
    if not verdict['stable']:
        return (f'{label}: the law does not stabilize the analysis plant (closed-loop pole '
                f'radius {verdict["closed_loop_pole_radius"]:.6f} ≥ 1)')
    if verdict['gamma_met'] is False:
        return (f'{label}: the law as served reaches a mixed-sensitivity peak of '
                f'{verdict["mixed_peak"]:.6g}, more than 1 % above its γ = '
                f'{verdict["gamma"]:.6g}')
    return None


def hinf_acceptor(model, weights, make_law):
    """``accept(kd, gamma)`` for :func:`rgpc_ros.core.hinf.sampled_mixsyn`: builds the law
    ``make_law(kd)`` would serve and returns None or the reason it fails; the verdict of the
    last accepted law is kept in ``accept.verdict``."""
    def accept(kd, gamma):
        try:
            law = make_law(kd)
        except Exception as exc:         # a degenerate candidate: refuse it with the reason
            return f'the controller cannot be written as a law ({exc})'
        v = verify_law(law, model, weights, gamma)
        why = failure_reason(v, 'H∞')
        if why is None:
            accept.verdict = v
        return why
    accept.verdict = None
    return accept


def slow_loop_check(radius, te, n2, lam, step_gain_sq):
    """(refuse?, message) for a primary loop whose slowest mode is near the unit circle.

    ``step_gain_sq`` is Σ g_i² of the design model's step response over the horizon, the
    quantity λ competes with in the GPC cost.
    """
    if radius <= 0:
        return False, None
    tau = np.inf if radius >= 1 else -te / np.log(radius)
    if tau <= SLOW_HORIZONS * n2 * te:
        return False, None
    hint = ''
    if lam > 0 and step_gain_sq < lam:
        hint = (f'; gpc.lambda = {lam:g} outweighs the plant\'s squared step response over the '
                f'horizon (Σg² = {step_gain_sq:.3g}): lower λ towards {0.1 * step_gain_sq:.3g}'
                ' or scale the plant gain')
    return True, (f'primary GPC: near-marginal closed loop (pole radius {radius:.9f}, slowest '
                  f'time constant {tau:.3g} s ≫ horizon N2·Te = {n2 * te:.3g} s): it would '
                  f'barely react to errors{hint}')


def weight_slip_hint(weights):
    """A hint when a weight looks entered in ascending powers of s, else None.

    W1 weights the sensitivity: large at low frequency, small at high. W3 weights the
    complementary sensitivity: the other way round.  A weight shaped the wrong way round is
    what reversing its coefficient lists produces.
    """
    out = []
    for name, w, low_big in (('hinf.w1', weights.w1, True), ('hinf.w3', weights.w3, False)):
        if w is None:
            continue
        n, d = np.asarray(w.num, float), np.asarray(w.den, float)
        if d[-1] == 0 or n.size < d.size:
            continue        # a pole at 0 or strictly proper: no static or infinite gain to compare
        g0 = abs(n[-1] / d[-1])
        ginf = abs(n[0] / d[0]) if n.size == d.size else 0.0
        if (g0 < ginf) if low_big else (g0 > ginf):
            out.append(f'{name} is {"smaller" if low_big else "larger"} at low than at high '
                       'frequency — were its coefficients entered in ascending powers of s? '
                       'Polynomials in s descend ([1, 30, 700] is s² + 30 s + 700)')
    return '; '.join(out) or None
