"""The robustness sweep agrees with the robust-stability theorem and with pole checks."""

import numpy as np
import pytest

from rgpc_ros.core.analysis import closed_loop_poles
from rgpc_ros.core.plant import ContinuousPlant, discretize
from rgpc_ros.core.robustness import sweep

pytestmark = pytest.mark.timeout(120)


def test_robustified_laws_stable_for_every_plant_in_the_bound(paper_design):
    d = paper_design
    for name in ('robustified', 'robustified_integral', 'hinf'):
        res = sweep(d.laws[name], d.model, d.weights, n=2000)
        assert res['fraction_stable'] == 1.0, name     # ‖W3·Sc‖∞ < 1 ⇒ robust stability
    res = sweep(d.laws['primary'], d.model, d.weights, n=2000)
    assert res['fraction_stable'] < 0.99                 # ‖W3·Sc0‖∞ = 31.7: some plants lost


def test_sweep_verdict_matches_closed_loop_poles(paper_design):
    # independent check: ZOH-sample each perturbed plant G(1 + W3·δ) and compute its poles
    d = paper_design
    law = d.laws['primary']
    rng = np.random.default_rng(0)
    g, w3 = d.plant, d.weights.w3
    agree = 0
    for _ in range(40):
        r, a = rng.uniform(-1, 1), 10 ** rng.uniform(-1, 3)
        num = np.polymul(g.num, np.polyadd(np.polymul(w3.den, [1, a]),
                                           r * np.polymul(w3.num, [-1, a])))
        den = np.polymul(g.den, np.polymul(w3.den, [1, a]))
        mp = discretize(ContinuousPlant.from_lists(num, den), d.te)
        pole_stable = np.max(np.abs(closed_loop_poles(law, mp))) < 1
        # the same δ through the vectorized sweep: one plant with these r, a
        from rgpc_ros.core.analysis import frequency_grid, loop_responses
        from rgpc_ros.core.statespace import warp
        w = frequency_grid(d.te, 4000)
        resp = loop_responses(law, d.model, w, d.weights)
        s = 1j * warp(w, d.te)
        f = 1 + r * (a - s) / (a + s) * resp['W3'] * resp['Sc']
        ph = np.unwrap(np.angle(f))
        sweep_stable = round((ph[-1] - ph[0]) / np.pi) == 0
        agree += pole_stable == sweep_stable
    # the ZOH of the perturbed continuous plant differs slightly from the warped-axis model
    assert agree >= 36
