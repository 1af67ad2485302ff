"""Reports from runs with gaps (real time: a late or missing sample is normal): the replay
names the gaps, every claim and figure uses the samples both signals have and says how many,
`rgpc replay` and `scripts/demo --real-time` end without a traceback."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from rgpc_ros.cli import main as rgpc
from rgpc_ros.io.recording import McapRecorder, read_messages, stamp_ns_of_cdr
from rgpc_ros.io.replay import load_run
from rgpc_ros.cli.demo import claims

from process_helpers import PAPER_FLAT, ROOT, node_env
from ros_helpers import record

pytestmark = pytest.mark.timeout(240)

TE_NS = 10_000_000


def copy_without(src, dst, drop):
    """Copy a recording, leaving out the messages of ``drop``: {topic: set of k}."""
    res = read_messages(str(src))
    rec = McapRecorder(str(dst), metadata=res.metadata['rgpc'])
    for topic, (schema, meta) in res.channels.items():
        rec.add_topic(topic, schema, meta['offered_qos_profiles'])
    for topic, _schema, log_ns, pub_ns, data in res.messages:
        k = round(stamp_ns_of_cdr(data) / TE_NS) if topic in drop else None
        if k is not None and k in drop[topic]:
            continue
        rec.write(topic, data, log_ns, pub_ns)
    rec.close()


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp('gaps')
    out = {}
    for law, drop in (('primary', {'/rgpc/command': {300}}),        # the last one, late
                      ('robustified', {'/rgpc/measurement': {120},
                                       '/rgpc/command': {200, 201, 202}})):
        full = d / f'{law}_full.mcap'
        record(full, dict(PAPER_FLAT, **{'scenario.duration': 3.0}), law)
        copy_without(full, d / f'{law}.mcap', drop)
        out[law] = (load_run(str(full)), load_run(str(d / f'{law}.mcap')))
    return out


def test_replay_names_the_gaps(runs):
    full, gapped = runs['robustified']
    assert full.complete and full.samples == full.expected == 301 and full.gap_text() == 'none'
    assert gapped.expected == 301 and gapped.samples == 301 - 4 and not gapped.complete
    assert gapped.missing == {'measurement': [120], 'command': [200, 201, 202]}
    assert gapped.gap_text() == 'measurement: 1 missing (k 120); command: 3 missing (k 200–202)'
    _, p = runs['primary']
    assert p.samples == 300 and p.missing['command'] == [300]
    # the samples kept are the full run's, at their own sample times
    keep = np.isin(np.round(full.signals.t / 0.01), np.round(gapped.signals.t / 0.01))
    assert np.array_equal(full.signals.y[keep], gapped.signals.y)
    # Table 1 from the gapped run: the same sample instants where none is missing
    mf, mg = full.metrics(), gapped.metrics()
    for key in ('error_before_load_pct', 'error_after_load_pct', 'max_u2'):
        assert mg[key] == pytest.approx(mf[key], rel=1e-12), key


def test_claims_on_runs_with_gaps(runs, paper_analysis):
    gapped = {n: g for n, (_f, g) in runs.items()}
    full = {n: f for n, (f, _g) in runs.items()}
    cl = {text: (ok, ev) for text, ok, ev in claims(paper_analysis, gapped)}
    ref = {text: (ok, ev) for text, ok, ev in claims(paper_analysis, full)}
    ok, ev = cl['robustified: tracking identical to the primary GPC']
    assert ok, ev
    assert 'over 149 common samples' in ev          # k 0…149 minus k 120
    assert 'over 150 common samples' in ref['robustified: tracking identical to the primary '
                                            'GPC'][1]
    ok, ev = cl['robustified: lower control energy than the primary GPC']
    assert '297 of 301 samples vs 300 of 301 samples' in ev
    assert {t: o for t, (o, _e) in cl.items()} == {t: o for t, (o, _e) in ref.items()}


def test_rgpc_replay_on_a_gapped_run(runs, tmp_path, capsys):
    _, gapped = runs['robustified']
    assert rgpc(['replay', gapped.path]) == 0
    out = capsys.readouterr().out
    assert '297 of 301 samples used; gaps: measurement: 1 missing (k 120)' in out
    assert rgpc(['replay', gapped.path, '--json', '--report', str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    run = next(iter(doc['runs'].values()))
    assert run['missing'] == {'measurement': 1, 'command': 3} and not run['complete']
    assert run['expected_samples'] == 301 and run['messages_lost'] == 0
    assert 'command: 3 missing (k 200–202)' in (tmp_path / 'report.md').read_text()


def test_demo_real_time_ends_with_a_report(tmp_path):
    p = subprocess.run([sys.executable, '-m', 'rgpc_ros.cli.demo', '--real-time', '--duration',
                        '1.0', '--out', str(tmp_path)], capture_output=True, text=True,
                       env=node_env(), cwd=ROOT, timeout=200)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    assert 'Traceback' not in p.stderr, p.stderr[-3000:]
    (run,) = list(tmp_path.iterdir())
    md = (run / 'report.md').read_text()
    assert 'Mode: real time' in md
    rows = [line for line in md.splitlines() if line.startswith('| ') and '.mcap' in line]
    assert len(rows) == 4, rows
    for row in rows:        # samples used of the run's, and the gaps named when there are any
        used, expected, gaps = re.search(r'\| (\d+) of (\d+) \| ([^|]+) \|', row).groups()
        assert int(expected) >= 101 and (used == expected) == (gaps.strip() == 'none'), row
    assert "## Does the paper's claim hold?" in md and 'common samples' in md
