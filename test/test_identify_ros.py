"""End to end over ROS: an identification experiment in lock-step (open loop: excitation_node
commands a PRBS; closed loop: the controller adds it to the reference), recorded to MCAP, then
`rgpc identify` from the MCAP alone; and the CLI's bad-input lines."""

import json

import numpy as np
import pytest
import yaml

from rgpc_ros.cli import main
from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.plant import ContinuousPlant, discretize
from rgpc_ros.core.polynomials import evaluate
from rgpc_ros.paths import config_path

from process_helpers import PAPER_FLAT
from ros_helpers import record

pytestmark = pytest.mark.timeout(240)


def record_experiment(path, open_loop, duration=30.0, **extra):
    """The identification experiment (config/identify_experiment.yaml) recorded: open loop,
    or under the H∞ law with the excitation on the reference.  Its log and parameters."""
    flat = dict(PAPER_FLAT, **load_yaml(config_path('identify_experiment.yaml')))
    flat.update({'scenario.duration': duration, **extra})
    if not open_loop:
        flat['scenario.excitation.target'] = 'reference'
    log, _ = record(path, flat, law=None if open_loop else 'hinf', timeout=120,
                    open_loop=open_loop)
    return log, validate(flat)


@pytest.fixture(scope='module')
def open_run(tmp_path_factory):
    path = tmp_path_factory.mktemp('id') / 'open.mcap'
    log, p = record_experiment(path, open_loop=True)
    return path, log, p


def test_open_loop_experiment_identified_from_the_mcap_alone(open_run, tmp_path, capsys):
    path, log, p = open_run
    assert len(log) == int(round(30.0 / 0.01)) + 1
    out = tmp_path / 'identified.yaml'
    rep = tmp_path / 'report'
    assert main(['identify', str(path), '--auto', '--out', str(out), '--json',
                 '--report', str(rep)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert not doc['closed_loop'] and doc['validation']['passed']
    # the identified response against the true plant (config/paper.yaml), up to 30 rad/s
    te = p['plant.te']
    m0 = discretize(ContinuousPlant.from_lists(p['plant.num'], p['plant.den']), te)
    w = np.logspace(-1, np.log10(30), 50)
    z = np.exp(1j * w * te)
    g0 = evaluate(m0.qB, z) / evaluate(m0.A, z)
    A, B = np.array(doc['discrete']['A']), np.array(doc['discrete']['B'])
    g = evaluate(np.concatenate([[0.0], B]), z) / evaluate(A, z)
    assert np.max(np.abs(g - g0) / np.abs(g0)) < 0.05
    # the YAML is read by rgpc design as it is, and keeps the rig's plant for plant_node
    assert main(['design', '--params', str(out), '--json']) == 0
    des = json.loads(capsys.readouterr().out)
    assert 'robustified_integral' in des['laws']
    doc_yaml = yaml.safe_load(out.read_text())
    assert doc_yaml['plant']['ros__parameters']['plant']['num'] == p['plant.num']
    assert (rep / 'report.md').is_file()
    for f in ('id_frequency_response.png', 'id_uncertainty_w3.png', 'id_validation.png'):
        assert (rep / f).stat().st_size > 10_000


@pytest.fixture(scope='module')
def closed_run(tmp_path_factory):
    path = tmp_path_factory.mktemp('id') / 'closed.mcap'
    record_experiment(path, open_loop=False, duration=30.0)
    return path


@pytest.fixture(scope='module')
def bad_runs(tmp_path_factory):
    """Recorded before any capsys (rclpy's EventsExecutor needs a real stderr)."""
    d = tmp_path_factory.mktemp('bad')
    record_experiment(d / 'plain.mcap', open_loop=False, duration=3.0,
           **{'scenario.excitation.shape': 'none'})
    record_experiment(d / 'short.mcap', open_loop=True, duration=1.0)
    record_experiment(d / 'sat.mcap', open_loop=True, duration=5.0,
           **{'limits.u_min': -0.3, 'limits.u_max': 0.3})
    return d


def test_closed_loop_experiment_under_hinf(closed_run, capsys):
    path = closed_run
    assert main(['identify', str(path), '--json']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc['closed_loop'] and doc['validation']['passed'], doc['validation']
    assert doc['order']['nk'] == 1


def test_bad_recordings_one_clear_line(open_run, bad_runs, capsys):
    path, _, _ = open_run
    # an order the data cannot support
    assert main(['identify', str(path), '--order', '150', '150', '1']) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'order the data cannot support' in err
    # a run without excitation (the paper's step scenario)
    assert main(['identify', str(bad_runs / 'plain.mcap')]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'no excitation' in err
    # too short
    assert main(['identify', str(bad_runs / 'short.mcap')]) == 2
    assert 'too short' in capsys.readouterr().err
    # saturated: limits narrower than the PRBS
    assert main(['identify', str(bad_runs / 'sat.mcap')]) == 2
    assert 'saturated' in capsys.readouterr().err


def test_lost_samples_one_clear_line(open_run, tmp_path, capsys):
    """A recording with measurement samples missing (rewritten without 5 of them)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer
    path, _, _ = open_run
    lossy = tmp_path / 'lossy.mcap'
    with open(path, 'rb') as src, open(lossy, 'wb') as dst:
        reader = make_reader(src)
        summary = reader.get_summary()
        w = Writer(dst)
        w.start(profile='ros2', library='test')
        for rec in reader.iter_metadata():
            w.add_metadata(rec.name, rec.metadata)
        ids = {}
        for sid, s in summary.schemas.items():
            ids[sid] = w.register_schema(s.name, s.encoding, s.data)
        chans = {}
        for cid, c in summary.channels.items():
            chans[cid] = w.register_channel(c.topic, c.message_encoding, ids[c.schema_id],
                                            c.metadata)
        n = 0
        for schema, ch, msg in reader.iter_messages():
            if ch.topic == '/rgpc/measurement':
                n += 1
                if 1000 <= n < 1005:
                    continue
            w.add_message(chans[ch.id], msg.log_time, msg.data, msg.publish_time)
        w.finish()
    assert main(['identify', str(lossy)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and 'lost samples: 5 of' in err
