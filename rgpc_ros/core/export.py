"""Exact, portable forms of the law that runs, and how accurate each served form is.

A served law runs as (see :mod:`rgpc_ros.core.rst`)::

    S u(t) = T w(t + lead) − R y(t) − v(t),   v = Qf·x,   x = ε or Δε,   ε = A y − q⁻¹B u

Its **state-space export** is one discrete realization of exactly that, with

* inputs ``[w(t + lead), y(t)]`` (reference preview, measurement), output ``u(t)``;
* x(t+1) = A x(t) + B [w(t+lead); y(t)],  u(t) = C x(t) + D [w(t+lead); y(t)];
* sample time ``te`` s; x = 0 is the law at rest (every past input and output zero);
* the linear law: actuator limits and the anti-windup memory of the runtime law are not in it.

It is built from the runtime law's own pieces — the low-order RST part in observer form, the
model residual as an FIR, Q in its balanced coordinates — connected without forming any
polynomial product, reduced to a minimal realization (scaled orthogonal staircase, slycot tb01pd)
and brought to real Schur form by an orthogonal similarity (upper quasi-triangular A, the
law's poles on its diagonal).  Orthogonal transformations keep the conditioning of the pieces.
Where the structural realization (before the reduction) is measurably closer to the running
law and carries no mode slower than the law's own, that one is served instead.

**Second-order sections** (scipy's ``sos`` convention: rows ``[b0, b1, b2, 1, a1, a2]`` in
z⁻¹, cascaded; ``scipy.signal.sosfilt``) are given per input: u = H_w·w(t+lead) + H_y·y.
Each channel's poles, zeros and gain come from its minimal realization (never from expanded
polynomials).  Running the two cascades in parallel duplicates the integrator (one per
channel): equal in exact arithmetic, but the state space is the form to run.

:func:`form_accuracy` states, for each form, the largest deviation of Sd, Sc and Gc computed
from that form from those of the running law over the analysis grid.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, signal

from .analysis import frequency_grid, loop_responses
from .polynomials import DELTA, evaluate, pmul, pshift

__all__ = ['LawExport', 'export_law', 'realize_law', 'feedback_realization', 'form_accuracy',
           'export_document', 'POLYNOMIAL_WARNING', 'INPUTS', 'OUTPUT']

INPUTS = ('w(t+lead)', 'y(t)')
OUTPUT = 'u(t)'
#: Deviation above which ``rgpc design`` warns that the direct-form polynomials are not exact.
POLYNOMIAL_WARNING = 1e-6


@dataclass
class LawExport:
    """State space (a, b, c, d) of one law, its SOS per input and the accuracy of every form."""

    name: str
    te: float
    lead: int
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    sos: dict = field(default_factory=dict)        #: input name → (n, 6) array
    accuracy: dict = field(default_factory=dict)   #: form → {'Sd', 'Sc', 'Gc', 'max'}
    form: str = ''                                 #: which realization A, B, C, D are

    @property
    def order(self):
        return int(self.a.shape[0])

    def freqresp(self, z):
        """(H_w, H_y) at complex points z: u = H_w w(t+lead) + H_y y."""
        return _ss_eval(self.a, self.b, self.c, self.d, z)

    def to_dict(self):
        """JSON-ready: the state space, its conventions, the SOS and the accuracy."""
        return {'te': float(self.te), 'lead': int(self.lead), 'inputs': list(INPUTS),
                'output': OUTPUT, 'order': self.order,
                'form': self.form,
                'equations': 'x(t+1) = A x(t) + B [w(t+lead); y(t)], '
                             'u(t) = C x(t) + D [w(t+lead); y(t)], x = 0 at rest',
                'A': self.a.tolist(), 'B': self.b.tolist(), 'C': self.c.tolist(),
                'D': self.d.tolist(),
                'sos': {k: v.tolist() for k, v in self.sos.items()},
                'sos_convention': 'scipy.signal sos rows [b0, b1, b2, 1, a1, a2] in z^-1; '
                                  'u = sosfilt(sos[w(t+lead)], w) + sosfilt(sos[y(t)], y)',
                'accuracy': self.accuracy}


# -- building blocks -----------------------------------------------------------------------
def _observer_form(den, nums):
    """Observer-canonical realization of [n_1/den, n_2/den, …] (ascending q⁻¹, den[0] ≠ 0).

    Returns (a, b, c, d) with one row of output and len(nums) inputs.
    """
    den = np.asarray(den, float)
    nums = [np.asarray(n, float) for n in nums]
    n = max([len(den)] + [len(p) for p in nums]) - 1
    s = np.zeros(n + 1)
    s[:len(den)] = den / den[0]
    num = np.zeros((len(nums), n + 1))
    for j, p in enumerate(nums):
        num[j, :len(p)] = p / den[0]
    a = np.zeros((n, n))
    if n:
        a[:, 0] = -s[1:]
        a[:-1, 1:] = np.eye(n - 1)
    b = (num[:, 1:] - np.outer(num[:, 0], s[1:])).T
    c = np.zeros((1, n))
    if n:
        c[0, 0] = 1.0
    return a, b.reshape(n, len(nums)), c, num[:, 0].reshape(1, -1)


def realize_law(law):
    """(a, b, c, d) of the running law before minimization (see module docstring)."""
    if law.kind != 'youla':
        s, r, t = law.implemented
        return _observer_form(s, [t, -np.asarray(r)])
    R0, S0, T0 = law.base
    # RST part: inputs [w⁺, y, v] → u
    a1, b1, c1, d1 = _observer_form(pmul(S0, DELTA), [T0, -np.asarray(R0), [-1.0]])
    # residual filter: inputs [y, u] → x = Dx·(A y − q⁻¹B u), an FIR (no feedthrough from u)
    dx = DELTA if law.q.drive == 'delta_eps' else np.array([1.0])
    a2, b2, c2, d2 = _observer_form([1.0], [pmul(dx, law.A), -pshift(pmul(dx, law.B), 1)])
    aq, bq, cq, dq = (np.atleast_2d(np.asarray(m, float)) for m in law.q.ss)
    n1, n2, nq = a1.shape[0], a2.shape[0], aq.shape[0]
    b1w, b1y, b1v = b1[:, :1], b1[:, 1:2], b1[:, 2:3]
    d1w, d1y, d1v = d1[0, 0], d1[0, 1], d1[0, 2]
    b2y, b2u = b2[:, :1], b2[:, 1:2]
    d2y = d2[0, 0]
    # v = Cq ξq + Dq (C2 ξ2 + D2y y);  u = C1 ξ1 + D1w w + D1y y + D1v v
    cv = np.hstack([np.zeros((1, n1)), dq * c2, cq])
    dvy = float(dq[0, 0] * d2y)
    cu = np.hstack([c1, np.zeros((1, n2 + nq))]) + d1v * cv
    duw, duy = d1w, d1y + d1v * dvy
    n = n1 + n2 + nq
    a = np.zeros((n, n))
    a[:n1, :n1] = a1
    a[n1:n1 + n2, n1:n1 + n2] = a2
    a[n1 + n2:, n1:n1 + n2] = bq @ c2
    a[n1 + n2:, n1 + n2:] = aq
    a[:n1] += b1v @ cv
    a[n1:n1 + n2] += b2u @ cu                       # u feeds the residual filter
    bw = np.zeros((n, 1))
    by = np.zeros((n, 1))
    bw[:n1] = b1w
    by[:n1] = b1y + b1v * dvy
    by[n1 + n2:] = bq * d2y
    bw[n1:n1 + n2] += b2u * duw
    by[n1:n1 + n2] += b2y + b2u * duy
    return a, np.hstack([bw, by]), cu, np.array([[duw, duy]])


def feedback_realization(law):
    """(a, b, c, d) of the law's feedback part K (input y(t), output −u(t): u = F w − K y),
    from its minimal realization in real Schur form — the law that runs, no polynomial
    product formed."""
    a, b, c, d = _minimal_schur(*realize_law(law))
    return a, -b[:, 1:2], c, -d[:, 1:2]


def _minimal_schur(a, b, c, d, tol=1e-12):
    """Minimal realization (slycot tb01pd: diagonal scaling, orthogonal staircase) in real
    Schur form."""
    from slycot import tb01pd
    n = a.shape[0]
    if n:
        m, p = b.shape[1], c.shape[0]
        cpad = np.zeros((max(m, p), n))            # tb01pd wants C with max(m, p) rows
        cpad[:p] = c
        a, b, c, nr = tb01pd(n, m, p, a.copy(), b.copy(), cpad, job='M', equil='S', tol=tol)
        a, b, c = a[:nr, :nr], b[:nr, :m], c[:p, :nr]
    if a.shape[0]:
        t, u = linalg.schur(a, output='real')
        a, b, c = t, u.T @ b, c @ u
    return (np.array(a, float), np.array(b, float), np.array(c, float), np.array(d, float))


def _ss_eval(a, b, c, d, z):
    """Per-input responses C (zI − A)⁻¹ B + D at points z; returns a list (one per input)."""
    z = np.atleast_1d(np.asarray(z, complex))
    n = a.shape[0]
    if n == 0:
        return [np.full(z.shape, d[0, j], complex) for j in range(b.shape[1])]
    m = z[:, None, None] * np.eye(n)[None] - a[None]
    x = np.linalg.solve(m, np.broadcast_to(b.astype(complex), (len(z),) + b.shape))
    h = np.einsum('ij,kjl->kil', c, x)[:, 0, :] + d[0][None, :]
    return [h[:, j] for j in range(b.shape[1])]


def _channel_sos(a, b, c, d, j, te):
    """Second-order sections of input j (minimal SISO channel: poles, zeros, gain)."""
    import control as ct
    aj, bj, cj, dj = _minimal_schur(a, b[:, j:j + 1], c, d[:, j:j + 1])
    p = np.linalg.eigvals(aj) if aj.size else np.array([], complex)
    zz = np.asarray(ct.ss(aj, bj, cj, dj, te).zeros(), complex) if aj.size else \
        np.array([], complex)
    zz = zz[np.isfinite(zz)]
    # gain: match the response at a few points on the unit circle (median of the estimates)
    pts = np.exp(1j * np.pi * np.array([0.13, 0.29, 0.47, 0.61]))
    h = _ss_eval(aj, bj, cj, dj, pts)[0]
    shape = np.array([np.prod(q - zz) / np.prod(q - p) for q in pts])
    k = float(np.median(np.real(h / shape))) if np.all(np.abs(shape) > 0) else float(dj[0, 0])
    if len(zz) < len(p):                  # causal: pad with zeros at the origin (z⁻¹ form)
        zz = np.concatenate([zz, np.zeros(len(p) - len(zz))])
    return signal.zpk2sos(zz, p, k)


# -- accuracy ------------------------------------------------------------------------------
def _closed_loop(G, K, F):
    L = G * K
    return {'Sd': 1 / (1 + L), 'Sc': L / (1 + L), 'Gc': G * F / (1 + L)}


def form_accuracy(law, model, exp=None, w=None, run=None,
                  forms=('implemented', 'paper', 'state_space', 'sos')):
    """Largest |X_form − X_running| over the grid for X in Sd, Sc, Gc, for each served form:
    ``implemented`` (u-form polynomials), ``paper`` (S Δu = T w − R y), ``state_space``,
    ``sos``.  The running law's responses are :func:`~rgpc_ros.core.analysis.loop_responses`
    (``run``: already computed on ``w``); ``forms`` limits which forms are measured."""
    te = model.te
    w = frequency_grid(te) if w is None else w
    z = np.exp(1j * w * te)
    run = loop_responses(law, model, w) if run is None else run
    G = run['G']
    zl = z ** law.lead
    want, forms = set(forms), {}
    if 'implemented' in want:
        s, r, t = law.implemented
        forms['implemented'] = (evaluate(r, z) / evaluate(s, z),
                                evaluate(t, z) * zl / evaluate(s, z))
    if 'paper' in want:
        sdel = evaluate(pmul(law.S, DELTA), z)
        forms['paper'] = (evaluate(law.R, z) / sdel, evaluate(law.T, z) * zl / sdel)
    if exp is not None and 'state_space' in want:
        hw, hy = exp.freqresp(z)
        forms['state_space'] = (-hy, hw * zl)
    if exp is not None and 'sos' in want:
        if exp.sos:
            sw = signal.sosfreqz(exp.sos[INPUTS[0]], worN=w * te)[1]
            sy = signal.sosfreqz(exp.sos[INPUTS[1]], worN=w * te)[1]
            forms['sos'] = (-sy, sw * zl)
    out = {}
    for name, (K, F) in forms.items():
        cl = _closed_loop(G, K, F)
        dev = {k: float(np.max(np.abs(cl[k] - run[k]))) for k in ('Sd', 'Sc', 'Gc')}
        dev = {k: (v if np.isfinite(v) else float('inf')) for k, v in dev.items()}
        dev['max'] = max(dev.values())
        out[name] = dev
    return out


def export_law(law, model, w=None):
    """:class:`LawExport` of ``law`` (closed around ``model`` for the accuracy figures).

    Two candidates, both in real Schur form: the minimal realization, and the structural one
    (the pieces as connected, which may keep a few redundant states) when its extra modes are
    no slower than the law's own.  The one whose Sd, Sc, Gc deviate least from the running
    law's is served (``form`` says which).
    """
    raw = realize_law(law)
    mini = _minimal_schur(*raw)
    cands = [('real Schur form of the minimal realization', mini)]
    def rad(a):
        return float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0
    if raw[0].shape[0] > mini[0].shape[0] and rad(raw[0]) <= rad(mini[0]) + 1e-9:
        t, u = linalg.schur(raw[0], output='real')
        cands.append(('real Schur form of the structural realization (order '
                      f'{raw[0].shape[0]}, minimal {mini[0].shape[0]}; the extra modes are no '
                      'slower than the law\'s)', (t, u.T @ raw[1], raw[2] @ u, raw[3])))
    w = frequency_grid(model.te) if w is None else w
    run = loop_responses(law, model, w)
    best = None
    for form, (a, b, c, d) in cands:
        exp = LawExport(law.name, law.te, law.lead, a, b, c, d, form=form)
        exp.accuracy = form_accuracy(law, model, exp, w, run, forms=('state_space',))
        if best is None or exp.accuracy['state_space']['max'] < \
                best.accuracy['state_space']['max']:
            best = exp
    a, b, c, d = mini
    best.sos = {INPUTS[j]: _channel_sos(a, b, c, d, j, law.te) for j in range(2)}
    best.accuracy = dict(form_accuracy(law, model, best, w, run,
                                       forms=('implemented', 'paper', 'sos')),
                         state_space=best.accuracy['state_space'])
    return best


def export_document(design, names=None):
    """{'te', 'conventions', 'laws': {name: LawExport.to_dict()}} for ``rgpc design --export``."""
    names = list(design.laws) if names is None else names
    return {'te': float(design.te),
            'conventions': {'inputs': list(INPUTS), 'output': OUTPUT,
                            'lead': 'w(t+lead) is the reference `lead` samples ahead',
                            'rest': 'x = 0: every past input and output zero',
                            'linear': 'actuator limits and anti-windup are not part of the '
                                      'export'},
            'laws': {n: design.exports()[n].to_dict() for n in names}}
