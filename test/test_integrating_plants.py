"""Integrating plants (issue 16, item 4): a hydraulic cylinder's position is an integrator.

The GPC needs nothing special.  Inside the H∞ problems the plant's pole at s = 0 (w = 0) is
moved to Re = −hinf.axis_pole_shift (default 0.01 rad/s) — reported in the law's info — and
all four laws are served and verified on the true, integrating plant: stable, |W1·Sd| < 1 and
|W3·Sc| < 1, the H∞-derived hinf/robustified within 1 % of their γ (the design's verdict, and
re-checked independently from what is served on python-control's ZOH sample of the true plant,
law_checks.py), and no steady error after the load step (noise off) for the laws with integral
action.
"""

import warnings

import numpy as np
import pytest

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, limits_from, scenario_from
from rgpc_ros.core.simulate import simulate
from rgpc_ros.paths import config_path

from law_checks import independent_check

CYLINDERS = {                       # integrator + one lag, + two lags, + a lightly damped mode
    'one lag': ([10.0], [0.05, 1.0, 0.0]),
    'two lags': ([200.0], [0.01, 0.3, 1.0, 0.0]),
    'damped mode': ([1.5e4], [1.0, 2 * 0.2 * 60.0, 3600.0, 0.0]),
}


def _design(num, den, **extra):
    flat = load_yaml(config_path('default.yaml'))
    flat.update({'plant.num': num, 'plant.den': den, 'scenario.noise.variance': 0.0,
                 'scenario.duration': 4.0, **extra})
    return design_all(validate(flat))


@pytest.mark.timeout(120)
@pytest.mark.parametrize('name', sorted(CYLINDERS))
def test_cylinder_laws_served_verified_and_without_steady_error(name):
    num, den = CYLINDERS[name]
    d = _design(num, den)
    for law in ('primary', 'hinf', 'robustified', 'robustified_integral'):
        assert law in d.laws, d.failures.get(law)
    shift = d.laws['hinf'].info['axis_pole_shift']
    assert shift['shift'] == 0.01 and abs(complex(*shift['poles'][0])) < 1e-5
    for n, law in d.laws.items():
        v = law.info['verdict']
        assert v['stable'] and v['closed_loop_pole_radius'] < 1
        assert v['spec_met'], n
        # independent of the design's verdict: the served law closed around python-control's
        # ZOH sample of the true integrating plant (as the plant sweep checks it)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            rad, peak, w1sd, w3sc = independent_check(d, n, num, den, d.te)
        assert rad < 1.0, (n, rad)
        if n in ('hinf', 'robustified'):
            assert peak <= 1.01 * law.info['gamma'], (n, peak)
        if n != 'primary':      # the robust bounds, on the true integrating plant
            assert w1sd < 1 and w3sc < 1, (n, w1sd, w3sc)
    p = d.params
    sc = scenario_from(p)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        for n, law in d.laws.items():
            s = simulate(law, d.plant, d.te, sc, limits_from(p))
            tail = s.t > sc.duration - 0.3
            err = np.max(np.abs(s.y[tail] - s.w[tail]))
            if n in ('primary', 'robustified_integral'):      # integral action: no error
                assert err < 1e-3, n
            else:
                # the H∞ law cancels the shifted pole: a mode at ≈ −0.01 rad/s remains on the
                # true plant and the last 0.2 % decays with τ ≈ 100 s (README, issue 16)
                assert err < 5e-3, n


def test_axis_poles_refused_with_a_reason_when_the_shift_is_off():
    num, den = CYLINDERS['one lag']
    d = _design(num, den, **{'hinf.axis_pole_shift': 0.0})
    assert 'primary' in d.laws and 'hinf' not in d.laws
    assert 'imaginary axis' in d.failures['hinf'] and '\n' not in d.failures['hinf']
    assert not set(d.laws) & set(d.failures)
