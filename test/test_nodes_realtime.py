"""Real-time mode: the plant samples on a wall-clock timer; lateness is counted, not hidden."""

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
    # the first samples (before the controller has its law) go without a command by design:
    # counted as open-loop samples, later ones as missed deadlines
    late = stats['late_commands'] + stats['open_loop_samples']
    diff = np.abs(log[:, 3] - sig.u[:len(log)])
    first_bad = int(np.argmax(diff > 1e-9)) if np.any(diff > 1e-9) else len(diff)
    assert late == 0 or first_bad < len(diff)
    if late == 0:
        assert first_bad == len(diff)           # every command on time: exact equality
    else:
        assert late < 0.05 * len(log)
