"""youla.integral_time: ρ derived from it, the default meets the issue's targets, and the
trade-off table behaves as theory says."""

import math

import pytest

from rgpc_ros.core.config import load_yaml, validate, youla_rho
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.errors import ConfigError
from rgpc_ros.core.tradeoff import integral_time_tradeoff, load_error_pct, tradeoff_markdown
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(300)


def test_rho_is_derived_from_the_integral_time_and_rho_overrides():
    p = validate({'youla.integral_time': 0.5})
    assert youla_rho(p) == (pytest.approx(math.exp(-0.01 / 0.5)), 'youla.integral_time')
    p = validate({'youla.integral_time': 0.5, 'youla.rho': 0.999})
    assert youla_rho(p) == (0.999, 'youla.rho')
    with pytest.raises(ConfigError, match='youla.rho = 0.3'):
        validate({'youla.rho': 0.3})
    with pytest.raises(ConfigError, match='youla.integral_time'):
        validate({'youla.integral_time': 0.0})


@pytest.mark.parametrize('cfg', ['paper.yaml', 'default.yaml'])
def test_default_integral_time_removes_the_load_error_within_the_bounds(cfg):
    # the targets: both weighted bounds below 1 at every grid frequency and
    # ≤ 0.01 % error 1 s after the load step in the paper's scenario
    p = validate(load_yaml(config_path(cfg)))
    d = design_all(p)
    law = d.laws['robustified_integral']
    a = d.analysis()['robustified_integral']
    assert a['w1sd_below_1_everywhere'] and a['w3sc_below_1_everywhere']
    assert a['max_tracking_difference'] < 1e-9
    err = load_error_pct(law, d.plant, d.te, scenario_from(p))
    assert err <= 0.01
    rep = law.info['q_reduction']
    assert rep['rho_source'] == 'youla.integral_time'
    assert rep['integral_time'] == pytest.approx(p['youla.integral_time'])
    # the slowest integral action at ρ = 0.999 (τ ≈ 10 s) misses the target by far
    slow = design_all(dict(p, **{'youla.rho': 0.999}))
    assert load_error_pct(slow.laws['robustified_integral'], d.plant, d.te,
                          scenario_from(p)) > 0.1


def test_tradeoff_is_monotone_where_theory_says(paper_design):
    # Faster integral action (smaller τ) pushes |Sd| down over a wider low-frequency band; by
    # Bode's sensitivity integral it must rise elsewhere (waterbed): the mixed peak and
    # max |W3·Sc| cannot fall as τ shrinks, while max |W1·Sd| (W1 weighs low frequencies,
    # W1(0) = 100) falls.  The load error 1 s after the step is carried by the slow mode
    # near ρ = exp(−Te/τ) once τ exceeds the fixed modes of the primary loop (slowest
    # 0.985, ≈ 0.66 s): above the default it grows with τ.  Below that no monotonicity is
    # claimed (measured: it grows again, the fixed modes dominate); max u² is set by the
    # reference transient, identical for every Youla law, so no claim either.
    rows = integral_time_tradeoff(paper_design, [0.5, 1.0, 2.0, 5.0])
    assert all('error' not in r for r in rows)
    for a, b in zip(rows, rows[1:]):               # τ increasing
        assert b['mixed_peak'] <= a['mixed_peak']
        assert b['w3sc_peak'] <= a['w3sc_peak']
        assert b['w1sd_peak'] >= a['w1sd_peak']
    tail = [r for r in rows if r['integral_time'] >= 1.0]
    for a, b in zip(tail, tail[1:]):
        assert b['load_error_pct'] >= a['load_error_pct']
    (dflt,) = [r for r in rows if r['default']]
    assert dflt['integral_time'] == 1.0 and dflt['bounds_met']
    assert dflt['load_error_pct'] <= 0.01
    md = tradeoff_markdown(rows)
    assert '**1 (default)**' in md and md.count('\n') == len(rows) + 1
