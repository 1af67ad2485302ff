"""Configuration: ROS 2 parameter YAML, every field checked with a message naming it."""

import math

import pytest

from rgpc_ros.core.config import FIELDS, load_yaml, validate
from rgpc_ros.core.errors import ConfigError


def write(tmp_path, text):
    p = tmp_path / 'p.yaml'
    p.write_text(text)
    return str(p)


def test_nested_keys_flatten_like_rclpy(tmp_path):
    path = write(tmp_path, '/**:\n  ros__parameters:\n    gpc: {n2: 8}\n'
                 '    scenario:\n      noise: {seed: 3}\n')
    flat = load_yaml(path)
    assert flat == {'gpc.n2': 8, 'scenario.noise.seed': 3}
    p = validate(flat)
    assert p['gpc.n2'] == 8 and p['gpc.n1'] == 1


@pytest.mark.parametrize('text, match', [
    ('[1, 2]', 'expected a ROS 2 parameter file'),
    ('a: [', 'not valid YAML'),
    ('/**:\n  foo: 1\n', "no 'ros__parameters'"),
    ('node:\n  ros__parameters: {}\n', "no '/\\*\\*' section"),
])
def test_bad_files(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_yaml(write(tmp_path, text))


@pytest.mark.parametrize('flat, match', [
    ({'plant.te': 0.0}, r'plant.te = 0.0: allowed range'),
    ({'plant.te': float('nan')}, 'plant.te = nan'),
    ({'gpc.n1': 3, 'gpc.n2': 2}, 'need n1 ≤ n2'),
    ({'gpc.nu': 7}, 'need 1 ≤ nu ≤ n2'),
    ({'gpc.lambda': -0.1}, 'gpc.lambda = -0.1'),
    ({'gpc.n2': True}, 'expected an integer'),
    ({'plant.num': [1.0, float('inf')]}, 'every entry must be a finite number'),
    ({'plant.den': []}, 'must not be empty'),
    ({'hinf.domain': 'magic'}, 'allowed values are sampled, continuous'),
    ({'scenario.noise.variance': -1.0}, 'scenario.noise.variance'),
    ({'scenario.noise.seed': -4}, 'scenario.noise.seed'),
    ({'limits.u_min': 5.0, 'limits.u_max': 1.0}, 'need u_min < u_max'),
    ({'model.num': [1.0]}, 'give both or neither'),
    ({'gpc.n3': 1}, 'unknown parameter'),
])
def test_bad_values_named(flat, match):
    with pytest.raises(ConfigError, match=match):
        validate(flat)


def test_every_field_has_a_description_and_valid_default():
    for f in FIELDS:
        assert f.description
    p = validate({})
    assert math.isinf(p['limits.u_max'])


def test_improper_plant_refused():
    from rgpc_ros.core.design import design_all
    with pytest.raises(ConfigError, match='improper'):
        design_all(validate({'plant.num': [1.0, 2.0, 3.0], 'plant.den': [1.0, 1.0]}))
