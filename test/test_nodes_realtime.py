"""Real-time mode: the plant samples on a wall-clock timer; lateness is counted, not hidden."""

import os

import numpy as np
import pytest

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.simulate import simulate
from rgpc_ros.paths import config_path

pytestmark = pytest.mark.timeout(120)


def test_real_time_run_matches_offline_until_first_late_command(loop):
    flat = dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': 3.0})
    run = loop(flat, law='robustified', mode='real_time').run(timeout=60)
    log, stats = run.log, run.stats
    periods = np.array(stats['periods'])
    assert abs(np.median(periods) - 0.01) < 0.001
    p = validate(flat)
    d = design_all(p)
    sig = simulate(d.laws['robustified'], d.plant, d.te, scenario_from(p))
    # the plant starts only when the controller has its law and listens: the design (about
    # 1 s, 100 samples) is not run open loop; a first command later than Te is counted apart
    # as open-loop samples, later ones as missed deadlines
    assert stats['open_loop_samples'] <= 5, stats['open_loop_samples']
    late = stats['late_commands'] + stats['open_loop_samples']
    diff = np.abs(log[:, 3] - sig.u[:len(log)])
    # the first late command: the plant holds u (the logged command repeats the last one
    # bit for bit — a computed command never does under this noise), or, when the first
    # command was late, from sample 0 on (open loop)
    held = np.flatnonzero(log[1:, 3] == log[:-1, 3]) + 1
    first_late = 0 if stats['open_loop_samples'] else int(held[0]) if held.size else len(log)
    print(f'\nlate {late} (open loop {stats["open_loop_samples"]}), first late sample '
          f'{first_late} of {len(log)}, missing disturbance {stats["missing_disturbance"]}')
    assert late > 0 or first_late == len(log)
    # until the first late command the run is the offline simulation, sample for sample
    assert np.all(diff[:first_late] <= 1e-9), int(np.argmax(diff[:first_late] > 1e-9))
    assert late < 0.05 * len(log)


@pytest.mark.timeout(120)
def test_real_time_run_waits_for_a_late_design_server_instead_of_running_open_loop(tmp_path):
    """As a user may start them: controller, disturbance and plant in real time first, the
    design server 3 s later.  The controller joins the loop only with its law, so the plant
    waits: no sample runs open loop while the design is fetched (before: ~300 of them)."""
    import re
    import time
    from process_helpers import LoopProcesses
    rt = 'mode:=real_time'
    with LoopProcesses(tmp_path, ['scenario.noise.variance:=0.0'],
                       prefix=f'late{os.getpid()}') as nodes:
        nodes.start('disturbance')
        nodes.start('controller', rt, 'law:=robustified')
        plant = nodes.start('plant', rt, 'steps:=300')
        assert plant.wait_log('waiting for', timeout=30), plant.log[-2000:]
        time.sleep(3.0)
        nodes.start('design_server')
        assert plant.wait_log('run complete: 300 samples', timeout=60), \
            '\n'.join(f'--- {n}\n{log[-1500:]}' for n, log in nodes.logs().items())
    line = plant.log.split('run complete: 300 samples;')[1].splitlines()[0]
    counts = {k: int(v) for k, v in re.findall(r'(\w+) (\d+)', line)}
    assert counts['open_loop_samples'] <= 5, line
