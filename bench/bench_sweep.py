"""Robustness sweep: 10 000 perturbed plants inside the W3 bound, vectorized, per law, against
the same count of closed-loop pole computations done one plant at a time (same run, a sample
of 200 plants scaled up).

    .venv/bin/python bench/bench_sweep.py [--n 10000]
"""

import argparse
import sys
import time
import warnings

import numpy as np

import common

warnings.filterwarnings('ignore')


def bar(done, n):
    k = int(30 * done / n)
    sys.stdout.write(f'\r  [{"#" * k}{"." * (30 - k)}] {done}/{n}')
    sys.stdout.flush()
    if done == n:
        sys.stdout.write('\n')


def per_plant_baseline(design, law, m=200):
    """Closed-loop poles of m perturbed plants, one at a time (ZOH of G·(1 + W3·δ))."""
    from rgpc_ros.core.analysis import closed_loop_poles
    from rgpc_ros.core.plant import discretize
    from rgpc_ros.core.robustness import perturbed_plant
    rng = np.random.default_rng(1)
    t0 = time.perf_counter()
    for _ in range(m):
        r, a = rng.uniform(-1, 1), 10 ** rng.uniform(-1, 3)
        mp = discretize(perturbed_plant(design.plant, design.weights.w3, r, a), design.te)
        closed_loop_poles(law, mp)
    return (time.perf_counter() - t0) / m


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--n', type=int, default=10000)
    args = ap.parse_args()
    from rgpc_ros.core.robustness import sweep
    d = common.paper_design()
    for name, law in d.laws.items():
        print(f'{name}:')
        t0 = time.perf_counter()
        res = sweep(law, d.sampled_plant, d.weights, n=args.n, progress=bar)
        el = time.perf_counter() - t0
        per = per_plant_baseline(d, law) if name in ('primary', 'hinf') else None
        extra = (f'; one-at-a-time pole check {per * 1e3:.2f} ms/plant → {per * args.n:.1f} s '
                 f'for {args.n} (ratio {per * args.n / el:.0f}×)') if per else ''
        print(f'  {args.n} plants in {el:.3f} s: stable {res["fraction_stable"] * 100:.2f} %, '
              f'worst ‖Sd‖∞ {res["sd_peak"].max():.3g}, worst ‖Sc‖∞ '
              f'{res["sc_peak"][res["stable"]].max() if res["stable"].any() else np.nan:.3g}'
              + extra)


if __name__ == '__main__':
    main()
