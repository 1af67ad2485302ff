"""Closed-loop simulation of the paper's scenario and its Table 1 metrics.

Sample k is at time t = k·Te (s).  At each sample: the plant output y(k) = Cx(k) + d(k)
(load disturbance d on the plant output), the measurement y_m(k) = y(k) + η(k), the law
computes u(k) from y_m(k) and w(k + lead), and u(k) is held over [kTe, (k+1)Te).
"""

from dataclasses import dataclass

import numpy as np

from .config import parameter_record, record_from
from .excitation import excitation_from
from .plant import ZOHSimulator, discretize
from .polynomials import DELTA, padd, pmul, pshift

__all__ = ['Scenario', 'scenario_from', 'limits_from', 'Signals', 'NoiseStream',
           'ScenarioSignals', 'run_closed_loop', 'simulate', 'simulate_open_loop', 'seed_at_rest',
           'table1_metrics']


@dataclass(frozen=True)
@parameter_record('scenario.', exclude='scenario.excitation.',
                  names={'scenario.noise.seed': 'seed'})
class Scenario:
    """Time-domain experiment (paper §5): reference step, load step on y, noise on y_m.

    Its fields are the ``scenario.*`` parameters (defaults and meanings in
    :data:`rgpc_ros.core.config.FIELDS`): ``duration``, ``reference_amplitude``,
    ``reference_time``, ``disturbance_amplitude``, ``disturbance_time``, ``noise_variance``,
    ``noise_start``, ``seed`` (``scenario.noise.seed``), then ``excitation``.
    Times in s.  ``noise_variance`` is the variance of η (the paper's 0.001); η is drawn
    from ``numpy.random.default_rng(seed)`` for the whole run (zero before noise_start), so a
    run is reproducible from its seed.
    """

    #: identification excitation (:class:`~rgpc_ros.core.excitation.Excitation`) or None;
    #: with ``target == 'reference'`` it is added to the reference
    excitation: object = None

    def _ref_excitation(self):
        e = self.excitation
        return e if e is not None and e.active and e.target == 'reference' else None

    def n_samples(self, te):
        return int(round(self.duration / te)) + 1

    def reference(self, t):
        """w(t), vectorized."""
        t = np.asarray(t, float)
        w = np.where(t >= self.reference_time - 1e-12, self.reference_amplitude, 0.0)
        e = self._ref_excitation()
        return w if e is None else w + e.at_time(t)

    def disturbance(self, t):
        t = np.asarray(t, float)
        return np.where(t >= self.disturbance_time - 1e-12, self.disturbance_amplitude, 0.0)

    def noise(self, te, n=None):
        """η for samples 0 … n−1 (default: the whole run)."""
        return NoiseStream(self, te).take(self.n_samples(te) if n is None else n)

    def reference_preview(self, k, te, lead):
        """w(k·Te + lead·Te): the reference a law with preview ``lead`` sees at sample k
        (k an int gives a float, computed without numpy: the per-sample path of the nodes)."""
        if isinstance(k, (int, np.integer)):
            t = k * te + lead * te
            w = self.reference_amplitude if t >= self.reference_time - 1e-12 else 0.0
            e = self._ref_excitation()
            return w if e is None else w + e.at(k + lead)
        return self.reference(np.asarray(k) * te + lead * te)


def scenario_from(p):
    """:class:`Scenario` from validated flat parameters."""
    return record_from(Scenario, p, excitation=excitation_from(p))


def limits_from(p):
    """The actuator limits of validated flat parameters: u_min, u_max, du_max."""
    return {'u_min': p['limits.u_min'], 'u_max': p['limits.u_max'],
            'du_max': p['limits.du_max']}


class NoiseStream:
    """η(k), k = 0, 1, … drawn in order from ``default_rng(seed)``; any chunking of the
    draws gives the same sequence, so a node producing η sample by sample matches
    :func:`simulate` exactly."""

    def __init__(self, scenario, te):
        self.scenario = scenario
        self.te = te
        self.rng = np.random.default_rng(scenario.seed)
        self.k = 0
        self.sigma = float(np.sqrt(scenario.noise_variance))

    def take(self, n):
        """The next n samples."""
        eta = self.rng.normal(0.0, self.sigma, n)
        t = (self.k + np.arange(n)) * self.te
        self.k += n
        return np.where(t >= self.scenario.noise_start - 1e-12, eta, 0.0)


class ScenarioSignals:
    """The scenario's signals over samples 0 … n − 1 at Te (default n: the whole run): times
    ``t`` [s], reference ``w``, load disturbance ``d``, noise ``eta``, and the reference a law
    with preview ``lead`` sees, :meth:`w_lead` (computed once per lead)."""

    def __init__(self, scenario, te, n=None):
        self.scenario, self.te = scenario, te
        self.n = scenario.n_samples(te) if n is None else int(n)
        self.t = np.arange(self.n) * te
        self.w = scenario.reference(self.t)
        self.d = scenario.disturbance(self.t)
        self.eta = scenario.noise(te, self.n)
        self._leads = {}

    def w_lead(self, lead):
        """w(k + lead) for k = 0 … n − 1."""
        if lead not in self._leads:
            self._leads[lead] = self.scenario.reference_preview(np.arange(self.n), self.te,
                                                                lead)
        return self._leads[lead]


def run_closed_loop(signals, sim, law_step, k0, k1, u, y, before=None):
    """Samples k0 … k1 − 1 of the loop (module docstring): y(k) = plant output + d(k), the law
    sees y_m = y + η, ``u(k) = law_step(k, y_m)`` is held by ``sim`` (a ZOHSimulator).
    Writes ``u[k]``, ``y[k]``; ``before(k)`` is called before each sample (e.g. snapshots)."""
    d, eta = signals.d, signals.eta
    for k in range(k0, k1):
        if before is not None:
            before(k)
        yk = sim.output() + d[k]
        uk = law_step(k, yk + eta[k])
        sim.advance(uk)
        u[k], y[k] = uk, yk


@dataclass
class Signals:
    """Sampled signals of a run (arrays of equal length)."""

    t: np.ndarray
    w: np.ndarray     #: reference w(t)
    y: np.ndarray     #: plant output incl. load disturbance
    ym: np.ndarray    #: measurement y + η
    u: np.ndarray     #: applied command
    d: np.ndarray
    eta: np.ndarray


def simulate(law, plant, te, scenario, limits=None, method='auto'):
    """Run ``law`` (a :class:`~rgpc_ros.core.laws.Law`) on the exact ZOH plant; return Signals.

    ``method``: ``'exact'`` steps the runtime law sample by sample (the code the controller
    node runs, so a lock-step ROS run equals it bit for bit); ``'linear'`` computes the same
    closed loop with vectorized filters (scipy.signal.lfilter, ~10⁷ samples/s; equal to
    'exact' to rounding, tested); ``'auto'`` takes 'linear' when no actuator limit is set.

    Parameters
    ----------
    law : Law
    plant : ContinuousPlant
        The true plant (s-domain), simulated exactly under ZOH.
    te : float
        Sample time [s].
    scenario : Scenario
        Reference, load disturbance d on the output, measurement noise η (seeded).
    limits : dict, optional
        ``u_min``, ``u_max``, ``du_max`` (actuator saturation and rate limit).
    method : {'auto', 'exact', 'linear'}

    Returns
    -------
    Signals
        ``t`` [s], ``w``, ``y`` (true output incl. d), ``ym`` (measured, y + η), ``u``,
        ``d``, ``eta``, one entry per sample k = 0 … n − 1.

    Examples
    --------
    >>> from rgpc_ros.core import design_all, scenario_from, shipped_params
    >>> p = shipped_params('paper.yaml')
    >>> d = design_all(p)
    >>> s = simulate(d.laws['primary'], d.plant, d.te, scenario_from(p))
    >>> len(s.t), round(float(s.y[140]), 3)          # 5 s at 10 ms; at rest on w = 1
    (501, 1.0)
    """
    limits = limits or {}
    active = any(np.isfinite(v) for v in limits.values())
    if method == 'linear' or (method == 'auto' and not active):
        if active:
            raise ValueError("method 'linear' cannot apply actuator limits")
        return _simulate_linear(law, plant, te, scenario)
    rt = law.runtime(**limits)
    sig = ScenarioSignals(scenario, te)
    w_lead = sig.w_lead(law.lead)
    # memory at rest: past references as the law would have seen them
    seed_at_rest(rt, scenario, te, law.lead)
    y, u = np.empty(sig.n), np.empty(sig.n)
    run_closed_loop(sig, ZOHSimulator(plant, te), lambda k, ym: rt.step(ym, w_lead[k]),
                    0, sig.n, u, y)
    return Signals(t=sig.t, w=sig.w, y=y, ym=y + sig.eta, u=u, d=sig.d, eta=sig.eta)


def _simulate_linear(law, plant, te, scenario):
    """The closed loop as LTI filters (plant at rest, memory as in :func:`seed_at_rest`).

    With the model residual ε = A y_m − q⁻¹B u = A (d + η) (independent of u), the Youla
    correction v = Q(Δ)ε is an open-loop filtered signal, run in Q's modal form; then
    Pc u = A T w⁺ − A R (d + η) − A v and y = q⁻¹B/A · u + d, Pc = A S + q⁻¹B R (u-form S).
    The reference enters with its past as the law sees it at rest (w⁺ before t = 0).
    """
    from scipy import signal           # (seconds to import: only where it is used)
    sig = ScenarioSignals(scenario, te)
    n, t, d, eta = sig.n, sig.t, sig.d, sig.eta
    m = discretize(plant, te)
    A, qB = m.A, m.qB
    if law.kind == 'youla':
        R, S0, T = law.base
        S = pmul(S0, DELTA)
        eps = signal.lfilter(A, [1.0], d + eta)
        x = eps if law.q.drive == 'eps' else signal.lfilter(DELTA, [1.0], eps)
        v = _modal_filter(law.q.ss, x)
    else:
        S, R, T = law.implemented
        v = np.zeros(n)
    pc = padd(pmul(A, S), pshift(pmul(m.B, R), 1))
    # reference as the law sees it, with the history it is seeded with at rest
    h = max(len(T), 1)
    w_full = scenario.reference_preview(np.arange(-h, n), te, law.lead)
    tw = signal.lfilter(T, [1.0], w_full)[h:]
    rhs = tw - signal.lfilter(R, [1.0], d + eta) - v
    u = signal.lfilter(A, pc, rhs)
    y = signal.lfilter(qB, A, u) + d
    return Signals(t=t, w=sig.w, y=y, ym=y + eta, u=u, d=d, eta=eta)


def _modal_filter(ss, x):
    """y = C(zI − A)⁻¹B x + D x, zero initial state, as a sum of first-order complex
    recursions (one lfilter each) on the eigenvectors of A."""
    from scipy import signal
    a, b, c, d = ss
    lam, vec = np.linalg.eig(a)
    cv = (c @ vec).ravel()
    vb = np.linalg.solve(vec, b).ravel()
    out = np.full(x.shape, float(np.ravel(d)[0])) * x
    xc = x.astype(complex)
    for li, r in zip(lam, cv * vb):
        out = out + np.real(r * signal.lfilter([0.0, 1.0], [1.0, -li], xc))
    return out


def seed_at_rest(rt, scenario, te, lead):
    """Initial memory of a runtime law for a plant at rest at t = 0: past u, y zero, past
    references as the law would have seen them."""
    h = rt.history_needed
    rt.seed([0.0] * h, [0.0] * h, scenario.reference_preview(np.arange(-h, 0), te, lead))


def table1_metrics(sig, scenario):
    """Table 1 of the paper from a run: control energy, noise band, steady errors (%).

    * ``max_u2``: max u²(t) over the run (the paper's "maximum control energy").
    * ``max_u2_transient``: max u² before the noise starts.
    * ``band_min``/``band_max``: range of the plant output y once the noise is on.
    * ``error_before_load_pct``: |w − y|/|w| in % just before the load step.
    * ``error_after_load_pct``: same, just before the noise starts (load rejection).
    * ``overshoot_pct``: peak of y above w before the load step, in %.
    """
    t, y, u, w = sig.t, sig.y, sig.u, sig.w
    te = float(np.min(np.diff(t))) if len(t) > 1 else 1.0

    def at(time):
        # the last sample before ``time`` (by sample time: a run read back may have gaps)
        return int(np.clip(np.searchsorted(t, time - te + 1e-9 * te, side='right') - 1,
                           0, len(t) - 1))

    amp = scenario.reference_amplitude or 1.0
    kb = at(scenario.disturbance_time)
    ka = at(scenario.noise_start)
    noisy = t >= scenario.noise_start - 1e-12
    before_noise = ~noisy
    pre_load = t < scenario.disturbance_time - 1e-12
    out = {
        'max_u2': float(np.max(u ** 2)),
        'max_u2_transient': float(np.max(u[before_noise] ** 2)) if before_noise.any() else None,
        'band_min': float(np.min(y[noisy])) if noisy.any() else None,
        'band_max': float(np.max(y[noisy])) if noisy.any() else None,
        'error_before_load_pct': float(abs(w[kb] - y[kb]) / abs(amp) * 100),
        'error_after_load_pct': float(abs(w[ka] - y[ka]) / abs(amp) * 100),
        'overshoot_pct': float(max(0.0, (np.max(y[pre_load]) - amp) / abs(amp) * 100))
        if pre_load.any() else None,
        'rms_u_noise': float(np.sqrt(np.mean((u[noisy] - np.mean(u[noisy])) ** 2)))
        if noisy.any() else None,
    }
    return out


def simulate_open_loop(plant, te, scenario, limits=None):
    """The open-loop experiment as excitation_node and plant_node run it (exact ZOH): u(k) =
    excitation at k clipped to the limits, y = plant output + d, y_m = y + η.  Signals."""
    limits = limits or {}
    lo, hi = limits.get('u_min', -np.inf), limits.get('u_max', np.inf)
    sig = ScenarioSignals(scenario, te)
    n = sig.n
    u_exc = np.clip(scenario.excitation.at(np.arange(n)), lo, hi)
    u, y = np.empty(n), np.empty(n)
    run_closed_loop(sig, ZOHSimulator(plant, te), lambda k, ym: u_exc[k], 0, n, u, y)
    return Signals(t=sig.t, w=np.zeros(n), y=y, ym=y + sig.eta, u=u, d=sig.d, eta=sig.eta)
