"""Offline speed: one controller update, the design pipeline, and the simulation — each with
a baseline measured in the same run.

    .venv/bin/python bench/bench_offline.py [--repeats 5]

* controller step: RuntimeLaw.step per law (median, p99 µs) vs a bare 8-tap Python FIR update.
* design: design_all on config/paper.yaml with W2 = 0.1 vs python-control ``mixsyn`` alone on
  the same continuous weights (mixsyn needs W2: without it the problem is singular and it
  hangs).
* simulation: samples/s of ``simulate`` (linear path) vs a plain per-sample Python loop of the
  same law and vs python-control ``forced_response`` on the closed loop (primary GPC; the
  robustified law's rate alongside; 5, 100 and 1000 s runs).
"""

import argparse
import statistics
import time
import warnings

import numpy as np

import common

warnings.filterwarnings('ignore')


def _percentiles(xs):
    xs = np.asarray(xs) * 1e6
    return float(np.median(xs)), float(np.percentile(xs, 99))


def bench_step(design, n=20000):
    out = {}
    taps = [0.1] * 8
    buf = [0.0] * 8

    def fir(x):
        buf.insert(0, x)
        buf.pop()
        acc = 0.0
        for c, v in zip(taps, buf):
            acc += c * v
        return acc
    ts = []
    for i in range(n):
        t0 = time.perf_counter()
        fir(0.001 * i)
        ts.append(time.perf_counter() - t0)
    out['baseline_fir8'] = _percentiles(ts)
    for name, law in design.laws.items():
        rt = law.runtime()
        ts = []
        for i in range(n):
            t0 = time.perf_counter()
            rt.step(0.001 * (i % 100), 1.0)
            ts.append(time.perf_counter() - t0)
        out[name] = _percentiles(ts)
    return out


def bench_design(repeats):
    import control as ct
    from rgpc_ros.core.config import validate
    from rgpc_ros.core.design import design_all
    p = validate({'model.extra_delay': 1, 'hinf.w2.num': [0.1], 'hinf.w2.den': [1.0]})
    G = ct.tf([9000], [1, 30, 700, 1000])
    W1 = ct.tf([1 / 900, 0, 1], [0.01, 0.02, 0.01])
    W2 = ct.tf([0.1], [1])
    W3 = ct.tf([0.1, 1], [3.16 / 300, 3.16])
    t_ours, t_mix = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        d = design_all(p)
        d.analysis()
        t_ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ct.mixsyn(G, W1, W2, W3)
        t_mix.append(time.perf_counter() - t0)
    return statistics.median(t_ours), statistics.median(t_mix)


def bench_sim(design, duration, repeats):
    import control as ct
    from rgpc_ros.core.plant import ZOHSimulator
    from rgpc_ros.core.simulate import Scenario, seed_at_rest, simulate
    law = design.laws['primary']
    sc = Scenario(duration=duration)
    n = sc.n_samples(design.te)
    t_sim, t_loop, t_fr, t_you = [], [], [], []
    # closed loop from w(t+lead) and d to y for forced_response
    from rgpc_ros.core.polynomials import DELTA, padd, pmul, pshift
    s, r, t = law.implemented
    A, qB = design.sampled_plant.A, design.sampled_plant.qB
    pc = padd(pmul(A, s), pmul(qB, r))
    m = max(len(pc), len(qB) + len(t))
    gc = ct.tf(np.pad(pmul(qB, t), (0, m - len(pmul(qB, t)))), np.pad(pc, (0, m - len(pc))),
               design.te)
    del DELTA, pshift
    w = sc.reference_preview(np.arange(n), design.te, law.lead)
    for _ in range(repeats):
        t0 = time.perf_counter()
        simulate(law, design.plant, design.te, sc)          # 'auto': linear, no limits
        t_sim.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        simulate(design.laws['robustified'], design.plant, design.te, sc)
        t_you.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        rt = law.runtime()
        sim = ZOHSimulator(design.plant, design.te)
        seed_at_rest(rt, sc, design.te, law.lead)
        for k in range(n):
            y = sim.output()
            sim.advance(rt.step(y, w[k]))
        t_loop.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ct.forced_response(gc, T=np.arange(n) * design.te, U=w)
        t_fr.append(time.perf_counter() - t0)
    return (n, statistics.median(t_sim), statistics.median(t_loop), statistics.median(t_fr),
            statistics.median(t_you))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeats', type=int, default=5)
    args = ap.parse_args()
    design = common.paper_design()
    st = bench_step(design)
    base = st.pop('baseline_fir8')
    print(f'controller step (µs, median / p99); baseline 8-tap Python FIR '
          f'{base[0]:.2f} / {base[1]:.2f}')
    for name, (med, p99) in st.items():
        print(f'  {name:22s} {med:6.2f} / {p99:6.2f}   ratio to baseline {med / base[0]:.2f}')
    ours, mix = bench_design(args.repeats)
    print(f'design pipeline (GPC + H∞ + both Q + analysis), W2 = 0.1: {ours:.3f} s; '
          f'python-control mixsyn alone {mix:.3f} s; ratio {ours / mix:.2f}')
    for dur in (5.0, 100.0, 1000.0):
        n, ts, tl, tf, ty = bench_sim(design, dur, args.repeats)
        print(f'simulation {dur:g} s ({n} samples): simulate primary {n / ts:10.0f} samples/s, '
              f'robustified {n / ty:10.0f} | per-sample Python loop {n / tl:9.0f} (ratio '
              f'{tl / ts:.1f}) | forced_response on the closed loop {n / tf:9.0f} (ratio '
              f'{tf / ts:.1f})')


if __name__ == '__main__':
    main()
