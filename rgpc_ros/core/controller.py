"""The controller's logic, sample by sample, without ROS: what ``controller_node`` runs.

:class:`Controller` holds the served laws (runtime specs from the design service), runs all of
them at once through a :class:`~rgpc_ros.core.switching.LawSwitcher` (one drives the actuator,
the others are conditioned on the applied command, so a switch is bumpless), keeps the history
of applied u and measured y, and answers one measurement at a time::

    u = controller.answer(k, y, u_held)

with k the sample index (t = k·Te, Te = ``te`` s), y the measured output (NaN: a bad sample,
the last command is held) and ``u_held`` the command u(k − 1) the plant reports it held (NaN
when unknown).  Everything that is a transfer between command sources goes through the
switcher's blend: a law switch (:meth:`switch`), a reloaded design (:meth:`load`, conditioned
on the history a slice per sample by :class:`Conditioning`), leaving the safe output after a
silent plant (:meth:`silent`, then the next :meth:`answer`), and a controller (re)started
mid-run (the first answer at k > 0 starts every law at the measured operating point).

Polynomials follow the package convention (ascending powers of q⁻¹); the reference comes from
``scenario.reference_preview(k, te, lead)``.
"""

import math
from collections import deque

import numpy as np

from .rst import RuntimeLaw
from .simulate import seed_at_rest
from .switching import LawSwitcher

__all__ = ['Controller', 'Conditioning', 'CONDITION_PER_SAMPLE', 'HISTORY_DEFAULT',
           'HISTORY_MIN', 'RESTART_SEED_SAMPLES', 'GAP_MAX']

#: history samples a reload conditions its new laws on per loop sample (all laws together):
#: ≈ 0.3 ms of Python, so a reload never holds up a sample even at Te = 1 ms
CONDITION_PER_SAMPLE = 32
#: samples of (k, u, y) history a restart seeds, and the least history ever kept
RESTART_SEED_SAMPLES, HISTORY_MIN = 64, 16
#: default length of the (k, u, y) history [samples]
HISTORY_DEFAULT = 1000
#: the most lost samples the laws are advanced through one by one (real time, ≈ 2.5 ms of
#: Python for all four laws); after a longer gap every law starts anew at the operating point
#: (the held command and the measured y), as a restarted controller does (≈ 20 ms, once)
GAP_MAX = 50


class Conditioning:
    """New runtime laws brought up to the present on the controller's history, a slice per
    sample: the same recursion as :meth:`RuntimeLaw.condition` (seeded on the oldest sample,
    then tracking the applied u and measured y of every later one), spread over samples.
    ``prepare(law)``: what each law needs before it joins (its tracking map: one law per
    sample once all have caught up)."""

    def __init__(self, laws, history, scenario, te, per_sample=CONDITION_PER_SAMPLE,
                 prepare=None):
        self.laws, self.scenario, self.te = dict(laws), scenario, te
        self.per_sample = max(1, int(per_sample))
        self._next = {n: history[0][0] for n in self.laws}   # next history sample per law
        self._seeded = set()
        self._unprepared = list(self.laws) if prepare is not None else []
        self._prepare = prepare

    def advance(self, history):
        """Condition on up to ``per_sample`` history samples (a law that has caught up takes
        each new sample besides), then prepare one law per sample; True once every law has
        seen the newest sample and is prepared."""
        newest, oldest = history[-1][0], history[0][0]
        budget = self.per_sample
        for name, rt in self.laws.items():
            k = max(self._next[name], oldest)          # (older samples have gone)
            lag = newest - k + 1
            n = lag if lag <= 1 else min(lag, budget)
            if n <= 0:
                continue
            if lag > 1:
                budget -= n
            first = len(history) - lag
            for i in range(first, first + n):
                kk, u, y = history[i]
                w = self.scenario.reference_preview(kk, self.te, rt.lead)
                if name in self._seeded:
                    rt.track(y, w, u)
                else:                                  # the oldest sample: at rest on it
                    rt.condition([u], [y], [w])
                    self._seeded.add(name)
            self._next[name] = k + n
        if not all(k > newest for k in self._next.values()):
            return False
        if self._unprepared:
            self._prepare(self.laws[self._unprepared.pop(0)])
            return False
        return True


class Controller:
    """Served laws, their switcher and the loop's history (see module docstring).

    Parameters
    ----------
    scenario : rgpc_ros.core.simulate.Scenario
        Gives the reference w(k + lead).
    te : float
        Sample time [s].
    limits : dict
        ``u_min``, ``u_max``, ``du_max`` of every runtime law.
    history_samples : int
        Samples of (k, u, y) kept to condition reloaded laws (at least HISTORY_MIN).
    """

    def __init__(self, scenario, te, limits, history_samples=HISTORY_DEFAULT):
        self.scenario, self.te, self.limits = scenario, float(te), dict(limits)
        self.history = deque(maxlen=max(HISTORY_MIN, int(history_samples)))
        self.specs = {}                # law → runtime spec
        self.law_name = None           # the law asked for
        self.switcher = None           # LawSwitcher, once a law runs
        self.incoming = None           # reloaded laws being conditioned (Conditioning)
        self.swapped_in = ()           # laws of a reload put in place at the last answer
        self.last_k = -1               # the last sample answered
        self._resume_from = None       # safe output commanded while the plant was silent
        self.counts = {'bad_measurements': 0, 'missed_measurements': 0,
                       'applied_corrections': 0, 'restarts': 0, 'new_runs': 0}

    # -- laws ---------------------------------------------------------------------------------
    @property
    def running(self):
        """Whether a law drives the output (a law was started)."""
        return self.switcher is not None

    @property
    def law(self):
        """The RuntimeLaw driving the actuator, or None."""
        return self.switcher.law if self.switcher is not None else None

    def load(self, specs, law_name=None):
        """Take the served ``specs`` (law → runtime spec).  Before any law runs, start
        ``law_name`` when it is served (True: it runs now).  Later, the laws whose spec
        changed are rebuilt and conditioned on the history a slice per sample; once caught up
        they replace the old ones at one sample boundary (:attr:`swapped_in`), the running one
        handing over through the blend."""
        old_specs, self.specs = self.specs, dict(specs)
        if self.switcher is None:
            name = law_name if law_name is not None else self.law_name
            if name in self.specs:
                self._start(name)
                return True
            self.law_name = name
            return False
        sw = self.switcher
        for n in [n for n in sw.laws if n not in self.specs and n != self.law_name]:
            del sw.laws[n]
        changed = [n for n, spec in self.specs.items()
                   if spec != old_specs.get(n) or n not in sw.laws]
        if not self.history:
            for n in changed:
                sw.replace(n, self._conditioned(n))
        else:
            self.incoming = Conditioning({n: self._build(n) for n in changed}, self.history,
                                         self.scenario, self.te, prepare=sw.prepare)
        return False

    def switch(self, name):
        """Make ``name`` (a served law) the one driving the actuator: bumpless, through the
        blend; the first law started when none runs yet."""
        if self.switcher is None:
            self._start(name)
        else:
            self.switcher.switch(name)
            self.law_name = name

    def _start(self, name, transfer_from=None):
        """Every served law anew (at rest, or conditioned on the history), ``name`` driving;
        ``transfer_from``: blend from that constant command (a restart mid-run)."""
        self.switcher = LawSwitcher({n: self._conditioned(n) for n in self.specs}, name)
        if transfer_from is not None:
            self.switcher.transfer_from(transfer_from)
        self.law_name = name

    def _build(self, name):
        return RuntimeLaw.from_spec(self.specs[name], name=name, **self.limits)

    def _conditioned(self, name):
        """A fresh runtime law for ``name``, its memory conditioned on the history of applied
        u and measured y (at rest when there is none)."""
        rt = self._build(name)
        if self.history:
            ks = [h[0] for h in self.history]
            k_next = ks[-1] + 1
            n = len(ks)
            w_hist = self.scenario.reference_preview(np.arange(k_next - n, k_next), self.te,
                                                     rt.lead)
            rt.condition([h[1] for h in self.history], [h[2] for h in self.history], w_hist)
        else:
            seed_at_rest(rt, self.scenario, self.te, rt.lead)
        return rt

    # -- one sample ---------------------------------------------------------------------------
    def new_run(self):
        """The plant started a new run (it restarted: stamps back to k = 0, at rest): the
        history and the last sample are forgotten and every law starts anew at rest, the law
        asked for driving — as a controller started with the run."""
        self.history.clear()
        self.last_k, self._resume_from, self.incoming = -1, None, None
        if self.switcher is not None:
            self._start(self.law_name)
        self.counts['new_runs'] += 1

    def silent(self, u_safe):
        """The plant is silent and the actuator is told ``u_safe`` (once per silence): every
        law is conditioned on it, and the next :meth:`answer` blends away from it."""
        if self.switcher is not None and self._resume_from is None:
            self.switcher.applied(u_safe)
        self._resume_from = float(u_safe)

    def track(self, k, y, u_held):
        """Sample ``k`` while the controller does not command (a lifecycle node inactive):
        the actuator holds ``u_held``, every law runs in observer form on the measured y with
        that command applied (a bad y: advanced with it held), nothing is sent — so their
        memory is the plant's when commanding resumes, however long it stopped and whatever
        the plant did meanwhile; the next :meth:`answer` blends away from ``u_held``."""
        sw = self.switcher
        if sw is None:
            return
        gap = k - 1 - self.last_k if self.last_k >= 0 else 0
        for _ in range(min(max(gap, 0), GAP_MAX)):
            sw.hold(u_held)                    # samples lost on the way: u_held meanwhile
        if math.isfinite(y):
            sw.track(y, lambda lead: self.scenario.reference_preview(k, self.te, lead), u_held)
        else:
            sw.hold(u_held)
            y = sw.law.last_y
        self.history.append((k, float(u_held), y))
        self.last_k, self._resume_from = k, float(u_held)

    def answer(self, k, y, u_held=math.nan):
        """u(k) for measurement ``y`` at sample ``k`` (NaN: hold the last command);
        ``u_held``: the command u(k − 1) the plant reports it held (NaN: unknown)."""
        self.swapped_in = ()
        sw = self.switcher
        gap = k - 1 - self.last_k
        if self.last_k >= 0 and gap > GAP_MAX and math.isfinite(y):
            # a long silence (a partition, a frozen controller): the laws' memory is of another
            # time, so they start anew at the operating point, from the command held
            self.counts['missed_measurements'] += gap
            self.history.clear()
        if not self.history and k > 0:
            # (re)started mid-run: the laws start at the operating point (the held command
            # u(k−1) is in the measurement) and the command blends from the held one
            u_prev = u_held if math.isfinite(u_held) else 0.0
            if math.isfinite(y):
                n = min(RESTART_SEED_SAMPLES, self.history.maxlen)
                self.history.extend((k - n + j, u_prev, y) for j in range(n))
                self._start(self.law_name, transfer_from=u_prev)
                sw = self.switcher
                self.counts['restarts'] += 1
        elif self._resume_from is not None:
            # leaving the safe output: from what the actuator holds, through the blend
            sw.resume(u_held if math.isfinite(u_held) else self._resume_from)
        elif self.last_k >= 0:
            # real time: what the actuator really held, and the samples whose measurement was
            # lost on the way.  The laws learn the command the plant reports it held (a late
            # command is not applied) and advance through the missing samples with it, so
            # their memory and time base stay the plant's; a steady lateness would otherwise
            # act as a delay, lost samples as a faster clock, neither designed for.  In
            # lock-step neither happens (the command is exact, no sample is skipped).
            held = u_held if math.isfinite(u_held) else sw.law.last_u
            corrected, advanced = sw.advance_through_gap(held, gap if gap <= GAP_MAX else 0)
            self.counts['applied_corrections'] += corrected
            self.counts['missed_measurements'] += advanced
        self._resume_from = None
        if math.isfinite(y):
            u = sw.step(y, lambda lead: self.scenario.reference_preview(k, self.te, lead))
        else:
            self.counts['bad_measurements'] += 1
            u = sw.hold(sw.law.last_u)
            y = sw.law.last_y
        self.history.append((k, u, y))
        self.last_k = k
        if self.incoming is not None and self.incoming.advance(self.history):
            for n, rt in self.incoming.laws.items():
                sw.replace(n, rt)
            self.swapped_in = tuple(self.incoming.laws)
            self.incoming = None
        return u
