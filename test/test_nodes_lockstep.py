"""The loop over real rclpy/Fast DDS in lock-step equals the offline simulation."""

import numpy as np
import pytest

from rgpc_ros.core.config import validate
from rgpc_ros.core.design import design_all, scenario_from
from rgpc_ros.core.simulate import simulate

from process_helpers import PAPER_FLAT

pytestmark = pytest.mark.timeout(120)

@pytest.fixture(scope='module')
def offline():
    p = validate(PAPER_FLAT)
    d = design_all(p)
    return d, scenario_from(p)


@pytest.mark.parametrize('law', ['primary', 'robustified', 'robustified_integral', 'hinf'])
def test_lock_step_equals_offline_simulation(law, offline, loop):
    d, sc = offline
    run = loop(dict(PAPER_FLAT, **{'scenario.duration': 5.0}), law=law).run(timeout=60)
    log, ctrl = run.log, run['controller']
    sig = simulate(d.laws[law], d.plant, d.te, sc)
    assert log.shape[0] == len(sig.t)
    np.testing.assert_array_equal(log[:, 0], np.arange(len(sig.t)))
    assert np.max(np.abs(log[:, 1] - sig.ym)) <= 1e-9
    assert np.max(np.abs(log[:, 2] - sig.y)) <= 1e-9
    assert np.max(np.abs(log[:, 3] - sig.u)) <= 1e-9
    assert ctrl.law_name == law and ctrl.counts['bad_measurements'] == 0
    # against the per-sample path, which runs the node's own code: bit for bit
    ex = simulate(d.laws[law], d.plant, d.te, sc, method='exact')
    np.testing.assert_array_equal(log[:, 3], ex.u)
    np.testing.assert_array_equal(log[:, 1], ex.ym)
