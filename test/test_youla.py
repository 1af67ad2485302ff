"""The two robustified laws against the paper's claims and the design notes' figures."""

import dataclasses

import numpy as np
import pytest

from rgpc_ros.core.analysis import frequency_grid, loop_responses
from rgpc_ros.core.config import validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.simulate import Scenario, simulate, table1_metrics

pytestmark = pytest.mark.timeout(120)


def test_primary_peaks_match_paper(paper_analysis):
    # Reference: the paper §5 and design notes §1 (6.86 / 5.93 at 158.7 rad/s; the paper's
    # 202.6 rad/s is the Tustin-warped value).
    a = paper_analysis['primary']
    assert a['sd_peak'] == pytest.approx(6.86, rel=0.01)
    assert a['sc_peak'] == pytest.approx(5.93, rel=0.01)
    assert a['sd_peak_w'] == pytest.approx(158.7, rel=0.01)
    assert a['sc_peak_w'] == pytest.approx(158.7, rel=0.01)
    assert a['sd_peak_w_warped'] == pytest.approx(202.6, rel=0.01)
    assert not a['w3sc_below_1_everywhere']       # the paper: robust stability violated


def test_robustified_keeps_tracking(paper_design):
    a = paper_design.analysis()['robustified']
    assert a['max_tracking_difference'] < 1e-9


def test_robustified_equals_hinf_sensitivities(paper_design):
    w = frequency_grid(paper_design.te, 800)
    r1 = loop_responses(paper_design.laws['robustified'], paper_design.sampled_plant, w)
    rh = loop_responses(paper_design.laws['hinf'], paper_design.sampled_plant, w)
    np.testing.assert_allclose(r1['Sd'], rh['Sd'], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(r1['Sc'], rh['Sc'], rtol=1e-6, atol=1e-9)


def test_robustified_meets_weights_everywhere(paper_analysis):
    a = paper_analysis['robustified']
    assert a['w1sd_below_1_everywhere'] and a['w3sc_below_1_everywhere']


def test_robustified_runtime_has_only_the_integrator_on_the_circle(paper_design):
    law = paper_design.laws['robustified']
    p = law.runtime_poles()
    on = np.abs(p) >= 1 - 1e-9
    assert np.all(np.abs(p[on] - 1.0) < 1e-9)      # only z = 1, the intended integrator
    assert np.sum(on) == 1
    # the paper's Q has its pole at z = 1: so does ours (drive 'eps' = Q′/Δ)
    assert law.q.drive == 'eps' and law.q.pole_radius() < 1


def test_robustified_implemented_law_cancels_delta(paper_design):
    law = paper_design.laws['robustified']
    assert any(abs(c - 1.0) < 1e-6 for c in law.cancelled)


def test_robustified_loses_integral_action_like_the_paper(paper_design, paper_params):
    sc = Scenario(duration=4.0, noise_variance=0.0)
    sig = simulate(paper_design.laws['robustified'], paper_design.plant, paper_design.te, sc)
    sig0 = simulate(paper_design.laws['primary'], paper_design.plant, paper_design.te, sc)
    before = sig.t < sc.disturbance_time
    # tracking identical to the primary law's, sample for sample (Youla invariance)
    assert np.max(np.abs(sig.y[before] - sig0.y[before])) < 1e-9
    m = table1_metrics(sig, sc)
    assert m['error_before_load_pct'] < 1e-3
    assert m['error_after_load_pct'] > 0.1          # a steady error remains after the load


def test_integral_law_meets_weights_and_design_notes_peak(paper_params):
    # Reference: design notes §2, exact loop peak 0.720 for the stable-Q route with
    # Δ′ = 1 − 0.999 q⁻¹ (the expert override; the default integral time is faster, see
    # test_integral_time.py).
    d = design_all(dict(paper_params, **{'youla.rho': 0.999}))
    a = d.analysis()['robustified_integral']
    assert a['w1sd_below_1_everywhere'] and a['w3sc_below_1_everywhere']
    assert a['mixed_peak'] <= 1.02 * 0.720
    assert a['max_tracking_difference'] < 1e-9
    assert a['sd_at_w_min'] < 2e-4                   # integral action: |Sd| → 0 at low ω


def test_integral_law_has_zero_steady_error_after_load(paper_design):
    sc = Scenario(duration=60.0, noise_variance=0.0)
    sig = simulate(paper_design.laws['robustified_integral'], paper_design.plant,
                   paper_design.te, sc)
    assert abs(sig.w[-1] - sig.y[-1]) < 1e-4
    # and the paper's law keeps its offset over the same horizon
    sig_p = simulate(paper_design.laws['robustified'], paper_design.plant, paper_design.te, sc)
    assert abs(sig_p.w[-1] - sig_p.y[-1]) > 1e-3


def test_q_reduction_reported(paper_design):
    rep = paper_design.q_report
    assert rep['order'] <= rep['order_full']
    assert rep['order'] == paper_design.params['youla.q_order']
    # the reduction's cost is measured, and small (design notes: order 10 loses nothing)
    assert abs(rep['mixed_peak_change']) < 0.01 * rep['mixed_peak_full']


def test_paper_time_domain_claims(paper_design, paper_params):
    sc = scenario_from(paper_params)
    m = {n: table1_metrics(simulate(law, paper_design.plant, paper_design.te, sc), sc)
         for n, law in paper_design.laws.items()}
    # tracking identical before the load step (Youla); noise band narrower; energy lower
    assert m['robustified']['overshoot_pct'] == pytest.approx(m['primary']['overshoot_pct'])
    for n in ('robustified', 'robustified_integral'):
        assert (m[n]['band_max'] - m[n]['band_min']) < 0.5 * (
            m['primary']['band_max'] - m['primary']['band_min'])
        assert m[n]['max_u2'] < 0.2 * m['primary']['max_u2']


def test_default_config_designs_every_law():
    d = design_all(validate({}))
    an = d.analysis()
    for name in ('robustified', 'robustified_integral'):
        assert an[name]['max_tracking_difference'] < 1e-9
        assert an[name]['stable']


@pytest.mark.parametrize('cfg', ['paper.yaml', 'default.yaml'])
def test_linear_simulation_equals_the_runtime_law(cfg):
    # the vectorized closed loop (lfilter, modal Q) against the per-sample runtime law
    from rgpc_ros.core.config import load_yaml
    from rgpc_ros.paths import config_path
    p = validate(load_yaml(config_path(cfg)))
    d = design_all(p)
    sc = scenario_from(p)
    for name, law in d.laws.items():
        a = simulate(law, d.plant, d.te, sc, method='exact')
        b = simulate(law, d.plant, d.te, sc, method='linear')
        assert np.max(np.abs(a.u - b.u)) <= 1e-9, name
        assert np.max(np.abs(a.y - b.y)) <= 1e-9, name
    with pytest.raises(ValueError, match='limits'):
        simulate(law, d.plant, d.te, sc, {'u_max': 1.0}, method='linear')


def test_table1_what_is_reproduced_and_what_is_not(paper_design, paper_params):
    """README "Agreement with the paper's Table 1", figure by figure (seed 0).

    Reproduced: the qualitative rows (tracking identical, band narrower, energy lower, a load
    error that remains for the paper's robustified law).  Not reproduced: the absolute values.
    References: the paper's legible Table 1 (PAPER_TABLE1); max u² 3875 (primary) and 213
    (Youla laws' reference transient) from the design notes' independent computation; the
    load error from DC gains alone: the robustified law's feedback is the H∞ controller K∞
    (same Sd), so its steady error after the 0.35 load step is 0.35 / (1 + G(1)·K∞(1)),
    G(1) = 9000/1000."""
    from rgpc_ros.core.report import PAPER_TABLE1
    d, sc = paper_design, scenario_from(paper_params)
    m = {n: table1_metrics(simulate(law, d.plant, d.te, sc), sc) for n, law in d.laws.items()}
    u2 = {n: m[n]['max_u2'] for n in m}
    assert u2['primary'] == pytest.approx(3875, rel=1e-3)
    assert u2['robustified'] == pytest.approx(213, rel=2e-3)
    paper = PAPER_TABLE1['max_u2']
    assert paper['primary'] / u2['primary'] > 1.5                    # 6335 vs 3875
    assert u2['robustified'] / paper['robustified'] > 7               # 213 vs 29.53
    assert u2['hinf'] / paper['hinf'] > 100                           # 1714 vs 12.74
    # the energy ratio primary / robustified: paper 215, here 18
    assert 15 < u2['primary'] / u2['robustified'] < 25
    rt = d.laws['hinf'].runtime()
    e_ss = 100 * 0.35 / (1 + 9.0 * sum(rt.R) / sum(rt.S))
    quiet = dataclasses.replace(sc, noise_variance=0.0, duration=30.0)
    s = simulate(d.laws['robustified'], d.plant, d.te, quiet)
    assert 100 * abs(s.w[-1] - s.y[-1]) == pytest.approx(e_ss, rel=1e-6)
    assert e_ss == pytest.approx(0.224, abs=5e-4)
    # what `rgpc simulate` reports, 1 s after the load: 0.219 %; the paper's 1.04 % is not
    assert m['robustified']['error_after_load_pct'] == pytest.approx(0.219, abs=1e-3)
    assert PAPER_TABLE1['error_after_load_pct']['robustified'] > 4 * e_ss
