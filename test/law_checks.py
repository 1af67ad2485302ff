"""Independent checks of a served law on a plant sampled by python-control, from what is
served (``Law.runtime_spec()``), not from the design's own model or analysis."""

import numpy as np

import control as ct


def true_plant_z(num, den, te, delay=0):
    """control.sample_system(num/den, te, ZOH)·z^−delay as a state-space system."""
    dead = ct.tf([1.0], np.r_[1.0, np.zeros(delay)], te)
    return ct.ss(ct.sample_system(ct.tf(num, den), te, 'zoh') * dead)


def _fir(p, te):
    """Polynomial ascending in q⁻¹ as a discrete transfer function."""
    p = np.asarray(p, float)
    return ct.tf(p, np.r_[1.0, np.zeros(len(p) - 1)], te)


def _q_filter(spec, te):
    """The served Youla filter Qf as a python-control state space."""
    n = spec['q_n']
    return ct.ss(np.reshape(spec['q_a'], (n, n)), np.reshape(spec['q_b'], (n, 1)),
                 np.reshape(spec['q_c'], (1, n)), np.reshape(spec['q_d'], (1, 1)), te)


def _controller_blocks(spec, te):
    """The served law as python-control blocks, y → u (w = 0): RST: S u = −R y; Youla:
    S0Δ u = −R0 y − Qf·x, x = Δε or ε, ε = A y − q⁻¹B u.  (blocks, summing junctions)."""
    def ss(sys, name, inp, out):
        return ct.ss(sys, name=name, inputs=inp, outputs=out)

    s = np.asarray(spec['S'])
    h1 = ss(ct.tf(np.r_[1.0, np.zeros(len(s) - 1)], s, te), 'H', 'e', 'u')
    blocks = [h1, ss(-1 * _fir(spec['R'], te), 'R', 'y', 'r')]
    if spec['kind'] == 'rst':
        sums = [ct.summing_junction(['r'], 'e', dt=te)]
    else:
        qf = _q_filter(spec, te)
        drive = _fir([1.0, -1.0] if spec['q_drive'] == 'delta_eps' else [1.0], te)
        blocks += [ss(_fir(spec['A'], te), 'A', 'y', 'ay'),
                   ss(_fir(np.r_[0.0, spec['B']], te), 'B', 'u', 'bu'),
                   ss(drive, 'D', 'eps', 'x'), ss(-1 * qf, 'Q', 'x', 'v')]
        sums = [ct.summing_junction(['ay', '-bu'], 'eps', dt=te),
                ct.summing_junction(['r', 'v'], 'e', dt=te)]
    return blocks, sums


def served_controller(spec, te):
    """The served law y → u (w = 0) as one python-control state space."""
    blocks, sums = _controller_blocks(spec, te)
    return ct.interconnect(blocks + sums, inplist=['y'], outlist=['u'], dt=te)


def served_closed_loop(spec, gz, te):
    """The loop a served runtime spec closes around the plant ``gz`` (w = 0), as it runs
    (:func:`_controller_blocks`).  Returns (closed-loop state space with every internal
    state, loop gain L(z) function)."""
    blocks, sums = _controller_blocks(spec, te)
    plant = ct.ss(gz, name='P', inputs='u', outputs='y')
    cl = ct.interconnect([plant] + blocks + sums, inplist=['u'], outlist=['y'], dt=te)
    qf = _q_filter(spec, te) if spec['kind'] != 'rst' else None

    def loop(z):                                  # L = G·K, K = (R0 + D·Qf·A)/(S − D·Qf·q⁻¹B)
        ev = lambda p: np.polyval(np.asarray(p, float)[::-1], 1 / z)   # noqa: E731
        if spec['kind'] == 'rst':
            k = ev(spec['R']) / ev(spec['S'])
        else:
            dq = (1 - 1 / z if spec['q_drive'] == 'delta_eps' else 1) * qf(z)
            k = (ev(spec['R']) + dq * ev(spec['A'])) / (ev(spec['S']) - dq * ev(spec['B']) / z)
        return gz(z) * k
    return cl, loop


def independent_check(d, name, num, den, te, delay=0):
    """(closed-loop pole radius, mixed peak, max |W1·Sd|, max |W3·Sc|) of a served law on
    control.sample_system(G)·z^−delay."""
    w = d.weights
    return served_bounds(d.laws[name].runtime_spec(), (w.w1.num, w.w1.den),
                         (w.w3.num, w.w3.den), true_plant_z(num, den, te, delay), te)


def served_bounds(spec, w1, w3, gz, te):
    """(closed-loop pole radius, mixed peak, max |W1·Sd|, max |W3·Sc|) of the served runtime
    ``spec`` closed around the discrete plant ``gz``; ``w1``, ``w3``: (num, den) in s,
    descending, evaluated on the bilinear-warped axis ν = 2/Te·tan(ωTe/2) up to π/Te."""
    cl, loop = served_closed_loop(spec, gz, te)
    rad = float(np.max(np.abs(np.linalg.eigvals(cl.A))))
    w = np.geomspace(1e-3, np.pi / te * (1 - 1e-6), 6000)
    nu = 2 / te * np.tan(w * te / 2)

    def parts(ww, nn):
        L = loop(np.exp(1j * ww * te))
        w1v = np.polyval(w1[0], 1j * nn) / np.polyval(w1[1], 1j * nn)
        w3v = np.polyval(w3[0], 1j * nn) / np.polyval(w3[1], 1j * nn)
        return np.abs(w1v / (1 + L)), np.abs(w3v * L / (1 + L))

    def mixed(ww, nn):
        a, b = parts(ww, nn)
        return np.sqrt(a ** 2 + b ** 2)

    m = mixed(w, nu)
    i = int(np.argmax(m))
    fine = np.geomspace(w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)], 400)
    w1sd, w3sc = parts(w, nu)
    return (rad, float(max(m[i], np.max(mixed(fine, 2 / te * np.tan(fine * te / 2))))),
            float(np.max(w1sd)), float(np.max(w3sc)))


def served_step(spec, gz, te, seconds, limits=None):
    """A unit reference step at t = 0 under the served runtime ``spec`` (stepped by
    RuntimeLaw, the class the controller runs) on the discrete plant ``gz`` (python-control),
    from rest, noise-free: (t [s], y, u).  ``limits``: {'u_min', 'u_max', 'du_max'}."""
    from rgpc_ros.core.rst import RuntimeLaw
    law = RuntimeLaw.from_spec(spec, **(limits or {}))
    a, b, c, d = (np.asarray(m, float) for m in (gz.A, gz.B, gz.C, gz.D))
    assert not np.any(d), 'a sampled plant answers a command from the next sample on'
    x = np.zeros(a.shape[0])
    n = int(round(seconds / te))
    y, u = np.empty(n), np.empty(n)
    for k in range(n):
        y[k] = float(c[0] @ x)
        u[k] = law.step(y[k], 1.0)
        x = a @ x + b[:, 0] * u[k]
    return np.arange(n) * te, y, u
