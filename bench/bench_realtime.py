"""Real-time mode: sampling jitter and missed deadlines of the loop against a bare rclpy
timer at the same period, same run.

    .venv/bin/python bench/bench_realtime.py [--seconds 60] [--runs 5] [--te 0.01 0.001]
                                             [--setups one_process processes] [--law …]

Per run and Te, interleaved (so a change of the machine's load hits both alike):

* **bare timer**: an rclpy timer at Te publishing a two-joint JointState to a subscriber in the
  same process (EventsExecutor) — the floor the middleware and the OS give;
* **one_process**: the whole loop in one process and one executor (:class:`LoopRun`, what
  ``rgpc_loop -p mode:=real_time`` runs);
* **processes**: design server, disturbance and controller as separate processes
  (``python -m rgpc_ros.nodes.<node>``), the plant in this process (its sampling statistics
  are read here).

``--priority P`` runs the bare timer and the loop's plant and controller alike with SCHED_FIFO
priority P (doc/ros-interface.md, "Two loop modes"); by default both run at normal priority.

Jitter = |period − Te| of successive plant samples (wall clock, at the timer callback);
rttest-style, the latency of each sample after its instant on the timer's schedule
(min/mean/p99/max) and the page faults (minor/major, getrusage) of this process during each
part (with ``--priority`` the nodes and the bare timer ``mlockall`` where permitted, the
scheduling line says so: runtime.lock_memory).  CPU % of
each process over the sampling (user + system, /proc): the bare timer's process (timer and
subscriber), the loop's one process, or each node's process (the plant here).  A
sample whose command did not arrive before the next sample instant is a missed deadline
(counted by the plant).  Prints each run and the medians: p99 jitter loop / bare timer
(goal ≤ 1) and missed deadlines (goal at 10 ms: 0 in every run; at 1 ms: ≤ the bare timer's
share of periods > 1.5·Te + 0.5 percentage points).
"""

import argparse
import time

import numpy as np

import common  # noqa: F401


def bare_timer(te, seconds, kind='events'):
    """Periods of an rclpy timer at ``te`` publishing a JointState to a subscriber."""
    from builtin_interfaces.msg import Time
    from rclpy.node import Node
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from rgpc_ros.nodes.qos import LOOP_QOS
    ctx = common.context()
    node = Node('bare_timer', context=ctx)
    pub = node.create_publisher(JointState, '/bench/bare', LOOP_QOS)
    got = [0]
    node.create_subscription(JointState, '/bench/bare', lambda m: got.__setitem__(0, got[0] + 1),
                             LOOP_QOS)
    stamps = []
    done = Future()

    def tick():
        stamps.append(time.monotonic())
        k = len(stamps)
        m = JointState(name=['a', 'b'], position=[0.1 * k, 0.0], effort=[0.0, 0.0])
        m.header.stamp = Time(sec=k // 100, nanosec=(k % 100) * 10_000_000)
        pub.publish(m)
        if stamps[-1] - stamps[0] > seconds:
            done.set_result(True)

    def start():
        # as the plant starts sampling: from a callback, once the executor's threads exist
        if pub.get_subscription_count() == 0:
            return
        start_timer.cancel()
        _same_scheduling_as_the_loop()
        _cpu_from()
        node.create_timer(te, tick)
    ex = common.executor(kind, ctx)
    ex.add_node(node)
    start_timer = node.create_timer(0.02, start)
    ex.spin_until_future_complete(done, timeout_sec=seconds + 10)
    _cpu_to('bare timer')
    node.destroy_node()
    ex.shutdown()
    ctx.try_shutdown()
    return np.diff(stamps)


#: CPU % per process of the last bare timer or loop run: {process: %}
CPU = {}
_cpu_start = {'wall': 0.0, 'procs': {}}   # since _cpu_from: wall time, name → (pid, CPU s)


def _cpu_from(procs=()):
    """Start timing CPU: this process (pid None) and ``procs`` ((name, pid) pairs)."""
    _cpu_start['wall'] = time.monotonic()
    _cpu_start['procs'] = {name: (pid, common.cpu_seconds(pid))
                           for name, pid in [(None, None)] + list(procs)}


def _cpu_to(this):
    """CPU % of each process since :func:`_cpu_from` into :data:`CPU`, this process named
    ``this``."""
    wall = time.monotonic() - _cpu_start['wall']
    CPU.clear()
    CPU.update({this if name is None else name: (common.cpu_seconds(pid) - c0) / wall * 100
                for name, (pid, c0) in _cpu_start['procs'].items()})


def _same_scheduling_as_the_loop():
    """What the plant does when its sampling starts (runtime.prepare_real_time), here for
    the bare timer: every thread that exists now (executor, timers, middleware)."""
    from rgpc_ros.nodes.runtime import prepare_real_time
    prepare_real_time(PRIORITY['value'])


def real_time_flat(te, seconds):
    from rgpc_ros.core.config import load_yaml
    from rgpc_ros.paths import config_path
    flat = dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': seconds,
                                                         'plant.te': te})
    if te < 0.005:
        flat['gpc.n2'] = int(round(0.06 / te))   # keep the 60 ms horizon of the paper
    return flat


#: SCHED_FIFO priority of the loop (--priority): the plant's and controller's parameter
PRIORITY = {'value': 0}


def one_process(te, seconds, law, during=None):
    """(periods, missed deadlines, samples) of a real-time LoopRun; ``during(domain)`` is
    called once the plant samples (e.g. to start re-designs) and may return a stop function."""
    prio = {'realtime_priority': PRIORITY['value']}
    with common.loop_run(real_time_flat(te, seconds), law=law, mode='real_time', plant=prio,
                         controller=prio) as run:
        stop = _start_when_sampling(run.executor, run['plant'], run.context.get_domain_id(),
                                    during)
        run.spin(timeout=seconds * 3 + 120)
        _cpu_to('every node')
        if stop:
            stop()
        return np.asarray(run.stats['periods']), run.stats['late_commands'], run['plant'].k


def _start_when_sampling(executor, plant, arg, during, procs=()):
    """Spin until the plant samples; then start timing CPU (this process and ``procs``) and
    call ``during(arg)`` (None: nothing), returning what it returns."""
    while plant.k < 10:
        executor.spin_once(timeout_sec=0.01)
    _cpu_from(procs)
    return during(arg) if during is not None else None


def processes(te, seconds, law, during=None):
    """The same with the design server, disturbance and controller as separate processes and
    the plant here; ``during(domain)`` as in :func:`one_process`."""
    from rgpc_ros.nodes.loop import loop_overrides
    from rgpc_ros.nodes.plant import PlantNode
    from rgpc_ros.nodes.runtime import spin_until
    flat = real_time_flat(te, seconds)
    ctx = common.context()
    domain = ctx.get_domain_id()
    params = {'mode': 'real_time', 'plant.te': te, 'scenario.duration': float(seconds),
              'law': law, 'realtime_priority': PRIORITY['value']}
    if 'gpc.n2' in flat and flat['gpc.n2'] != 6:
        params['gpc.n2'] = flat['gpc.n2']
    try:
        with common.NodeProcesses(['design_server', 'disturbance', 'controller'], domain,
                                  params) as nodes:
            ov = loop_overrides(flat, mode='real_time',
                                plant={'realtime_priority': PRIORITY['value']})['plant']
            plant = PlantNode(parameter_overrides=ov, context=ctx)
            ex = common.executor('events', ctx)
            ex.add_node(plant)
            stop = _start_when_sampling(ex, plant, domain, during,
                                        [(n, p.pid) for n, p in zip(nodes.names, nodes.procs)])
            spin_until(ex, plant.finished, ctx, timeout=seconds * 3 + 120)
            _cpu_to('plant')
            if stop:
                stop()
            out = np.asarray(plant.stats['periods']), plant.stats['late_commands'], plant.k
            plant.destroy_node()
            ex.shutdown()
            return out
    finally:
        ctx.try_shutdown()


SETUPS = {'one_process': one_process, 'processes': processes}


def jitter_p99(periods, te):
    return float(np.percentile(np.abs(periods - te), 99)) * 1e3


def share_over(periods, te, factor=1.5):
    return float(np.mean(periods > factor * te)) * 100


def wakeup_latency(periods, te):
    """rttest-style latency [ms] of each sample after its instant on the timer's schedule: a
    rcl timer keeps the schedule t0 + k·Te (the next call is due one period after the last
    *due* time), so the lateness of sample k is Σ (period − Te) up to it; measured from the
    least late sample (the schedule's phase is not known), so the minimum is 0."""
    lat = np.concatenate([[0.0], np.cumsum(np.asarray(periods) - te)]) * 1e3
    return lat - lat.min()


def _stats(periods, te):
    j = np.abs(periods - te) * 1e3
    lat = wakeup_latency(periods, te)
    return (f'jitter median {np.median(j):.3f} ms, p99 {np.percentile(j, 99):.3f} ms, max '
            f'{j.max():.3f} ms; periods > 1.5·Te {share_over(periods, te):.2f} %; latency '
            f'after the instant min/mean/p99/max {lat.min():.3f}/{lat.mean():.3f}/'
            f'{np.percentile(lat, 99):.3f}/{lat.max():.3f} ms')


def page_faults():
    """(minor, major) page faults of this process so far (getrusage)."""
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_minflt, r.ru_majflt


def _summary(te, setup, rows, seconds):
    """The line over the runs of one setup; ``rows``: (bare timer p99 jitter, loop p99 jitter,
    missed deadlines, samples, bare timer share over 1.5·Te) per run."""
    jb, jl, late, n, sb = common.columns(rows)
    return (f'== Te = {te * 1e3:g} ms, {setup}, {len(rows)} runs of {seconds:g} s: '
            f'p99 jitter median loop {np.median(jl):.3f} ms / bare timer '
            f'{np.median(jb):.3f} ms = ratio {np.median(jl / jb):.2f} (goal ≤ 1); '
            f'missed deadlines per run {late.astype(int).tolist()} (median share '
            f'{np.median(late / n * 100):.2f} %), bare timer periods > 1.5·Te median '
            f'{np.median(sb):.2f} %')


def add_priority_option(ap):
    ap.add_argument('--priority', type=int, default=0, help='SCHED_FIFO priority for the '
                    'bare timer and the loop alike (this process and the plant/controller '
                    'processes; the design worker stays normal); 0 = normal scheduling')


def use_priority(priority):
    """The same real-time setup for the bare timer (this process, from now on) and the
    loop's nodes."""
    from rgpc_ros.nodes.runtime import prepare_real_time
    PRIORITY['value'] = priority
    note = prepare_real_time(priority)
    print(f'scheduling: {note or "normal (no real-time priority)"}, set again on every '
          f'thread when a bare timer or a plant starts sampling', flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=60.0)
    ap.add_argument('--runs', type=int, default=5)
    ap.add_argument('--te', type=float, nargs='+', default=[0.01, 0.001])
    ap.add_argument('--setups', nargs='+', default=list(SETUPS), choices=list(SETUPS))
    ap.add_argument('--law', default=None, help='default: robustified at Te ≥ 5 ms, hinf below')
    add_priority_option(ap)
    args = ap.parse_args()
    use_priority(args.priority)
    for te in args.te:
        law = args.law or ('robustified' if te >= 0.005 else 'hinf')
        res = {s: [] for s in args.setups}
        for r in range(args.runs):
            for setup in args.setups:
                f0 = page_faults()
                base = bare_timer(te, args.seconds)
                cpu_bare = CPU['bare timer']
                f1 = page_faults()
                per, late, n = SETUPS[setup](te, args.seconds, law)
                f2 = page_faults()
                cpu = ', '.join(f'{name} {pct:.1f} %' for name, pct in CPU.items())
                res[setup].append((jitter_p99(base, te), jitter_p99(per, te), late, n,
                                   share_over(base, te)))
                print(f'Te = {te * 1e3:g} ms, run {r + 1}, {setup}, law {law}: bare timer '
                      f'{_stats(base, te)}; page faults minor/major {f1[0] - f0[0]}/'
                      f'{f1[1] - f0[1]}; CPU {cpu_bare:.1f} % | loop {_stats(per, te)}; page '
                      f'faults of this process (the plant'
                      f'{"" if setup == "processes" else " and every node"}, start and design '
                      f'included) {f2[0] - f1[0]}/{f2[1] - f1[1]}; CPU per process: {cpu}; '
                      f'missed deadlines {late} of {n} ({late / max(n, 1) * 100:.2f} %)',
                      flush=True)
        for setup, rows in res.items():
            print(_summary(te, setup, rows, args.seconds), flush=True)


if __name__ == '__main__':
    main()
