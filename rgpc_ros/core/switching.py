"""Law switching: every law runs at once, one drives the actuator, a switch is a short blend.

Bumpless here is a property of the **output** (see doc/switching.md): over
the 2 s after a switch, max |y − w| stays within 2 × the larger of the two laws' own max
|y − w| over the same samples, and the command's rate stays that of the laws run alone.

The mechanism (:class:`LawSwitcher`, what the controller node runs):

* every law that does not drive the actuator runs all the time in the observer form of an RST
  law (Åström & Wittenmark's anti-windup form, :meth:`RuntimeLaw.track`), conditioned on the
  command really applied, with the observer polynomial Ao of :func:`observer_polynomial`:
  its own command v stays close to the applied u and its Youla filter sees the true residual;
* at a switch the applied command goes from the old law's to the new law's along a raised
  cosine over ``blend`` samples (both laws conditioned on the blended command); after
  ``blend + deg Ao`` samples the new law runs exactly its served recursion;
* leaving a held or safe output and a controller restart are the same transfer, from a
  constant command instead of a law (:meth:`LawSwitcher.transfer_from`).

Offline (:func:`simulate_switches`): the runtime law objects on the exact ZOH plant with the
scenario's d and η, a switch at sample k meaning samples k, k+1, … are the new law's (the
controller node's convention).  The transfer methods doc/switching.md compares with this one live
in bench/bench_switching.py.
"""

import copy
import math
from dataclasses import dataclass

import numpy as np

from .plant import ZOHSimulator
from .polynomials import roots
from .simulate import ScenarioSignals, run_closed_loop, seed_at_rest

__all__ = ['BLEND_SAMPLES', 'OBSERVER_RADIUS', 'observer_polynomial', 'blend_weight',
           'LatentBank', 'LawSwitcher', 'SwitchRun', 'ObserverBlend', 'HistorySeeding', 'run_alone',
           'simulate_switches',
           'switch_ratios']

#: Roots of a law's S further out than this are pulled in to it in its observer polynomial.
OBSERVER_RADIUS = 0.8
#: Length of the command blend at a switch [samples].
BLEND_SAMPLES = 60


def observer_polynomial(S, radius=OBSERVER_RADIUS):
    """Ao for a law's u-form S (ascending q⁻¹): S with every root of modulus > ``radius``
    moved radially to ``radius`` (integrator and slow poles included), monic.

    At high frequency Ao ≈ S, so a latent law hardly follows the other law's noisy command;
    at low frequency it is conditioned on the applied command, so its integrator and slow
    poles cannot drift.  ``radius`` 0 gives Ao = 1 (memory = applied command).
    """
    S = np.asarray(S, float) / float(S[0])
    r = roots(S)
    mag = np.abs(r)
    moved = np.where(mag > radius, r / np.where(mag > 0, mag, 1.0) * radius, r)
    ao = np.real(np.poly(moved)) if moved.size else np.array([1.0])
    return [float(v) for v in ao]


def blend_weight(j, n):
    """Weight of the new command j samples after the switch (j = 0: the switch sample) in a
    blend over n samples: a raised cosine from 0 to 1 (1 for j ≥ n), so the command's rate
    at the switch is the old source's and the weight changes by at most π/(2n) per sample."""
    if n <= 0 or j >= n:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * j / n)


class LatentBank:
    """The laws that do not drive the actuator, tracked together: one
    :meth:`~rgpc_ros.core.rst.RuntimeLaw.track` of each is z⁺ = F z + G x
    (:meth:`RuntimeLaw.tracking_map`), so all of them are one block-diagonal matrix–vector
    product per sample, x = [y, u applied, w(t + lead) for each lead].  Their memory lives
    here, in z, until :meth:`flush` writes it back into the law objects.  Same recursion as
    tracking each law, rounded in another order (1e-15 relative; ``test_law_switcher``).
    """

    def __init__(self, laws):
        self.laws = tuple(laws)
        self.leads = sorted({rt.lead for rt in self.laws})
        maps = [rt.tracking_map() for rt in self.laws]
        n = sum(F.shape[0] for F, _ in maps)
        self._F, self._G = np.zeros((n, n)), np.zeros((n, 2 + len(self.leads)))
        self._slices, i = [], 0
        for rt, (F, G) in zip(self.laws, maps):
            m = F.shape[0]
            self._F[i:i + m, i:i + m] = F
            self._G[i:i + m, 0] = G[:, 0]                               # y
            self._G[i:i + m, 2 + self.leads.index(rt.lead)] = G[:, 1]  # w(t + lead)
            self._G[i:i + m, 1] = G[:, 2]                               # u applied
            self._slices.append(slice(i, i + m))
            i += m
        self.z = np.array([v for rt in self.laws for v in rt.memory()], float)
        self._x = np.zeros(2 + len(self.leads))

    def track(self, y, w_at, u):
        """One sample of every law: measurement y, ``w_at(lead)`` → w(t + lead), u applied."""
        x = self._x
        x[0], x[1] = y, u
        for j, lead in enumerate(self.leads):
            x[2 + j] = w_at(lead)
        self.z = self._F @ self.z + self._G @ x

    def flush(self):
        """Write the memory back into the law objects."""
        for rt, sl in zip(self.laws, self._slices):
            rt.set_memory(self.z[sl])


class LawSwitcher:
    """Several :class:`~rgpc_ros.core.rst.RuntimeLaw` objects, one driving the actuator.

    ``laws``: name → RuntimeLaw (their memory already initialised).  Each gets its observer
    polynomial (``radius``).  Per sample call :meth:`step` with the measurement and a function
    ``w_at(lead)`` → w(t + lead).  The laws that neither drive nor blend out are tracked
    together in a :class:`LatentBank`; :attr:`laws` writes their memory back first.
    """

    def __init__(self, laws, active, blend=BLEND_SAMPLES, radius=OBSERVER_RADIUS):
        self._laws = dict(laws)
        if active not in self._laws:
            raise KeyError(active)
        self.blend = int(blend)
        self.radius = float(radius)
        for rt in self._laws.values():
            rt.set_observer(observer_polynomial(rt.S, self.radius))
        self.active = active
        self._source = None          # RuntimeLaw or float the command is leaving
        self._j = 0                  # samples into the transfer
        self._bank = None            # LatentBank of the laws tracked together, or None

    @property
    def laws(self):
        """name → RuntimeLaw, every law's memory current (the bank written back)."""
        self._flush()
        return self._laws

    @laws.setter
    def laws(self, laws):
        self._flush()
        self._laws = dict(laws)

    def _flush(self):
        if self._bank is not None:
            self._bank.flush()
            self._bank = None

    @property
    def law(self):
        """The RuntimeLaw driving the actuator (after a transfer, alone)."""
        return self._laws[self.active]

    def switch(self, name, law=None):
        """Start a transfer to ``name`` (``law``: a new RuntimeLaw for it, e.g. a reloaded
        design, conditioned already); the old law blends out over ``blend`` samples."""
        self._flush()
        old = self.law
        if law is not None:
            law.set_observer(observer_polynomial(law.S, self.radius))
            self._laws[name] = law
        if name == self.active and law is None:
            return
        self.active = name
        self._source, self._j = old, 0

    def replace(self, name, law):
        """Put ``law`` (conditioned already) in place of ``name``'s; when ``name`` drives the
        actuator, the old object blends out as at a switch."""
        if name == self.active:
            self.switch(name, law=law)
        else:
            self._flush()
            law.set_observer(observer_polynomial(law.S, self.radius))
            self._laws[name] = law

    def prepare(self, law):
        """Build ``law``'s tracking map for this switcher's observer ahead of time (a law that
        will be put in with :meth:`replace`), so that the sample it joins does not."""
        law.tracking_map(observer_polynomial(law.S, self.radius))

    def transfer_from(self, u):
        """Start a transfer from the constant command ``u`` (a held/safe output, or the
        command a restarted controller finds applied)."""
        self._source, self._j = float(u), 0

    def step(self, y, w_at):
        """u(t) from the measurement y(t); every law's memory conditioned on it."""
        act = self.law
        src = self._source
        latent = tuple(rt for rt in self._laws.values() if rt is not act and rt is not src)
        bank = self._bank
        if bank is None or bank.laws != latent:
            self._flush()
            bank = self._bank = LatentBank(latent) if latent else None
        u = act.step(y, w_at(act.lead))
        if src is not None:
            lam = blend_weight(self._j, self.blend)
            if isinstance(src, float):
                u_src = src
            else:
                u_src = src.step(y, w_at(src.lead))
            if lam < 1.0:
                u = (1.0 - lam) * u_src + lam * u
                act.applied(u)
            self._j += 1
            if lam >= 1.0:
                self._source = None
        if bank is not None:
            bank.track(y, w_at, u)
        if src is not None and not isinstance(src, float):
            src.applied(u)
        return u

    def track(self, y, w_at, u):
        """One sample while no law commands (the actuator holds ``u``): every law in observer
        form on the measurement y with ``u`` applied; a transfer under way is over (the next
        command blends from the held one: :meth:`resume`)."""
        for rt in self.laws.values():
            rt.track(y, w_at(rt.lead), u)
        self._source = None
        return float(u)

    def hold(self, u):
        """Advance every law one sample with ``u`` applied and no new measurement."""
        laws = self.laws
        for rt in laws.values():
            rt.hold(u)
        if self._source is not None and not isinstance(self._source, float) and \
                self._source not in laws.values():
            self._source.hold(u)
        return float(u)

    def applied(self, u):
        """The actuator got ``u`` at the last sample (a safe output): tell every law."""
        for rt in self.laws.values():
            rt.applied(u)

    def resume(self, u):
        """The actuator held ``u`` (a safe output, or what the plant reports it held after a
        silence): every law is conditioned on it and the command blends away from it."""
        self.applied(u)
        self.transfer_from(u)

    def advance_through_gap(self, u_held, gap):
        """Before a measurement that follows ``gap`` lost samples (real time): the plant
        reports it held ``u_held`` (a late command is not applied), so every law learns that
        command when the driving law had sent another, then advances through the ``gap``
        missing samples with it — their memory and time base stay the plant's.  Returns
        (1 if the applied command was corrected else 0, samples advanced)."""
        corrected = 0
        if u_held != self.law.last_u:
            self.applied(u_held)
            corrected = 1
        gap = max(0, int(gap))
        for _ in range(gap):
            self.hold(u_held)
        return corrected, gap


@dataclass
class SwitchRun:
    """Signals of one run over samples ``k0`` … ``k0 + len(y) − 1``."""

    k0: int
    y: np.ndarray     #: plant output incl. load disturbance
    u: np.ndarray     #: applied command
    w: np.ndarray     #: reference


def _law_step(ctl, sig):
    """The per-sample call of :func:`~rgpc_ros.core.simulate.run_closed_loop` for a
    LawSwitcher or a single RuntimeLaw."""
    if isinstance(ctl, LawSwitcher):
        return lambda k, ym: ctl.step(ym, lambda lead: sig.w_lead(lead)[k])
    w_lead = sig.w_lead(ctl.lead)
    return lambda k, ym: ctl.step(ym, w_lead[k])


def _at_rest(law, scenario, te):
    rt = law.runtime()
    seed_at_rest(rt, scenario, te, rt.lead)
    return rt


def run_alone(laws, plant, te, scenario, n=None):
    """Each law alone over the scenario: {name: SwitchRun} (the runtime law as it runs)."""
    sig = ScenarioSignals(scenario, te, n)
    out = {}
    for name, law in laws.items():
        u, y = np.empty(sig.n), np.empty(sig.n)
        rt = _at_rest(law, scenario, te)
        run_closed_loop(sig, ZOHSimulator(plant, te), _law_step(rt, sig), 0, sig.n, u, y)
        out[name] = SwitchRun(0, y, u, sig.w.copy())
    return out


class ObserverBlend:
    """The transfer that runs (:class:`LawSwitcher`): every law in observer form from the
    start, a blend of ``blend`` samples at the switch.  A transfer method for
    :func:`simulate_switches` has these two calls (others are compared in
    bench/bench_switching.py)."""

    def __init__(self, blend=BLEND_SAMPLES, radius=OBSERVER_RADIUS):
        self.blend, self.radius = blend, radius

    def lead_in(self, runtime_laws, old):
        """The controller that runs up to the switch (``runtime_laws``: name → at rest)."""
        return LawSwitcher(runtime_laws, old, blend=self.blend, radius=self.radius)

    def take_over(self, ctl, old, new, k, past):
        """The controller from the switch sample ``k`` on: ``ctl`` a copy of the lead-in
        controller at k, ``past`` = (u, y_m, signals) of the run before k."""
        # the other latent laws do not change the command: leave them out
        ctl.laws = {m: ctl.laws[m] for m in (old, new)}
        ctl.switch(new)
        return ctl


class HistorySeeding:
    """The classical RST bumpless start, kept as the counter-example: the old law alone up
    to the switch, then the new law seeded with its history (u applied, y measured, w as the
    new law sees it) — exact at the switch sample, and far outside the bound under noise."""

    def __init__(self, laws):
        self.laws = laws            #: name → Law

    def lead_in(self, runtime_laws, old):
        return runtime_laws[old]

    def take_over(self, ctl, old, new, k, past):
        u_old, ym_old, sig = past
        rt = self.laws[new].runtime()
        rt.seed(u_old[:k], ym_old[:k], sig.w_lead(rt.lead)[:k])
        return rt


def simulate_switches(laws, plant, te, scenario, old, switch_at, window, n=None,
                      method=None):
    """Switch from ``old`` to every other law at each sample of ``switch_at``, with the
    transfer ``method`` (default :class:`ObserverBlend`, what the controller runs).

    Returns {(new, k): SwitchRun over k−1 … k+window−1} (the sample before the switch
    included, for Δu at the switch).  The old law's run up to the switches is computed once
    and the loop continued from snapshots.
    """
    method = method or ObserverBlend()
    sig = ScenarioSignals(scenario, te, n)
    n = sig.n
    ks = sorted(int(k) for k in switch_at)
    if ks[0] < 1 or ks[-1] + window > n:
        raise ValueError(f'switch samples must lie in 1 … {n - window}')
    ctl = method.lead_in({name: _at_rest(law, scenario, te) for name, law in laws.items()},
                         old)
    sim = ZOHSimulator(plant, te)
    snaps = {}

    def snapshot(k):
        if k in ks:
            snaps[k] = (copy.deepcopy(sim), copy.deepcopy(ctl))
    u_old, y_old = np.empty(n), np.empty(n)
    run_closed_loop(sig, sim, _law_step(ctl, sig), 0, ks[-1] + 1, u_old, y_old, snapshot)
    past = (u_old, y_old + sig.eta, sig)
    out = {}
    for k in ks:
        sim0, ctl0 = snaps[k]
        for name in laws:
            if name == old:
                continue
            new = method.take_over(copy.deepcopy(ctl0), old, name, k, past)
            u, y = np.empty(n), np.empty(n)
            u[k - 1], y[k - 1] = u_old[k - 1], y_old[k - 1]
            run_closed_loop(sig, copy.deepcopy(sim0), _law_step(new, sig), k, k + window,
                            u, y)
            sl = slice(k - 1, k + window)
            out[(name, k)] = SwitchRun(k - 1, y[sl], u[sl], sig.w[sl])
    return out


def switch_ratios(sw, alone, old, new, k, window, du_span=20, transfer=0):
    """The bound's ratios for one switch at sample ``k`` (``sw`` from
    :func:`simulate_switches`, ``alone`` from :func:`run_alone`):

    * ``output``: max |y − w| over k … k+window−1 switched, over the larger of the two laws'
      max |y − w| alone over the same samples (bound: ≤ 2);
    * ``du_switch``: |u(k) − u(k−1)| switched, over the largest |Δu| of the two unswitched
      runs within k ± ``du_span`` (bound: ≤ 1);
    * ``du_transfer``: the largest |Δu| over the ``transfer`` samples from the switch, over
      the largest |Δu| of the unswitched runs from k − du_span to k + transfer + du_span.
    """
    err = np.max(np.abs(sw.y[1:] - sw.w[1:]))
    ref = max(np.max(np.abs(alone[m].y[k:k + window] - alone[m].w[k:k + window]))
              for m in (old, new))

    def du_ref(hi):
        lo = max(1, k - du_span)
        return max(np.max(np.abs(np.diff(alone[m].u[lo - 1:hi + 1]))) for m in (old, new))
    du = abs(sw.u[1] - sw.u[0])
    du_t = np.max(np.abs(np.diff(sw.u[:transfer + 2])))
    return {'output': err / ref, 'du_switch': du / du_ref(k + du_span),
            'du_transfer': du_t / du_ref(k + transfer + du_span)}
