"""Identification excitation: a PRBS or a multisine, a function of the sample index only.

The same :class:`Excitation` drives the simulator, the controller node (``target:
reference``: added to the reference, closed loop under any served law) and the excitation
node (``target: command``: the command itself, open loop), so a lock-step run over ROS and
:func:`rgpc_ros.core.simulate.simulate` see the same signal sample for sample.

Conventions: sample k is at t = k·Te; the signal is zero before ``start`` and after
``start + length`` (``length`` 0 = to the end of the run).  ``band`` [rad/s] is the upper
edge of the excited band (0 = up to the Nyquist frequency π/Te):

* ``prbs`` — a maximum-length binary sequence (:func:`scipy.signal.max_len_seq`, initial
  register state from ``seed``) of levels ±amplitude, each bit held for
  p = max(1, floor(0.443·2π/(band·Te))) samples, so the −3 dB edge of its spectrum,
  0.443/(p·Te) Hz, lies at or above ``band``.
* ``multisine`` — a sum of equal-amplitude cosines on the grid 2π/(L·Te), up to ``band``,
  with Schroeder phases (low crest factor), scaled to a peak of ``amplitude``; L = the
  excited length in samples.
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .config import parameter_record, record_from

__all__ = ['Excitation', 'excitation_from', 'SHAPES', 'TARGETS']

SHAPES = ('none', 'prbs', 'multisine')
TARGETS = ('reference', 'command')


@dataclass(frozen=True)
@parameter_record('scenario.excitation.')
class Excitation:
    """See module docstring.  Times in s, ``band`` in rad/s.

    Its fields are the ``scenario.excitation.*`` parameters (``shape``, ``target``,
    ``amplitude``, ``band``, ``start``, ``length``, ``seed``; defaults and meanings in
    :data:`rgpc_ros.core.config.FIELDS`), then ``te`` and ``n_total``.
    """

    te: float = 0.01
    n_total: int = 0          #: samples of the run (used when ``length`` is 0)

    @property
    def active(self):
        return self.shape != 'none' and self.amplitude != 0.0

    @property
    def k0(self):
        return int(round(self.start / self.te))

    @property
    def n(self):
        """Excited samples."""
        if self.length > 0:
            return int(round(self.length / self.te))
        return max(self.n_total - self.k0, 0)

    @property
    def hold(self):
        """PRBS bit length in samples."""
        if self.band <= 0:
            return 1
        return max(1, int(np.floor(0.443 * 2 * np.pi / (self.band * self.te))))

    @cached_property
    def sequence(self):
        """The excited samples (length :attr:`n`)."""
        n = self.n
        if not self.active or n <= 0:
            return np.zeros(max(n, 0))
        if self.shape == 'prbs':
            p = self.hold
            bits = int(np.ceil(n / p))
            nbits = max(4, min(24, int(np.ceil(np.log2(bits + 1)))))
            rng = np.random.default_rng(self.seed)
            state = rng.integers(0, 2, nbits)
            if not state.any():
                state[0] = 1
            from scipy import signal   # (seconds to import: only where it is used)
            seq = signal.max_len_seq(nbits, state=state, length=bits)[0]
            return self.amplitude * (2.0 * np.repeat(seq, p)[:n] - 1.0)
        # multisine: Schroeder phases, peak-normalized
        w_max = np.pi / self.te if self.band <= 0 else min(self.band, np.pi / self.te)
        m = max(1, int(np.floor(w_max * n * self.te / (2 * np.pi))))
        m = min(m, n // 2 - 1) if n > 4 else 1
        kk = np.arange(1, m + 1)
        phase = -np.pi * kk * (kk - 1) / m
        t = np.arange(n)
        x = np.cos(2 * np.pi * np.outer(t, kk) / n + phase).sum(axis=1)
        return self.amplitude * x / np.max(np.abs(x))

    def at(self, k):
        """Value at sample k (int → float; array → array)."""
        seq = self.sequence
        if isinstance(k, (int, np.integer)):
            j = int(k) - self.k0
            return float(seq[j]) if 0 <= j < seq.size else 0.0
        j = np.asarray(k, dtype=int) - self.k0
        ok = (j >= 0) & (j < seq.size)
        out = np.zeros(j.shape)
        out[ok] = seq[j[ok]]
        return out

    def at_time(self, t):
        """Value at time(s) t (rounded to the sample grid)."""
        if np.isscalar(t):
            return self.at(int(round(float(t) / self.te)))
        return self.at(np.rint(np.asarray(t, float) / self.te).astype(int))


def excitation_from(p):
    """:class:`Excitation` from validated flat parameters (``scenario.excitation.*``)."""
    te = p['plant.te']
    return record_from(Excitation, p, te=te,
                       n_total=int(round(p['scenario.duration'] / te)) + 1)
