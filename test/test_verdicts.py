"""Verdicts a user gets when the specification or the tuning is off (issue 16, items 1, 5, 6):
a near-marginal primary refused with a hint on λ, a weight entered in ascending powers of s
named as a likely slip, γ ≥ 1 said in a warning."""

import warnings

import pytest

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all
from rgpc_ros.core.errors import DesignError
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(120)


def _flat(**extra):
    flat = load_yaml(config_path('default.yaml'))
    flat.update(extra)
    return flat


def test_near_marginal_primary_is_refused_with_a_lambda_hint():
    # DC gain 2.5e-5: λ = 0.04 swamps the GPC (pole radius 0.9999999, 99.99 % steady error)
    with pytest.raises(DesignError) as exc:
        design_all(validate(_flat(**{'plant.num': [1.0], 'plant.den': [1.0, 8.0, 4e4]})))
    msg = str(exc.value)
    assert 'near-marginal' in msg and 'gpc.lambda = 0.04' in msg and '\n' not in msg
    # the hint is right: λ lowered as it says, the same plant is served
    lam = float(msg.split('lower λ towards ')[1].split()[0])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        d = design_all(validate(_flat(**{'plant.num': [1.0], 'plant.den': [1.0, 8.0, 4e4],
                                         'gpc.lambda': lam})))
    assert d.laws['primary'].info['verdict']['stable']


def test_ascending_weight_is_named_as_a_likely_slip():
    f = _flat()
    f['hinf.w1.num'] = list(reversed(f['hinf.w1.num']))     # entered in ascending powers
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        d = design_all(validate(f))
    said = list(d.failures.values()) + [w for law in d.laws.values()
                                        for w in law.info['verdict']['warnings']]
    assert any('hint:' in s and 'ascending' in s for s in said), said
    assert 'hinf' not in d.laws or any('≥ 1' in w for w in
                                       d.laws['hinf'].info['verdict']['warnings'])


def test_gamma_at_least_one_is_a_warning():
    # weights asking for more than any law can give: W1 ten times the paper's
    f = _flat()
    f['hinf.w1.num'] = [10 * x for x in f['hinf.w1.num']]
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        d = design_all(validate(f))
    assert 'hinf' in d.laws, d.failures
    v = d.laws['hinf'].info['verdict']
    assert v['gamma'] >= 1 and any('≥ 1' in w for w in v['warnings']), v
