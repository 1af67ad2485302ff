"""Monte-Carlo robustness sweep over perturbed plants inside the W3 uncertainty bound.

Perturbed plants G_p = G·(1 + W3·δ) with multiplicative uncertainty δ(s) = r·(a − s)/(a + s),
|r| < 1 (random), a log-uniform in [0.1, 1000] rad/s — stable, ‖δ‖∞ = |r| < 1 — read on the
warped axis like the weights.  For a loop that is nominally stable, 1 + L_p = (1 + L)(1 +
W3·δ·Sc), so G_p is stabilized iff the curve 1 + W3·δ·Sc(e^(jω)) does not encircle the
origin: that winding number, and the perturbed peaks ‖Sd_p‖∞ = max |Sd/(1 + W3δSc)|,
‖Sc_p‖∞ = max |Sc(1 + W3δ)/(1 + W3δSc)|, are computed vectorized over plants and frequencies.
"""

import numpy as np

from .analysis import frequency_grid, loop_responses
from .plant import ContinuousPlant
from .statespace import warp

__all__ = ['sweep', 'perturbed_plant']


def perturbed_plant(plant, w3, r, a):
    """The continuous plant G·(1 + W3·δ) for δ(s) = r·(a − s)/(a + s) (one plant of the
    sweep's family, |r| < 1, a in rad/s): G·(W3d·(a + s) + W3n·r·(a − s)) / (W3d·(a + s)),
    coefficients descending in s, with the dead time of ``plant``."""
    num = np.polymul(plant.num, np.polyadd(np.polymul(w3.den, [1, a]),
                                           r * np.polymul(w3.num, [-1, a])))
    den = np.polymul(plant.den, np.polymul(w3.den, [1, a]))
    return ContinuousPlant.from_lists(num, den, delay=plant.delay)


def sweep(law, model, weights, n=10000, seed=0, n_freq=800, chunk=1000, progress=None):
    """Fraction of perturbed plants stabilized and the perturbed peaks (dict of arrays).

    Parameters
    ----------
    law : Law
    model : SampledModel
        The nominal analysis plant.
    weights : Weights
        W3 bounds the multiplicative uncertainty of the perturbed plants.
    n : int
        Number of perturbed plants (δ drawn from ``numpy.random.default_rng(seed)``).
    n_freq, chunk : int
        Frequency grid size; plants evaluated per vectorized chunk.
    progress : callable, optional
        ``progress(done, n)`` after each chunk.

    Returns
    -------
    dict
        ``stable`` (bool per plant), ``sd_peak``, ``sc_peak`` (per plant) and
        ``fraction_stable``.

    Examples
    --------
    >>> from rgpc_ros.core import design_all, shipped_params
    >>> d = design_all(shipped_params('paper.yaml'))
    >>> sweep(d.laws['hinf'], d.sampled_plant, d.weights, n=200)['fraction_stable']   # ‖W3·Sc‖∞ < 1
    1.0
    """
    te = model.te
    w = frequency_grid(te, n_freq)
    r = loop_responses(law, model, w, weights)
    w3sc = r['W3'] * r['Sc']
    nu = warp(w, te)
    rng = np.random.default_rng(seed)
    stable = np.empty(n, dtype=bool)
    sd_peak = np.empty(n)
    sc_peak = np.empty(n)
    done = 0
    while done < n:
        m = min(chunk, n - done)
        rr = rng.uniform(-1, 1, m)[:, None]
        a = 10 ** rng.uniform(-1, 3, m)[:, None]
        s = 1j * nu[None, :]
        delta = rr * (a - s) / (a + s)
        f = 1 + delta * w3sc[None, :]
        # winding number over ω ∈ (−π/Te, π/Te): the curve is conjugate-symmetric, so twice
        # the phase change over (0, π/Te) — plus the closing from ω = 0 to the Nyquist point
        ph = np.unwrap(np.angle(f), axis=1)
        wind = np.round((ph[:, -1] - ph[:, 0]) / np.pi).astype(int)
        stable[done:done + m] = (wind == 0) & (np.min(np.abs(f), axis=1) > 1e-12)
        sd_peak[done:done + m] = np.max(np.abs(r['Sd'][None, :] / f), axis=1)
        sc_peak[done:done + m] = np.max(np.abs(r['Sc'][None, :] * (1 + r['W3'][None, :]
                                                                   * delta) / f), axis=1)
        done += m
        if progress:
            progress(done, n)
    return {'stable': stable, 'sd_peak': sd_peak, 'sc_peak': sc_peak,
            'fraction_stable': float(np.mean(stable))}
