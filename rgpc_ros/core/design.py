"""The design pipeline: configuration → every law of the paper, checked before it is served.

Two plants are kept apart (design notes §1):

* the **analysis plant** — the true ``plant`` sampled exactly under ZOH; the loop is analysed,
  simulated, robustified (Youla) and H∞-designed against it;
* the **design model** — the plant (or ``model.num/den``) sampled with
  ``model.discretization`` plus ``model.extra_delay`` samples; only the GPC is designed on it.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from .analysis import analyze_law, closed_loop_poles, frequency_grid
from .config import youla_rho
from .errors import DesignError
from .gpc import GPCTuning, design_gpc
from .hinf import Weights, check_weight, design_hinf
from .laws import LAW_NAMES, Law
from .plant import ContinuousPlant, discretize
from .polynomials import DELTA, pmul
from .excitation import excitation_from
from .simulate import Scenario
from .youla import q_from_controller, q_mixed_sensitivity, youla_polynomials

__all__ = ['Design', 'design_all', 'scenario_from', 'limits_from']


@dataclass
class Design:
    """Everything a design produced."""

    params: dict
    plant: ContinuousPlant
    model: object          #: analysis plant, SampledModel (exact ZOH)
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
            self._exports = {n: export_law(law, self.model) for n, law in self.laws.items()}
        return self._exports

    @property
    def te(self):
        return self.model.te

    def analysis(self, w=None):
        """Per-law frequency analysis (see :func:`rgpc_ros.core.analysis.analyze_law`)."""
        prim = self.laws['primary']
        return {name: analyze_law(law, self.model, self.weights, w,
                                  reference=prim if law.kind == 'youla' else None)
                for name, law in self.laws.items()}

    def to_dict(self):
        laws = {name: law.to_dict() for name, law in self.laws.items()}
        for name, exp in self.exports().items():
            laws[name]['state_space'] = exp.to_dict()
            laws[name]['accuracy'] = exp.accuracy
        return {'te': self.te, 'laws': laws, 'failures': dict(self.failures),
                'plant_model': {'A': self.model.A.tolist(), 'B': self.model.B.tolist()},
                'design_model': {'A': self.design_model.A.tolist(),
                                 'B': self.design_model.B.tolist()},
                'seconds': self.seconds}


def _weight(p, key, shift):
    num, den = p[f'hinf.{key}.num'], p[f'hinf.{key}.den']
    if not num:
        return None
    w = ContinuousPlant.from_lists(num, den or [1.0], name=f'hinf.{key}')
    return check_weight(key, w, shift)


def scenario_from(p):
    """:class:`Scenario` from validated flat parameters."""
    return Scenario(duration=p['scenario.duration'],
                    reference_amplitude=p['scenario.reference.amplitude'],
                    reference_time=p['scenario.reference.time'],
                    disturbance_amplitude=p['scenario.disturbance.amplitude'],
                    disturbance_time=p['scenario.disturbance.time'],
                    noise_variance=p['scenario.noise.variance'],
                    noise_start=p['scenario.noise.start'], seed=p['scenario.noise.seed'],
                    excitation=excitation_from(p))


def limits_from(p):
    return {'u_min': p['limits.u_min'], 'u_max': p['limits.u_max'],
            'du_max': p['limits.du_max']}


def design_all(p):
    """Design every law from validated flat parameters ``p``; raise DesignError on failure.

    A law is refused (DesignError naming it) when its loop on the analysis plant is not
    stable or its Youla parameter is unstable beyond the intended integrator.
    """
    t0 = time.perf_counter()
    secs = {}
    te = p['plant.te']
    plant = ContinuousPlant.from_lists(p['plant.num'], p['plant.den'], 'plant')
    model = discretize(plant, te, 'zoh', 0)
    dplant = plant
    if p['model.num']:
        dplant = ContinuousPlant.from_lists(p['model.num'], p['model.den'], 'model')
    dmodel = discretize(dplant, te, p['model.discretization'], p['model.extra_delay'])
    shift = p['hinf.weight_pole_shift']
    weights = Weights(w1=_weight(p, 'w1', shift), w3=_weight(p, 'w3', shift),
                      w2=_weight(p, 'w2', shift))

    tuning = GPCTuning(p['gpc.n1'], p['gpc.n2'], p['gpc.nu'], p['gpc.lambda'],
                       tuple(p['gpc.t_filter']))
    g = design_gpc(dmodel.A, dmodel.B, tuning)
    laws = {'primary': Law('primary', te, g.R, g.S, g.T, g.lead,
                           info={'gains': g.gains.tolist()})}
    _require_stable(laws['primary'], model, 'primary GPC')
    secs['gpc'] = time.perf_counter() - t0

    t1 = time.perf_counter()
    h = design_hinf(plant, model, weights, domain=p['hinf.domain'],
                    regularize=p['hinf.regularize'], time_budget=p['hinf.time_budget'])
    hinf_info = {'gamma': h.gamma, 'domain': h.domain, 'continuous_gamma': h.continuous_gamma,
                 'continuous_note': h.continuous_note, 'regularization': h.regularization,
                 'removed_modes': [[z.real, z.imag] for z in h.removed_modes],
                 'K': {'num': h.num.tolist(), 'den': h.den.tolist()}}
    laws['hinf'] = Law('hinf', te, pmul(h.num, DELTA), h.den, pmul(h.num, DELTA), 0,
                       info=hinf_info)
    _require_stable(laws['hinf'], model, 'H∞')
    secs['hinf'] = time.perf_counter() - t1

    t1 = time.perf_counter()
    base = (g.R, g.S, g.T)
    q = q_from_controller(g.R, g.S, model.A, model.B, h.num, h.den, te)
    laws['robustified'] = _youla_law('robustified', te, base, g.lead, model, q,
                                     {'q_route': 'inversion of the H∞ law (Q has a pole at z = 1)'})
    secs['youla_inversion'] = time.perf_counter() - t1

    _require_stable(laws['robustified'], model, 'robustified')

    # The stable-Q law is an addition to the paper: when its problem cannot be solved the
    # other laws are still served and the reason is reported (a controller asking for it is
    # refused with that reason).
    t1 = time.perf_counter()
    failures, rep = {}, {}
    try:
        q2, rep = q_mixed_sensitivity(g.R, g.S, model.A, model.B, weights, te,
                                      rho=youla_rho(p)[0], order=p['youla.q_order'],
                                      time_budget=p['hinf.time_budget'],
                                      margin=p['youla.gamma_margin'])
        law2 = _youla_law('robustified_integral', te, base, g.lead, model, q2,
                          {'q_route': 'Eq. (22) over stable Q', 'gamma': rep['gamma']})
        _require_stable(law2, model, 'robustified_integral')
        laws['robustified_integral'] = law2
        rep = dict(rep)
        q_full = rep.pop('q_full')
        if rep['order'] < rep['order_full']:
            # what the reduction costs: mixed-sensitivity peak of the full and reduced Q
            w = frequency_grid(te, 800)
            full = _youla_law('robustified_integral_full', te, base, g.lead, model, q_full, {})
            rep['mixed_peak_full'] = analyze_law(full, model, weights, w)['mixed_peak']
            rep['mixed_peak_reduced'] = analyze_law(law2, model, weights, w)['mixed_peak']
            rep['mixed_peak_change'] = rep['mixed_peak_reduced'] - rep['mixed_peak_full']
        rep['rho_source'] = youla_rho(p)[1]
        rep['integral_time'] = -te / np.log(rep['rho'])      # τ with ρ = exp(−Te/τ)
        law2.info['q_reduction'] = {k: v for k, v in rep.items()
                                    if k not in ('removed_modes',)}
    except DesignError as exc:
        failures['robustified_integral'] = str(exc)
        rep = {}                       # nothing served: no figures of it either
    secs['youla_stable_q'] = time.perf_counter() - t1
    secs['total'] = time.perf_counter() - t0
    laws = {k: laws[k] for k in LAW_NAMES if k in laws}
    return Design(params=p, plant=plant, model=model, design_model=dmodel, weights=weights,
                  laws=laws, hinf=h, q_report=rep, seconds=secs, failures=failures)


def _youla_law(name, te, base, lead, model, q, info):
    R0, S0, T0 = base
    if q.pole_radius() >= 1.0:
        raise DesignError(f'{name}: Q is unstable (pole radius {q.pole_radius():.6f})')
    R1, S1, T1 = youla_polynomials(R0, S0, T0, model.A, model.B, q)
    return Law(name, te, R1, S1, T1, lead, kind='youla', base=base, A=model.A, B=model.B, q=q,
               info=dict(info))


def _require_stable(law, model, label):
    hidden = [r for r in (law.cancelled if law.cancelled is not None else [])
              if abs(r) > 1 + 1e-9]
    if hidden and law.kind == 'rst':
        raise DesignError(f'{label}: the minimal law cancels an unstable common factor '
                          f'(root radius {max(abs(r) for r in hidden):.6f}): its polynomial '
                          'form would carry a hidden unstable mode')
    poles = closed_loop_poles(law, model)
    rad = float(np.max(np.abs(poles))) if poles.size else 0.0
    if not rad < 1.0:
        raise DesignError(f'{label}: the law does not stabilize the analysis plant '
                          f'(closed-loop pole radius {rad:.6f} ≥ 1); change the tuning')
