"""rgpc_ros.validation without rclpy: layout, values, stamps and the sample gate, each
refusal with its reason; refusals counted and their log lines throttled per reason."""

import math
from array import array

import pytest

from rgpc_ros import validation as v
from rgpc_ros.interface import ACTUATOR, D_NAME, ETA_NAME, Y_MEASURED, Y_TRUE

NAMES = [Y_MEASURED, Y_TRUE]


def reason(fn, *args):
    with pytest.raises(v.Refused) as exc:
        fn(*args)
    return exc.value.reason


def test_measurement_layout_and_values():
    assert v.measurement(NAMES, [0.5, 0.4], [0.1, 0.1]) == (0.5, 0.1)
    assert reason(v.measurement, ['gripper', Y_TRUE], [0.5, 0.4], [0.1, 0.1]) == 'names'
    assert reason(v.measurement, NAMES, [0.5], [0.1, 0.1]) == 'lengths'
    assert reason(v.measurement, NAMES, [0.5, 0.4], []) == 'lengths'
    assert reason(v.measurement_values, math.nan, 0.0, 1e6) == 'non_finite'
    assert reason(v.measurement_values, 1e300, 0.0, 1e6) == 'out_of_bounds'
    assert reason(v.measurement_values, 0.0, math.inf, 1e6) == 'non_finite'


def test_command_limits():
    assert v.command([ACTUATOR], [1.0], [0.5], -1.0, 1.0, 1e6) == 0.5
    assert reason(v.command, [ACTUATOR], [1.0], [1.5], -1.0, 1.0, 1e6) == 'out_of_bounds'
    assert reason(v.command, [ACTUATOR], [1.0], [1e300], -math.inf, math.inf, 1e6) == \
        'out_of_bounds'
    assert reason(v.command, [ACTUATOR, 'x'], [1.0], [0.5], -1, 1, 1e6) == 'names'
    assert reason(v.command, [ACTUATOR], [1.0], [0.5, 0.5], -1, 1, 1e6) == 'lengths'


def test_disturbance_layout():
    assert v.disturbance([D_NAME, ETA_NAME], [0.35, 0.01], 1e6) == (0.35, 0.01)
    assert reason(v.disturbance, [ETA_NAME, D_NAME], [0.35, 0.01], 1e6) == 'names'
    assert reason(v.disturbance, [D_NAME, ETA_NAME], [], 1e6) == 'lengths'
    assert reason(v.disturbance, [D_NAME, ETA_NAME], [0.0, math.nan], 1e6) == 'non_finite'


def test_stamps():
    te = 0.01
    assert v.sample_index(5, 10_000_000, te) == 501
    assert reason(v.sample_index, -1_000_000, 0, te) == 'stamp_range'
    assert reason(v.sample_index, 2 ** 31 - 1, 999_999_999, te) == 'stamp_range'
    assert v.sample_index(2_000_000_000, 0, te) == 200_000_000_000   # in range: the gate says


def test_gate_lock_step_and_real_time():
    g = v.SampleGate(1)
    g.check(500)                       # first sample: whatever its index
    g.answered(500)
    assert reason(g.check, 500) == 'duplicate'
    assert reason(g.check, 499) == 'stale'
    assert reason(g.check, 502) == 'not_expected'
    g.check(501)
    rt = v.SampleGate(v.REAL_TIME_WINDOW)
    rt.answered(10)
    rt.check(10 + v.REAL_TIME_WINDOW)
    assert reason(rt.check, 11 + v.REAL_TIME_WINDOW) == 'not_expected'
    assert reason(rt.check, 200_000_000_000) == 'not_expected'
    rt.resync()
    rt.check(0)


def test_verdict_order_layout_values_stamp():
    bad_stamp = v.Refused('duplicate', 'again')

    def stamp():
        raise bad_stamp
    _, _, r, expected = v.verdict(lambda: v.measurement(['x', Y_TRUE], [0, 0], [0, 0]),
                                  lambda: 7)
    assert r.reason == 'names' and not expected
    _, k, r, expected = v.verdict(lambda: v.measurement_values(math.nan, 0.0, 1.0), lambda: 7)
    assert r.reason == 'non_finite' and expected and k == 7       # answered by holding
    _, _, r, expected = v.verdict(lambda: v.measurement_values(math.nan, 0.0, 1.0), stamp)
    assert r.reason == 'non_finite' and not expected
    vals, k, r, expected = v.verdict(lambda: 1.0, lambda: 7)
    assert (vals, k, r, expected) == (1.0, 7, None, True)


def test_refusals_counted_and_throttled_per_reason():
    now = [0.0]
    log = v.Refusals(period=2.0, clock=lambda: now[0])
    lines = [log.refuse('measurement', v.Refused('duplicate', 'sample 5')) for _ in range(100)]
    assert lines[0] == 'refused measurement: sample 5; total 1' and not any(lines[1:])
    assert log.refuse('measurement', v.Refused('names', 'x'))     # another reason: its own line
    now[0] = 2.0                                                  # one period later: a line
    line = log.refuse('measurement', v.Refused('duplicate', 'sample 6'))
    assert line == 'refused measurement: sample 6 (and 99 more since the last report); total 101'
    now[0] = 4.5
    assert log.refuse('measurement', v.Refused('duplicate', 'sample 7')) == \
        'refused measurement: sample 7; total 102'                # none since: no tail
    assert log.as_dict() == {'refused.measurement.duplicate': 102,
                             'refused.measurement.names': 1}
    assert log.total == 103


def detail(fn, *args):
    with pytest.raises(v.Refused) as exc:
        fn(*args)
    assert str(exc.value) == f'{exc.value.reason}: {exc.value.detail}'
    return exc.value.detail


def test_every_refusal_names_what_which_field_the_value_and_what_is_allowed():
    """The one line a user reads in the log (README: "a clear one-line error")."""
    assert detail(v.measurement, ['gripper', Y_TRUE], [0.5, 0.4], [0.1, 0.1]) == \
        f"measurement names ['gripper', '{Y_TRUE}'], expected ['{Y_MEASURED}', '{Y_TRUE}']"
    assert detail(v.measurement, NAMES, [0.5], [0.1, 0.1]) == \
        'measurement position has 1 entries, expected 2'
    assert detail(v.measurement_values, math.nan, 0.0, 1e6) == 'measurement y = nan'
    assert detail(v.measurement_values, -2e6, 0.0, 1e6) == \
        'measurement y = -2e+06, |y| > 1e+06'
    assert detail(v.measurement_values, 0.0, math.inf, 1e6) == 'measurement u(k−1) = inf'
    assert detail(v.command, [ACTUATOR], [1.0], [1.5], -1.0, 1.0, 1e6) == \
        'command u = 1.5 outside the actuator limits [-1, 1]'
    assert detail(v.command, [ACTUATOR], [1.0], [math.nan], -1.0, 1.0, 1e6) == 'command u = nan'
    assert detail(v.command, [ACTUATOR], [1.0], [-3e6], -math.inf, math.inf, 1e6) == \
        'command u = -3e+06, |u| > 1e+06'
    assert detail(v.command, ['x'], [1.0], [0.5], -1, 1, 1e6) == \
        f"command names ['x'], expected ['{ACTUATOR}']"
    assert detail(v.disturbance, [D_NAME, ETA_NAME], [0.0, math.nan], 1e6) == \
        'disturbance η = nan'
    assert detail(v.disturbance, [D_NAME, ETA_NAME], [-2.0, 0.0], 1.0) == \
        'disturbance d = -2, |d| > 1'
    assert detail(v.disturbance, [ETA_NAME, D_NAME], [0.0, 0.0], 1.0) == \
        f"disturbance names ['{ETA_NAME}', '{D_NAME}'], expected ['{D_NAME}', '{ETA_NAME}']"
    pair = f"expected ['{D_NAME}', '{ETA_NAME}'] repeated once per sample"
    for names, shown in ((list('abcdef'), "['a', 'b', 'c', 'd'] …"),
                         (list('abcde'), "['a', 'b', 'c', 'd'] …"),
                         (list('abcd'), "['a', 'b', 'c', 'd']"), (['a', 'b'], "['a', 'b']")):
        assert detail(v.disturbance_window, names, [0.0] * len(names), 1.0) == \
            f'disturbance names {shown}, {pair}'
    assert detail(v.disturbance_window, [D_NAME, ETA_NAME] * 3, [0.0] * 5, 1.0) == \
        'disturbance position has 5 entries, expected 6'
    assert detail(v.disturbance_window, [D_NAME, ETA_NAME] * 3,
                  [0.0, 0.0, 0.0, math.inf, 0.0, 0.0], 1.0) == 'disturbance η = inf'
    assert detail(v.sample_index, -1, 0, 0.01) == \
        f'stamp -1.000000000 s is sample -100, outside 0 … {v.k_max(0.01)}'
    g = v.SampleGate()                  # lock-step by default: exactly the next sample
    g.answered(500)
    assert detail(g.check, 500) == 'sample 500 was answered already'
    assert detail(g.check, 499) == 'sample 499 is before the last answered, 500'
    assert detail(g.check, 502) == 'sample 502, expected 501'
    rt = v.SampleGate(50)
    rt.answered(10)
    assert detail(rt.check, 61) == 'sample 61, expected 11 … 60'


@pytest.mark.parametrize('te', [0.001, 0.003, 0.01, 0.02])
def test_stamp_range_ends_at_sample_0_and_inside_int32_seconds(te):
    """Sample 0 is a sample; the last accepted index's stamp has int32 seconds, and the range
    ends there (within the one second of margin the bound keeps below 2³¹ − 1 s)."""
    assert v.sample_index(0, 0, te) == 0
    km = v.k_max(te)
    sec, ns = divmod(round(km * te * 1e9), 10 ** 9)
    assert sec <= 2 ** 31 - 1 and v.sample_index(sec, ns, te) == km
    sec, ns = divmod(round((km + 1) * te * 1e9), 10 ** 9)
    assert reason(v.sample_index, sec, ns, te) == 'stamp_range'
    assert (km + 1) * te > 2 ** 31 - 1 - 1.0 - te         # not more than a second short


def test_the_measured_u_is_the_first_joints_effort_and_the_window_ends_at_its_maximum():
    assert v.measurement(NAMES, [0.5, 0.4], [0.1, 9.0]) == (0.5, 0.1)
    for n in (1, 2, 3):             # every window length, as rclpy gives it (array.array)
        got = v.disturbance_window([D_NAME, ETA_NAME] * n, array('d', [0.25, -0.5] * n), 1.0)
        assert got == [(0.25, -0.5)] * n
    n = v.DISTURBANCE_AHEAD_MAX
    assert len(v.disturbance_window([D_NAME, ETA_NAME] * n, [0.0] * 2 * n, 1.0)) == n
    assert reason(v.disturbance_window, [D_NAME, ETA_NAME] * (n + 1), [0.0] * 2 * (n + 1),
                  1.0) == 'names'
