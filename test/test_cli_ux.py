"""What a user of `rgpc` sees around the numbers (issue 16, item 7; issue 14, interfaces):
--version, `rgpc params`, did-you-mean, YAML errors with line and column, the horizon note
when Te changes, one default configuration for every command."""

import json
import re

import pytest

from rgpc_ros import cli
from rgpc_ros.core.config import FIELDS
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(120)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(['--version'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith('rgpc ') and out.split()[1][0].isdigit()


def test_params_lists_every_field_with_type_default_range_meaning(rgpc):
    code, out, _ = rgpc('params', '--json')
    rows = {r['name']: r for r in json.loads(out)['parameters']}
    assert code == 0 and set(rows) == {f.name for f in FIELDS}
    n2 = rows['gpc.n2']
    assert n2['type'] == 'integer' and n2['default'] == 6 and n2['range'] == [1, 1000]
    assert rows['hinf.domain']['range'] == ['sampled', 'continuous']
    assert all(r['meaning'] for r in rows.values())
    code, text, _ = rgpc('params')
    assert code == 0 and 'gpc.lambda' in text and 'in [1, 1000]' in text


def test_misspelled_name_gets_a_suggestion(rgpc):
    code, _, err = rgpc('design', '--set', 'gpc.lamda=0.1')
    assert code == 2 and 'did you mean gpc.lambda?' in err


def test_yaml_error_names_line_and_column(tmp_path, rgpc):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    gpc: {n2: 6\n    x: 1\n')
    code, _, err = rgpc('design', '--params', str(bad))
    assert code == 2 and f'{bad}:4:6: not valid YAML' in err
    assert len(err.strip().splitlines()) == 1


def test_changing_te_notes_the_horizon(rgpc):
    code, _, err = rgpc('simulate', '--set', 'plant.te=0.005', '--set',
                       'scenario.duration=0.5', '--law', 'primary')
    # the halved horizon does not even stabilize: the note says why and what keeps it
    assert 'N2·Te from 60 ms to 30 ms; --set gpc.n2=12 keeps it' in err
    assert code == 2 and 'does not stabilize' in err
    code, _, err = rgpc('simulate', '--set', 'plant.te=0.005', '--set', 'gpc.n2=12',
                       '--set', 'scenario.duration=0.5', '--law', 'primary')
    assert code == 0 and 'note' not in err


def test_every_command_reads_the_same_default_configuration():
    ap = cli.build_parser()
    for cmd in ('design', 'analyze', 'simulate'):
        assert ap.parse_args([cmd]).params == config_path(cli.DEFAULT_PARAMS)
    assert ap.parse_args(['report', '--out', 'x']).params == config_path(cli.DEFAULT_PARAMS)


def test_params_shows_the_value_that_runs_beside_the_default(rgpc):
    """paper.yaml (the default file) sets model.extra_delay = 1, the table default is 0:
    `rgpc params` shows what runs without --params, and follows --params / --set."""
    code, out, _ = rgpc('params', '--json')
    rows = {r['name']: r for r in json.loads(out)['parameters']}
    assert rows['model.extra_delay']['default'] == 0 and rows['model.extra_delay']['value'] == 1
    code, out, _ = rgpc('params', '--json', '--params', config_path('default.yaml'),
                       '--set', 'gpc.lambda=0.5')
    rows = {r['name']: r for r in json.loads(out)['parameters']}
    assert rows['model.extra_delay']['value'] == 0 and rows['gpc.lambda']['value'] == 0.5
    code, text, _ = rgpc('params')
    line = next(ln for ln in text.splitlines() if ln.startswith('model.extra_delay'))
    assert '1 (default 0)' in line


def test_export_without_out_is_refused_before_designing(rgpc, monkeypatch):
    def no_design(p):
        raise AssertionError('designed before refusing')
    monkeypatch.setattr(cli, 'design_all', no_design)
    code, _, err = rgpc('design', '--export', 'json')
    assert code == 2 and '--export needs --out FILE' in err


def test_a_report_directory_that_cannot_be_made_is_refused_before_designing(rgpc, monkeypatch,
                                                                           tmp_path):
    def no_design(p):
        raise AssertionError('designed before refusing')
    monkeypatch.setattr(cli, 'design_all', no_design)
    blocker = tmp_path / 'a_file'
    blocker.write_text('')
    code, _, err = rgpc('report', '--out', str(blocker / 'report'))
    assert code == 2 and f'--out {blocker / "report"}: cannot create' in err
    assert len(err.strip().splitlines()) == 1


def test_the_primary_verdict_claims_no_hinf_bound(rgpc):
    """The primary GPC is designed without W1, W3: its verdict says so and shows the bounds
    it misses, instead of 'spec met' (paper.yaml: max |W3·Sc| = 31.7, the two-delay design
    model on the one-delay plant)."""
    code, text, _ = rgpc('design')
    block = text.split('[primary]')[1].split('\n[')[0]
    verdict = next(ln for ln in block.splitlines() if 'verdict:' in ln)
    assert 'no H∞ bound claimed' in verdict and 'spec met' not in verdict
    assert float(re.search(r'max \|W3·Sc\| ([\d.]+)', verdict).group(1)) > 1
    hinf = text.split('[hinf]')[1].split('\n[')[0]
    assert 'spec met (stable, mixed peak ≤ γ)' in hinf


def test_a_backwards_denominator_gets_a_hint(rgpc):
    code, _, err = rgpc('design', '--set', 'plant.den=[1000.0, 700.0, 30.0, 1.0]')
    assert code == 2
    assert 'plant.den is read in descending powers of s' in err
    assert 'write [1.0, 30.0, 700.0, 1000.0]' in err
