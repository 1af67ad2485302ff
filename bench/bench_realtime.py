"""Real-time mode: sampling jitter and missed deadlines of the loop against a bare rclpy
timer at the same period, same run.

    .venv/bin/python bench/bench_realtime.py [--seconds 30] [--te 0.01 0.001]

Jitter = |period − Te| of successive plant samples (wall clock).  A sample whose command
did not arrive before the next sample instant is a missed deadline (counted by the plant).
"""

import argparse
import time

import numpy as np

import common  # noqa: F401


def bare_timer(te, seconds, kind='events'):
    from rclpy.node import Node
    from rclpy.task import Future
    ctx = common.context()
    node = Node('bare_timer', context=ctx)
    stamps = []
    done = Future()

    def tick():
        stamps.append(time.monotonic())
        if stamps[-1] - stamps[0] > seconds:
            done.set_result(True)
    node.create_timer(te, tick)
    ex = common.executor(kind, ctx)
    ex.add_node(node)
    ex.spin_until_future_complete(done, timeout_sec=seconds + 10)
    node.destroy_node()
    ex.shutdown()
    ctx.try_shutdown()
    return np.diff(stamps)


def loop_real_time(te, seconds, kind='events', law='robustified'):
    from rgpc_ros.core.config import load_yaml
    from rgpc_ros.paths import config_path
    flat = dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': seconds,
                                                         'plant.te': te})
    if te < 0.005:
        flat['gpc.n2'] = int(round(0.06 / te))   # keep the 60 ms horizon of the paper
    with common.loop_run(flat, law=law, mode='real_time',
                         executor='single_threaded' if kind == 'single' else kind) as run:
        run.spin(timeout=seconds * 3 + 60)
        stats = run.stats
        return np.asarray(stats['periods']), stats['late_commands'], run['plant'].k


def _stats(periods, te):
    j = np.abs(periods - te) * 1e3
    half = float(np.mean(periods > 1.5 * te) * 100)
    return (f'jitter median {np.median(j):.3f} ms, p99 {np.percentile(j, 99):.3f} ms, max '
            f'{j.max():.3f} ms; periods > 1.5·Te: {half:.2f} %')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=30.0)
    ap.add_argument('--te', type=float, nargs='+', default=[0.01, 0.001])
    ap.add_argument('--law', default='robustified')
    args = ap.parse_args()
    for te in args.te:
        base = bare_timer(te, args.seconds)
        per, late, n = loop_real_time(te, args.seconds, law=args.law)
        jb = np.percentile(np.abs(base - te), 99)
        jl = np.percentile(np.abs(per - te), 99)
        print(f'Te = {te * 1e3:g} ms, {args.seconds:g} s, law {args.law}', flush=True)
        print(f'  bare timer: {_stats(base, te)}')
        print(f'  loop      : {_stats(per, te)}; missed deadlines {late} of {n} '
              f'({late / max(n, 1) * 100:.2f} %); p99 ratio loop/bare {jl / jb:.2f}', flush=True)


if __name__ == '__main__':
    main()
