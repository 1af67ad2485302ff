"""The ros2_control conventions without ROS (rgpc_ros/rig.py): joint by name, command
packing, lost samples from the stamps, the sampling-period check, the held reference."""

import math

import numpy as np
import pytest

from rgpc_ros.core.design import scenario_from
from rgpc_ros.rig import (GAP_MAX, HeldReference, PeriodMonitor, command_vector,
                          joint_command, joint_value, sample_step)
from rgpc_ros.validation import Refused

NAMES = ['base_joint', 'boom_cylinder', 'gripper']
ARRAYS = {'position': [0.1, 0.2, 0.3], 'velocity': [1.0, 2.0, 3.0], 'effort': [7.0, 8.0]}


@pytest.mark.parametrize('joint, interface, value', [
    ('boom_cylinder', 'position', 0.2), ('boom_cylinder', 'velocity', 2.0),
    ('base_joint', 'effort', 7.0), ('gripper', 'position', 0.3)])
def test_joint_value_by_name(joint, interface, value):
    assert joint_value(NAMES, ARRAYS, joint, interface) == value


@pytest.mark.parametrize('joint, interface, reason, text', [
    ('stick', 'position', 'names', "joint 'stick' not in the state message"),
    ('gripper', 'effort', 'lengths', "state effort has 2 entries, joint 'gripper' is entry 2")])
def test_joint_value_refusals(joint, interface, reason, text):
    with pytest.raises(Refused, match=text) as exc:
        joint_value(NAMES, ARRAYS, joint, interface)
    assert exc.value.reason == reason


def test_nan_is_returned_for_the_caller_to_hold():
    assert math.isnan(joint_value(['j'], {'position': [math.nan]}, 'j', 'position'))


@pytest.mark.parametrize('joints, hold, data', [
    ([], [], [0.5]),
    (['gripper', 'boom_cylinder'], [0.25], [0.25, 0.5]),
    (['boom_cylinder', 'gripper', 'stick'], [9.0, 0.1, 0.2], [0.5, 0.1, 0.2]),
    (['a', 'boom_cylinder', 'b'], [], [0.0, 0.5, 0.0])])
def test_command_vector(joints, hold, data):
    assert command_vector(joints, 'boom_cylinder', 0.5, hold) == data


@pytest.mark.parametrize('joints, hold', [
    ([], []), (['gripper', 'boom_cylinder'], [0.25]), (['boom_cylinder', 'gripper', 'stick'],
                                                       [9.0, 0.1, 0.2])])
def test_joint_command_reads_what_command_vector_packs(joints, hold):
    data = command_vector(joints, 'boom_cylinder', -1.75, hold)
    assert joint_command(data, joints, 'boom_cylinder') == -1.75
    with pytest.raises(Refused) as err:
        joint_command(data + [0.0], joints, 'boom_cylinder')
    assert err.value.reason == 'lengths'


@pytest.mark.parametrize('prev, ns, step', [
    (None, 123, 1), (0, 10_000_000, 1), (0, 30_200_000, 3), (0, 4_000_000, 1),
    (0, -10_000_000, 1), (0, (GAP_MAX + 1) * 10_000_000, 1), (0, GAP_MAX * 10_000_000, GAP_MAX)])
def test_sample_step_from_ros_time_stamps(prev, ns, step):
    base = 1_765_000_000 * 10 ** 9          # stamps in ROS time, ≈ 1.7e9 s
    assert sample_step(None if prev is None else base + prev, base + ns, 0.01) == step


def test_period_monitor_warns_once_beyond_20_percent():
    m = PeriodMonitor(0.01, window=10)
    lines = [m.add(k * 0.0119) for k in range(30)]          # 19 %: not warned
    assert not any(lines) and not m.mismatch and m.period == pytest.approx(0.0119)
    m = PeriodMonitor(0.01, window=10)
    lines = [m.add(k * 0.02) for k in range(30)]
    warned = [ln for ln in lines if ln]
    assert len(warned) == 1 and m.mismatch
    assert warned[0].startswith('sampling period 20 ms differs from plant.te = 10 ms by 100 %')


def test_held_reference(paper_params):
    sc = scenario_from(paper_params)
    ref = HeldReference(sc)
    assert ref.reference_preview(200, 0.01, 2) == sc.reference_preview(200, 0.01, 2)
    ref.value = 0.4
    assert ref.reference_preview(3, 0.01, 5) == 0.4
    np.testing.assert_array_equal(ref.reference_preview(np.arange(4), 0.01, 1), [0.4] * 4)
    assert ref.disturbance_time == sc.disturbance_time       # the rest is the scenario's
