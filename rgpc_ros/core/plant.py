"""Continuous plant, its sampled models and an exact zero-order-hold simulator.

Conventions
-----------
* Continuous transfer functions are given as ``num``, ``den`` in **descending powers of s**
  (the python-control / scipy.signal convention), time in seconds.
* Sampled models are returned as polynomials in **ascending powers of q⁻¹** (see
  :mod:`rgpc_ros.core.polynomials`) in the CARIMA form of the paper, Eq. (1) with C = 1::

      A(q⁻¹) y(t) = B(q⁻¹) u(t − 1)        i.e.  G(q⁻¹) = q⁻¹ B(q⁻¹) / A(q⁻¹)

  so ``B[0]`` multiplies u(t − 1).  Extra sample delays of a model appear as leading zeros
  of B.  ``A[0] = 1``.
* A dead time of the true plant is given in **whole samples** (``plant.delay``): the command
  computed at sample t acts on the plant over [(t + delay)·Te, (t + delay + 1)·Te).  It makes
  a biproper plant (numerator degree = denominator degree) usable in a sampled loop.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError
from .polynomials import as_poly, pshift, strip

__all__ = ['ContinuousPlant', 'SampledModel', 'discretize', 'ZOHSimulator', 'DISCRETIZATIONS',
           'operating_point']

#: the sampling methods of :func:`scipy.signal.cont2discrete` a design model may use
DISCRETIZATIONS = ('zoh', 'foh', 'tustin', 'bilinear', 'impulse', 'euler', 'backward_diff')


@dataclass(frozen=True)
class ContinuousPlant:
    """A continuous SISO transfer function num(s)/den(s), descending powers of s, with an
    input dead time of ``delay`` whole samples of the loop's sample time (0 = none).

    :meth:`freqresp` and :meth:`poles` are those of the rational part num/den; the dead time
    enters wherever the plant is sampled (:func:`discretize`, :class:`ZOHSimulator`).
    """

    num: np.ndarray
    den: np.ndarray
    delay: int = 0

    @classmethod
    def from_lists(cls, num, den, name='plant', delay=0):
        """Validate and build; the plant must be proper with a non-zero denominator and
        ``delay`` an integer ≥ 0 (samples)."""
        num = np.trim_zeros(as_poly(num, f'{name}.num'), 'f')
        den = np.trim_zeros(as_poly(den, f'{name}.den'), 'f')
        if den.size == 0:
            raise ConfigError(f'{name}.den: the denominator is zero')
        if num.size == 0:
            what = 'the plant has no gain' if name in ('plant', 'model') else \
                'a zero weight: give a non-zero numerator, or leave an optional weight empty'
            raise ConfigError(f'{name}.num: the numerator is zero ({what})')
        if num.size > den.size:
            raise ConfigError(f'{name}: improper transfer function (numerator degree '
                              f'{num.size - 1} > denominator degree {den.size - 1})')
        if isinstance(delay, bool) or int(delay) != delay or delay < 0:
            raise ConfigError(f'{name}.delay: expected an integer ≥ 0 (samples), got {delay!r}')
        return cls(num / den[0], den / den[0], int(delay))

    @classmethod
    def from_params(cls, p):
        """The true plant of validated flat parameters: ``plant.num``, ``plant.den``,
        ``plant.delay`` (a recording's parameters from before ``plant.delay`` mean none)."""
        return cls.from_lists(p['plant.num'], p['plant.den'], 'plant', p.get('plant.delay', 0))

    @property
    def strictly_proper(self):
        return self.num.size < self.den.size

    def freqresp(self, w):
        """Complex response at s = jω for w in rad/s."""
        s = 1j * np.asarray(w, dtype=float)
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def poles(self):
        return np.roots(self.den)


@dataclass(frozen=True)
class SampledModel:
    """q⁻¹·B/A with A monic, both ascending powers of q⁻¹, sample time te in s."""

    A: np.ndarray
    B: np.ndarray
    te: float

    @property
    def delay(self):
        """Total input delay in samples (1 + number of leading zeros of B)."""
        nz = np.flatnonzero(self.B)
        return 1 + (int(nz[0]) if nz.size else 0)

    @property
    def qB(self):
        """Numerator q⁻¹·B as one polynomial."""
        return pshift(self.B, 1)


def discretize(plant, te, method='zoh', extra_delay=0, field='plant'):
    """Sample a continuous plant into the CARIMA form q⁻¹B/A.

    Parameters
    ----------
    plant : ContinuousPlant
        Its dead time ``plant.delay`` (samples) is part of the sampled model.
    te : float
        Sample time in s (> 0).
    method : str
        Any method of :func:`scipy.signal.cont2discrete`; ``'zoh'`` is exact for a plant
        driven through a zero-order hold.
    extra_delay : int
        Whole-sample input delays (≥ 0) added to ``plant.delay``.
    field : {'plant', 'model'}
        Which configuration entry the plant comes from; it words the remedy of an error.

    Raises
    ------
    ConfigError
        When the sampled model has a direct feed-through (q⁰ term): a law that reads y(t)
        to compute u(t) cannot run on such a model.  The message names the change that
        removes it: ``plant.delay`` for a biproper true plant, ``model.discretization`` or
        ``model.extra_delay`` for a design model.
    """
    if not (np.isfinite(te) and te > 0):
        raise ConfigError(f'plant.te: sample time must be > 0 s, got {te!r}')
    if method not in DISCRETIZATIONS:
        raise ConfigError(f'model.discretization: unknown method {method!r}; '
                          f'allowed: {", ".join(DISCRETIZATIONS)}')
    if int(extra_delay) != extra_delay or extra_delay < 0:
        raise ConfigError(f'model.extra_delay: expected an integer ≥ 0, got {extra_delay!r}')
    from scipy import signal           # (seconds to import: only where it is used)
    numd, dend, _ = signal.cont2discrete((plant.num, plant.den), te, method=method)
    numd = np.atleast_2d(numd)[0]
    n = len(dend)
    numq = np.zeros(n)
    numq[n - len(numd):] = numd        # same length: descending z ≡ ascending q⁻¹
    a = np.asarray(dend, dtype=float)
    numq, a = numq / a[0], a / a[0]
    numq = pshift(numq, plant.delay + int(extra_delay))
    if abs(numq[0]) > 1e-14 * max(1.0, np.max(np.abs(numq))):
        raise ConfigError(_feedthrough_message(field, method, plant, numq[0]))
    return SampledModel(A=strip(a), B=strip(numq[1:]), te=float(te))


def _feedthrough_message(field, method, plant, d0):
    """Why a sampled model has a q⁰ term, and the one change that removes it."""
    head = (f'{field}: the {method} sample has a direct feed-through ({d0:.4g}·u(t)) but a '
            'sampled loop reads y(t) before it computes u(t)')
    if not plant.strictly_proper:
        remedy = ('set plant.delay ≥ 1 (the computation or transport delay the real loop '
                  'has) or give a strictly proper plant' if field == 'plant' else
                  'set model.extra_delay ≥ 1 or give a strictly proper model')
        return f'{head}: the {field} is biproper (numerator degree = denominator degree); {remedy}'
    return f"{head}: use model.discretization 'zoh' or set model.extra_delay ≥ 1"


class ZOHSimulator:
    """Exact zero-order-hold simulation of a continuous plant, one sample at a time.

    The state advances as x(k+1) = Ad x(k) + Bd u_a(k) with the acting command
    u_a(k) = u(k − delay) held over [k·te, (k+1)·te); the output y(k) = Cd x(k) + Dd u_a(k)
    is read before u(k) is given.  A biproper plant (Dd ≠ 0) therefore needs ``delay ≥ 1``.
    """

    def __init__(self, plant, te):
        if not plant.strictly_proper and plant.delay == 0:
            raise ConfigError('plant: a sampled loop needs a strictly proper plant or a dead '
                              'time: the plant is biproper (numerator degree = denominator '
                              'degree); set plant.delay ≥ 1')
        from scipy import signal       # (seconds to import: only where it is used)
        a, b, c, d = signal.tf2ss(plant.num, plant.den)
        ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), te, method='zoh')
        self.ad, self.bd, self.cd = ad, bd[:, 0], cd[0]
        self.dd = float(dd[0, 0])
        self.x = np.zeros(ad.shape[0])
        #: commands in transit, oldest first: u(k − delay) … u(k − 1)
        self.in_transit = deque([0.0] * plant.delay)

    def output(self):
        """Plant output y(k) for the current state (before the disturbance)."""
        y = float(self.cd @ self.x)
        if self.dd:
            y += self.dd * self.in_transit[0]
        return y

    def advance(self, u):
        """Give u(k) and move to the next sample instant (u acts ``delay`` samples later)."""
        if self.in_transit:
            self.in_transit.append(float(u))
            u = self.in_transit.popleft()
        self.x = self.ad @ self.x + self.bd * float(u)


def operating_point(commands):
    """The command that holds the loop's operating point, from the commands applied before
    (oldest first): their Hann-weighted mean (weights ``numpy.hanning(n + 2)[1:-1]``, summing
    to 1; one command gives itself).

    A noisy law's command swings far around its operating point (the paper's robustified law
    under the paper's noise: u standard deviation 3.3 around 0.072): a plain mean of the last
    second lets that swing through its sidelobes (standard deviation of the held value 0.026,
    i.e. ±0.2 in y at the plant's gain of 9 once held for seconds); the Hann window, whose
    sidelobes fall off 30 times faster, 0.0012 (offline, the paper's loop, 100 samples).
    """
    u = np.asarray(commands, dtype=float)
    if u.size == 0:
        raise ValueError('operating_point: no command applied yet')
    w = np.hanning(u.size + 2)[1:-1]
    return float(w @ u / w.sum())
