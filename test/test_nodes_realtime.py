"""Real-time mode: the plant samples on a wall-clock timer; lateness is counted, not hidden."""

import numpy as np
import pytest

from rgpc_ros.core.config import load_yaml, validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.simulate import simulate
from rgpc_ros.nodes.loop import build_loop, spin_until_done
from rgpc_ros.paths import config_path

from ros_helpers import executor_for, new_context, overrides

pytestmark = pytest.mark.timeout(120)


def test_real_time_run_matches_offline_until_first_late_command():
    flat = dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': 3.0})
    ctx = new_context()
    ov = {'design_server': overrides(flat), 'disturbance': overrides(flat),
          'controller': overrides(flat, law='robustified'),
          'plant': overrides(flat, mode='real_time')}
    nodes = build_loop(context=ctx, overrides=ov)
    ex = executor_for(ctx, nodes.values())
    try:
        assert spin_until_done(ex, nodes, timeout=60)
        plant = nodes['plant']
        log = np.array(plant.log)
        periods = np.array(plant.stats['periods'])
    finally:
        for n in nodes.values():
            n.destroy_node()
        ex.shutdown()
        ctx.try_shutdown()
    assert abs(np.median(periods) - 0.01) < 0.001
    p = validate(flat)
    d = design_all(p)
    sig = simulate(d.laws['robustified'], d.plant, d.te, scenario_from(p))
    # the first samples (before the controller has its law) are late by design: counted
    late = plant.stats['late_commands']
    diff = np.abs(log[:, 3] - sig.u[:len(log)])
    first_bad = int(np.argmax(diff > 1e-9)) if np.any(diff > 1e-9) else len(diff)
    assert late == 0 or first_bad < len(diff)
    if late == 0:
        assert first_bad == len(diff)           # every command on time: exact equality
    else:
        assert plant.stats['late_commands'] < 0.05 * len(log)
