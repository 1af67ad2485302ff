"""A dead time on the true plant (``plant.delay``, whole samples) and biproper plants (issue 16).

References are independent of the package: python-control samples the plant
(``control.sample_system``, ZOH) and multiplies by z^−delay; the closed loops are rebuilt from
the served runtime specs (test/law_checks.py).  Over ROS the loop runs as a user starts it
and is compared with ``simulate`` of the same design sample for sample.
"""

import os
import warnings

import numpy as np
import pytest

import control as ct

from rgpc_ros.cli import main as rgpc
from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.errors import ConfigError, DesignError
from rgpc_ros.core.plant import ContinuousPlant, ZOHSimulator, discretize
from rgpc_ros.io.recording import read_messages
from rgpc_ros.io.replay import load_run
from rgpc_ros.core.simulate import simulate
from rgpc_ros.paths import config_path

from law_checks import independent_check, true_plant_z
from process_helpers import LoopProcesses

PAPER = ([9000.0], [1.0, 30.0, 700.0, 1000.0])
BIPROPER = ([2.0, 30.0], [1.0, 10.0])                     # (2s + 30)/(s + 10)
TE = 0.01
H_INF_LAWS = ('hinf', 'robustified')
#: default.yaml with a dead time of two samples; N2 reaches past it (N2 = 6 + 2) and the
#: integral action is slower (τ = 2 s) so that robustified_integral meets both bounds
DELAYED = {'plant.delay': 2, 'gpc.n2': 8, 'youla.integral_time': 2.0}


def _flat(**extra):
    return dict(load_yaml(config_path('default.yaml')), **extra)


def _design(**extra):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return design_all(validate(_flat(**extra)))


@pytest.mark.parametrize('num, den, delay', [(*PAPER, 1), (*PAPER, 3), (*BIPROPER, 1),
                                             (*BIPROPER, 4)])
def test_zoh_simulator_equals_python_control_with_the_dead_time(num, den, delay):
    u = np.random.default_rng(delay).normal(size=300)
    sim = ZOHSimulator(ContinuousPlant.from_lists(num, den, delay=delay), TE)
    y = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = sim.output()
        sim.advance(uk)
    ref = ct.forced_response(true_plant_z(num, den, TE, delay), U=u).outputs
    assert np.max(np.abs(y - ref)) <= 1e-9 * np.max(np.abs(ref))
    assert np.all(y[:delay] == 0.0)            # nothing reaches the output before the delay


def test_the_simulator_refuses_a_biproper_plant_without_a_delay_in_words():
    """What plant_node says at start for such a plant (the design refuses it before, with
    its own words: the next test)."""
    with pytest.raises(ConfigError) as exc:
        ZOHSimulator(ContinuousPlant.from_lists(*BIPROPER, delay=0), TE)
    assert str(exc.value) == ('plant: a sampled loop needs a strictly proper plant or a dead '
                              'time: the plant is biproper (numerator degree = denominator '
                              'degree); set plant.delay ≥ 1')


def test_sampled_model_carries_the_dead_time():
    m = discretize(ContinuousPlant.from_lists(*PAPER, delay=3), TE)
    ref = ct.sample_system(ct.tf(*PAPER), TE, 'zoh')
    assert m.delay == 4                        # the ZOH sample's own q⁻¹ plus three
    z = np.exp(1j * np.linspace(0.1, 3.0, 7))
    g = np.polyval(m.qB[::-1], 1 / z) / np.polyval(m.A[::-1], 1 / z)
    np.testing.assert_allclose(g, ref(z) * z ** -3, rtol=1e-9)


@pytest.mark.timeout(300)
@pytest.mark.parametrize('num, den, delay, n2', [(*PAPER, 2, 8), (*PAPER, 1, 7), (*BIPROPER, 1, 6)])
def test_every_law_served_and_verified_on_the_delayed_plant(num, den, delay, n2):
    d = _design(**{'plant.num': num, 'plant.den': den, 'plant.delay': delay, 'gpc.n2': n2,
                   'youla.integral_time': 2.0})
    assert sorted(d.laws) == ['hinf', 'primary', 'robustified', 'robustified_integral'], \
        d.failures
    # q⁻¹ of the ZOH sample (a biproper plant has none: its feed-through acts at once)
    total = delay + (len(num) < len(den))
    assert d.sampled_plant.delay == total and d.design_model.delay == total
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        for name, law in d.laws.items():
            rad, peak, w1sd, w3sc = independent_check(d, name, num, den, TE, delay)
            assert rad < 1.0, (name, rad)
            if name in H_INF_LAWS:
                assert peak <= 1.01 * law.info['gamma'], (name, peak, law.info['gamma'])
            if name == 'robustified_integral':
                assert w1sd < 1 and w3sc < 1, (w1sd, w3sc)


@pytest.mark.timeout(120)
def test_integral_laws_have_no_steady_error_after_the_load_step_with_dead_time():
    p = validate(_flat(**DELAYED, **{'scenario.duration': 20.0, 'scenario.noise.variance': 0.0}))
    d = design_all(p)
    for name in ('primary', 'robustified_integral'):
        s = simulate(d.laws[name], d.plant, d.te, scenario_from(p))
        assert abs(s.w[-1] - s.y[-1]) < 1e-4, (name, s.y[-1])


def test_biproper_plant_without_delay_is_refused_with_the_remedy_that_works(capsys):
    with pytest.raises(ConfigError, match=r'biproper.*set plant\.delay ≥ 1'):
        _design(**{'plant.num': BIPROPER[0], 'plant.den': BIPROPER[1]})
    code = rgpc(['design', '--params', config_path('default.yaml'),
                 '--set', f'plant.num={BIPROPER[0]}', '--set', f'plant.den={BIPROPER[1]}'])
    err = capsys.readouterr().err.strip()
    assert code == 2 and '\n' not in err and 'plant.delay ≥ 1' in err, err
    # the remedy named is the one that removes the problem
    assert rgpc(['design', '--params', config_path('default.yaml'),
                 '--set', f'plant.num={BIPROPER[0]}', '--set', f'plant.den={BIPROPER[1]}',
                 '--set', 'plant.delay=1']) == 0


def test_biproper_design_model_names_its_own_remedy():
    with pytest.raises(ConfigError, match=r'model: .*set model\.extra_delay ≥ 1'):
        _design(**{'model.num': BIPROPER[0], 'model.den': BIPROPER[1]})


def test_continuous_h_infinity_with_dead_time_refused_at_validation():
    with pytest.raises(ConfigError, match='plant.delay = 2 with hinf.domain = continuous'):
        validate(_flat(**{'plant.delay': 2, 'hinf.domain': 'continuous'}))


def test_unstable_primary_with_dead_time_names_a_longer_horizon():
    with pytest.raises(DesignError, match=r"dead time is 2 samples.*gpc\.n2 = 8"):
        _design(**{'plant.delay': 2})


@pytest.mark.timeout(120)
@pytest.mark.parametrize('law', ['primary', 'robustified_integral', 'hinf'])
def test_lock_step_over_ros_equals_simulate_with_dead_time(law, loop):
    flat = _flat(**DELAYED)
    p = validate(flat)
    d = design_all(p)
    run = loop(dict(flat, **{'scenario.duration': 5.0}), law=law).run(timeout=60)
    sig = simulate(d.laws[law], d.plant, d.te, scenario_from(p), method='exact')
    np.testing.assert_array_equal(run.log[:, 0], np.arange(len(sig.t)))
    np.testing.assert_array_equal(run.log[:, 3], sig.u)
    np.testing.assert_array_equal(run.log[:, 2], sig.y)
    lin = simulate(d.laws[law], d.plant, d.te, scenario_from(p))     # the LTI-filter path
    assert np.max(np.abs(lin.y - sig.y)) <= 1e-9


@pytest.mark.timeout(180)
def test_nodes_as_processes_run_the_dead_time_given_on_the_command_line(tmp_path):
    """plant, controller, design server, disturbance and recorder as a user starts them, the
    dead time given with -p to every node: the recording equals simulate of that design."""
    path = tmp_path / 'run.mcap'
    params = [f'{k}:={v}' for k, v in DELAYED.items()] + ['scenario.duration:=3.0']
    with LoopProcesses(tmp_path, params, (config_path('default.yaml'),),
                       prefix=f'dead{os.getpid()}') as nodes:
        nodes.start('recorder', f'path:={path}')
        nodes.start('design_server')
        nodes.start('controller', 'law:=robustified_integral')
        nodes.start('disturbance')
        plant = nodes.start('plant', 'wait_for_nodes:=[recorder]', 'start_timeout:=60.0')
        done = plant.wait_log('run complete: 301 samples', timeout=120)
        assert nodes.stop('recorder') == 0, nodes['recorder'].log[-1500:]
        assert done, '\n'.join(f'--- {n}\n{log[-1500:]}' for n, log in nodes.logs().items())
    assert read_messages(str(path)).complete
    sig = load_run(str(path)).signals
    p = validate(_flat(**DELAYED, **{'scenario.duration': 3.0}))
    d = design_all(p)
    ref = simulate(d.laws['robustified_integral'], d.plant, d.te, scenario_from(p),
                   method='exact')
    assert len(sig.u) == len(ref.u) == 301
    assert np.max(np.abs(sig.u - ref.u)) <= 1e-9 * np.max(np.abs(ref.u))
    assert np.max(np.abs(sig.y - ref.y)) <= 1e-9
