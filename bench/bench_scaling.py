"""How cost grows (issue 24, goal 3): each row a same-run ratio against its smallest case, and
the growth exponent p of time ∝ size^p fitted over the rows (log-log least squares).

    .venv/bin/python bench/bench_scaling.py [--quick] [--only design|recordings|sweep|loops]

- **design**: ``design_all`` (GPC, H∞, both Youla laws, the analysis) against the plant order
  2 … 8 (the paper's plant with real poles −40, −60, … added, DC gain 9 kept; the model is the
  plant, without the paper's extra model delay, N2 = 20: the paper's tuning does not stabilize
  orders above 3) and against N2 6 … 120 on the paper's plant (no extra model delay either:
  with it N2 = 30 does not stabilize); median of ``--repeats``.
- **recordings**: ``rgpc replay`` and ``rgpc identify --auto`` as processes (a user's run), on
  an open-loop PRBS experiment of 4 k … 60 k samples in the loop's own layout: wall time and
  peak RSS (``os.wait4``).
- **sweep**: the vectorized robustness sweep (``core.robustness.sweep``) over 1 k … 100 k
  perturbed plants, per law.
- **loops**: 1, 2, 4, 8 loops at 100 Hz on one machine, each its five nodes as separate
  processes in a namespace of its own (``-r`` remaps), ``--loop-seconds`` of real time: late
  commands per loop and CPU % per loop (user + system time of its processes over the run),
  against a bare rclpy 100 Hz timer with a JointState echo in the same run (two processes,
  rclpy's SingleThreadedExecutor, as ``rclpy.spin``).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

import common

sys.path.insert(0, os.path.join(common.ROOT, 'test'))
from process_helpers import LoopProcesses, rgpc_process  # noqa: E402 (the tests' helpers)

warnings.filterwarnings('ignore')


def growth(sizes, times):
    """Exponent p of times ∝ sizes^p (log-log least squares)."""
    s, t = np.log(np.asarray(sizes, float)), np.log(np.asarray(times, float))
    return float(np.polyfit(s, t, 1)[0])


def table(title, size_name, rows, keys):
    """rows: (size, {key: value}); prints each value and its ratio to the first row's."""
    print(f'\n{title}')
    head = f'  {size_name:>10}' + ''.join(f' | {k:>22}' for k in keys)
    print(head)
    base = rows[0][1]
    for size, vals in rows:
        cells = []
        for k in keys:
            v = vals.get(k)
            if v is None or not np.isfinite(v):
                cells.append(f' | {"—":>22}')
            else:
                ratio = f'{v / base[k]:6.2f}×' if base.get(k) else '   —  '
                cells.append(f' | {v:11.4g} ({ratio})')
        print(f'  {size:>10}' + ''.join(cells))
    for k in keys:
        pts = [(s, v[k]) for s, v in rows if v.get(k) is not None and np.isfinite(v[k])]
        if len(pts) >= 2 and all(v > 0 for _, v in pts):
            sizes, vals = (np.asarray(c, float) for c in zip(*pts))
            slope, offset = np.polyfit(sizes, vals, 1)
            unit = size_name[:-1] if size_name.endswith('s') else size_name
            print(f'  {k}: grows as {size_name}^{growth(sizes, vals):.2f}; linear fit '
                  f'{offset:.4g} + {slope:.4g} per {unit}')


# -- design --------------------------------------------------------------------------------------
def plant_of_order(n):
    """The paper's plant 9000/(s³ + 30 s² + 700 s + 1000) (poles −1.5, −14 ± 21j), order n:
    n = 2 keeps the complex pair, n > 3 adds real poles −40, −60, …; DC gain 9."""
    poles = [-14 + 21j, -14 - 21j]
    if n >= 3:
        poles.append(-1.5)
    poles += [-40.0 - 20.0 * i for i in range(max(0, n - 3))]
    den = np.real(np.poly(poles))
    return [9.0 * float(den[-1])], [float(v) for v in den]


def design_seconds(overrides, repeats):
    from rgpc_ros.core.config import load_yaml, validate
    from rgpc_ros.core.design import design_all
    flat = load_yaml(common.PAPER)
    flat.update(overrides)
    p = validate(flat)
    from rgpc_ros.core.errors import RgpcError
    times, served = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        try:
            d = design_all(p)
        except RgpcError as exc:
            return float('nan'), [f'none ({exc})'[:160]]
        times.append(time.perf_counter() - t0)
        served = sorted(d.laws)
    return common.median(times), served


def bench_design(quick, repeats):
    design_seconds({}, 1)          # imports and first-call costs, not timed
    orders = (2, 3, 5) if quick else (2, 3, 4, 5, 6, 8)
    rows = []
    for n in orders:
        num, den = plant_of_order(n)
        sec, served = design_seconds({'plant.num': num, 'plant.den': den, 'gpc.n2': 20,
                                      'model.extra_delay': 0}, repeats)
        print(f'  order {n}: {sec:.3f} s, laws served: {", ".join(served)}', flush=True)
        rows.append((n, {'design [s]': sec}))
    table('design_all against the plant order (model = plant, model.extra_delay 0, N2 20)',
          'order', rows,
          ['design [s]'])
    rows = []
    for n2 in ((6, 30, 60) if quick else (6, 15, 30, 60, 120)):
        sec, served = design_seconds({'gpc.n2': n2, 'model.extra_delay': 0}, repeats)
        print(f'  N2 {n2}: {sec:.3f} s, laws served: {", ".join(served)}', flush=True)
        rows.append((n2, {'design [s]': sec}))
    table('design_all against the prediction horizon N2 (paper plant, model.extra_delay 0)',
          'N2', rows,
          ['design [s]'])


# -- recordings ----------------------------------------------------------------------------------
def write_experiment(path, n, te=0.01, seed=0):
    """An open-loop PRBS experiment of ``n`` samples on the paper's plant, in the loop's layout
    (/rgpc/measurement, /rgpc/command), with the `rgpc` record replay and identify read."""
    import control
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore
    from scipy import signal
    rng = np.random.default_rng(seed)
    u = 0.5 * np.repeat(rng.integers(0, 2, n // 4 + 1) * 2.0 - 1.0, 4)[:n]
    gd = control.c2d(control.tf([9000.0], [1.0, 30.0, 700.0, 1000.0]), te, 'zoh')
    num, den = np.ravel(gd.num[0][0]), np.ravel(gd.den[0][0])
    y = signal.lfilter(np.concatenate([np.zeros(len(den) - len(num)), num]), den, u)
    ym = y + rng.normal(0.0, np.sqrt(0.001), n)
    ts = get_typestore(Stores.ROS2_JAZZY)
    typ = 'sensor_msgs/msg/JointState'
    with open(path, 'wb') as fh:
        w = Writer(fh)
        w.add_metadata('rgpc', {'params': json.dumps({
            'plant.te': te, 'scenario.duration': (n - 1) * te,
            'scenario.excitation.shape': 'prbs', 'scenario.excitation.target': 'command',
            'limits.u_min': -10.0, 'limits.u_max': 10.0}), 'law': '', 'mode': 'lock_step'})
        schema = w.register_msgdef(typ, ts.generate_msgdef(typ, ros_version=2)[0])
        for k in range(n):
            t = int(round(k * te * 1e9))
            stamp = {'sec': t // 10**9, 'nanosec': t % 10**9}
            held = float(u[k - 1]) if k else 0.0
            w.write_message('/rgpc/measurement', schema, dict(
                header={'stamp': stamp, 'frame_id': ''},
                name=['actuator_measured', 'actuator_true'], position=[ym[k], y[k]],
                velocity=[], effort=[held, held]), log_time=t + 300_000, publish_time=t)
            w.write_message('/rgpc/command', schema, dict(
                header={'stamp': stamp, 'frame_id': ''}, name=['actuator'], position=[0.0],
                velocity=[], effort=[float(u[k])]), log_time=t + 800_000, publish_time=t)
        w.finish()


def bench_recordings(quick):
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in ((4000, 16000) if quick else (4000, 8000, 16000, 30000, 60000)):
            path = os.path.join(tmp, f'exp{n}.mcap')
            write_experiment(path, n)
            vals = {}
            for cmd, extra in (('replay', []), ('identify', ['--auto'])):
                code, rss, wall, err = rgpc_process([cmd, path, '--json', *extra])
                if code != 0:
                    print(f'  rgpc {cmd} {path}: exit {code}: {err.strip()[-300:]}')
                vals[f'{cmd} [s]'] = wall if code == 0 else float('nan')
                vals[f'{cmd} RSS [MB]'] = rss
            print(f'  {n} samples: ' + ', '.join(f'{k} {v:.3g}' for k, v in vals.items()),
                  flush=True)
            rows.append((n, vals))
    table('rgpc replay / identify --auto (processes) against the recording length',
          'samples', rows, ['replay [s]', 'replay RSS [MB]', 'identify [s]',
                            'identify RSS [MB]'])


# -- sweep ---------------------------------------------------------------------------------------
def bench_sweep(quick):
    from rgpc_ros.core.robustness import sweep
    d = common.paper_design()
    counts = (1000, 10000) if quick else (1000, 10000, 100000)
    rows = []
    for n in counts:
        vals = {}
        for name, law in d.laws.items():
            t0 = time.perf_counter()
            sweep(law, d.sampled_plant, d.weights, n=n)
            vals[f'{name} [s]'] = time.perf_counter() - t0
        print(f'  {n} plants: ' + ', '.join(f'{k} {v:.3g}' for k, v in vals.items()),
              flush=True)
        rows.append((n, vals))
    table('robustness sweep against the number of plants', 'plants', rows,
          [f'{name} [s]' for name in d.laws])


# -- loops ---------------------------------------------------------------------------------------
def run_loops(count, seconds):
    """``count`` namespaced real-time loops at once; per loop (late commands, CPU %)."""
    from rgpc_ros.domains import claim_domain_id
    domain = claim_domain_id()
    env = {'ROS_DOMAIN_ID': str(domain)}
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        loops = []
        try:
            for i in range(count):
                lp = LoopProcesses(os.path.join(tmp, f'l{i}'), env=env, prefix=f'scale{i}',
                                   params=['mode:=real_time',
                                           f'scenario.duration:={seconds}'])
                os.makedirs(lp.logdir)
                lp.start('design_server')
                lp.start('disturbance')
                lp.start('controller', 'law:=robustified')
                lp.start('plant', 'start_timeout:=120.0')
                loops.append(lp)
            for lp in loops:
                if not lp['plant'].wait_log('commands from', 180):
                    raise RuntimeError('a loop did not start: ' + lp['plant'].log[-500:])
            # CPU over the middle of the runs, every process still running
            time.sleep(1.0)
            cpu0, t0 = [_loop_cpu(lp) for lp in loops], time.monotonic()
            time.sleep(max(1.0, seconds - 4.0))
            cpu1, wall = [_loop_cpu(lp) for lp in loops], time.monotonic() - t0
            for lp in loops:
                lp['plant'].wait_log('run complete:', seconds + 60)
            for lp, c0, c1 in zip(loops, cpu0, cpu1):
                out.append((_count(lp['plant'].log, 'late_commands'),
                            100.0 * (c1 - c0) / wall))
        finally:
            for lp in loops:
                lp.stop_all()
    return out


def _loop_cpu(lp):
    return sum(common.cpu_seconds(p.proc.pid) for p in lp.procs.values())


def _count(log, key):
    import re
    m = re.findall(rf'{key} (\d+)', log)
    return int(m[-1]) if m else float('nan')


PING_PONG = r'''
import os, sys, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
rclpy.init()
side, kind = sys.argv[1], sys.argv[2]
node = Node(f'pp_{side}')
out = node.create_publisher(JointState, f'/pp/{side}', 10)
def answer(msg):
    if side == 'b':
        out.publish(msg)
node.create_subscription(JointState, '/pp/' + ('b' if side == 'a' else 'a'), answer, 10)
if side == 'a':
    msg = JointState(name=['actuator_measured', 'actuator_true'], position=[0.0, 0.0],
                     effort=[0.0, 0.0])
    node.create_timer(0.01, lambda: out.publish(msg))
if kind == 'events':
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
else:
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor()
ex.add_node(node)
ex.spin()
'''


def bare_ping_pong_cpu(seconds, domain, kind):
    """CPU % of the baseline: a bare rclpy 100 Hz timer publishing a JointState and a second
    process answering each one (the loop's message pattern, no laws, no plant), the two
    processes together."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    procs = [subprocess.Popen([sys.executable, '-c', PING_PONG, side, kind], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for side in ('b', 'a')]
    try:
        time.sleep(4.0)
        c0, t0 = sum(common.cpu_seconds(p.pid) for p in procs), time.monotonic()
        time.sleep(max(1.0, seconds - 4.0))
        c1, wall = sum(common.cpu_seconds(p.pid) for p in procs), time.monotonic() - t0
    finally:
        for p in procs:
            p.kill()
            p.wait(10)
    return 100.0 * (c1 - c0) / wall


def bench_loops(quick, seconds):
    from rgpc_ros.domains import claim_domain_id
    domain = claim_domain_id()
    # the baseline spins rclpy's SingleThreadedExecutor, as rclpy.spin does: the
    # EventsExecutor's own spin() busy-waits (199 % for the pair, 2026-12-17; the nodes spin
    # it in slices, runtime.spin_while_ok)
    bare = bare_ping_pong_cpu(seconds, domain, 'single')
    print(f'  baseline, a bare rclpy 100 Hz timer and a JointState echo (2 processes, '
          f'SingleThreadedExecutor): CPU {bare:.1f} %', flush=True)
    rows = []
    for count in ((1, 2) if quick else (1, 2, 4, 8)):
        per = run_loops(count, seconds)
        late = [p[0] for p in per]
        cpu = [p[1] for p in per]
        n = seconds * 100 + 1
        vals = {'late % per loop': 100.0 * float(np.mean(late)) / n,
                'CPU % per loop': float(np.mean(cpu)),
                'CPU / bare ping-pong': float(np.mean(cpu)) / bare}
        print(f'  {count} loop(s): late commands {late} of {n} each; CPU % per loop '
              f'{[round(c, 1) for c in cpu]}', flush=True)
        rows.append((count, vals))
    table('real-time loops at 100 Hz on one machine (separate processes, normal priority)',
          'loops', rows, ['late % per loop', 'CPU % per loop', 'CPU / bare ping-pong'])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='fewer, smaller cases')
    ap.add_argument('--only', choices=('design', 'recordings', 'sweep', 'loops'))
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--loop-seconds', type=float, default=20.0)
    args = ap.parse_args()
    print(f'bench_scaling {time.strftime("%Y-%m-%d %H:%M")}, load average '
          f'{os.getloadavg()[0]:.1f}, {os.cpu_count()} cores')
    jobs = {'design': lambda: bench_design(args.quick, 1 if args.quick else args.repeats),
            'recordings': lambda: bench_recordings(args.quick),
            'sweep': lambda: bench_sweep(args.quick),
            'loops': lambda: bench_loops(args.quick, 5.0 if args.quick else
                                         args.loop_seconds)}
    for name, job in jobs.items():
        if args.only in (None, name):
            job()


if __name__ == '__main__':
    main()
