"""Scenario and Excitation are built from the one parameter table (core.config.FIELDS): every
``scenario.*`` parameter lands in its own attribute, with the table's default."""

import dataclasses

from rgpc_ros.core.config import FIELDS, defaults, shipped_params, validate
from rgpc_ros.core.design import scenario_from
from rgpc_ros.core.excitation import Excitation
from rgpc_ros.core.simulate import Scenario

SCENARIO_ATTRIBUTES = ('duration', 'reference_amplitude', 'reference_time',
                       'disturbance_amplitude', 'disturbance_time', 'noise_variance',
                       'noise_start', 'seed', 'excitation')
EXCITATION_ATTRIBUTES = ('shape', 'target', 'amplitude', 'band', 'start', 'length', 'seed',
                         'te', 'n_total')


def test_record_fields_are_the_documented_ones_with_the_table_defaults():
    assert tuple(f.name for f in dataclasses.fields(Scenario)) == SCENARIO_ATTRIBUTES
    assert tuple(f.name for f in dataclasses.fields(Excitation)) == EXCITATION_ATTRIBUTES
    table = defaults()
    generated = [f for cls in (Scenario, Excitation) for f in dataclasses.fields(cls)
                 if 'parameter' in f.metadata]
    assert sorted(f.metadata['parameter'] for f in generated) == sorted(
        f.name for f in FIELDS if f.name.startswith('scenario.'))
    for f in generated:
        assert f.default == table[f.metadata['parameter']], f.name


def test_every_scenario_parameter_reaches_its_attribute():
    p = dict(shipped_params('paper.yaml'))
    changed = {'scenario.duration': 7.0, 'scenario.reference.amplitude': 2.0,
               'scenario.reference.time': 0.3, 'scenario.disturbance.amplitude': -0.5,
               'scenario.disturbance.time': 2.5, 'scenario.noise.variance': 0.004,
               'scenario.noise.start': 3.5, 'scenario.noise.seed': 11,
               'scenario.excitation.shape': 'prbs', 'scenario.excitation.target': 'command',
               'scenario.excitation.amplitude': 0.2, 'scenario.excitation.band': 30.0,
               'scenario.excitation.start': 1.0, 'scenario.excitation.length': 2.0,
               'scenario.excitation.seed': 5}
    p.update(changed)
    sc = scenario_from(validate(p))
    assert (sc.duration, sc.reference_amplitude, sc.reference_time, sc.disturbance_amplitude,
            sc.disturbance_time, sc.noise_variance, sc.noise_start, sc.seed) == \
        (7.0, 2.0, 0.3, -0.5, 2.5, 0.004, 3.5, 11)
    e = sc.excitation
    assert (e.shape, e.target, e.amplitude, e.band, e.start, e.length, e.seed) == \
        ('prbs', 'command', 0.2, 30.0, 1.0, 2.0, 5)
    assert e.te == p['plant.te'] and e.n_total == int(round(7.0 / p['plant.te'])) + 1
