"""Property-based tests (hypothesis) over random stable plants, delays and tunings."""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st
from scipy import signal

from rgpc_ros.core.config import validate
from rgpc_ros.core.design import design_all
from rgpc_ros.core.errors import RgpcError
from rgpc_ros.core.gpc import GPCTuning, design_gpc
from rgpc_ros.core.laws import Law
from rgpc_ros.core.polynomials import (DELTA, evaluate, padd, pmul, pshift,
                                       series_division)
from rgpc_ros.core.youla import QParameter, youla_polynomials

pytestmark = pytest.mark.timeout(300)

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def plants(draw):
    na = draw(st.integers(1, 3))
    poles = [draw(st.floats(-0.9, 0.9)) for _ in range(na)]
    A = np.real(np.poly(poles))
    nb = draw(st.integers(1, 3))
    delay = draw(st.integers(0, 2))
    b = [draw(st.floats(0.05, 2.0)) * draw(st.sampled_from([-1, 1])) for _ in range(nb)]
    B = np.concatenate([np.zeros(delay), b])
    return A, B, delay


@st.composite
def tunings(draw, delay):
    n1 = draw(st.integers(1, delay + 1))
    n2 = draw(st.integers(max(n1, delay + 1), 10))
    nu = draw(st.integers(1, min(3, n2 - delay)))
    lam = draw(st.sampled_from([0.01, 0.1, 1.0, 10.0]))
    return GPCTuning(n1, n2, nu, lam)


@SETTINGS
@given(st.data())
def test_diophantine_identities_hold(data):
    A, B, _ = data.draw(plants())
    T = np.array([1.0, -data.draw(st.floats(0.0, 0.9))])
    AD = pmul(A, DELTA)
    for j in range(1, 9):
        E, F = series_division(T, AD, j)
        lhs, rhs = T, padd(pmul(E, AD), pshift(F, j))
        n = max(len(lhs), len(rhs))
        np.testing.assert_allclose(np.pad(lhs, (0, n - len(lhs))),
                                   np.pad(rhs, (0, n - len(rhs))), atol=1e-10)


def _stable_q(data):
    n = data.draw(st.integers(1, 3))
    poles = [data.draw(st.floats(-0.9, 0.9)) for _ in range(n)]
    a = np.diag(poles)
    b = np.array([[data.draw(st.floats(-1, 1))] for _ in range(n)])
    c = np.array([[data.draw(st.floats(-1, 1)) for _ in range(n)]])
    d = np.array([[data.draw(st.floats(-1, 1))]])
    return QParameter(ss=(a, b, c, d), drive='delta_eps', te=1.0)


def _stabilizing_gpc(data):
    A, B, delay = data.draw(plants())
    g = design_gpc(A, B, data.draw(tunings(delay)))
    pc = padd(pmul(A, DELTA, g.S), pshift(pmul(B, g.R), 1))
    from rgpc_ros.core.polynomials import roots
    assume(np.max(np.abs(roots(pc))) < 0.999)       # the primary law must stabilize
    return A, B, g, pc


def _youla_law(g, A, B, q):
    R1, S1, T1 = youla_polynomials(g.R, g.S, g.T, A, B, q)
    law = Law('x', 1.0, R1, S1, T1, g.lead, kind='youla', base=(g.R, g.S, g.T), A=A, B=B,
              q=q)
    return law, R1, S1, T1


@SETTINGS
@given(st.data())
def test_youla_keeps_tracking_for_any_stable_q(data):
    A, B, g, pc = _stabilizing_gpc(data)
    law, R1, S1, T1 = _youla_law(g, A, B, _stable_q(data))
    z = np.exp(1j * np.linspace(0.01, 3.1, 64))
    gc0 = evaluate(pshift(pmul(B, g.T), 1), z) / evaluate(pc, z)
    pc1 = padd(pmul(A, DELTA, S1), pshift(pmul(B, R1), 1))
    gc1 = evaluate(pshift(pmul(B, T1), 1), z) / evaluate(pc1, z)
    np.testing.assert_allclose(gc1, gc0, rtol=1e-7, atol=1e-9)
    # and the Youla law object (what runs) has the same tracking
    F, K = law.reference(z), law.feedback(z)
    G = evaluate(pshift(B, 1), z) / evaluate(A, z)
    np.testing.assert_allclose(G * F / (1 + G * K) * z ** (-g.lead), gc0, rtol=1e-7,
                               atol=1e-9)


@SETTINGS
@given(st.data())
def test_runtime_law_reproduces_transfer_function_simulation(data):
    A, B, g, pc = _stabilizing_gpc(data)
    youla = data.draw(st.booleans())
    if youla:
        q = _stable_q(data)
        law = _youla_law(g, A, B, q)[0]
    else:
        law = Law('x', 1.0, g.R, g.S, g.T, g.lead)
    rng = np.random.default_rng(data.draw(st.integers(0, 1000)))
    n = 120
    w = rng.normal(size=n)            # w(t + lead), t = 0 … n−1
    d = rng.normal(size=n) * 0.1      # output disturbance
    rt = law.runtime()
    ybuf, ubuf = np.zeros(len(A)), np.zeros(len(B) + 1)
    y_out = np.zeros(n)
    qB = pshift(B, 1)
    for k in range(n):
        # plant: A y = q⁻¹B u (exact difference equation), output disturbance added
        yk = -np.dot(A[1:], ybuf[:len(A) - 1]) + np.dot(qB[1:], ubuf[:len(qB) - 1])
        y_out[k] = yk + d[k]
        u = rt.step(y_out[k], w[k])
        ybuf = np.concatenate([[yk], ybuf[:-1]])
        ubuf = np.concatenate([[u], ubuf[:-1]])
    # transfer functions: y = q⁻¹B T/Pc · w(t+lead) + A Δ S/Pc · d
    y_tf = signal.lfilter(pshift(pmul(B, g.T), 1), pc, w) + \
        signal.lfilter(pmul(A, DELTA, g.S), pc, d)
    if youla:
        # Sd1 = Sd0 − M Q with M = q⁻¹ABΔ/Pc
        qd = signal.dlsim((q.ss[0], q.ss[1], q.ss[2], q.ss[3], 1.0),
                          signal.lfilter(pshift(pmul(A, B, DELTA), 1), pc, d))[1][:, 0]
        y_tf = y_tf - qd
    scale = max(1.0, np.max(np.abs(y_tf)))
    assert np.max(np.abs(y_out - y_tf)) <= 1e-7 * scale


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n2=st.integers(1, 12), nu=st.integers(1, 4), lam=st.sampled_from([0.0, 0.01, 1.0]),
       delay=st.integers(0, 2), pole=st.floats(0.5, 50.0), gain=st.floats(0.1, 1e4))
def test_design_raises_only_documented_errors(n2, nu, lam, delay, pole, gain):
    flat = {'plant.num': [gain], 'plant.den': [1.0, pole + 10.0, 10.0 * pole],
            'gpc.n2': n2, 'gpc.nu': nu, 'gpc.lambda': lam, 'model.extra_delay': delay,
            'hinf.time_budget': 5.0}
    try:
        d = design_all(validate(flat))
    except RgpcError as exc:
        assert str(exc)
        return
    # every law is served or refused with a reason: none silently missing
    assert set(d.laws) | set(d.failures) == {'primary', 'robustified', 'robustified_integral',
                                             'hinf'}, (sorted(d.laws), d.failures)
    assert all(d.failures.values())
    for law in d.laws.values():
        assert np.all(np.isfinite(law.implemented[0]))
