"""Which measurement the controller answers (rgpc_ros.intake, no ROS graph): the rules the
controller_node's docstring and doc/faults.md state, each on real sensor_msgs/JointState
messages with a clock the test moves.  The same rules over ROS, with the nodes as processes:
test_misbehaving (floods, a restarted plant), test_multi_host (partitions)."""

import math

import pytest
from sensor_msgs.msg import JointState

from rgpc_ros import validation
from rgpc_ros.interface import Y_MEASURED, Y_TRUE, stamp_of
from rgpc_ros.intake import RESYNC_RUN, MeasurementIntake

TE = 0.01


class Wall:
    """A monotonic clock the test moves (seconds)."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def meas(k, y=0.5, u=0.1, names=(Y_MEASURED, Y_TRUE)):
    msg = JointState(name=list(names), position=[y, y], effort=[u, 0.0])
    msg.header.stamp = stamp_of(k, TE)
    return msg


def intake(mode='lock_step'):
    wall, said, runs = Wall(), [], []
    it = MeasurementIntake(TE, mode, 1e6, validation.Refusals(period=0.0, clock=wall),
                           said.append, lambda: runs.append(wall.t), clock=wall)
    return it, wall, said, runs


def answer(it, k, **kw):
    got = it.checked(meas(k, **kw))
    if got is not None:
        it.answered(got[0])
    return got


def test_lock_step_answers_exactly_the_next_sample_once():
    it, _, said, _ = intake()
    assert answer(it, 7) == (7, 0.5, 0.1)          # the first sample, whatever its index
    assert answer(it, 8) == (8, 0.5, 0.1)
    assert answer(it, 8) is None                    # a copy
    assert answer(it, 10) is None                   # one skipped: not this loop's next
    assert answer(it, 5) is None                    # gone back
    assert answer(it, 9) == (9, 0.5, 0.1)
    counts = it.refusals.as_dict()
    assert counts['refused.measurement.duplicate'] == 1
    assert counts['refused.measurement.not_expected'] == 1
    assert counts['refused.measurement.stale'] == 1
    assert len(said) == 3 and 'sample 10, expected 9' in said[1]


def test_a_bad_value_at_the_expected_sample_is_answered_as_nan_and_a_bad_layout_never():
    it, _, _, _ = intake()
    answer(it, 0)
    k, y, u = it.checked(meas(1, y=math.nan))
    assert k == 1 and math.isnan(y) and math.isnan(u)  # the laws hold their last command
    k, y, u = it.checked(meas(1, y=2e6))                # beyond limits.y_abs_max
    assert k == 1 and math.isnan(y) and math.isnan(u)
    assert it.checked(meas(1, names=('a', 'b'))) is None
    counts = it.refusals.as_dict()
    assert counts['refused.measurement.non_finite'] == 1
    assert counts['refused.measurement.out_of_bounds'] == 1
    assert counts['refused.measurement.names'] == 1


def test_real_time_window_grows_with_the_plants_clock_during_a_silence():
    it, wall, _, _ = intake('real_time')
    answer(it, 0)
    far = validation.REAL_TIME_WINDOW + 40
    assert it.checked(meas(far)) is None            # at once: beyond the window
    wall.t += 0.5                                   # 50 samples of silence (a partition)
    assert it.window() == validation.REAL_TIME_WINDOW + 50
    assert answer(it, far) == (far, 0.5, 0.1)       # the current sample, answered at once
    assert it.checked(meas(far + validation.REAL_TIME_WINDOW + 5)) is None  # absurd: still not


def test_a_restarted_plant_is_a_new_run_after_the_resync_silence():
    it, wall, said, runs = intake()
    for k in range(500, 503):
        answer(it, k)
    # the plant restarts: sample 0 again, refused as stale while the loop may still be alive
    assert answer(it, 0) is None and runs == []
    wall.t += validation.RESYNC_AFTER / 2
    assert it.follow() is None and runs == []
    wall.t += validation.RESYNC_AFTER
    assert it.follow() is not None                  # k = 0 after the silence: a new run
    assert runs == [wall.t] and 'the plant restarted, a new run' in said[-1]
    assert answer(it, 0) == (0, 0.5, 0.1)
    assert answer(it, 1) == (1, 0.5, 0.1)


def test_stamps_advancing_beyond_the_window_are_followed_copies_of_one_never():
    it, wall, said, runs = intake()
    answer(it, 10)
    for _ in range(20):                              # a flood of copies of one sample
        assert answer(it, 900) is None
    wall.t += 2 * validation.RESYNC_AFTER
    assert it.follow() is None
    assert answer(it, 900) is None                  # still a copy: never followed
    for k in range(901, 900 + RESYNC_RUN):           # advancing, not yet RESYNC_RUN of them
        assert answer(it, k) is None
    # the RESYNC_RUN-th stamp in a row one sample on is followed, not one before
    assert answer(it, 900 + RESYNC_RUN) == (900 + RESYNC_RUN, 0.5, 0.1)
    assert runs == [] and 'following the plant\'s stamps again' in said[-1]
    assert answer(it, 901 + RESYNC_RUN) == (901 + RESYNC_RUN, 0.5, 0.1)   # and then as usual


@pytest.mark.parametrize('mode', ['lock_step', 'real_time'])
def test_answered_moves_the_plants_liveness_heard_does_too(mode):
    it, wall, _, _ = intake(mode)
    wall.t += 3.0
    it.heard()
    assert it.last_wall == wall.t
    wall.t += 1.0
    answer(it, 0)
    assert it.last_wall == wall.t


def test_the_resync_waits_until_the_silence_is_longer_than_resync_after():
    it, wall, _, runs = intake()
    answer(it, 500)
    assert answer(it, 0) is None                    # a restarted plant's k = 0
    wall.t += validation.RESYNC_AFTER               # exactly RESYNC_AFTER: not yet
    assert it.follow() is None and runs == []
    wall.t += 0.01
    assert it.follow() is not None and len(runs) == 1
    assert it.follow() is None                      # followed once: nothing kept any more


def test_a_silence_without_a_refused_stamp_follows_nothing():
    it, wall, _, runs = intake()
    wall.t += 10 * validation.RESYNC_AFTER           # before any measurement
    assert it.follow() is None
    answer(it, 500)
    wall.t += 10 * validation.RESYNC_AFTER
    assert it.follow() is None and runs == []


def test_one_stamp_gone_back_but_not_to_zero_is_not_a_new_run_yet():
    """A lock-step plant restarts at k = 0; a stamp that went back elsewhere (a stale copy, a
    replay) is followed only as stamps advancing one by one, like any other."""
    it, wall, _, runs = intake()
    answer(it, 500)
    assert answer(it, 7) is None
    wall.t += 2 * validation.RESYNC_AFTER
    assert it.follow() is None and runs == []
    assert answer(it, 8) is None                    # one step on: RESYNC_RUN − 1 of them
    assert answer(it, 9) == (9, 0.5, 0.1) and len(runs) == 1


def test_a_copy_of_the_last_sample_does_not_hide_a_restart():
    """After a lock-step plant's restart (it sends k = 0 only), a copy of the last answered
    sample (a duplicate) must not replace k = 0 as the stamp to follow: the loop would
    deadlock."""
    it, wall, _, runs = intake()
    for k in range(500, 503):
        answer(it, k)
    assert answer(it, 0) is None
    assert answer(it, 502) is None                  # a duplicate, after the restart's k = 0
    assert it.checked(meas(2 ** 40)) is None        # an absurd stamp (stamp_range)
    wall.t += 2 * validation.RESYNC_AFTER
    assert it.follow() is not None and len(runs) == 1


def test_reset_takes_any_sample_next():
    it, _, _, _ = intake()
    answer(it, 500)
    it.reset()
    assert answer(it, 3) == (3, 0.5, 0.1)
    assert answer(it, 4) == (4, 0.5, 0.1)
