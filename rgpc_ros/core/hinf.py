"""H∞ mixed-sensitivity synthesis on slycot, with its assumptions checked first.

Problem (paper Eq. 20–21, python-control ``augw`` convention, negative feedback u = K(w − y))::

    min_K ‖ [W1·Sd ; W2·K·Sd ; W3·Sc] ‖∞,   Sd = 1/(1 + G K),  Sc = G K/(1 + G K)

W2 is optional.  Two domains:

* ``sampled`` (default): the problem of the loop that actually runs — the ZOH-sampled plant
  mapped to the w-plane by the bilinear transform, weights read on the warped axis — solved
  in the w-plane and mapped back.  The sampled ZOH plant is biproper in w, so the problem is
  regular even without W2, and the resulting γ is the best any discrete law can reach.
* ``continuous``: the textbook problem on G(s); singular without W2 (D12 = 0).

The solver is slycot ``sb10ad`` in its single-γ mode (job 4) inside a bisection written
here, so every call is a bounded computation and the whole search has a time budget
(python-control's ``hinfsyn`` lets sb10ad scan from γ = 1e100, which can run for ever).
"""

import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import signal

from .config import HINF_DOMAINS, SOLVER_TIME_BUDGET
from .errors import (ConfigError, DesignError, InfeasibleProblemError, SingularProblemError,
                     SolverTimeoutError)
from .plant import ContinuousPlant
from .statespace import (balanced_realization, from_wplane, residualize_fast, ss_to_qpoly,
                         to_wplane)

__all__ = ['Weights', 'HinfResult', 'HinfDesign', 'generalized_plant', 'check_assumptions',
           'hinfsyn_bounded', 'design_hinf', 'check_weight', 'sampled_mixsyn',
           'ss_to_qpoly', 'shift_axis_poles', 'central_controller', 'ROUTES']

#: w-plane modes faster than this multiple of 2/Te are treated as spurious (they map to
#: |z + 1| < ~2e-3, a controller mode on the unit circle) and residualized.
FAST_MODE_FACTOR = 1e3

#: An invariant zero with |Re s| ≤ this × max(1, |s|) counts as lying on the imaginary axis.
AXIS_ZERO_RTOL = 1e-7
#: The same for a zero shared by every row (column) of a non-square P12 (P21): looser, since
#: each row's zero carries the error of the w-plane mapping (1.6e-6 seen for a zero at s = 0).
AXIS_ZERO_COMMON_RTOL = 1e-5
#: Assumption A1: a mode with Re s ≥ −this × max(1, |s|) is checked, and its PBH matrix
#: [A − sI, B2] ([A − sI; C2]) loses rank when its smallest singular value ≤ this × its largest.
A1_RTOL = 1e-9
#: Assumption A2: D12 (D21) loses rank when its smallest singular value ≤ this × max(1, max|D|).
A2_RTOL = 1e-8


@dataclass(frozen=True)
class Weights:
    """Mixed-sensitivity weights as continuous transfer functions (descending powers of s)."""

    w1: ContinuousPlant
    w3: ContinuousPlant
    w2: ContinuousPlant = None


@dataclass(frozen=True)
class HinfResult:
    """Output of :func:`hinfsyn_bounded`: γ reached and the central controller (a, b, c, d)."""

    gamma: float
    controller: tuple
    calls: int
    seconds: float
    gamma_opt: float = None        #: smallest feasible γ of the bisection
    route: str = ''                #: how the served controller was obtained (see ROUTES)
    tried: tuple = ()              #: (route, reason) of the routes refused before it
    shifted_poles: tuple = ()      #: plant poles on the imaginary axis moved by the shift


@dataclass
class HinfDesign:
    """The served discrete H∞ law K(q⁻¹) = num/den (ascending q⁻¹, den[0] = 1), u = K(w − y)."""

    num: np.ndarray
    den: np.ndarray
    te: float
    gamma: float                  #: γ of the problem that produced the served law
    domain: str                   #: 'sampled' or 'continuous'
    controller_ss: tuple          #: discrete (a, b, c, d) after residualization
    removed_modes: list = field(default_factory=list)   #: residualized w/s-plane eigenvalues
    continuous_gamma: float = None
    continuous_note: str = ''
    regularization: float = 0.0   #: ε added as W2 = ε, 0 when none was needed
    solver_calls: int = 0
    solver_seconds: float = 0.0
    gamma_opt: float = None       #: smallest feasible γ (gamma ≥ gamma_opt: the served level)
    route: str = ''               #: route that produced the served, verified controller
    tried: tuple = ()             #: (route, reason) of routes whose law failed verification
    shifted_poles: tuple = ()     #: plant poles on the imaginary axis shifted for the problem
    axis_shift: float = 0.0


def check_weight(name, w, pole_shift=0.0):
    """Return the weight with poles checked; poles with Re ≥ −shift move to −shift if shift > 0.

    An H∞ weight must be proper and stable: a pole on the imaginary axis (e.g. W1 = 100/s,
    "integral weighting") makes the weighted closed loop unbounded for every controller.
    """
    if w.num.size > w.den.size:
        raise ConfigError(f'hinf.{name}: improper weight (numerator degree '
                          f'{w.num.size - 1} > denominator degree {w.den.size - 1})')
    poles = w.poles()
    bad = poles[poles.real >= -1e-12] if poles.size else poles
    if bad.size == 0:
        return w
    if pole_shift > 0:
        shifted = np.where(poles.real > -pole_shift, -pole_shift + 1j * poles.imag, poles)
        den = np.real(np.poly(shifted)) * w.den[0]
        return ContinuousPlant(w.num.copy(), den)
    where = ', '.join(f's = {p.real:.4g}{p.imag:+.4g}j' for p in bad)
    raise ConfigError(
        f'hinf.{name}: pole at {where} is not in the open left half-plane; a weight must be '
        'stable or no controller can make the weighted closed loop finite. Move the pole '
        f'left (e.g. replace s by s + 0.001), or set hinf.weight_pole_shift: 0.001 to let '
        'the design do it and report the shift')


def _tf_ss(w):
    """State space of a weight; a static gain gets no states (scipy would give one at s = 0)."""
    if len(w.den) == 1:
        return (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)),
                np.array([[w.num[-1] / w.den[0]]]))
    return signal.tf2ss(w.num, w.den)


def generalized_plant(g_ss, weights):
    """Augmented plant of the mixed-sensitivity problem, python-control ``augw`` layout.

    Inputs [w; u], outputs [z1 = W1 v; (z2 = W2 u); z3 = W3 G u; v = w − G u].
    Returns (a, b, c, d) as float arrays; nmeas = ncon = 1.
    """
    import control as ct
    g = ct.ss(*g_ss)
    ws = [ct.ss(*_tf_ss(weights.w1)),
          None if weights.w2 is None else ct.ss(*_tf_ss(weights.w2)),
          ct.ss(*_tf_ss(weights.w3))]
    with warnings.catch_warnings():
        warnings.filterwarnings('ignore', message='.*connect.*', category=FutureWarning)
        p = ct.augw(g, ws[0], ws[1], ws[2])
    return (np.asarray(p.A, float), np.asarray(p.B, float), np.asarray(p.C, float),
            np.asarray(p.D, float))


def check_assumptions(a, b, c, d, nmeas=1, ncon=1, context='continuous'):
    """Raise SingularProblemError naming the first violated standing assumption.

    (A1) (A, B2) stabilizable and (C2, A) detectable; (A2) D12 full column rank and D21 full
    row rank; (A3)/(A4) P12 and P21 have no invariant zeros on the imaginary axis.
    """
    n = a.shape[0]
    nz = c.shape[0] - nmeas
    nw = b.shape[1] - ncon
    b1, b2 = b[:, :nw], b[:, nw:]
    c1, c2 = c[:nz], c[nz:]
    d12, d21 = d[:nz, nw:], d[nz:, :nw]
    eig = np.linalg.eigvals(a) if n else np.array([])
    for lam in eig[eig.real >= -A1_RTOL * np.maximum(1.0, np.abs(eig))]:
        pencil = a - lam * np.eye(n)
        if _below_rank(np.hstack([pencil, b2]), n, A1_RTOL):
            raise SingularProblemError(
                f'{context} H∞ problem: the mode at s = {lam.real:.4g}{lam.imag:+.4g}j cannot '
                'be stabilized by the controller (assumption A1). It usually comes from a weight '
                'with a pole on or right of the imaginary axis: make every weight stable')
        if _below_rank(np.vstack([pencil, c2]), n, A1_RTOL):
            raise SingularProblemError(
                f'{context} H∞ problem: the mode at s = {lam.real:.4g}{lam.imag:+.4g}j is not '
                'seen by the measurement (assumption A1, detectability)')
    d_scale = np.max(np.abs(d))
    if _below_rank(d12, ncon, A2_RTOL, d_scale):
        raise SingularProblemError(
            f'{context} H∞ problem is singular: D12 = {np.ravel(d12).tolist()} has not full '
            'column rank (assumption A2) — the plant is strictly proper and no control weight '
            'W2 penalizes u at high frequency. Remedies: give hinf.w2 (a small constant such as '
            '0.01), set hinf.regularize: 1e-3 to let the design add W2 = ε and report it, or use '
            "hinf.domain: sampled, which is regular for a sampled plant")
    if _below_rank(d21, nmeas, A2_RTOL, d_scale):
        raise SingularProblemError(
            f'{context} H∞ problem is singular: D21 has not full row rank (assumption A2) — '
            'the measurement carries no direct part of the exogenous input')
    for name, sub, label in (('P12', (a, b2, c1, d12), 'A3'), ('P21', (a, b1, c2, d21), 'A4')):
        common = _common_axis_zeros(*sub)
        for zero in np.concatenate([_invariant_zeros(*sub), common]):
            if abs(zero.real) <= AXIS_ZERO_RTOL * max(1.0, abs(zero)) or zero in common:
                raise SingularProblemError(
                    f'{context} H∞ problem: {name} has a zero on the imaginary axis at '
                    f's = {zero.real:.3g}{zero.imag:+.4g}j (assumption {label}); no '
                    'controller can shape the loop there. Move the plant or weight zero off '
                    'the axis')


def _below_rank(m, rank, rtol, scale=None):
    """Whether ``m`` has fewer than ``rank`` singular values above ``rtol`` × max(1, scale)
    (``scale``: the largest singular value of ``m`` unless given; an empty ``m`` has none)."""
    sv = np.linalg.svd(m, compute_uv=False) if m.size else np.array([0.0])
    return sv.size < rank or sv[-1] <= rtol * max(1.0, sv[0] if scale is None else scale)


def _common_axis_zeros(a, b, c, d):
    """Imaginary-axis points where a non-square (A, B, C, D) loses rank because every row
    (tall) or every column (wide) has a zero there: the SISO zeros of each row/column on the
    axis that all of them share.  The non-square invariant-zero computation can miss such a
    zero (seen: a plant zero at s = 0 in the 2×1 P12)."""
    rows, cols = c.shape[0], b.shape[1]
    if rows == cols or a.shape[0] == 0:
        return np.array([], dtype=complex)
    parts = [(b, c[i:i + 1], d[i:i + 1]) for i in range(rows)] if rows > cols else \
        [(b[:, j:j + 1], c, d[:, j:j + 1]) for j in range(cols)]
    common = None
    for bb, cc, dd in parts:
        z = _invariant_zeros(a, bb, cc, dd)
        z = z[np.abs(z.real) <= AXIS_ZERO_COMMON_RTOL * np.maximum(1.0, np.abs(z))]
        if common is None:
            common = z
        else:
            common = np.array([x for x in common
                               if z.size and np.min(np.abs(z - x))
                               <= AXIS_ZERO_COMMON_RTOL * max(1.0, abs(x))],
                              dtype=complex)
        if not common.size:
            break
    return common


def _invariant_zeros(a, b, c, d):
    """Invariant zeros of (A, B, C, D), also for non-square systems (slycot ab08nd)."""
    import control as ct
    if a.shape[0] == 0:
        return np.array([], dtype=complex)
    z = np.asarray(ct.ss(a, b, c, d).zeros(), dtype=complex)
    return z[np.isfinite(z)]


def hinfsyn_bounded(a, b, c, d, nmeas=1, ncon=1, rtol=1e-6,
                    time_budget=SOLVER_TIME_BUDGET,
                    context='continuous', margin=0.0):
    """γ-bisection over sb10ad job 4 (one γ per call); bounded in calls and seconds.

    Returns :class:`HinfResult` with the central controller at the smallest feasible γ found,
    or at (1 + margin) times it when ``margin`` > 0 (a better conditioned controller).
    Raises InfeasibleProblemError when no γ ≤ 1e8 is feasible and SolverTimeoutError when the
    budget runs out.  Call :func:`check_assumptions` first.
    """
    from slycot import sb10ad
    from slycot.exceptions import SlycotArithmeticError
    start = time.perf_counter()
    n, m, p = a.shape[0], b.shape[1], c.shape[0]
    calls = 0

    def attempt(gam):
        nonlocal calls
        calls += 1
        if time.perf_counter() - start > time_budget:
            raise SolverTimeoutError(
                f'{context} H∞ synthesis: no answer within hinf.time_budget = {time_budget} s '
                f'({calls} solver calls); the problem is badly scaled or nearly singular')
        try:
            out = sb10ad(n, m, p, ncon, nmeas, gam, a, b, c, d, job=4)
        except SlycotArithmeticError as exc:
            if getattr(exc, 'info', 6) in (1, 2, 3, 4, 5):
                msg = ' '.join(str(exc).replace('::', ' ').split())   # one line
                raise SingularProblemError(f'{context} H∞ problem rejected by sb10ad: '
                                           f'{msg}') from exc
            return None
        except ValueError:
            return None
        if np.max(np.linalg.eigvals(out[5]).real) >= 0:
            return None
        return out

    hi, out_hi = 1.0, None
    while True:
        out_hi = attempt(hi)
        if out_hi is not None:
            break
        if hi > 1e8:
            raise InfeasibleProblemError(f'{context} H∞ problem: no stabilizing controller '
                                         'reaches γ ≤ 1e8; check the plant and weights')
        hi *= 4.0
    lo = 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        out = attempt(mid)
        if out is None:
            lo = mid
        else:
            hi, out_hi = mid, out
    if margin > 0:
        out = attempt(hi * (1 + margin))
        if out is not None:
            hi, out_hi = hi * (1 + margin), out
    return HinfResult(gamma=hi, controller=tuple(np.asarray(x, float) for x in out_hi[1:5]),
                      calls=calls, seconds=time.perf_counter() - start)


def _with_w2(weights, eps):
    return Weights(w1=weights.w1, w3=weights.w3,
                   w2=ContinuousPlant(np.array([float(eps)]), np.array([1.0])))


#: Routes to a served controller, tried in order until one passes verification: the central
#: controller at γ_opt·(1 + δ) (backing off the optimum removes the near-singular
#: I − γ⁻²XY that puts a spurious pole near w = −∞) with fast modes residualized in balanced,
#: ordered-Schur coordinates; last the controller at γ_opt itself.
ROUTES = ((1e-4, 'central controller at γ_opt·(1 + 1e-4)'),
          (1e-3, 'central controller at γ_opt·(1 + 1e-3)'),
          (5e-3, 'central controller at γ_opt·(1 + 5e-3)'),
          (0.0, 'central controller at γ_opt, fast modes residualized'))

#: A pole with Re λ ≤ this × max(1, |λ|) counts as lying on the imaginary axis (it is not
#: unstable): with the shift ε, poles with −ε < Re λ ≤ that move to Re λ = −ε.
AXIS_POLE_RTOL = 1e-6


def shift_axis_poles(ss, shift):
    """Move the poles of a SISO (a, b, c, d) on (or within ``shift`` left of) the imaginary
    axis to Re = −shift.

    Used only inside an H∞ problem (an axis pole of the plant makes P21 lose rank there,
    assumption A4); the resulting law is verified on the true plant.  Returns
    ``(ss, shifted_poles)``; nothing changes when there is no axis pole or shift = 0.
    """
    a, b, c, d = (np.atleast_2d(np.asarray(x, float)) for x in ss)
    if not a.size or shift <= 0:
        return (a, b, c, d), ()
    def near_axis(lam):
        return (lam.real > -shift) & (lam.real <= AXIS_POLE_RTOL * np.maximum(1.0, np.abs(lam)))

    eig = np.linalg.eigvals(a)
    on_axis = near_axis(eig)
    if not np.any(on_axis):
        return (a, b, c, d), ()
    lam, v = np.linalg.eig(a)
    k = near_axis(lam)
    if np.linalg.cond(v[:, k]) < 1e8 and len(set(np.round(lam[k], 9))) == int(k.sum()):
        # simple axis poles: a rank-one update per pole moves it and leaves every other
        # eigenvalue where it is (w_i·v_j = 0), in the given, well-scaled realization
        wl = np.linalg.inv(v)
        a2 = a + np.real(sum((-shift - lam[i].real) * np.outer(v[:, i], wl[i])
                             for i in np.flatnonzero(k)))
        return (a2, b, c, d), tuple(complex(x) for x in eig[on_axis])
    num, den = signal.ss2tf(a, b, c, d)           # repeated axis poles (e.g. 1/s²)
    r = np.roots(den)
    r = np.where(near_axis(r), -shift + 1j * r.imag, r)
    den2 = np.real(np.poly(r)) * den[0]
    out = signal.tf2ss(np.atleast_2d(num)[0], den2)
    return tuple(np.atleast_2d(np.asarray(x, float)) for x in out), \
        tuple(complex(x) for x in eig[on_axis])


def central_controller(pw, gamma, nmeas=1, ncon=1):
    """Central controller (a, b, c, d) of the problem ``pw`` at level γ (one sb10ad call),
    or None when γ is not feasible."""
    from slycot import sb10ad
    from slycot.exceptions import SlycotArithmeticError
    a, b, c, d = pw
    try:
        out = sb10ad(a.shape[0], b.shape[1], c.shape[0], ncon, nmeas, gamma, a, b, c, d,
                     job=4)
    except (SlycotArithmeticError, ValueError):
        return None
    return tuple(np.asarray(x, float) for x in out[1:5])


def sampled_mixsyn(qB, A, te, weights, time_budget=SOLVER_TIME_BUDGET,
                   context='sampled (w-plane)',
                   margin=0.0, accept=None, axis_shift=0.0):
    """Mixed-sensitivity H∞ design for the sampled plant qB/A (ascending q⁻¹) in the w-plane.

    Returns ``(kd, result, removed)``: the discrete controller (a, b, c, d) with its spurious
    fast modes residualized, the :class:`HinfResult` of the w-plane problem (``gamma`` is the
    level of the returned controller, ``route`` how it was obtained) and the removed w-plane
    eigenvalues.

    ``accept(kd, gamma)`` verifies a candidate law as it will run and returns None or the
    reason it fails; the :data:`ROUTES` are then tried in order and DesignError names the
    reasons when none passes.  Without ``accept`` the controller at (1 + margin)·γ_opt is
    returned unverified.  Plant poles on the imaginary axis are moved to Re w = −axis_shift
    (reported in ``result.shifted_poles``).
    """
    n = max(len(qB), len(A))   # equal lengths: ascending q⁻¹ ≡ descending z
    num = np.trim_zeros(np.pad(qB, (0, n - len(qB))), 'f')   # leading zeros: same polynomial
    a, b, c, d = signal.tf2ss(num, np.pad(A, (0, n - len(A))))
    gw, shifted = shift_axis_poles(to_wplane(a, b, c, d, te), axis_shift)
    # the companion form of tf2ss is ill-conditioned in the w-plane at short Te: balance it
    gw = balanced_realization(*gw, dico='C')
    pw = generalized_plant(gw, weights)
    check_assumptions(*pw, context=context)
    res = hinfsyn_bounded(*pw, time_budget=time_budget, context=context, margin=margin)
    thr = FAST_MODE_FACTOR * 2.0 / te
    if accept is None:
        ak, bk, ck, dk, removed = residualize_fast(*res.controller, thr)
        return (from_wplane(ak, bk, ck, dk, te),
                replace(res, gamma_opt=res.gamma, route='central controller',
                        shifted_poles=shifted), removed)
    tried = []
    for delta, route in ROUTES:
        gam = res.gamma * (1 + delta)
        k = res.controller if delta == 0 else central_controller(pw, gam)
        if k is None:
            tried.append((route, 'γ not feasible'))
            continue
        try:
            ak, bk, ck, dk, removed = residualize_fast(*k, thr)
            kd = from_wplane(ak, bk, ck, dk, te)
        except (DesignError, np.linalg.LinAlgError, ValueError) as exc:
            tried.append((route, str(exc)))
            continue
        why = accept(kd, gam)
        if why is None:
            return kd, replace(res, gamma=gam, gamma_opt=res.gamma, route=route,
                               tried=tuple(tried), shifted_poles=shifted), removed
        tried.append((route, why))
    raise DesignError(f'{context}: no route gives a law that meets its γ = {res.gamma:.6g} '
                      f'(best tried: {tried[0][1]})')


def design_hinf(plant, model, weights, domain='sampled', regularize=0.0,
                time_budget=SOLVER_TIME_BUDGET,
                accept=None, axis_shift=0.0):
    """Design the discrete H∞ law for the sampled loop.

    Parameters
    ----------
    plant : ContinuousPlant
        True plant G(s).
    model : SampledModel
        Its exact ZOH sample q⁻¹B/A (the plant the law runs against).
    weights : Weights
        Continuous weights; in the sampled domain they are read on the warped axis.
    domain : {'sampled', 'continuous'}
        Which problem produces the served law (see module docstring).
    regularize : float
        ε ≥ 0: when the continuous problem is singular for lack of W2, add W2 = ε.
    time_budget : float
        Seconds allowed to each bisection.
    accept : callable, optional
        ``accept(kd, gamma)`` → None or the reason a candidate law fails verification
        (see :func:`sampled_mixsyn`); in the continuous domain γ is None (the sampled loop
        has no γ of its own there).
    axis_shift : float
        Plant poles on the imaginary axis are moved to Re = −axis_shift inside the H∞
        problems only (0 = refuse them); reported in ``shifted_poles``.
    """
    te = model.te
    if domain not in HINF_DOMAINS:
        raise ConfigError(f"hinf.domain: expected 'sampled' or 'continuous', got {domain!r}")
    # Continuous problem: solved when regular (or regularized), for the record or to serve.
    cont_w = weights
    eps_used = 0.0
    if weights.w2 is None and regularize > 0:
        cont_w, eps_used = _with_w2(weights, regularize), float(regularize)
    cont_gamma, cont_note, cont_res = None, '', None
    g_ss, _ = shift_axis_poles(signal.tf2ss(plant.num, plant.den), axis_shift)
    try:
        if plant.delay:
            raise DesignError(f'not solved: the continuous problem has no dead time '
                              f'(plant.delay = {plant.delay} samples)')
        pc = generalized_plant(g_ss, cont_w)
        check_assumptions(*pc, context='continuous')
        cont_res = hinfsyn_bounded(*pc, time_budget=time_budget, context='continuous')
        cont_gamma = cont_res.gamma
        if eps_used:
            cont_note = f'regularized with W2 = {eps_used:g}'
    except DesignError as exc:       # singular, infeasible or over budget: only for the record
        if domain == 'continuous':
            raise
        cont_note = str(exc)
        eps_used = 0.0

    if domain == 'continuous':
        res = replace(cont_res, gamma_opt=cont_res.gamma, route='Tustin of the continuous '
                      'central controller, fast modes residualized')
        k = res.controller
        thr = FAST_MODE_FACTOR * 2.0 / te
        ak, bk, ck, dk, removed = residualize_fast(*k, thr)
        kd = from_wplane(ak, bk, ck, dk, te)
        if accept is not None:
            why = accept(kd, None)
            if why is not None:
                raise DesignError(f'continuous H∞ law: {why}')
        gamma = res.gamma
    else:
        kd, res, removed = sampled_mixsyn(model.qB, model.A, te, weights, time_budget,
                                          accept=accept, axis_shift=axis_shift)
        gamma = res.gamma
    num, den = ss_to_qpoly(*kd)
    return HinfDesign(num=num, den=den, te=te, gamma=float(gamma), domain=domain,
                      controller_ss=kd, removed_modes=[complex(x) for x in removed],
                      continuous_gamma=cont_gamma, continuous_note=cont_note,
                      regularization=eps_used if domain == 'continuous' or cont_gamma else 0.0,
                      solver_calls=res.calls, solver_seconds=res.seconds,
                      gamma_opt=float(res.gamma_opt), route=res.route, tried=res.tried,
                      shifted_poles=res.shifted_poles, axis_shift=float(axis_shift))
