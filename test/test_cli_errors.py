"""The rgpc command's errors (issue 9): numbers YAML reads as strings, a plant zero at s = 0
caught by the A3 pre-check, a zero W1 numerator named as such, and an unexpected exception
as one line with its own exit code."""

import math

import pytest

from rgpc_ros import cli
from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(120)


def test_exponent_without_a_dot_is_a_number(monkeypatch):
    seen = {}
    monkeypatch.setattr(cli, 'validate', lambda flat: seen.update(flat) or validate(flat))
    args = cli.build_parser().parse_args(['design', '--set', 'plant.num=[1e-12]',
                                          '--set', 'gpc.lambda=4e-2', '--set', 'hinf.domain=1e3x'])
    with pytest.raises(Exception, match='hinf.domain'):
        cli._params(args)
    assert seen['plant.num'] == [1e-12] and seen['gpc.lambda'] == 0.04
    assert seen['hinf.domain'] == '1e3x'            # not a number: left a string


def test_plant_zero_at_s0_is_one_line(rgpc):
    # the primary GPC is checked first: its loop around a plant with no DC gain is
    # near-marginal (issue 16), refused in one line before any H∞ problem is set up
    code, _, err = rgpc('design', '--set', 'plant.num=[1.0, 0.0]')
    assert code == cli.EXIT_USER
    assert len(err.strip().splitlines()) == 1, err
    assert 'near-marginal' in err


def test_plant_zero_at_s0_is_caught_by_the_A3_check():
    # the H∞ problem's own pre-check on the same plant (2×1 P12: the zero every row shares)
    import numpy as np
    from rgpc_ros.core.errors import SingularProblemError
    from rgpc_ros.core.hinf import Weights, design_hinf
    from rgpc_ros.core.plant import ContinuousPlant, discretize
    p = validate(load_yaml(config_path('paper.yaml')))
    plant = ContinuousPlant.from_lists([1.0, 0.0], p['plant.den'])
    model = discretize(plant, p['plant.te'])
    w = Weights(w1=ContinuousPlant.from_lists(p['hinf.w1.num'], p['hinf.w1.den']),
                w3=ContinuousPlant.from_lists(p['hinf.w3.num'], p['hinf.w3.den']))
    with pytest.raises(SingularProblemError) as exc:
        design_hinf(plant, model, w, domain='sampled', axis_shift=0.0)
    msg = str(exc.value)
    assert 'P12 has a zero on the imaginary axis' in msg and 'assumption A3' in msg
    assert '\n' not in msg and np.isfinite(p['plant.te'])


def test_zero_w1_numerator_is_called_a_zero_weight(rgpc):
    code, _, err = rgpc('design', '--set', 'hinf.w1.num=[0.0]')
    assert code == cli.EXIT_USER
    assert 'hinf.w1.num: the numerator is zero (a zero weight' in err
    assert 'plant has no gain' not in err


def test_unexpected_exception_is_one_line_and_its_own_exit_code(rgpc, monkeypatch):
    def broken(p):
        raise ZeroDivisionError('float division by zero\nsecond line')
    monkeypatch.setattr(cli, 'design_all', broken)
    code, _, err = rgpc('design')
    assert code == cli.EXIT_INTERNAL != cli.EXIT_USER
    assert err.strip() == 'rgpc design: internal error: ZeroDivisionError: float division by zero'


def test_y_abs_max_is_a_configurable_field():
    p = validate(dict(load_yaml(config_path('paper.yaml')), **{'limits.y_abs_max': 50.0}))
    assert p['limits.y_abs_max'] == 50.0 and p['limits.u_abs_max'] == 1e6
    with pytest.raises(ValueError, match='limits.y_abs_max'):
        validate({'limits.y_abs_max': -1.0})
    assert math.isinf(validate({})['limits.u_max'])
