"""The design pipeline: configuration → every law of the paper, checked before it is served.

Two plants are kept apart (design notes §1):

* the **analysis plant** — the true ``plant`` sampled exactly under ZOH, delayed by its dead
  time ``plant.delay``; the loop is analysed, simulated, robustified (Youla) and H∞-designed
  against it;
* the **design model** — the plant with its dead time (or ``model.num/den`` without it)
  sampled with ``model.discretization`` plus ``model.extra_delay`` samples; only the GPC is
  designed on it.
"""

import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .analysis import analyze_law, closed_loop_poles
from .config import youla_rho
from .errors import DesignError
from .gpc import GPCTuning, design_gpc
from .hinf import Weights, check_weight, design_hinf
from .statespace import ss_to_qpoly
from .laws import LAW_NAMES, Law
from .plant import ContinuousPlant, discretize
from .polynomials import DELTA, pmul
from .simulate import limits_from, scenario_from  # noqa: F401 - (re-exported)
from .verify import failure_reason, hinf_acceptor, slow_loop_check, verify_law, weight_slip_hint
from .youla import q_from_controller, q_mixed_sensitivity, youla_polynomials

__all__ = ['Design', 'design_all', 'scenario_from', 'limits_from']


@dataclass
class Design:
    """Everything a design produced."""

    params: dict
    plant: ContinuousPlant
    sampled_plant: object  #: the true plant sampled exactly (ZOH, its delay): the analysis plant
    design_model: object   #: the model the GPC was designed on
    weights: Weights
    laws: dict
    hinf: object
    q_report: dict
    seconds: dict = field(default_factory=dict)
    failures: dict = field(default_factory=dict)   #: law → why it is not served
    _exports: dict = field(default=None, repr=False)

    def exports(self):
        """law → :class:`~rgpc_ros.core.export.LawExport` (exact state space, SOS and the
        measured accuracy of every served form); computed once."""
        if self._exports is None:
            from .export import export_law
            self._exports = {n: export_law(law, self.sampled_plant) for n, law in self.laws.items()}
        return self._exports

    @property
    def te(self):
        return self.sampled_plant.te

    def analysis(self, w=None):
        """Per-law frequency analysis (see :func:`rgpc_ros.core.analysis.analyze_law`)."""
        prim = self.laws['primary']
        return {name: analyze_law(law, self.sampled_plant, self.weights, w,
                                  reference=prim if law.kind == 'youla' else None)
                for name, law in self.laws.items()}

    def to_dict(self):
        laws = {name: law.to_dict() for name, law in self.laws.items()}
        for name, exp in self.exports().items():
            laws[name]['state_space'] = exp.to_dict()
            laws[name]['accuracy'] = exp.accuracy
        return {'te': self.te, 'laws': laws, 'failures': dict(self.failures),
                'plant_model': {'A': self.sampled_plant.A.tolist(),
                                'B': self.sampled_plant.B.tolist()},
                'design_model': {'A': self.design_model.A.tolist(),
                                 'B': self.design_model.B.tolist()},
                'seconds': self.seconds, 'params': dict(self.params)}


def _weight(p, key, shift):
    num, den = p[f'hinf.{key}.num'], p[f'hinf.{key}.den']
    if not num:
        return None
    w = ContinuousPlant.from_lists(num, den or [1.0], name=f'hinf.{key}')
    return check_weight(key, w, shift)


def design_all(p):
    """Design every law from validated flat parameters ``p``; raise DesignError on failure.

    The primary GPC is refused (DesignError) when its loop on the analysis plant is not
    stable or near-marginal; every other law is verified as served (stable loop, achieved
    mixed-sensitivity peak within 1 % of its γ: :mod:`rgpc_ros.core.verify`) and, when it
    fails, left out with its reason in ``failures``.  Each served law carries its verdict in
    ``info['verdict']``.

    Parameters
    ----------
    p : dict
        Flat parameters as :func:`rgpc_ros.core.config.validate` returns them (every field,
        defaults filled in; polynomials in s descending, Te in seconds).

    Returns
    -------
    Design
        ``laws`` (name → :class:`~rgpc_ros.core.laws.Law`, q⁻¹ polynomials ascending),
        ``failures`` (name → one-line reason), the analysis plant ``model``, the
        ``design_model``, ``weights``, the H∞ result ``hinf``, the stable-Q report
        ``q_report`` and ``seconds`` per stage.

    Raises
    ------
    DesignError
        When the primary GPC cannot be served (then nothing is).

    Examples
    --------
    >>> from rgpc_ros.core.config import shipped_params
    >>> d = design_all(shipped_params('paper.yaml'))
    >>> sorted(d.laws)
    ['hinf', 'primary', 'robustified', 'robustified_integral']
    >>> round(float(d.laws['primary'].R[0]), 2)      # the paper's R0 = 155.85 − …
    155.85
    """
    clock = _StageClock()
    plant, model, dmodel, weights = _plants_and_weights(p)
    with clock('gpc'):
        g, primary = _primary_stage(p, model, dmodel, weights)
    # Every other law is verified as served (core/verify.py); a law that fails is refused
    # with its reason and the others are still served.
    laws, failures = {'primary': primary}, {}
    with clock('hinf'):
        h = _hinf_stage(p, plant, model, weights, laws, failures)
    with clock('youla_inversion'):
        _inversion_stage(g, h, model, weights, laws, failures)
    with clock('youla_stable_q'):
        rep = _stable_q_stage(p, g, model, weights, laws, failures)
    laws = {k: laws[k] for k in LAW_NAMES if k in laws}
    failures = _slip_hint(weights, laws, failures)
    return Design(params=p, plant=plant, sampled_plant=model, design_model=dmodel,
                  weights=weights, laws=laws, hinf=h, q_report=rep, seconds=clock.seconds(),
                  failures=failures)


class _StageClock:
    """Wall seconds per named design stage (``with clock('gpc'): …``) and in total."""

    def __init__(self):
        self._t0 = time.perf_counter()
        self._secs = {}

    @contextmanager
    def __call__(self, stage):
        t1 = time.perf_counter()
        try:
            yield
        finally:
            self._secs[stage] = time.perf_counter() - t1

    def seconds(self):
        return dict(self._secs, total=time.perf_counter() - self._t0)


def _plants_and_weights(p):
    """The true plant, the analysis plant (exact ZOH, dead time included), the GPC's design
    model and the H∞ weights of ``p``."""
    te = p['plant.te']
    plant = ContinuousPlant.from_params(p)
    model = discretize(plant, te, 'zoh', 0, field='plant')
    dplant = plant          # the design model is the plant, dead time included, unless given
    if p['model.num']:
        dplant = ContinuousPlant.from_lists(p['model.num'], p['model.den'], 'model')
    dmodel = discretize(dplant, te, p['model.discretization'], p['model.extra_delay'],
                        field='model')
    shift = p['hinf.weight_pole_shift']
    weights = Weights(w1=_weight(p, 'w1', shift), w3=_weight(p, 'w3', shift),
                      w2=_weight(p, 'w2', shift))
    return plant, model, dmodel, weights


def _primary_stage(p, model, dmodel, weights):
    """The primary GPC on the design model, refused (DesignError) unless its loop on the
    analysis plant is stable and not near-marginal: (GPC design, Law)."""
    g = design_gpc(dmodel.A, dmodel.B, _tuning(p))
    law = Law('primary', model.te, g.R, g.S, g.T, g.lead, info={'gains': g.gains.tolist()})
    _require_stable(law, model, 'primary GPC',
                    hint=lambda: _dead_time_hint(p, model, dmodel) + _coefficient_order_hint(p))
    _require_not_marginal(law, model, dmodel, p)
    _verdict(law, model, weights, None)
    return g, law


def _dead_time_hint(p, model, dmodel):
    """What to change when the primary GPC's loop is unstable on a model with dead time
    (samples beyond the one-sample delay of every sampled plant): the first of a few
    candidate changes that gives a stable loop on the analysis plant, checked here (so a
    hint never asks for a change that does not work), and where the dead time comes from
    (an inherited ``model.extra_delay`` is a delay the true plant does not have)."""
    dead = dmodel.delay - 1
    if not dead:
        return ''
    extra, n1, n2, lam = (p['model.extra_delay'], p['gpc.n1'], p['gpc.n2'], p['gpc.lambda'])
    hint = f"; the model's dead time is {dead} samples"
    if extra:
        hint += (f' ({extra} of them from model.extra_delay = {extra}, the paper\'s design '
                 f'model: a delay the true plant does not have)')
    candidates = ([{'model.extra_delay': 0}] if extra else []) + [
        {'gpc.n2': n2 + dead}, {'gpc.n1': n1 + dead, 'gpc.n2': n2 + dead},
        {'gpc.lambda': 10 * lam}, {'gpc.lambda': 100 * lam}]
    for change in candidates:
        radius = _primary_pole_radius(dict(p, **change), model)
        if radius < 1.0:
            said = ', '.join(f'{k} = {v:g}' for k, v in change.items())
            return hint + f'; checked: {said} gives a stable loop (pole radius {radius:.4f})'
    return hint + ('; none of model.extra_delay = 0, a longer horizon or a 10–100× gpc.lambda '
                   'stabilizes it: the plant may need a slower design (gpc.nu, gpc.t_filter)')


def _coefficient_order_hint(p):
    """A note when a denominator reads like ascending powers of s (constant term first) —
    the configuration's polynomials in s are descending (python-control's order): a monic
    polynomial written backwards ends in 1 and starts with its constant term."""
    for name in ('plant.den', 'model.den'):
        den = list(p.get(name) or [])
        if len(den) > 1 and den[-1] == 1.0 and abs(den[0]) > 1.0:
            return (f'; hint: {name} is read in descending powers of s (highest first): '
                    f'{den} is {den[0]:g}·s^{len(den) - 1} + … + 1 — if you meant '
                    f'{den[-1]:g}·s^{len(den) - 1} + … + {den[0]:g}, write {den[::-1]}')
    return ''


def _primary_pole_radius(p, model):
    """Closed-loop pole radius of the primary GPC of ``p`` on the analysis plant."""
    _, _, dmodel, _ = _plants_and_weights(p)
    g = design_gpc(dmodel.A, dmodel.B, _tuning(p))
    poles = closed_loop_poles(Law('primary', model.te, g.R, g.S, g.T, g.lead), model)
    return float(np.max(np.abs(poles))) if poles.size else 0.0


def _tuning(p):
    return GPCTuning(p['gpc.n1'], p['gpc.n2'], p['gpc.nu'], p['gpc.lambda'],
                     tuple(p['gpc.t_filter']))


def _hinf_stage(p, plant, model, weights, laws, failures):
    """The H∞ law (``laws['hinf']``) or its reason in ``failures`` (and robustified's, which
    needs it); the HinfResult or None.  A continuous problem the user asked for that cannot
    be solved raises."""
    te = model.te

    def hinf_law(kd):
        return _hinf_law(*ss_to_qpoly(*kd), te)

    try:
        h = design_hinf(plant, model, weights, domain=p['hinf.domain'],
                        regularize=p['hinf.regularize'], time_budget=p['hinf.time_budget'],
                        accept=hinf_acceptor(model, weights, hinf_law),
                        axis_shift=p['hinf.axis_pole_shift'])
        law = _hinf_law(h.num, h.den, te, info=_hinf_info(h))
        _verdict(law, model, weights, h.gamma if h.domain == 'sampled' else None,
                 refuse_label='H∞')
        laws['hinf'] = law
        return h
    except DesignError as exc:
        if p['hinf.domain'] == 'continuous':
            raise                      # the problem the user asked for cannot be solved
        failures['hinf'] = str(exc)
        failures['robustified'] = f'needs the H∞ law, which is not served ({exc})'
        return None


def _hinf_info(h):
    """What the H∞ law's info carries of its design (γ, route, remedies applied, K)."""
    info = {'gamma': h.gamma, 'gamma_opt': h.gamma_opt, 'domain': h.domain,
            'route': h.route, 'routes_refused': [list(t) for t in h.tried],
            'continuous_gamma': h.continuous_gamma,
            'continuous_note': h.continuous_note, 'regularization': h.regularization,
            'removed_modes': [[z.real, z.imag] for z in h.removed_modes],
            'K': {'num': h.num.tolist(), 'den': h.den.tolist()}}
    if h.shifted_poles:
        info['axis_pole_shift'] = {
            'shift': h.axis_shift, 'poles': [[z.real, z.imag] for z in h.shifted_poles],
            'note': f'plant poles on the imaginary axis moved to Re = −{h.axis_shift:g} '
                    'inside the H∞ problem only; the law is verified on the true plant'}
    return info


def _inversion_stage(g, h, model, weights, laws, failures):
    """robustified: Q from the inversion of the served H∞ law (the paper's route)."""
    if 'hinf' not in laws:
        return
    te = model.te
    try:
        q = q_from_controller(g.R, g.S, model.A, model.B, h.num, h.den, te)
        law = _youla_law('robustified', te, (g.R, g.S, g.T), g.lead, model, q,
                         {'q_route': 'inversion of the H∞ law (Q has a pole at z = 1)',
                          'gamma': h.gamma})
        _require_stable(law, model, 'robustified')
        _verdict(law, model, weights, h.gamma if h.domain == 'sampled' else None,
                 refuse_label='robustified')
        laws['robustified'] = law
    except DesignError as exc:
        failures['robustified'] = str(exc)


def _stable_q_stage(p, g, model, weights, laws, failures):
    """robustified_integral: Eq. (22) over stable Q; its report ({} when refused).

    The stable-Q law is an addition to the paper: when its problem cannot be solved the
    other laws are still served and the reason is reported (a controller asking for it is
    refused with that reason).  Nothing is stored before every check has passed."""
    te = model.te
    rho, rho_source = youla_rho(p)
    try:
        # Δ′ = 1 − ρq⁻¹ stands for Δ inside the Eq. (22) problem only (ρ from the integral
        # time the user chose); the law that runs keeps the exact Δ and is verified as served
        law, rep = _stable_q_law(g, (g.R, g.S, g.T), model, weights, te, p, rho)
    except DesignError as exc:
        failures['robustified_integral'] = str(exc)
        return {}                      # nothing served: no figures of it either
    source = {'rho_source': rho_source, 'integral_time': -te / np.log(rho)}
    rep.update(source)
    law.info['q_reduction'].update(source)
    laws['robustified_integral'] = law
    return rep


def _slip_hint(weights, laws, failures):
    """A weight that looks like a slip (:func:`weight_slip_hint`) named in every served law's
    warnings and every refusal (a refused law may be refused for the same slip)."""
    hint = weight_slip_hint(weights)
    if not hint:
        return failures
    for law in laws.values():
        if law.info['verdict']['warnings']:
            law.info['verdict']['warnings'].append(f'hint: {hint}')
    return {n: f'{why}; hint: {hint}' for n, why in failures.items()}


def _stable_q_law(g, base, model, weights, te, p, rho):
    """robustified_integral for one ρ: (law, report), verified; DesignError when refused."""
    q2, rep = q_mixed_sensitivity(g.R, g.S, model.A, model.B, weights, te, rho=rho,
                                  order=p['youla.q_order'], time_budget=p['hinf.time_budget'],
                                  margin=p['youla.gamma_margin'],
                                  axis_shift=p['hinf.axis_pole_shift'])
    rep = dict(rep)
    q_full = rep.pop('q_full')
    info = {'q_route': 'Eq. (22) over stable Q', 'gamma': rep['gamma']}
    law2 = _youla_law('robustified_integral', te, base, g.lead, model, q2, info)
    _require_stable(law2, model, 'robustified_integral')
    v = _stable_q_verdict(law2, model, weights, rep['gamma'])
    if rep['order'] < rep['order_full']:
        # what the reduction costs: mixed-sensitivity peak of the full and reduced Q
        full = _youla_law('robustified_integral', te, base, g.lead, model, q_full, dict(info))
        vf = _stable_q_verdict(full, model, weights, rep['gamma'])
        rep['mixed_peak_full'] = vf['mixed_peak']
        rep['mixed_peak_reduced'] = v['mixed_peak']
        rep['mixed_peak_change'] = rep['mixed_peak_reduced'] - rep['mixed_peak_full']
        if not v['spec_met'] and vf['spec_met']:
            # the reduced Q misses the bounds: serve the full one, and say so
            law2, v, rep['order'] = full, vf, rep['order_full']
            rep['reduction_refused'] = ('the reduced Q misses |W1·Sd| < 1 or |W3·Sc| < 1: '
                                        'the full-order Q is served')
    why = failure_reason(v, 'robustified_integral')
    if why is None and not v['spec_met']:
        why = (f'robustified_integral: with ρ = {rho:.6g} the law as served misses '
               f'|W1·Sd| < 1 or |W3·Sc| < 1 (max |W1·Sd| = {v["w1sd_peak"]:.4g}, max |W3·Sc| = '
               f'{v["w3sc_peak"]:.4g}); a longer youla.integral_time costs less peak '
               f'(rgpc report shows the trade-off)')
    if why:
        raise DesignError(why)
    law2.info['verdict'] = v
    law2.info['q_reduction'] = {k: val for k, val in rep.items() if k != 'removed_modes'}
    return law2, rep


def _stable_q_verdict(law, model, weights, gamma_relaxed):
    """Verdict of the stable-Q law: its Eq. (22) problem is solved with Δ′ = 1 − ρq⁻¹ for the
    integral time the user chose, so its γ bounds that problem, not the exact-Δ law that runs;
    what the law claims, and what is checked, is a stable loop with |W1·Sd| < 1 and
    |W3·Sc| < 1 on the analysis plant (spec_met), its achieved peak reported beside γ."""
    v = verify_law(law, model, weights, None)
    v['gamma'] = float(gamma_relaxed)
    v['gamma_label'] = 'γ of Eq. (22) with Δ′ = 1 − ρq⁻¹'
    v['spec_met'] = bool(v['stable'] and v['bounds_met'])
    if v['stable'] and not v['bounds_met']:
        v['warnings'].append(f'bound not met: max |W1·Sd| = {v["w1sd_peak"]:.4g}, '
                             f'max |W3·Sc| = {v["w3sc_peak"]:.4g}')
    return v


def _verdict(law, model, weights, gamma, refuse_label=None):
    """Attach the verdict of ``law`` to its info; raise DesignError when it refuses it."""
    v = verify_law(law, model, weights, gamma)
    why = failure_reason(v, refuse_label or law.name)
    if why:
        raise DesignError(why)
    law.info['verdict'] = v
    return v


def _require_not_marginal(law, model, dmodel, p):
    """Refuse a primary loop that barely moves (slowest mode ≫ the horizon), with a λ hint."""
    from scipy.signal import lfilter
    poles = closed_loop_poles(law, model)
    rad = float(np.max(np.abs(poles))) if poles.size else 0.0
    step = lfilter(dmodel.qB, dmodel.A, np.ones(p['gpc.n2'] + 1))
    gsq = float(np.sum(step[p['gpc.n1']:p['gpc.n2'] + 1] ** 2))
    refuse, msg = slow_loop_check(rad, model.te, p['gpc.n2'], p['gpc.lambda'], gsq)
    if refuse:
        raise DesignError(msg)


def _hinf_law(num, den, te, info=None):
    """The H∞ law K = num/den as an RST law (R = T = num·Δ, S = den, so S·Δ = den·Δ).

    Its minimal form is K itself, given here rather than found by root matching: when K has a
    zero within ~1e-5 of z = 1 (an integrating plant at Te = 1 ms), num·Δ has a near-double
    root that float rounding splits, the factor Δ is not recognised as common and the law
    would run a hidden near-marginal mode.
    """
    num, den = np.asarray(num, float), np.asarray(den, float)
    implemented = (den / den[0], num / den[0], num / den[0])
    return Law('hinf', te, pmul(num, DELTA), den, pmul(num, DELTA), 0, info=info or {},
               implemented=implemented, cancelled=np.array([1.0 + 0j]))


def _youla_law(name, te, base, lead, model, q, info):
    R0, S0, T0 = base
    if q.pole_radius() >= 1.0:
        raise DesignError(f'{name}: Q is unstable (pole radius {q.pole_radius():.6f})')
    R1, S1, T1 = youla_polynomials(R0, S0, T0, model.A, model.B, q)
    return Law(name, te, R1, S1, T1, lead, kind='youla', base=base, A=model.A, B=model.B, q=q,
               info=dict(info))


def _require_stable(law, model, label, hint=''):
    hidden = [r for r in (law.cancelled if law.cancelled is not None else [])
              if abs(r) > 1 + 1e-9]
    if hidden and law.kind == 'rst':
        raise DesignError(f'{label}: the minimal law cancels an unstable common factor '
                          f'(root radius {max(abs(r) for r in hidden):.6f}): its polynomial '
                          'form would carry a hidden unstable mode')
    poles = closed_loop_poles(law, model)
    rad = float(np.max(np.abs(poles))) if poles.size else 0.0
    if not rad < 1.0:
        hint = hint() if callable(hint) else hint
        raise DesignError(f'{label}: the law does not stabilize the analysis plant '
                          f'(closed-loop pole radius {rad:.6f} ≥ 1); change the tuning{hint}')
