"""The plant's memory over a long real-time run (issue 26: RSS flat within 5 MB over 10 min).

    .venv/bin/python bench/bench_plant_rss.py [--minutes 10] [--every 10]

Design server, disturbance, controller and plant run as separate processes
(``python -m rgpc_ros.nodes.<node>``, config/paper.yaml, ``mode: real_time``, ``steps: -1``);
the plant's resident set size is read from /proc/<pid>/status every ``--every`` s.  The
baseline is the plant's own RSS one minute in (start-up, imports and the first windows done);
prints the RSS over time and the growth from that baseline to the end (goal ≤ 5 MB, and
flat: its in-memory log and periods are windows of LOG_WINDOW samples, which fill in 100 s at
Te = 10 ms).  A second column gives the controller's RSS, measured alike, for comparison.
"""

import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))

from process_helpers import LoopProcesses  # noqa: E402
from rgpc_ros.domains import claim_domain_id  # noqa: E402


def rss_mb(pid):
    with open(f'/proc/{pid}/status') as fh:
        for line in fh:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--every', type=float, default=10.0)
    args = ap.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(claim_domain_id()))
    with tempfile.TemporaryDirectory() as logdir, LoopProcesses(logdir, env=env) as procs:
        procs.start('design_server')
        procs.start('disturbance')
        ctrl = procs.start('controller', 'law:=robustified', 'mode:=real_time')
        plant = procs.start('plant', 'mode:=real_time', 'steps:=-1')

        t0, rows = time.monotonic(), []
        while time.monotonic() - t0 < args.minutes * 60:
            if procs.ended():
                sys.exit(f'a node ended: {procs.ended()}')
            t = time.monotonic() - t0
            rows.append((t, rss_mb(plant.proc.pid), rss_mb(ctrl.proc.pid)))
            print(f'{t:7.0f} s  plant {rows[-1][1]:8.1f} MB  controller {rows[-1][2]:8.1f} MB',
                  flush=True)
            time.sleep(args.every)
    base = next((r for r in rows if r[0] >= 60), rows[0])
    end = rows[-1]
    print(f'plant RSS growth from {base[0]:.0f} s to {end[0]:.0f} s: {end[1] - base[1]:+.2f} MB '
          f'(goal ≤ 5 MB); controller {end[2] - base[2]:+.2f} MB')


if __name__ == '__main__':
    main()
