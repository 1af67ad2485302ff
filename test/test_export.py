"""The exported state space / SOS of every law against the law that runs.

Independent checks: the loop is closed from the exported A, B, C, D with python-control
(``ct.ss(...)(z)``, slycot tb05ad) around the plant sampled by python-control's own ZOH
``c2d`` — not through rgpc_ros's export helpers — and the time-domain run is a plain loop over
A, B, C, D against ``simulate(..., method='exact')`` (the runtime law the controller node runs).
"""

import io
import json

import control as ct
import numpy as np
import pytest
import yaml
from scipy import signal

from rgpc_ros.cli import main
from rgpc_ros.core.analysis import frequency_grid, loop_responses
from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all
from rgpc_ros.core.plant import ZOHSimulator
from rgpc_ros.core.polynomials import DELTA, evaluate, pmul
from rgpc_ros.core.simulate import Scenario, simulate
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(300)

CONFIGS = ('paper.yaml', 'default.yaml')


@pytest.fixture(scope='module', params=CONFIGS)
def design(request):
    return design_all(validate(load_yaml(config_path(request.param))))


def _ct_loop(d, name, w):
    """Sd, Sc, Gc from the exported matrices and python-control's ZOH plant."""
    ss = d.to_dict()['laws'][name]['state_space']
    te, lead = ss['te'], ss['lead']
    law_ss = ct.ss(np.array(ss['A']), np.array(ss['B']), np.array(ss['C']), np.array(ss['D']),
                   te)
    plant = ct.c2d(ct.tf(d.params['plant.num'], d.params['plant.den']), te, 'zoh')
    z = np.exp(1j * w * te)
    H = np.array([law_ss(zi) for zi in z])          # (n, 1, 2): u = H [w(t+lead); y]
    G = np.array([plant(zi) for zi in z]).ravel()
    K, F = -H[:, 0, 1], H[:, 0, 0] * z ** lead
    L = G * K
    return {'Sd': 1 / (1 + L), 'Sc': L / (1 + L), 'Gc': G * F / (1 + L)}


def test_state_space_closed_loop_equals_the_running_law(design):
    w = frequency_grid(design.te, 600)
    for name, law in design.laws.items():
        ref = loop_responses(law, design.sampled_plant, w)
        got = _ct_loop(design, name, w)
        for key in ('Sd', 'Sc', 'Gc'):
            dev = np.max(np.abs(got[key] - ref[key]))
            assert dev <= 1e-9, (name, key, dev)


def test_time_domain_run_of_the_export_equals_exact_simulation(design):
    # reference step after the preview horizon: the law at rest is x = 0; noise seeded, on
    sc = Scenario(duration=5.0, reference_time=0.2)
    for name, law in design.laws.items():
        e = design.exports()[name]
        ref = simulate(law, design.plant, design.te, sc, method='exact')
        w_lead = sc.reference_preview(np.arange(len(ref.t)), design.te, law.lead)
        # open loop on the measured signals, scipy's dlsim
        _, u_open, _ = signal.dlsim((e.a, e.b, e.c, e.d, design.te),
                                    np.column_stack([w_lead, ref.ym]))
        assert np.max(np.abs(u_open[:, 0] - ref.u)) <= 1e-9, name
        # closed loop: a plain loop over A, B, C, D around the ZOH plant
        sim = ZOHSimulator(design.plant, design.te)
        x = np.zeros(e.order)
        u = np.empty(len(ref.t))
        y = np.empty(len(ref.t))
        for k in range(len(ref.t)):
            y[k] = sim.output() + ref.d[k]
            inp = np.array([w_lead[k], y[k] + ref.eta[k]])
            u[k] = e.c[0] @ x + e.d[0] @ inp
            x = e.a @ x + e.b @ inp
            sim.advance(u[k])
        assert np.max(np.abs(u - ref.u)) <= 1e-9, name
        assert np.max(np.abs(y - ref.y)) <= 1e-9, name


def test_reported_accuracy_is_the_measured_one(design):
    from rgpc_ros.core.analysis import frequency_grid as grid
    w = grid(design.te)
    z = np.exp(1j * w * design.te)
    doc = design.to_dict()['laws']
    for name, law in design.laws.items():
        ref = loop_responses(law, design.sampled_plant, w)
        G, zl = ref['G'], z ** law.lead
        acc = doc[name]['accuracy']
        imp = doc[name]['implemented']
        sd = evaluate(pmul(doc[name]['S'], DELTA), z)
        ss = doc[name]['state_space']
        sw = signal.sosfreqz(np.array(ss['sos']['w(t+lead)']), worN=w * design.te)[1]
        sy = signal.sosfreqz(np.array(ss['sos']['y(t)']), worN=w * design.te)[1]
        forms = {'paper': (evaluate(doc[name]['R'], z) / sd, evaluate(doc[name]['T'], z) * zl / sd),
                 'implemented': (evaluate(imp['R'], z) / evaluate(imp['S'], z),
                                 evaluate(imp['T'], z) * zl / evaluate(imp['S'], z)),
                 'sos': (-sy, sw * zl)}
        for form, (K, F) in forms.items():
            L = G * K
            cl = {'Sd': 1 / (1 + L), 'Sc': L / (1 + L), 'Gc': G * F / (1 + L)}
            for key in ('Sd', 'Sc', 'Gc'):
                dev = float(np.max(np.abs(cl[key] - ref[key])))
                assert acc[form][key] == pytest.approx(dev, rel=1e-6, abs=1e-13), (name, form)
        # the state space, recomputed with python-control on the same grid
        got = _ct_loop(design, name, w)
        for key in ('Sd', 'Sc', 'Gc'):
            dev = float(np.max(np.abs(got[key] - ref[key])))
            assert abs(acc['state_space'][key] - dev) <= 1e-10, (name, key)
            assert acc['state_space'][key] <= 1e-9
        assert acc['state_space']['max'] == max(acc['state_space'][k] for k in ('Sd', 'Sc', 'Gc'))


def test_state_space_conventions_and_export_files(tmp_path, capsys):
    out = io.StringIO()
    assert main(['design', '--json', '--export', 'yaml', '--out', str(tmp_path / 'l.yaml')],
                out=out) == 0
    err = capsys.readouterr().err.strip().splitlines()
    # one warning line: the paper's robustified_integral polynomials are not the law that runs
    assert len(err) == 1 and 'warning' in err[0] and 'robustified_integral' in err[0]
    doc = json.loads(out.getvalue())
    y = yaml.safe_load((tmp_path / 'l.yaml').read_text())
    for name, law in doc['laws'].items():
        ss = law['state_space']
        n = ss['order']
        assert ss['inputs'] == ['w(t+lead)', 'y(t)'] and ss['output'] == 'u(t)'
        assert np.shape(ss['A']) == (n, n) and np.shape(ss['B']) == (n, 2)
        assert np.shape(ss['C']) == (1, n) and np.shape(ss['D']) == (1, 2)
        assert ss['te'] == doc['te'] and ss['lead'] == law['lead']
        assert np.allclose(np.tril(ss['A'], -2), 0)          # real Schur: quasi-triangular
        assert y['laws'][name]['A'] == ss['A'] and y['laws'][name]['sos'] == ss['sos']
        assert set(law['accuracy']) == {'paper', 'implemented', 'state_space', 'sos'}
    assert main(['design', '--export', 'json', '--out', str(tmp_path / 'l.json')],
                out=io.StringIO()) == 0
    j = json.loads((tmp_path / 'l.json').read_text())
    assert j['laws']['hinf']['D'] == doc['laws']['hinf']['state_space']['D']
    assert main(['design', '--export', 'json'], out=io.StringIO()) == 2   # --out missing


@pytest.mark.timeout(120)
def test_design_server_serves_the_state_space():
    from rclpy.node import Node
    from rcl_interfaces.srv import GetParameters
    from ros_helpers import executor_for, new_context, overrides, wait_for
    from rgpc_ros.nodes.design_server import DesignServer
    flat = load_yaml(config_path('paper.yaml'))
    ctx = new_context()
    ds = DesignServer(context=ctx, parameter_overrides=overrides(flat))
    client = Node('export_client', context=ctx)
    ex = executor_for(ctx, [ds, client])
    try:
        cli = client.create_client(GetParameters, '/rgpc/get_law')
        assert wait_for(ex, cli.service_is_ready, 20)
        name = 'robustified_integral'
        keys = ['n', 'A', 'B', 'C', 'D', 'inputs', 'lead', 'te']
        req = GetParameters.Request(names=[f'{name}.state_space.{k}' for k in keys] +
                                    [f'{name}.accuracy.state_space', f'{name}.sos.w',
                                     f'{name}.S'])
        fut = cli.call_async(req)
        assert wait_for(ex, fut.done, 20)
        v = fut.result().values
        n = v[0].integer_value
        # the served values against the same design computed here, independently of the
        # server (which designs on its worker and keeps only what it serves)
        e = design_all(validate(flat, strict=False)).exports()[name]
        assert n == e.order
        np.testing.assert_array_equal(np.reshape(v[1].double_array_value, (n, n)), e.a)
        np.testing.assert_array_equal(np.reshape(v[2].double_array_value, (n, 2)), e.b)
        np.testing.assert_array_equal(np.reshape(v[3].double_array_value, (1, n)), e.c)
        np.testing.assert_array_equal(np.reshape(v[4].double_array_value, (1, 2)), e.d)
        assert list(v[5].string_array_value) == ['w(t+lead)', 'y(t)']
        assert v[8].double_value == e.accuracy['state_space']['max'] <= 1e-9
        assert len(v[9].double_array_value) % 6 == 0
        assert len(v[10].double_array_value) > 0          # the existing interface is kept
    finally:
        ds.destroy_node()
        client.destroy_node()
        ex.shutdown()
        ctx.try_shutdown()
