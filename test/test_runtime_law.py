"""RuntimeLaw, the law sample by sample as the controller runs it, against computations
written here: the actuator limits and anti-windup against a loop over the difference
equation, and every served law of config/paper.yaml against python-control's simulation of
the same served coefficients (law_checks.served_controller: the blocks S, R, A, q⁻¹B, Δ, Qf
interconnected), on a random measurement."""

import numpy as np
import pytest

import control as ct

from law_checks import served_controller
from rgpc_ros.core.rst import RuntimeLaw

pytestmark = pytest.mark.timeout(120)

#: Δu(t) = 2 (w(t) − y(t)) − 1.5 (w(t − 1) − y(t − 1)): S = 1 − q⁻¹, R = T = 2 − 1.5 q⁻¹
PI = dict(S=[1.0, -1.0], R=[2.0, -1.5], T=[2.0, -1.5])
U_MIN, U_MAX, DU_MAX = -0.5, 1.0, 0.3


def _reference_pi(ys, ws, anti_windup):
    """The PI law above with u in [U_MIN, U_MAX] and |Δu| ≤ DU_MAX (from the last command
    applied); its memory u(t − 1) the applied command (anti-windup) or its own unlimited
    output.  (applied u, saturated?) per sample."""
    memory = applied = 0.0
    y1 = w1 = 0.0
    out = []
    for y, w in zip(ys, ws):
        v = memory + 2.0 * (w - y) - 1.5 * (w1 - y1)
        lim = min(max(v, applied - DU_MAX), applied + DU_MAX)
        lim = min(max(lim, U_MIN), U_MAX)
        out.append((lim, lim != v))
        memory, applied = (lim if anti_windup else v), lim
        y1, w1 = y, w
    return out


@pytest.mark.parametrize('anti_windup', [True, False])
def test_limits_and_anti_windup_as_the_difference_equation(anti_windup):
    # w up, down and back: the command hits the rate limit both ways and both bounds
    ws = [0.0] * 3 + [1.0] * 12 + [-1.0] * 14 + [0.0] * 8 + [0.4] * 6
    ys = list(np.random.default_rng(1).normal(scale=0.05, size=len(ws)))
    law = RuntimeLaw(**PI, u_min=U_MIN, u_max=U_MAX, du_max=DU_MAX, anti_windup=anti_windup)
    got = []
    for y, w in zip(ys, ws):
        got.append((law.step(y, w), law.saturated))
    want = _reference_pi(ys, ws, anti_windup)
    np.testing.assert_allclose([u for u, _ in got], [u for u, _ in want], rtol=0, atol=1e-12)
    assert [s for _, s in got] == [s for _, s in want]
    us = np.array([u for u, _ in got])
    # the sequence is one that tests every limit
    assert us.max() == U_MAX and us.min() == U_MIN
    assert np.isclose(np.max(np.diff(us)), DU_MAX) and np.isclose(np.min(np.diff(us)), -DU_MAX)


def test_the_law_without_limits_is_the_unlimited_difference_equation():
    ws = [0.0] * 3 + [1.0] * 12 + [-1.0] * 14
    ys = list(np.random.default_rng(2).normal(scale=0.05, size=len(ws)))
    law = RuntimeLaw(**PI)
    memory, y1, w1 = 0.0, 0.0, 0.0
    for y, w in zip(ys, ws):
        memory += 2.0 * (w - y) - 1.5 * (w1 - y1)
        assert law.step(y, w) == pytest.approx(memory, abs=1e-12) and not law.saturated
        y1, w1 = y, w


@pytest.mark.parametrize('name', ['primary', 'robustified', 'robustified_integral', 'hinf'])
def test_every_served_law_steps_as_python_control_simulates_its_coefficients(paper_design,
                                                                           name):
    spec = paper_design.laws[name].runtime_spec()
    te = paper_design.te
    y = np.random.default_rng(3).normal(size=400)
    law = RuntimeLaw.from_spec(spec)
    u = np.array([law.step(v, 0.0) for v in y])
    ref = ct.forced_response(served_controller(spec, te), U=y).outputs
    if name.startswith('robustified'):
        assert spec['kind'] == 'youla'           # the Q filter's path is checked too
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-8 * np.max(np.abs(ref)))


def test_a_law_scaled_through_is_the_same_law():
    """S, R, T all twice as large (S[0] = 2): the same commands."""
    ws = [0.0] * 3 + [1.0] * 12
    ys = list(np.random.default_rng(4).normal(scale=0.05, size=len(ws)))
    a = RuntimeLaw(**PI)
    b = RuntimeLaw(**{k: [2.0 * c for c in v] for k, v in PI.items()})
    for y, w in zip(ys, ws):
        assert b.step(y, w) == pytest.approx(a.step(y, w), abs=1e-12)


def test_after_seeding_the_rate_limit_counts_from_the_last_command_applied():
    """A law started at an operating point (a restart, a switch) from the history u = 0.8:
    its first command moves at most DU_MAX from 0.8, not from 0."""
    law = RuntimeLaw(**PI, du_max=DU_MAX)
    law.seed([0.8, 0.8], [0.0, 0.0], [0.0, 0.0])
    assert law.step(0.0, 5.0) == pytest.approx(0.8 + DU_MAX)
    law = RuntimeLaw(**PI, du_max=DU_MAX)
    law.seed([0.8, 0.8], [0.0, 0.0], [0.0, 0.0])
    assert law.step(0.0, -5.0) == pytest.approx(0.8 - DU_MAX)


def test_track_returns_the_laws_own_command_and_remembers_the_applied_one():
    """A latent law: ``track`` gives what the law would command (its twin's ``step``) and
    from then on works from the command really applied (the twin told so by ``applied``)."""
    a, b = RuntimeLaw(**PI), RuntimeLaw(**PI)
    for y, w, u_applied in [(0.0, 1.0, 0.3), (0.1, 1.0, 0.2), (0.2, 1.0, 0.9)]:
        v = b.step(y, w)
        b.applied(u_applied)
        assert a.track(y, w, u_applied) == pytest.approx(v, abs=1e-12)
    assert a.step(0.3, 1.0) == pytest.approx(b.step(0.3, 1.0), abs=1e-12)


def test_hold_repeats_the_last_measurement_and_reference():
    """A bad sample: ``hold`` advances the law with the last y and w repeated and the held
    command applied — the twin told exactly that by ``track`` — just after w changed."""
    a, b = RuntimeLaw(**PI), RuntimeLaw(**PI)
    for law in (a, b):
        law.step(0.1, 0.0)
        law.step(0.2, 1.0)                       # w(t) ≠ w(t − 1)
    assert a.hold(0.5) == 0.5
    b.track(0.2, 1.0, 0.5)
    assert a.step(0.3, 1.0) == pytest.approx(b.step(0.3, 1.0), abs=1e-12)
