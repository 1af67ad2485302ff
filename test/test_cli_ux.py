"""What a user of `rgpc` sees around the numbers (issue 16, item 7; issue 14, interfaces):
--version, `rgpc params`, did-you-mean, YAML errors with line and column, the horizon note
when Te changes, one default configuration for every command."""

import io
import json

import pytest

from rgpc_ros import cli
from rgpc_ros.core.config import FIELDS
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(120)


def run(capsys, *argv):
    out = io.StringIO()
    code = cli.main(list(argv), out=out)
    return code, out.getvalue(), capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(['--version'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith('rgpc ') and out.split()[1][0].isdigit()


def test_params_lists_every_field_with_type_default_range_meaning(capsys):
    code, out, _ = run(capsys, 'params', '--json')
    rows = {r['name']: r for r in json.loads(out)['parameters']}
    assert code == 0 and set(rows) == {f.name for f in FIELDS}
    n2 = rows['gpc.n2']
    assert n2['type'] == 'integer' and n2['default'] == 6 and n2['range'] == [1, 1000]
    assert rows['hinf.domain']['range'] == ['sampled', 'continuous']
    assert all(r['meaning'] for r in rows.values())
    code, text, _ = run(capsys, 'params')
    assert code == 0 and 'gpc.lambda' in text and 'in [1, 1000]' in text


def test_misspelled_name_gets_a_suggestion(capsys):
    code, _, err = run(capsys, 'design', '--set', 'gpc.lamda=0.1')
    assert code == 2 and 'did you mean gpc.lambda?' in err


def test_yaml_error_names_line_and_column(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    gpc: {n2: 6\n    x: 1\n')
    code, _, err = run(capsys, 'design', '--params', str(bad))
    assert code == 2 and f'{bad}:4:6: not valid YAML' in err
    assert len(err.strip().splitlines()) == 1


def test_changing_te_notes_the_horizon(capsys):
    code, _, err = run(capsys, 'simulate', '--set', 'plant.te=0.005', '--set',
                       'scenario.duration=0.5', '--law', 'primary')
    # the halved horizon does not even stabilize: the note says why and what keeps it
    assert 'N2·Te from 60 ms to 30 ms; --set gpc.n2=12 keeps it' in err
    assert code == 2 and 'does not stabilize' in err
    code, _, err = run(capsys, 'simulate', '--set', 'plant.te=0.005', '--set', 'gpc.n2=12',
                       '--set', 'scenario.duration=0.5', '--law', 'primary')
    assert code == 0 and 'note' not in err


def test_every_command_reads_the_same_default_configuration():
    ap = cli.build_parser()
    for cmd in ('design', 'analyze', 'simulate'):
        assert ap.parse_args([cmd]).params == config_path(cli.DEFAULT_PARAMS)
    assert ap.parse_args(['report', '--out', 'x']).params == config_path(cli.DEFAULT_PARAMS)
