"""LawSwitcher's transfers, sample by sample, on two small RST laws whose commands are
written here (the switching tests over the paper's laws judge the outcome on the plant:
test_switching, test_switching_ros): the blend's weights, a transfer from a held command, a
reloaded active law, a hold during a transfer."""

import math

import pytest

from rgpc_ros.core.rst import RuntimeLaw
from rgpc_ros.core.switching import BLEND_SAMPLES, LawSwitcher, blend_weight, observer_polynomial

pytestmark = pytest.mark.timeout(60)


def _pi():
    return RuntimeLaw(S=[1.0, -1.0], R=[2.0, -1.5], T=[2.0, -1.5], name='pi')


def _slow():
    return RuntimeLaw(S=[1.0, -1.0], R=[0.5, -0.4], T=[0.5, -0.4], name='slow')


def _w(lead):
    return 1.0


def test_the_blend_is_a_raised_cosine_over_n_samples():
    n = 10
    assert blend_weight(0, n) == 0.0                       # the switch sample: the old command
    assert blend_weight(5, n) == pytest.approx(0.5)
    assert blend_weight(2, n) == pytest.approx(0.5 - 0.5 * math.cos(math.pi * 0.2))
    assert blend_weight(n, n) == 1.0 and blend_weight(n + 3, n) == 1.0
    assert blend_weight(0, 1) == 0.0 and blend_weight(1, 1) == 1.0
    assert blend_weight(0, 0) == 1.0 and blend_weight(3, -1) == 1.0   # no blend: at once


def test_a_transfer_from_a_held_command_starts_there_and_ends_on_the_law():
    sw = LawSwitcher({'pi': _pi()}, 'pi')
    for _ in range(3):
        sw.step(0.1, _w)
    sw.transfer_from(0.7)
    u = [sw.step(0.1, _w) for _ in range(BLEND_SAMPLES + 1)]
    assert u[0] == pytest.approx(0.7)                      # weight 0: the held command
    assert sw._source is None                              # the transfer is over
    # from the end of the blend on, the command is the law's own
    assert u[-1] == pytest.approx(sw.law._v) and u[1] != pytest.approx(sw.law._v)


def test_after_the_blend_the_new_law_commands_alone():
    a, b = _pi(), _slow()
    sw = LawSwitcher({'pi': a, 'slow': b}, 'pi')
    for _ in range(5):
        sw.step(0.2, _w)
    sw.switch('slow')
    for _ in range(BLEND_SAMPLES):
        sw.step(0.2, _w)
    after = sw.step(0.2, _w)
    assert sw._source is None and sw.active == 'slow'
    # the command is the new law's own, no longer the old one's or a mix
    assert after == pytest.approx(b._v) and after != pytest.approx(a._v)


def test_a_reloaded_active_law_blends_from_the_one_it_replaces():
    """A new design of the law that runs: the command at the reload is the old object's (the
    blend's weight 0), not the new one's."""
    old = _pi()
    sw = LawSwitcher({'pi': old}, 'pi')
    for _ in range(5):
        sw.step(0.2, _w)
    new = _slow()                                          # (the reloaded law, at rest)
    sw.switch('pi', law=new)
    twin = _pi()
    for _ in range(5):
        twin.step(0.2, 1.0)
    assert sw.step(0.3, _w) == pytest.approx(twin.step(0.3, 1.0))
    assert sw.law is new and sw._source is old


def test_a_hold_during_a_reload_advances_the_law_it_leaves_too():
    old = _pi()
    sw = LawSwitcher({'pi': old}, 'pi')
    sw.step(0.2, _w)
    sw.switch('pi', law=_slow())
    sw.step(0.2, _w)
    assert sw.hold(0.5) == 0.5
    assert old.last_u == 0.5 and sw.law.last_u == 0.5     # both told what the actuator held


@pytest.mark.parametrize('reload_active', [True, False])
def test_a_reloaded_law_runs_in_the_switchers_observer_form(reload_active):
    """Every law of a switcher — reloaded ones too — in observer form with the switcher's
    radius (here not the default), so that a reload conditions as the laws there from the
    start do."""
    sw = LawSwitcher({'pi': _pi(), 'slow': _slow()}, 'pi', radius=0.5)
    new = _slow()
    if reload_active:
        sw.switch('pi', law=new)
    else:
        sw.replace('slow', new)
    assert new.observer == pytest.approx(observer_polynomial(new.S, 0.5))
    assert new.observer != pytest.approx(observer_polynomial(new.S))   # (the default radius)


# -- the latent laws tracked together (LatentBank) --------------------------------------------

def _paper_runtime_laws(design, scenario):
    from rgpc_ros.core.simulate import seed_at_rest
    laws = {}
    for name, law in design.laws.items():
        rt = law.runtime(u_min=-3.0, u_max=3.0, du_max=0.5)
        seed_at_rest(rt, scenario, design.te, rt.lead)
        laws[name] = rt
    return laws


def test_the_tracking_map_is_track(paper_design):
    """F z + G x of RuntimeLaw.tracking_map against track() itself, 3000 samples of random y,
    w and applied u (the limits clipping the law's own command most of the time, and a law
    without anti-windup) — every entry of the memory within 1e-12 of its size."""
    import copy

    import numpy as np
    from rgpc_ros.core.design import scenario_from
    rng = np.random.default_rng(7)
    laws = _paper_runtime_laws(paper_design, scenario_from(paper_design.params))
    laws['naive'] = paper_design.laws['primary'].runtime(u_max=0.5, anti_windup=False)
    for name, rt in laws.items():
        rt.set_observer(observer_polynomial(rt.S))
        F, G = rt.tracking_map()
        z = np.array(rt.memory())
        twin = copy.deepcopy(rt)
        for _ in range(3000):
            x = rng.normal(size=3) * (1.0, 1.0, 2.0)
            twin.track(*x)
            z = F @ z + G @ x
        ref = np.array(twin.memory())
        assert np.max(np.abs(z - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref))), name


def test_laws_tracked_together_are_the_laws_tracked_alone(paper_design):
    """A LawSwitcher over the paper's four laws against each law stepped by hand (the driving
    law's step, the blend, every other law's track), through a switch, a held sample, a
    safe output and back, a reference changing every sample: the commands within 1e-12, and
    every law's memory (read through ``laws``) within 1e-12 of its size."""
    import copy

    import numpy as np
    from rgpc_ros.core.design import scenario_from
    sc = scenario_from(paper_design.params)
    rng = np.random.default_rng(3)
    laws = _paper_runtime_laws(paper_design, sc)
    sw = LawSwitcher(copy.deepcopy(laws), 'robustified')
    twins = {n: copy.deepcopy(rt) for n, rt in sw.laws.items()}    # with their observers

    def w_at(k):            # a reference that changes every sample, so that each lead counts
        return lambda lead: 1.0 + 0.5 * math.sin(0.05 * (k + lead))
    active, source, j = 'robustified', None, 0
    for k in range(600):
        y = 0.8 + 0.1 * rng.normal()
        if k == 200:
            sw.switch('hinf')
            active, source, j = 'hinf', twins['robustified'], 0
        if k == 400:                                  # a bad sample: every law held
            assert sw.hold(0.25) == 0.25
            for rt in twins.values():
                rt.hold(0.25)
            continue
        if k == 450:                                  # a safe output, then back
            sw.resume(0.1)
            for rt in twins.values():
                rt.applied(0.1)
            source, j = 0.1, 0
        u = twins[active].step(y, w_at(k)(twins[active].lead))
        if source is not None:
            lam = blend_weight(j, BLEND_SAMPLES)
            u_src = source if isinstance(source, float) else \
                source.step(y, w_at(k)(source.lead))
            if lam < 1.0:
                u = (1.0 - lam) * u_src + lam * u
                twins[active].applied(u)
            j += 1
        for rt in twins.values():
            if rt is not twins[active] and rt is not source:
                rt.track(y, w_at(k)(rt.lead), u)
        if source is not None and not isinstance(source, float):
            source.applied(u)
        if source is not None and lam >= 1.0:
            source = None
        assert sw.step(y, w_at(k)) == pytest.approx(u, rel=1e-12, abs=1e-12), k
    for name, rt in sw.laws.items():
        ref = np.array(twins[name].memory())
        got = np.array(rt.memory())
        assert np.max(np.abs(got - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref))), name
