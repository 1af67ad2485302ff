"""Re-design during a real-time loop: missed deadlines with re-designs against the same loop
without, same run.

    .venv/bin/python bench/bench_redesign.py [--seconds 30] [--runs 3] [--te 0.01]
                                             [--every 4] [--setups one_process processes]

A client in a process of its own (bench/redesign_client.py, as ``ros2 param set`` would) changes
gpc.lambda every ``--every`` s (default 4) while the loop runs in real time (robustified law),
so every write is a full re-design (all four laws, the exact exports) on the design server's
worker process, and a reload of every law in the controller (conditioned a slice per sample,
swapped in at once).  Per run: the loop without re-designs, then with; missed deadlines of both
(goal: none caused — the same count with as without), the re-designs served, and p99 jitter of
both.
"""

import argparse
import os
import signal
import subprocess
import sys

import numpy as np

import common  # noqa: F401
from bench_realtime import SETUPS, add_priority_option, jitter_p99, use_priority

HERE = os.path.dirname(os.path.abspath(__file__))


def with_redesigns(every, served):
    """A ``during`` hook for bench_realtime's setups: start the client on the loop's domain;
    its stop function appends (writes, announced) to ``served``."""
    def during(domain):
        env = common.node_env()
        proc = subprocess.Popen([sys.executable, os.path.join(HERE, 'redesign_client.py'),
                                 '--domain', str(domain), '--every', str(every)],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True)

        def stop():
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=20)
            fields = dict(f.split('=') for f in out.split())
            served.append((int(fields['writes']), int(fields['announced'])))
        return stop
    return during


def _summary(te, setup, rows, seconds):
    """The line over the runs of one setup; ``rows``: (missed deadlines without, with
    re-designs, re-designs announced, p99 jitter without, with) per run."""
    l0, l1, ann, j0, j1 = common.columns(rows)
    return (f'== {setup}, {len(rows)} runs of {seconds:g} s at Te = {te * 1e3:g} ms: '
            f'missed deadlines without re-design {l0.astype(int).tolist()}, with '
            f'{l1.astype(int).tolist()} ({ann.astype(int).tolist()} re-designs); median p99 '
            f'jitter with/without {np.median(j1):.3f}/{np.median(j0):.3f} ms')


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=30.0)
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--te', type=float, default=0.01)
    ap.add_argument('--every', type=float, default=4.0)
    ap.add_argument('--law', default='robustified')
    ap.add_argument('--setups', nargs='+', default=list(SETUPS), choices=list(SETUPS))
    add_priority_option(ap)
    args = ap.parse_args()
    use_priority(args.priority)
    te = args.te
    for setup in args.setups:
        rows = []
        for r in range(args.runs):
            per0, late0, n0 = SETUPS[setup](te, args.seconds, args.law)
            served = []
            per1, late1, n1 = SETUPS[setup](te, args.seconds, args.law,
                                            during=with_redesigns(args.every, served))
            writes, announced = served[0] if served else (0, 0)
            rows.append((late0, late1, announced, jitter_p99(per0, te), jitter_p99(per1, te)))
            print(f'Te = {te * 1e3:g} ms, {setup}, run {r + 1}: without re-design {late0} '
                  f'missed deadlines of {n0} (p99 jitter {jitter_p99(per0, te):.3f} ms) | with '
                  f'{announced} re-designs served ({writes} writes): {late1} missed of {n1} '
                  f'(p99 jitter {jitter_p99(per1, te):.3f} ms)', flush=True)
        print(_summary(te, setup, rows, args.seconds), flush=True)


if __name__ == '__main__':
    main()
