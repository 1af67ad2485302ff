"""The robustness sweep agrees with the robust-stability theorem and with pole checks."""

import numpy as np
import pytest

from rgpc_ros.core.analysis import closed_loop_poles, frequency_grid, loop_responses
from rgpc_ros.core.plant import discretize
from rgpc_ros.core.robustness import perturbed_plant, sweep
from rgpc_ros.core.statespace import warp

pytestmark = pytest.mark.timeout(120)


def test_robustified_laws_stable_for_every_plant_in_the_bound(paper_design):
    d = paper_design
    for name in ('robustified', 'robustified_integral', 'hinf'):
        res = sweep(d.laws[name], d.sampled_plant, d.weights, n=2000)
        assert res['fraction_stable'] == 1.0, name     # ‖W3·Sc‖∞ < 1 ⇒ robust stability
    # ‖W3·Sc0‖∞ = 31.7: plants lost — README (Performance): "stable: primary 17 %" of the
    # 10 000 plants of the seeded sweep (the pole check below says the verdicts are right)
    res = sweep(d.laws['primary'], d.sampled_plant, d.weights, n=10000)
    assert round(100 * res['fraction_stable']) == 17, res['fraction_stable']


def test_sweep_verdict_matches_closed_loop_poles(paper_design):
    # independent check: ZOH-sample each perturbed plant G(1 + W3·δ) and compute its poles
    d = paper_design
    law = d.laws['primary']
    rng = np.random.default_rng(0)
    w = frequency_grid(d.te, 4000)
    resp = loop_responses(law, d.sampled_plant, w, d.weights)
    s = 1j * warp(w, d.te)
    agree = 0
    for _ in range(40):
        r, a = rng.uniform(-1, 1), 10 ** rng.uniform(-1, 3)
        mp = discretize(perturbed_plant(d.plant, d.weights.w3, r, a), d.te)
        pole_stable = np.max(np.abs(closed_loop_poles(law, mp))) < 1
        # the same δ through the sweep's winding-number test: one plant with these r, a
        f = 1 + r * (a - s) / (a + s) * resp['W3'] * resp['Sc']
        ph = np.unwrap(np.angle(f))
        sweep_stable = round((ph[-1] - ph[0]) / np.pi) == 0
        agree += pole_stable == sweep_stable
    # the ZOH of the perturbed continuous plant differs slightly from the warped-axis model
    assert agree >= 36
