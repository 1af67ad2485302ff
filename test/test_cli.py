"""The rgpc command: JSON schema, errors as one line with exit code 2, report files."""

import io
import json
import os
import subprocess
import sys

import pytest

from rgpc_ros.cli import main
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(120)


def test_design_json_schema(rgpc):
    code, text, _ = rgpc('design', '--json')
    assert code == 0
    doc = json.loads(text)
    assert doc['te'] == 0.01
    assert set(doc['laws']) == {'primary', 'robustified', 'robustified_integral', 'hinf'}
    for law in doc['laws'].values():
        for key in ('R', 'S', 'T', 'lead', 'implemented'):
            assert key in law
        assert set(law['implemented']) >= {'R', 'S', 'T'}
    assert 'gamma' in doc['laws']['hinf']
    assert {'num', 'den'} <= set(doc['laws']['robustified']['Q'])
    assert doc['laws']['primary']['R'][0] == pytest.approx(155.853, abs=1e-3)


def test_analyze_and_simulate_json(rgpc):
    code, text, _ = rgpc('analyze', '--json', '--law', 'primary')
    assert code == 0 and 'sd_peak' in json.loads(text)['laws']['primary']
    code, text, _ = rgpc('simulate', '--json', '--law', 'hinf', '--set', 'scenario.duration=2.0')
    m = json.loads(text)['laws']['hinf']
    assert code == 0 and m['max_u2'] > 0


def test_simulate_csv(tmp_path, rgpc):
    path = tmp_path / 'run.csv'
    code, _, _ = rgpc('simulate', '--law', 'primary', '--csv', str(path),
                  '--set', 'scenario.duration=1.0')
    lines = path.read_text().splitlines()
    assert code == 0 and lines[0].startswith('t,w,d,eta,y_primary,u_primary')
    assert len(lines) == 1 + 101


@pytest.mark.parametrize('argv, fragment', [
    (['design', '--set', 'gpc.n2=0'], 'gpc.n2 = 0: allowed range is [1, 1000]'),
    (['design', '--set', 'plant.te=-1'], 'plant.te = -1'),
    (['design', '--set', 'gpc.lambda=abc'], 'gpc.lambda'),
    (['design', '--set', 'gpc.nn=3'], 'gpc.nn: unknown parameter'),
    (['design', '--params', '/nonexistent.yaml'], 'cannot read'),
    (['design', '--set', 'hinf.domain=continuous'], 'singular'),
    (['design', '--set', 'hinf.w1.den=[1.0, 0.0]', '--set', 'hinf.w1.num=[100.0]'],
     'hinf.w1: pole at s = 0'),
    (['simulate', '--law', 'pid'], "--law: invalid choice: 'pid'"),
    (['simulate', '--bogus'], 'unrecognized arguments: --bogus'),
])
def test_user_errors_exit_2_with_one_line(argv, fragment, capsys):
    code = main(argv, out=io.StringIO())
    err = capsys.readouterr().err
    assert code == 2
    assert fragment in err
    assert len(err.strip().splitlines()) == 1
    assert 'Traceback' not in err


def test_console_script_exit_code_and_no_traceback():
    exe = os.path.join(os.path.dirname(sys.executable), 'rgpc')
    p = subprocess.run([exe, 'design', '--set', 'gpc.nu=9'], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert 'gpc.nu = 9' in p.stderr and 'Traceback' not in p.stderr


def test_report_writes_figures_and_table(tmp_path, rgpc):
    code, text, _ = rgpc('report', '--out', str(tmp_path), '--json')
    doc = json.loads(text)
    assert code == 0
    names = sorted(os.path.basename(f) for f in doc['figures'])
    assert names == ['fig3_stability_robustness.png', 'fig4_nominal_performance.png',
                     'fig5_outputs.png', 'fig6_control.png', 'fig7_integral_time_tradeoff.png',
                     'fig8_loop_bode.png', 'fig9_nyquist.png']
    for f in doc['figures']:
        with open(f, 'rb') as fh:
            assert fh.read(8) == b'\x89PNG\r\n\x1a\n'
    md = (tmp_path / 'report.md').read_text()
    assert '## Table 1' in md and 'paper 6335' in md
    assert '## robustified_integral: integral time constant trade-off' in md
    assert '(default)**' in md and len(doc['integral_time_tradeoff']) >= 5
    assert '## Margins' in md and '| primary | 5.81' not in md      # paper plant: its own GM
    assert '## Effective parameters' in md and 'gpc.lambda: 0.04' in md


def test_report_on_another_plant_autoscales_and_prints_no_paper_values(tmp_path, rgpc):
    # a plant 1000× the paper's gain: u is 1000× smaller; the paper's digits do not apply
    code, text, _ = rgpc('report', '--out', str(tmp_path), '--json', '--params',
                     config_path('default.yaml'), '--set',
                     'plant.num=[9000000.0]', '--set', 'gpc.lambda=4e-8',
                     '--set', 'scenario.duration=2.0')
    assert code == 0, text
    md = (tmp_path / 'report.md').read_text()
    assert 'paper 6335' not in md and '(paper 1.04)' not in md
    import matplotlib.image as mpimg
    img = mpimg.imread(str(tmp_path / 'fig6_control.png'))
    assert img.std() > 0.01                     # the control signals are drawn, not empty


def test_shipped_configs_validate():
    from rgpc_ros.core.config import load_yaml, validate
    for name in ('paper.yaml', 'default.yaml'):
        p = validate(load_yaml(config_path(name)))
        assert p['plant.te'] == 0.01
