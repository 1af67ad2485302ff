"""The main job end to end on a short horizon: recordings, report sections, figures."""

import os
import subprocess
import sys

import pytest

from ros_helpers import process_env

pytestmark = pytest.mark.timeout(240)


def test_demo_end_to_end(tmp_path):
    env = process_env()
    p = subprocess.run([sys.executable, '-m', 'rgpc_ros.cli.demo', '--out', str(tmp_path),
                        '--duration', '3.0'], capture_output=True, text=True, env=env,
                       timeout=200)
    assert p.returncode == 0, p.stderr[-3000:]
    (run,) = list(tmp_path.iterdir())
    names = sorted(os.listdir(run))
    for law in ('primary', 'robustified', 'robustified_integral', 'hinf'):
        assert f'{law}.mcap' in names
    for fig in ('fig3_stability_robustness.png', 'fig4_nominal_performance.png',
                'fig5_outputs.png', 'fig6_control.png', 'fig7_integral_time_tradeoff.png'):
        assert fig in names
    md = (run / 'report.md').read_text()
    for section in ('## Runs', '## Table 1', '## Frequency domain', "## Does the paper's claim",
                    '## Integral time constant', '## Figures'):
        assert section in md
    assert '❌' not in md, md
    assert 'report:' in p.stdout and '| max u²(t) |' in p.stdout
