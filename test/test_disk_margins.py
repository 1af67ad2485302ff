"""Disk margins (python-control's ``disk_margins``, balanced: skew 0) in the law's verdict,
``rgpc analyze``, ``rgpc design`` and the report, against an independent computation.

The reference: α = min over ω of 2|1 + L|/|1 − L| (= 1/|S − ½|, Seiler, Packard & Gahinet,
IEEE CSM 2020, skew σ = 0), with L evaluated from the law as it runs
(:func:`rgpc_ros.core.analysis.loop_responses`: Youla form, primary RST plus Q — not the
state-space realization python-control is given) on a dense grid, refined by scipy's bounded
scalar minimizer; the disk gain margin (1 + α/2)/(1 − α/2) and the disk phase margin
2·arctan(α/2) from that α by the paper's formulas."""

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from rgpc_ros.core.analysis import frequency_grid, loop_responses
from rgpc_ros.core.verify import verify_law

pytestmark = pytest.mark.timeout(300)

LAWS = ('primary', 'robustified', 'robustified_integral', 'hinf')


def reference_disk_margin(law, model):
    """(α, ω) from 2|1 + L|/|1 − L| on 20 000 frequencies, refined between the neighbours."""
    def alpha(w):
        r = loop_responses(law, model, np.atleast_1d(w))
        L = r['G'] * r['K']
        return 2 * np.abs(1 + L) / np.abs(1 - L)
    w = frequency_grid(model.te, 20000)
    a = alpha(w)
    i = int(np.argmin(a))
    res = minimize_scalar(lambda x: float(alpha(x)[0]), bounds=(w[max(i - 1, 0)], w[i + 1]),
                          method='bounded', options={'xatol': 1e-9 * w[i]})
    return (float(res.fun), float(res.x)) if res.fun < a[i] else (float(a[i]), float(w[i]))


@pytest.mark.parametrize('name', LAWS)
def test_disk_margin_of_the_verdict_matches_the_independent_computation(paper_design, name):
    law = paper_design.laws[name]
    v = law.info['verdict']
    alpha, w_alpha = reference_disk_margin(law, paper_design.sampled_plant)
    # the verdict's grid (1200 points, python-control on 61 points around the minimum)
    assert v['disk_margin'] == pytest.approx(alpha, rel=1e-5)
    assert v['disk_margin_w'] == pytest.approx(w_alpha, rel=2e-3)
    gm = 20 * np.log10((1 + alpha / 2) / (1 - alpha / 2))
    assert v['disk_gain_margin_db'] == pytest.approx(gm, rel=1e-4)
    assert v['disk_phase_margin_deg'] == pytest.approx(np.degrees(2 * np.arctan(alpha / 2)),
                                                       rel=1e-4)
    # a disk margin is the more demanding: never above the classical margins
    assert v['disk_gain_margin_db'] <= min(abs(v['gain_margin_db']), 1e9) + 1e-9
    assert v['disk_phase_margin_deg'] <= abs(v['phase_margin_deg']) + 1e-9


def test_paper_values(paper_design):
    """Reference values (the independent computation above, on config/paper.yaml): the
    primary GPC's disk margin is small (its ‖Sd‖∞ = 6.86), the H∞-derived laws' large."""
    v = {n: paper_design.laws[n].info['verdict'] for n in LAWS}
    assert v['primary']['disk_margin'] == pytest.approx(0.1565, abs=2e-4)
    assert v['hinf']['disk_margin'] == pytest.approx(1.1312, abs=2e-4)
    assert v['robustified']['disk_margin'] == pytest.approx(v['hinf']['disk_margin'],
                                                            rel=1e-6)


def test_verify_law_on_another_grid_agrees(paper_design):
    law = paper_design.laws['robustified_integral']
    v = verify_law(law, paper_design.sampled_plant, paper_design.weights,
                   w=frequency_grid(paper_design.te, 4000))
    alpha = reference_disk_margin(law, paper_design.sampled_plant)[0]
    assert v['disk_margin'] == pytest.approx(alpha, rel=1e-6)


def test_rgpc_analyze_design_and_report_show_disk_margins(paper_design, tmp_path, rgpc):
    def out(*argv):
        code, text, err = rgpc(*argv)
        assert code == 0, err
        return text
    doc = json.loads(out('analyze', '--json'))
    for n in LAWS:
        assert doc['laws'][n]['disk_margin'] == pytest.approx(
            paper_design.laws[n].info['verdict']['disk_margin'], rel=1e-5)   # other grid
    text = out('analyze')
    assert 'disk margin α' in text and 'disk GM [±dB]' in text and 'disk PM [±deg]' in text
    design = out('design')
    alpha = paper_design.laws['hinf'].info['verdict']['disk_margin']
    assert f'disk margin α {alpha:.3f} (±' in design
    out('report', '--out', str(tmp_path), '--json')
    md = (tmp_path / 'report.md').read_text()
    assert '| disk margin α (at ω) | disk GM [±dB] | disk PM [±deg] |' in md
    assert f'| {alpha:.3f} (' in md
