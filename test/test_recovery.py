"""Real-time recovery on one host, the nodes as separate processes: a controller frozen
(SIGSTOP) for 2 s and thawed answers the current sample at once, not the backlog (issue 26
item 3: it used to work through 509 queued measurements while the plant held for 5 s); a plant
restarted mid-run (stamps back to k = 0) is a new run the controller follows, in lock-step and
in real time (issue 26 item 4: it deadlocked)."""

import os
import signal
import time

import pytest

from rgpc_ros.io.recording import read_messages, stamp_ns_of_cdr
from rgpc_ros.interface import COMMAND, MEASUREMENT, sample_of_ns

from process_helpers import LoopProcesses
from realtime_checks import REAL_TIME_PRIORITY, Timeline, expect_within, plant_counts

LAW = 'robustified'
TE = 0.01
#: frozen 5 s into the run (load step at 1.5 s and noise from 2.5 s already in) for 2 s; the
#: run ends 11 s after the thaw, so its last 10 s start 1 s after it (issue 22's criterion)
FREEZE_AT, FREEZE_FOR, RT_SECONDS = 5.0, 2.0, 18.0
JUDGED, RECOVERY = 1000, 100


def _logs(loop):
    return '\n'.join(f'--- {n}\n{log[-2500:]}' for n, log in loop.logs().items())


@pytest.mark.timeout(240)
def test_frozen_controller_answers_the_current_sample_after_the_thaw(tmp_path):
    path = tmp_path / 'run.mcap'
    params = ['mode:=real_time', f'scenario.duration:={RT_SECONDS}', REAL_TIME_PRIORITY]
    with LoopProcesses(tmp_path, params, prefix=f'freeze{os.getpid()}') as nodes:
        nodes.start('design_server')
        ctrl = nodes.start('controller', f'law:={LAW}')
        nodes.start('recorder', f'path:={path}')
        nodes.start('disturbance')
        plant = nodes.start('plant', 'wait_for_nodes:=[recorder]', 'start_timeout:=90.0')
        assert plant.wait_log('starting:', timeout=120), _logs(nodes)
        time.sleep(FREEZE_AT)
        freeze_ns = time.time_ns()
        ctrl.interrupt(signal.SIGSTOP)
        time.sleep(FREEZE_FOR)
        thaw_ns = time.time_ns()
        ctrl.interrupt(signal.SIGCONT)
        assert plant.wait_log('run complete:', timeout=RT_SECONDS + 30), _logs(nodes)
        died = nodes.ended()
        nodes.stop('recorder')
        assert not died, (died, _logs(nodes))
    logs = nodes.logs()
    tl, counts = Timeline(path), plant_counts(logs['plant'])
    k_freeze, k_thaw = tl.k_at(freeze_ns), tl.k_at(thaw_ns)
    back = tl.back_on_time(k_thaw)
    unfrozen = tl.error(k_freeze - 100, k_freeze)
    frozen = tl.error(k_freeze, k_thaw)
    after = tl.error(k_thaw, k_thaw + RECOVERY)
    last = tl.error(tl.n - JUDGED, tl.n)
    last_cmd = max((k for k in range(k_freeze - 10, k_thaw) if tl.on_time(k)))
    held = [tl.meas[k][2] for k in range(last_cmd + 2, k_thaw)]
    held_last = sum(1 for u in held if u == tl.cmd[last_cmd][2])
    print(f'frozen at k {k_freeze}, thawed at k {k_thaw}; commands applied again from k {back}'
          f' ({(back - k_thaw) * 0.01:.2f} s after the thaw); max |y − w| the second before '
          f'{unfrozen:.3f}, frozen {frozen:.3f}, the second after {after:.3f}, the last 10 s '
          f'{last:.3f}; held the last command for '
          f'{held_last} samples; plant: {counts}')
    assert sorted(tl.meas) == list(range(tl.n))
    # the plant held the last command for at most command_timeout (5 periods) — hold_mean
    # holds the operating point of the last second's commands from the first late sample —
    # and the same value until the thaw, and said so
    assert held_last <= 5 and len(set(held[held_last:])) == 1, held
    assert counts['command_timeouts'] >= 1 and 'no command on time for 0.05 s' in logs['plant']
    # commands back on the current sample within 0.1 s of the thaw, not a backlog answered
    assert back - k_thaw <= 10, (back, k_thaw)
    # the commands the plant did not apply are those of the freeze (counted), none after
    assert abs(counts['late_commands'] - (k_thaw - k_freeze)) <= 10, counts
    # back on the reference: the last 10 s, from 1 s after the thaw (the drift the plant's
    # held output made during the freeze decays in that second), as before the freeze
    assert tl.n - JUDGED >= k_thaw + RECOVERY, (tl.n, k_thaw)
    expect_within(last, 0.05 + unfrozen, 'max |y − w| over the last 10 s')
    # and the second right after the thaw (issue 26): within 3× the second before the freeze.
    # Met at this freeze instant since the plant holds the Hann-weighted mean (after 0.035 …
    # 0.039 against 0.029 before, 4 runs; the plain mean gave 0.11 … 0.31). It is not met at
    # every instant: offline (test_hold's loop) at 47 of 100 freeze instants, 15 with the
    # plain mean — the rest is the plant's slow mode (−1.5 rad/s), charged by the law's swing
    # at the freeze, drifting while no law acts (doc/multi-host.md)
    assert after <= 3 * unfrozen, (after, unfrozen)


NEW_RUN = 300


@pytest.mark.timeout(240)
@pytest.mark.parametrize('mode, restart_disturbance', [
    ('lock_step', True), ('lock_step', False), ('real_time', True), ('real_time', False)])
def test_restarted_plant_is_a_new_run_the_controller_follows(tmp_path, mode,
                                                              restart_disturbance):
    """A plant SIGKILLed mid-run and started again (stamps back to k = 0), the controller kept,
    the disturbance node kept or restarted: the controller follows the new run (issue 26 item
    4: it deadlocked; the kept disturbance node ignored the tick of k = 0 and the new plant
    hung).  In lock-step a recorder runs too: it closes the first run's file, whole, and
    records the second into run-2.mcap, each file saying which run it holds."""
    path = tmp_path / 'rec' / 'run.mcap'
    # a first run far longer than the 4 s before the kill: lock-step on a quiet machine runs
    # 2000 samples/s, and a 60 s run (6001 samples) was over before the kill
    params = [f'mode:={mode}', 'scenario.duration:=600.0', REAL_TIME_PRIORITY]
    recorded = mode == 'lock_step'
    wait = ['wait_for_nodes:=[recorder]'] if recorded else []
    with LoopProcesses(tmp_path, params, prefix=f'restart{os.getpid()}') as nodes:
        nodes.start('design_server')
        ctrl = nodes.start('controller', f'law:={LAW}')
        nodes.start('disturbance')
        rec = nodes.start('recorder', f'path:={path}') if recorded else None
        plant = nodes.start('plant', 'start_timeout:=90.0', *wait)
        assert ctrl.wait_log('answering', timeout=120), _logs(nodes)
        time.sleep(4.0)                        # the first run is well on
        plant.interrupt(signal.SIGKILL)
        plant.finish(10)
        if restart_disturbance:
            nodes.stop('disturbance')
            nodes.start('disturbance', name='disturbance2')
        plant2 = nodes.start('plant', f'steps:={NEW_RUN}', 'start_timeout:=60.0', *wait,
                             name='plant2')
        done = plant2.wait_log(f'run complete: {NEW_RUN} samples', timeout=90)
        died = {m: c for m, c in nodes.ended().items() if m != 'plant'}
        assert done, _logs(nodes)
        assert not died, (died, _logs(nodes))
        if recorded:
            assert rec.wait_exit(30) == 0, rec.log[-3000:]
            assert 'the plant restarted' in rec.log
    logs = nodes.logs()
    assert 'the plant restarted, a new run' in logs['controller'], logs['controller'][-3000:]
    counts = plant_counts(logs['plant2'])
    print(f'{mode}: the new run of {NEW_RUN} samples: {counts}')
    if mode == 'real_time':
        # followed at once (the resync it had waited RESYNC_AFTER = 1 s: 100 late samples)
        assert counts['late_commands'] <= 20 and counts['command_timeouts'] == 0, counts
        return
    assert counts['missed_commands'] == 0, counts
    # the recorder: two files, one run each, linked; every sample of each run in its file
    first, second = read_messages(str(path)), read_messages(str(path.parent / 'run-2.mcap'))
    assert first.complete and second.complete, (first.note, second.note)
    assert first.metadata['rgpc_run']['run'] == '1'
    assert first.metadata['rgpc_run_end']['next_file'] == 'run-2.mcap'
    assert second.metadata['rgpc_run']['run'] == '2'
    assert second.metadata['rgpc_run']['previous_file'] == 'run.mcap'
    assert 'stamp 0' in second.metadata['rgpc_run']['started_by']
    k1, k2 = _samples(first, MEASUREMENT), _samples(second, MEASUREMENT)
    assert len(k1) > 100 and k1 == list(range(len(k1)))          # the first run until the kill
    assert k2 == list(range(NEW_RUN)) and _samples(second, COMMAND) == list(range(NEW_RUN))
    from rosbags.rosbag2 import Reader
    with Reader(path.parent) as reader:        # the directory: both files, one split bag
        assert reader.message_count == len(first.messages) + len(second.messages)


def _samples(res, topic):
    """The samples k of ``topic`` in a recording, in the order recorded."""
    return [sample_of_ns(stamp_ns_of_cdr(m[4]), TE) for m in res.messages if m[0] == topic]
