"""What the actuator holds when the commands stop (``timeout_action: hold_mean``): the
operating point of the last second's commands, :func:`rgpc_ros.core.plant.operating_point`.

Reference: the paper's loop in steady state after the load step holds y = w = 1 against the
output load d = 0.35, so its operating point is u = (w − d)/G(0) with G(0) = 9000/1000 = 9
(Eq. (23)) — from the plant's DC gain, not from the code under test."""

import numpy as np
import pytest

from rgpc_ros.core import design_all, scenario_from, shipped_params, simulate
from rgpc_ros.core.plant import operating_point

pytestmark = pytest.mark.timeout(120)


def test_operating_point_of_a_constant_and_of_one_command():
    assert operating_point([0.3] * 100) == pytest.approx(0.3, abs=1e-15)
    assert operating_point([2.5]) == 2.5
    with pytest.raises(ValueError):
        operating_point([])


def test_the_held_command_of_the_noisy_robustified_law_is_its_operating_point():
    # the paper's robustified law under the paper's noise: u swings with a standard deviation
    # of about 3 around 0.072; the value held from the last second at any instant must be the
    # operating point, within 0.005 (0.045 in y once held at the plant's gain of 9) — the
    # plain mean of the same second was 0.004 … 0.137 over these instants (y ±0.6)
    p = shipped_params('paper.yaml')
    p['scenario.duration'] = 12.0
    d = design_all(p)
    sc = scenario_from(p)
    sig = simulate(d.laws['robustified'], d.plant, d.te, sc)
    u_ss = (1.0 - 0.35) / 9.0
    window = int(round(1.0 / d.te))
    instants = range(400, len(sig.u), 17)      # from 1.5 s after the noise starts
    held = np.array([operating_point(sig.u[k - window:k]) for k in instants])
    plain = np.array([np.mean(sig.u[k - window:k]) for k in instants])
    assert np.std(sig.u[400:]) > 2.0            # the swing the hold must not pass on
    assert np.max(np.abs(held - u_ss)) < 0.005, np.max(np.abs(held - u_ss))
    assert np.max(np.abs(plain - u_ss)) > 0.02   # the plain mean would not do (the old hold)
