"""The loop split over two hosts (network namespaces joined by a veth pair, test/netns_helpers.py),
the nodes as separate processes: plant, disturbance and recorder on the rig host, design server
and controller on the other, as a user runs them (doc/multi-host.md).

- lock-step, 3000 samples: every k on measurement, command and /clock in the rig's recording,
  and the run equals the offline simulation sample for sample (the network changes nothing);
- the same with ROS_STATIC_PEERS across a router, where multicast discovery does not reach;
- the design server started after the others, the recorder on the controller's host;
- real time with the link cut for 2 s at t = 10 s (test_partition*).
"""

import signal
import time

import numpy as np
import pytest

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.io.replay import load_run
from rgpc_ros.core.simulate import simulate
from rgpc_ros.paths import config_path

from netns_helpers import two_hosts  # noqa: F401 - the fixture
from realtime_checks import REAL_TIME_PRIORITY, Timeline, expect_within, plant_counts

LAW = 'robustified'
LOCK_STEP_SAMPLES = 3000


def _logs(*loops):
    return '\n'.join(f'--- {n}\n{log[-2500:]}' for lp in loops for n, log in lp.logs().items())


def split_loop(net, d, params, static_peers=False):
    """The loop's nodes on two hosts (not started yet): ``rig`` runs recorder, disturbance
    and plant, ``ctl`` design server and controller; each a LoopProcesses."""
    return (net.loop('rig', d, static_peers=static_peers, params=params),
            net.loop('ctl', d, static_peers=static_peers, params=params))


def start_split_loop(rig, ctl, path):
    """Start the five nodes (the plant waits for the recorder); returns the plant."""
    ctl.start('design_server')
    ctl.start('controller', f'law:={LAW}')
    rig.start('recorder', f'path:={path}')
    rig.start('disturbance')
    return rig.start('plant', 'wait_for_nodes:=[recorder]', 'start_timeout:=90.0')


def run_lock_step(net, d, steps, static_peers=False):
    """Controller + design server on ``ctl``, recorder + disturbance + plant on ``rig``;
    returns the recording's path once the plant's run is complete and the recorder stopped."""
    path = d / 'run.mcap'
    duration = [f'scenario.duration:={(steps - 1) * 0.01:.2f}']
    rig, ctl = split_loop(net, d, duration, static_peers)
    with rig, ctl:
        plant = start_split_loop(rig, ctl, path)
        done = plant.wait_log(f'run complete: {steps} samples', timeout=200)
        rig.stop('recorder')
        assert done, _logs(rig, ctl)
        assert not rig.ended() or set(rig.ended()) <= {'recorder'}, _logs(rig, ctl)
    assert rig.codes['recorder'] == 0, _logs(rig, ctl)
    return path


def check_equals_simulation(path, steps):
    run = load_run(str(path))
    assert run.complete, (run.note, run.gap_text())
    assert run.samples == steps and run.lost == 0, run.gap_text()
    flat = dict(load_yaml(config_path('paper.yaml')),
                **{'scenario.duration': (steps - 1) * 0.01})
    p = validate(flat)
    d = design_all(p)
    sig = simulate(d.laws[LAW], d.plant, d.te, scenario_from(p))
    assert len(sig.t) == steps
    np.testing.assert_array_equal(np.round(run.signals.t / 0.01), np.arange(steps))
    for name in ('ym', 'y', 'u'):
        err = np.max(np.abs(getattr(run.signals, name) - getattr(sig, name)))
        assert err <= 1e-9, f'{name}: max |recorded − simulated| = {err:.3g}'


@pytest.mark.timeout(300)
def test_lock_step_with_static_peers_across_a_router(two_hosts, tmp_path):  # noqa: F811
    net = two_hosts(routed=True)
    path = run_lock_step(net, tmp_path, LOCK_STEP_SAMPLES, static_peers=True)
    check_equals_simulation(path, LOCK_STEP_SAMPLES)


@pytest.mark.timeout(300)
def test_lock_step_across_two_hosts_with_a_late_design_server_equals_simulation(
        two_hosts, tmp_path):  # noqa: F811
    """Lock-step across two hosts (SUBNET discovery), with issue 22's other network faults in
    the same run: the design server reachable only once the loop's other nodes run (the
    controller waits for it, then joins), and the recorder on the controller's host, across
    the link from the plant.  Every sample is in that recording and the run equals the
    simulation sample for sample (the network changes nothing).  The recorder on the rig's
    host: the static-peers run and the partition runs."""
    net = two_hosts()
    path = tmp_path / 'run.mcap'
    steps = LOCK_STEP_SAMPLES
    rig, ctl = split_loop(net, tmp_path, [f'scenario.duration:={(steps - 1) * 0.01:.2f}'])
    with rig, ctl:
        controller = ctl.start('controller', f'law:={LAW}')
        ctl.start('recorder', f'path:={path}')
        rig.start('disturbance')
        plant = rig.start('plant', 'wait_for_nodes:=[recorder]', 'start_timeout:=90.0')
        assert controller.wait_log('waiting for the design service', 60), _logs(rig, ctl)
        assert plant.wait_log('waiting for', 60), _logs(rig, ctl)
        time.sleep(3.0)                     # the loop's other nodes up, no design server
        assert 'run complete' not in plant.log
        ctl.start('design_server')
        done = plant.wait_log(f'run complete: {steps} samples', timeout=200)
        ctl.stop('recorder')
        assert done, _logs(rig, ctl)
        assert not rig.ended(), _logs(rig, ctl)
    assert ctl.codes['recorder'] == 0, _logs(rig, ctl)
    check_equals_simulation(path, steps)


# -- real time: a partition ------------------------------------------------------------------
RT_SECONDS = 24.0          # the run: the link cut at 10 s for 2 s, then 12 s (the last 10 judged)
CUT_AT, CUT_FOR = 10.0, 2.0
RECOVERY = 100             # samples (1 s) the loop has after a fault before it is judged
JUDGED = 1000              # samples (10 s) at the end of a run over which recovery is judged


def cut_link(net, rig, ctl):
    """The fault of the partition tests: the link down for CUT_FOR s."""
    net.cut()
    time.sleep(CUT_FOR)
    net.heal()


def restart_controller(net, rig, ctl):
    """The controller host vanishes (SIGKILL) and comes back 1 s later: a new controller
    process, which loads its laws and joins the running loop."""
    ctl['controller'].interrupt(signal.SIGKILL)
    ctl['controller'].finish(10)
    time.sleep(1.0)
    ctl.start('controller', f'law:={LAW}', name='controller2')
    assert ctl['controller2'].wait_log('answering', timeout=60), _logs(rig, ctl)


def run_real_time(net, d, fault, static_peers=False):
    """The real-time loop split over two hosts; ``fault(net, rig, ctl)`` at CUT_AT s.
    Returns (Timeline, fault start ns, fault end ns, logs, plant counts)."""
    path = d / 'run.mcap'
    params = ['mode:=real_time', f'scenario.duration:={RT_SECONDS}', REAL_TIME_PRIORITY]
    rig, ctl = split_loop(net, d, params, static_peers)
    with rig, ctl:
        plant = start_split_loop(rig, ctl, path)
        assert plant.wait_log('starting:', timeout=120), _logs(rig, ctl)
        time.sleep(CUT_AT)
        cut_ns = time.time_ns()
        fault(net, rig, ctl)
        heal_ns = time.time_ns()
        if net.links_up_ns is not None and net.links_up_ns > cut_ns:
            heal_ns = net.links_up_ns      # (the links back, not after the neighbour flush)
        done = plant.wait_log('run complete:', timeout=RT_SECONDS + 30)
        died = {m: c for m, c in {**rig.ended(), **ctl.ended()}.items() if m != 'controller'}
        rig.stop('recorder')
        assert done, _logs(rig, ctl)
        assert not died, (died, _logs(rig, ctl))
    logs = {**rig.logs(), **ctl.logs()}
    assert rig.codes['recorder'] == 0, logs['recorder'][-2000:]
    return Timeline(path), cut_ns, heal_ns, logs, plant_counts(logs['plant'])


def profile(tl, span=100):
    """max |y − w| over each second of the run (what a failure shows first)."""
    return [round(tl.error(k, min(k + span, tl.n)), 3) for k in range(0, tl.n, span)]


def check_partition_recovered(tl, cut_ns, heal_ns, logs, counts):
    k_cut, k_heal = tl.k_at(cut_ns), tl.k_at(heal_ns)
    before = tl.error(500, k_cut)
    # recovered (issue 22): over the last 10 s, which start 2 s after the heal (the plant
    # drifted while it held the operating point, and the loop brings it back), as close to w as
    # before the cut
    assert tl.n - JUDGED >= k_heal + RECOVERY, (tl.n, k_heal)
    after = tl.error(tl.n - JUDGED, tl.n)
    missing = [k for k in range(tl.n) if k not in tl.cmd]
    late = [k for k in range(k_heal + 1, tl.n - 1) if not tl.on_time(k)]
    back = tl.back_on_time(k_heal)
    print(f'cut at k {k_cut}, healed at k {k_heal}; max |y − w| before {before:.3f}, '
          f'last 10 s {after:.3f}; missing commands {len(missing)} '
          f'({missing[:1]}…{missing[-1:]}); not on time after the heal {len(late)}; '
          f'on time from k {back} ({(back - k_heal) * 0.01:.2f} s after the heal); '
          f'plant: {counts}')
    print('max |y − w| per second:', profile(tl), '; not on time after the heal:', late[:40])
    # every measurement sample is in the rig's recording
    assert sorted(tl.meas) == list(range(tl.n)), 'measurement samples missing'
    # within 1 s after the heal the commands are on the current sample (50 in a row)
    assert back - k_heal <= 100, (back, k_heal)
    # the missing commands are those of the partition, but for a few samples a busy controller
    # found behind a newer one (answered the newest, learnt from the other: stale_measurements),
    # and the plant counted each sample without its command applied
    inside = [k for k in missing if k_cut - 3 <= k <= k_heal + 5]
    outside = [k for k in missing if not k_cut - 3 <= k <= k_heal + 5]
    assert len(inside) >= k_heal - k_cut - 5, (len(inside), k_cut, k_heal)
    assert len(outside) <= 0.005 * tl.n, outside
    not_applied = sum(1 for k in range(tl.n - 1) if not tl.on_time(k))
    counted = counts['late_commands'] + counts['open_loop_samples']
    assert abs(counted - not_applied) <= 1, (counts, not_applied)
    expect_within(after, before + 0.05, 'max |y − w| over the last 10 s')


@pytest.mark.timeout(300)
def test_partition_real_time_recovers(two_hosts, tmp_path):  # noqa: F811
    check_partition_recovered(*run_real_time(two_hosts(), tmp_path, cut_link))


@pytest.mark.timeout(300)
def test_partition_real_time_recovers_with_static_peers(two_hosts, tmp_path):  # noqa: F811
    check_partition_recovered(*run_real_time(two_hosts(routed=True), tmp_path, cut_link,
                                             static_peers=True))


@pytest.mark.timeout(300)
def test_controller_host_restart_mid_run(two_hosts, tmp_path):  # noqa: F811
    tl, gone_ns, back_ns, logs, counts = run_real_time(two_hosts(), tmp_path,
                                                       restart_controller)
    k_gone, k_back = tl.k_at(gone_ns), tl.k_at(back_ns)
    before = tl.error(500, k_gone)
    back = tl.back_on_time(k_gone)
    after = tl.error(back + RECOVERY, tl.n)
    print(f'controller killed at k {k_gone}, the new one answering by k {k_back}; commands '
          f'applied again from k {back}; max |y − w| before {before:.3f}, from 1 s after '
          f'{after:.3f}; plant: {counts}')
    late = [k for k in range(back, tl.n - 1) if not tl.on_time(k)]
    print('max |y − w| per second:', profile(tl), '; not on time after the new controller:',
          late[:40])
    assert sorted(tl.meas) == list(range(tl.n))
    assert back <= k_back + 100, (back, k_back)
    expect_within(after, before + 0.05, 'max |y − w| from 1 s after the new controller')
