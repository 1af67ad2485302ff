"""Identification of the actuator from an experiment: model, validation, uncertainty, W3.

Model structure (polynomials in q⁻¹ ascending, Te in s)::

    y(k) = q^-nk · B(q⁻¹)/A(q⁻¹) · u(k) + v(k),   A = 1 + a1 q⁻¹ + … + a_na q^-na,
                                                   B = b0 + b1 q⁻¹ + … + b_(nb−1) q^-(nb−1)

so in the package's CARIMA convention (q⁻¹·B'/A, :class:`~rgpc_ros.core.plant.SampledModel`)
B' = nk − 1 zeros followed by B.

Method — the **prediction-error method** (PEM) with the output-error noise model H = 1:
an ARX least-squares estimate starts a Gauss–Newton/Levenberg–Marquardt refinement
(:func:`scipy.optimize.least_squares`) of the simulation error y − (q^-nk B/A) u, with the
model simulated from rest at the first sample of the record (the experiment starts at rest).

Why this is consistent:

* **Open loop** (excitation on the command): u is independent of v, so the output-error
  estimate of B/A is consistent for *any* stationary output noise v, white or not (only its
  covariance figure assumes white residuals; the whiteness test below says whether it holds).
* **Closed loop** (excitation on the reference, any served law): u depends on past noise
  through the feedback, so an estimator is consistent only if its noise model is right
  (direct PEM, Ljung §13.4) or it uses an instrument independent of the noise (IV with the
  reference).  We use the direct PEM: the noise of this loop is the measurement noise η,
  white, added to the output the controller reads, so H = 1 *is* the true noise model; the
  prediction error at θ₀ is η(k), uncorrelated with u(k − j), j ≥ 1 (the loop has at least
  one sample of delay), and the criterion's minimum is the true plant.  The direct PEM uses
  every sample of u (lower variance than IV, and it gives a frequency-weighted fit and a
  parameter covariance directly).  When the disturbance is coloured (a real rig's load),
  set ``noise_order`` > 0: the Box–Jenkins noise model C/D of that order is estimated with
  the plant and the direct PEM is again consistent; the residual whiteness test below is the
  check that the noise model is adequate.

Order and delay (``auto``): nk is the delay that minimizes the output-error loss of a
(na_max, na_max, nk) model on the estimation part; then every (na, nb ≤ na) is fitted and the
order is the **simplest that fits as well**: among the candidates without spurious dynamics
(:func:`spurious_dynamics`: a lightly damped pole pair beyond the excited band, a pole that
cancels a zero) the best by Akaike's criterion N·log V + 2p, then the least (na, nb) with
fewer parameters and at least its B coefficients whose loss is not significantly larger
(F-test at :data:`F_LEVEL`) — :func:`_parsimonious`; on at most :data:`ORDER_SAMPLES`
estimation samples, the chosen order then fitted on all.  Each candidate's AIC, loss,
validation fit, flags and F-test are in ``candidates``.

Validation, on the held-out last part of the record (the model simulated over the whole
record, so initial conditions are exact): fit % = 100·(1 − ‖y − ŷ‖/‖y − ȳ‖); residual
whiteness (Ljung–Box portmanteau on 25 lags, 99 %) and input–residual independence for lags
τ = 0 … 24 (Ljung's χ² test with the input's own correlation, 99 %; negative lags are not
tested: in closed loop the input depends on past residuals by design).

Continuous equivalent (inverse ZOH): the discrete state space [[Ad, Bd], [0, 1]] =
expm([[Ac, Bc], [0, 0]]·Te) is inverted by the matrix logarithm; the remaining nk − 1 whole
samples of delay are the plant's dead time ``plant.delay`` (exact, no Padé approximant).  The
representation error of that continuous plant (re-sampled by ZOH, delayed) against the
discrete model is part of the W3 bound.

Uncertainty: the parameter covariance P = σ̂²(JᵀJ)⁻¹ of the PEM estimate maps through the
gradient of G(e^jωTe) to a 2×2 covariance of (Re, Im) at each ω; the band radius is
r(ω) = √χ²₂(0.99)·√λmax / |Ĝ| (relative, 99 %).  The proposed W3 (first order, read on the
Tustin-warped axis as the sampled design reads it) covers
``margin``·(e_c + r·(1 + e_c)), e_c the continuous representation error, at every ω up to π/Te,
and never less than ``floor`` (10 %: see :data:`W3_FLOOR`).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, optimize, signal, stats

from .errors import RgpcError
from .polynomials import evaluate
from .statespace import warp

__all__ = ['IdentificationError', 'IdData', 'PemModel', 'Identification', 'check_data',
           'fit_arx', 'fit_pem', 'select_delay', 'validate_model', 'identify',
           'continuous_equivalent', 'propose_w3', 'etfe', 'excited_band', 'spurious_dynamics',
           'CHI2_99_2', 'W3_MARGIN', 'W3_FLOOR']

CHI2_99_2 = float(np.sqrt(stats.chi2.ppf(0.99, 2)))   #: 99 % radius factor of a 2-D Gaussian
W3_MARGIN = 1.5            #: |W3| ≥ margin × estimated relative error (stated in the report)
#: |W3| ≥ this everywhere too: what one experiment cannot see (drift, nonlinearity, other
#: operating points) is not bounded by its covariance
W3_FLOOR = 0.1
LAGS = 25                  #: lags of the residual tests


class IdentificationError(RgpcError, ValueError):
    """The data cannot give a model (no excitation, too short, saturated, lost samples, an
    order the data cannot support); the message says which and what to do."""


@dataclass
class IdData:
    """Signals of an experiment, sample k at t = k·Te, k = 0 … N−1 from rest.

    ``u`` applied command, ``y`` measured output, ``r`` the excitation's reference (closed
    loop) or None (open loop), ``limits`` (u_min, u_max) the actuator's limits if known.
    """

    u: np.ndarray
    y: np.ndarray
    te: float
    r: np.ndarray = None
    limits: tuple = (-np.inf, np.inf)
    excitation: str = ''
    known_by: str = ''        #: how the experiment is known (record, a flag, inferred)

    @property
    def closed_loop(self):
        return self.r is not None


@dataclass
class PemModel:
    """y = q^-nk B/A u (+ C/D e): estimate, covariance of θ = (a1…a_na, b0…b_(nb−1))."""

    A: np.ndarray
    Bq: np.ndarray        #: B itself (b0 multiplies u(k − nk))
    nk: int
    te: float
    cov: np.ndarray       #: covariance of (a, b)
    sigma2: float         #: residual variance on the estimation part
    C: np.ndarray = field(default_factory=lambda: np.ones(1))
    D: np.ndarray = field(default_factory=lambda: np.ones(1))
    n_est: int = 0

    @property
    def na(self):
        return len(self.A) - 1

    @property
    def nb(self):
        return len(self.Bq)

    @property
    def num(self):
        """Numerator q^-nk B as one ascending polynomial."""
        return np.concatenate([np.zeros(self.nk), self.Bq])

    @property
    def carima_B(self):
        """B' of the package's q⁻¹B'/A convention."""
        return np.concatenate([np.zeros(self.nk - 1), self.Bq])

    def simulate(self, u):
        return signal.lfilter(self.num, self.A, u)

    def freqresp(self, w):
        z = np.exp(1j * np.asarray(w, float) * self.te)
        return evaluate(self.num, z) / evaluate(self.A, z)

    def gradient(self, w):
        """dG/dθ at each ω: array (len(w), na + nb), complex."""
        z = np.exp(1j * np.asarray(w, float) * self.te)
        A = evaluate(self.A, z)
        G = evaluate(self.num, z) / A
        cols = [-z ** -(i + 1) * G / A for i in range(self.na)]
        cols += [z ** -(self.nk + i) / A for i in range(self.nb)]
        return np.stack(cols, axis=1)

    def band(self, w, level=CHI2_99_2):
        """Relative radius r(ω) of the 99 % uncertainty disc around Ĝ(e^jωTe)."""
        g = self.gradient(w)
        gr = np.concatenate([g.real[:, :, None], g.imag[:, :, None]], axis=2)  # (n, p, 2)
        c = np.einsum('npi,pq,nqj->nij', gr, self.cov, gr)
        lam = np.linalg.eigvalsh(c)[:, -1]
        return level * np.sqrt(np.maximum(lam, 0.0)) / np.abs(self.freqresp(w))

    def poles(self):
        return np.roots(self.A) if self.na else np.zeros(0)

    def order_str(self):
        return f'na={self.na} nb={self.nb} nk={self.nk}'


# -- data checks --------------------------------------------------------------------------------
def check_data(data, n_params=0):
    """Raise IdentificationError with one clear line when the data cannot give a model."""
    u, y = np.asarray(data.u, float), np.asarray(data.y, float)
    n = len(u)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        bad = int(np.sum(~np.isfinite(u)) + np.sum(~np.isfinite(y)))
        raise IdentificationError(f'{bad} non-finite samples of u or y: lost or corrupted '
                                  'samples; record the experiment again')
    if n < 200:
        raise IdentificationError(f'too short: {n} samples; identification needs at least '
                                  '200 (a run of several slowest time constants)')
    exc = data.r if data.closed_loop else u
    src = 'reference' if data.closed_loop else 'command'
    d = np.abs(np.diff(exc))
    scale = max(np.max(np.abs(exc)), 1e-300)
    changes = int(np.sum(d > 1e-9 * scale))
    if changes < 10 or np.std(exc) <= 1e-12 * max(1.0, scale):
        raise IdentificationError(
            f'no excitation: the {src} changes at {changes} sample(s) only; run an '
            'identification experiment (scenario.excitation.shape: prbs or multisine)')
    lo, hi = data.limits
    if np.isfinite(lo) or np.isfinite(hi):
        tol = 1e-9 * max(1.0, np.max(np.abs(u)))
        sat = int(np.sum((u <= lo + tol) | (u >= hi - tol)))
        if sat > 0.01 * n:
            raise IdentificationError(
                f'saturated: the command sits on its limit [{lo:g}, {hi:g}] at {sat} of {n} '
                'samples; lower the excitation amplitude')
    if n_params and n_params * 10 > int(n * 2 / 3):
        raise IdentificationError(
            f'order the data cannot support: {n_params} parameters from {int(n * 2 / 3)} '
            'estimation samples (need ≥ 10 samples per parameter): lower the order or '
            'record longer')


# -- estimators -----------------------------------------------------------------------------------
def _regressor(u, y, na, nb, nk):
    n = len(y)
    k0 = max(na, nk + nb - 1)
    rows = np.arange(k0, n)
    cols = [-y[rows - i] for i in range(1, na + 1)]
    cols += [u[rows - nk - i] for i in range(nb)]
    return np.column_stack(cols) if cols else np.zeros((len(rows), 0)), y[rows]


#: a regression whose column-scaled condition number exceeds this is rank deficient
RANK_CONDITION = 1e10
#: longer regressions are solved through their Gram matrix (tall LAPACK factorizations crawl
#: on a loaded machine, a 10×10 one does not; refined twice, it is as accurate here)
GRAM_ROWS = 10_000


def _lstsq(phi, yy):
    """(θ, condition) of min ‖yy − φθ‖ (θ None when rank deficient)."""
    scale = np.linalg.norm(phi, axis=0)
    scale[scale == 0] = 1.0
    ps = phi / scale
    if len(ps) <= GRAM_ROWS:
        sv = np.linalg.svd(ps, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
        if not cond < RANK_CONDITION:
            return None, cond
        return np.linalg.lstsq(phi, yy, rcond=None)[0], cond
    gram = ps.T @ ps
    lam = np.linalg.eigvalsh(gram)
    cond = float(np.sqrt(lam[-1] / lam[0])) if lam[0] > 0 else np.inf
    if not cond < min(RANK_CONDITION, 1e7):      # the normal equations square it
        return None, cond
    th = linalg.solve(gram, ps.T @ yy, assume_a='pos')
    for _ in range(2):                 # iterative refinement: the accuracy of a QR solve
        th = th + linalg.solve(gram, ps.T @ (yy - ps @ th), assume_a='pos')
    return th / scale, cond


def fit_arx(u, y, na, nb, nk):
    """Least-squares ARX; returns (A, B, loss).  IdentificationError when rank deficient."""
    phi, yy = _regressor(u, y, na, nb, nk)
    th, cond = _lstsq(phi, yy) if phi.size else (None, np.inf)
    if th is None:
        raise IdentificationError(
            f'order the data cannot support: na={na} nb={nb} nk={nk} is not identifiable '
            f'from this input (regression rank deficient, condition {cond:.1e}); '
            'lower the order or excite more frequencies')
    e = yy - phi @ th
    return np.concatenate([[1.0], th[:na]]), th[na:], float(np.mean(e ** 2))


def _stabilize(a):
    """Reflect roots of A outside the unit circle inside it (a stable start for PEM)."""
    r = np.roots(a)
    if r.size and np.max(np.abs(r)) >= 1.0:
        r = np.where(np.abs(r) >= 1.0, 1.0 / np.conj(r), r)
        r = np.where(np.abs(r) >= 0.999, 0.999 * r / np.abs(r), r)
        a = np.real(np.poly(r))
    return a


def fit_pem(u, y, na, nb, nk, te, n_est=None, noise_order=0):
    """PEM (output error, or Box–Jenkins with ``noise_order`` > 0) on samples 0 … n_est−1."""
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    n_est = len(y) if n_est is None else int(n_est)
    ue, ye = u[:n_est], y[:n_est]
    a0, b0, _ = fit_arx(ue, ye, na, nb, nk)
    a0 = _stabilize(a0)
    # B re-fitted by least squares with A fixed (a better start than ARX's biased B)
    xs = signal.lfilter([1.0], a0, ue)
    cols = [np.concatenate([np.zeros(nk + i), xs[:n_est - nk - i]]) for i in range(nb)]
    b0, _ = _lstsq(np.column_stack(cols), ye)
    if b0 is None:
        raise IdentificationError(f'order the data cannot support: na={na} nb={nb} nk={nk} '
                                  '(B not identifiable from this input)')
    nc = int(noise_order)
    x0 = np.concatenate([a0[1:], b0, np.zeros(2 * nc)])
    scale = max(np.std(ye), 1e-12)

    def split(th):
        a = np.concatenate([[1.0], th[:na]])
        b = th[na:na + nb]
        c = np.concatenate([[1.0], th[na + nb:na + nb + nc]])
        dd = np.concatenate([[1.0], th[na + nb + nc:]])
        return a, b, c, dd

    def resid(th):
        a, b, c, dd = split(th)
        e = ye - signal.lfilter(np.concatenate([np.zeros(nk), b]), a, ue)
        if nc:
            e = signal.lfilter(dd, c, e)
        return np.clip(np.nan_to_num(e / scale, nan=1e10, posinf=1e10, neginf=-1e10),
                       -1e10, 1e10)

    def _shift(x, m):
        return np.concatenate([np.zeros(m), x[:len(x) - m]]) if m else x

    def jac(th):
        a, b, _, _ = split(th)
        yh = signal.lfilter(np.concatenate([np.zeros(nk), b]), a, ue)
        fy = signal.lfilter([1.0], a, yh)
        fu = signal.lfilter([1.0], a, ue)
        cols = [_shift(fy, i) for i in range(1, na + 1)]
        cols += [-_shift(fu, nk + i) for i in range(nb)]
        return np.nan_to_num(np.column_stack(cols) / scale)

    with np.errstate(all='ignore'):
        sol = optimize.least_squares(resid, x0, jac=jac if nc == 0 else '2-point',
                                     method='lm', x_scale='jac', max_nfev=100 * len(x0),
                                     xtol=1e-10, ftol=1e-10)
    th = sol.x
    a, b, c, dd = split(th)
    e = resid(th) * scale
    dof = max(n_est - len(th), 1)
    sigma2 = float(e @ e / dof)
    J = sol.jac * scale
    try:
        cov_full = sigma2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError as exc:
        raise IdentificationError(f'order the data cannot support: {na} {nb} {nk} gives a '
                                  'singular information matrix') from exc
    p = na + nb
    return PemModel(A=a, Bq=b, nk=nk, te=te, cov=cov_full[:p, :p], sigma2=sigma2, C=c, D=dd,
                    n_est=n_est)


def select_delay(u, y, te, nk_max=10, n_est=None, order=3):
    """nk in 1 … nk_max minimizing the output-error loss of an (order, order, nk) model on
    the estimation part (ARX losses are biased by the noise and pick too long delays)."""
    n_est = len(y) if n_est is None else n_est
    losses = {}
    for nk in range(1, nk_max + 1):
        try:
            losses[nk] = fit_pem(u, y, order, order, nk, te, n_est).sigma2
        except IdentificationError:
            continue
    if not losses:
        raise IdentificationError(f'no delay in 1 … {nk_max} gives a model of this data')
    return min(losses, key=losses.get), losses


# -- validation --------------------------------------------------------------------------------
def _xcorr(a, b, lags):
    """Normalized r_ab(τ) = Σ a(k) b(k − τ) / (N σa σb) for τ in lags (≥ 0)."""
    a = a - a.mean()
    b = b - b.mean()
    n = len(a)
    den = n * a.std() * b.std()
    full = signal.correlate(a, b, mode='full', method='fft')    # index n − 1 + τ
    return np.array([full[n - 1 + t] / den for t in lags])


def validate_model(model, u, y, n_est, noise_order=0):
    """Fit %, residual whiteness and input–residual tests on samples n_est … N−1."""
    yhat = model.simulate(u)
    e = y - yhat
    if noise_order:
        e = signal.lfilter(model.D, model.C, e)
    yv, ev, uv = y[n_est:], e[n_est:], u[n_est:]
    n = len(ev)
    fit = 100.0 * (1.0 - np.linalg.norm(y[n_est:] - yhat[n_est:]) /
                   max(np.linalg.norm(yv - yv.mean()), 1e-300))
    lags = np.arange(1, LAGS + 1)
    ree = _xcorr(ev, ev, lags)
    q_lb = float(n * (n + 2) * np.sum(ree ** 2 / (n - lags)))
    q_lb_lim = float(stats.chi2.ppf(0.99, LAGS))
    lags_u = np.arange(0, LAGS)
    reu = _xcorr(ev, uv, lags_u)
    ru = _xcorr(uv, uv, np.arange(0, LAGS))
    Ru = linalg.toeplitz(ru)
    x = np.sqrt(n) * reu
    q_xu = float(x @ np.linalg.lstsq(Ru, x, rcond=None)[0])
    q_xu_lim = float(stats.chi2.ppf(0.99, LAGS))
    bound = float(stats.norm.ppf(0.995) / np.sqrt(n))
    return {'fit_pct': float(fit), 'samples': int(n),
            'whiteness': {'lags': lags.tolist(), 'r': ree.tolist(), 'bound_99': bound,
                          'ljung_box': q_lb, 'limit_99': q_lb_lim, 'passed': q_lb < q_lb_lim},
            'input_residual': {'lags': lags_u.tolist(), 'r': reu.tolist(), 'bound_99': bound,
                               'chi2': q_xu, 'limit_99': q_xu_lim, 'passed': q_xu < q_xu_lim},
            'passed': bool(q_lb < q_lb_lim and q_xu < q_xu_lim),
            'residual_std': float(np.std(ev))}


# -- continuous equivalent and W3 ------------------------------------------------------------------
def continuous_equivalent(model):
    """(num, den, delay) of the inverse ZOH of q^-nk B/A: num, den descending s, the nk − 1
    extra samples of delay as the dead time ``delay`` in samples (``plant.delay``).
    IdentificationError when no real continuous equivalent exists (a discrete pole on the
    negative real axis or at 0)."""
    te = model.te
    na = model.na
    if model.nb > na:
        raise IdentificationError(f'{model.order_str()}: nb > na has no continuous '
                                  'equivalent under ZOH (use nb ≤ na)')
    p = model.poles()
    if np.any(np.abs(p) < 1e-8) or np.any((np.abs(p.imag) < 1e-9) & (p.real < 0)):
        raise IdentificationError(f'{model.order_str()}: a discrete pole at or left of 0 '
                                  f'({p[np.argmin(p.real)]:.3g}) has no continuous '
                                  'equivalent; lower the order or Te')
    # q⁻¹ (b0 + … ) / A in z: numerator z^(na−1)… padded to na coefficients after z^na
    numz = np.zeros(na + 1)
    numz[1:1 + model.nb] = model.Bq
    ad, bd, cd, dd = signal.tf2ss(numz, model.A)
    m = ad.shape[0]
    big = np.zeros((m + 1, m + 1))
    big[:m, :m], big[:m, m:] = ad, bd
    big[m, m] = 1.0
    lg = linalg.logm(big) / te
    if np.max(np.abs(lg.imag)) > 1e-6 * max(1.0, np.max(np.abs(lg.real))):
        raise IdentificationError(f'{model.order_str()}: the matrix logarithm is complex: no '
                                  'real continuous equivalent')
    lg = lg.real
    num, den = signal.ss2tf(lg[:m, :m], lg[:m, m:], cd, dd)
    num = np.atleast_2d(num)[0]
    num[np.abs(num) < 1e-12 * np.max(np.abs(num))] = 0.0
    num = np.trim_zeros(num, 'f')
    return num / den[0], den / den[0], model.nk - 1


def continuous_error(model, num, den, w, delay=0):
    """e_c(ω) = |Ĝ − G_c|/|G_c|, G_c = z^−delay · ZOH of the continuous (num, den)."""
    numd, dend, _ = signal.cont2discrete((num, den), model.te, method='zoh')
    numd = np.atleast_2d(numd)[0]
    z = np.exp(1j * np.asarray(w, float) * model.te)
    gc = np.polyval(numd, z) / np.polyval(dend, z) * z ** -float(delay)
    return np.abs(model.freqresp(w) - gc) / np.abs(gc), gc


def propose_w3(w, target, te):
    """First-order W3(s) = k0(1 + s/ωa)/(1 + s/ωb) with |W3(jν(ω))| ≥ target(ω) on the grid
    (ν the warped frequency) and the least mean log-magnitude; (num, den) descending s."""
    nu = warp(w, te)
    best = None
    for wa in np.geomspace(nu[0], max(nu[-1], nu[0] * 10), 60):
        for ratio in np.geomspace(1.0, 1e4, 50):
            wb = wa * ratio
            shape = np.sqrt((1 + (nu / wa) ** 2) / (1 + (nu / wb) ** 2))
            k0 = float(np.max(target / shape)) * (1 + 1e-9)
            cost = float(np.mean(np.log(k0 * shape)))
            if best is None or cost < best[0]:
                best = (cost, k0, wa, wb)
    _, k0, wa, wb = best
    return np.array([k0 / wa, k0]), np.array([1.0 / wb, 1.0])


def w3_magnitude(num, den, w, te):
    s = 1j * warp(w, te)
    return np.abs(np.polyval(num, s) / np.polyval(den, s))


def etfe(data, nperseg=512):
    """Non-parametric frequency response (Welch): S_yu/S_uu open loop, S_yr/S_ur closed
    loop (consistent under feedback); returns (w [rad/s], G, coherence)."""
    fs = 1.0 / data.te
    x = data.r if data.closed_loop else data.u
    nper = min(nperseg, len(x) // 4)
    f, sxy = signal.csd(x, data.y, fs=fs, nperseg=nper)
    _, sxu = signal.csd(x, data.u, fs=fs, nperseg=nper)
    _, coh = signal.coherence(x, data.y, fs=fs, nperseg=nper)
    keep = f > 0
    return 2 * np.pi * f[keep], (sxy / sxu)[keep], coh[keep]


# -- the whole identification ----------------------------------------------------------------------
@dataclass
class Identification:
    model: PemModel
    validation: dict
    num: np.ndarray
    den: np.ndarray
    w3_num: np.ndarray
    w3_den: np.ndarray
    w: np.ndarray
    band: np.ndarray          #: relative 99 % radius r(ω)
    cont_error: np.ndarray    #: e_c(ω)
    target: np.ndarray        #: margin × (e_c + r(1 + e_c))
    margin: float
    method: str
    candidates: list
    n_est: int
    data: IdData = None
    delay: int = 0            #: dead time of the continuous plant in samples (nk − 1)

    def plant_params(self):
        """The identified plant as flat parameters: ``plant.num``, ``plant.den`` (descending
        s) and ``plant.delay`` (samples)."""
        return {'plant.num': [float(v) for v in self.num],
                'plant.den': [float(v) for v in self.den], 'plant.delay': int(self.delay)}

    def to_dict(self):
        m = self.model
        return {'order': {'na': m.na, 'nb': m.nb, 'nk': m.nk}, 'te': m.te,
                'method': self.method,
                'discrete': {'A': m.A.tolist(), 'B': m.carima_B.tolist(),
                             'convention': 'q^-1 B/A, ascending q^-1'},
                'covariance': m.cov.tolist(), 'sigma2': m.sigma2,
                'plant': {'num': self.num.tolist(), 'den': self.den.tolist(),
                          'delay': int(self.delay)},
                'w3': {'num': self.w3_num.tolist(), 'den': self.w3_den.tolist(),
                       'margin': self.margin},
                'band_max_rel': float(np.max(self.band)),
                'continuous_error_max': float(np.max(self.cont_error)),
                'validation': self.validation, 'estimation_samples': self.n_est,
                'candidates': self.candidates}


#: a more complex model is taken only if it lowers the loss significantly (F-test at this
#: level).  No minimum relative improvement on top: at a high signal-to-noise ratio a real B
#: coefficient lowers the loss by 0.2 % only, and dropping it biases the model where the
#: excitation is weak (the 99 % band then misses the plant)
F_LEVEL = 0.95
#: candidate dynamics the data cannot support: a pole pair lighter than this damping ratio
#: beyond the excited band, or a pole this close to a zero (in the z-plane: they cancel)
ZETA_SPURIOUS = 0.05
CANCEL_DISTANCE = 0.02
#: the automatic delay and order are chosen on at most this many estimation samples
ORDER_SAMPLES = 8000
#: the excited band ends where this fraction of the excitation's power is reached
BAND_POWER = 0.95


def excited_band(data):
    """ω [rad/s] below which :data:`BAND_POWER` of the excitation's power lies (the input u
    open loop, the reference closed loop; Welch)."""
    x = np.asarray(data.r if data.closed_loop else data.u, float)
    f, pxx = signal.welch(x - x.mean(), fs=1.0 / data.te, nperseg=min(1024, len(x) // 4))
    c = np.cumsum(pxx)
    if c[-1] <= 0:
        return float(np.pi / data.te)
    return float(2 * np.pi * f[min(np.searchsorted(c, BAND_POWER * c[-1]), len(f) - 1)])


def spurious_dynamics(model, band_edge):
    """What in ``model`` the data cannot support, in words (empty: nothing): a lightly damped
    pole pair (ζ < :data:`ZETA_SPURIOUS`) above the excited band, a pole within
    :data:`CANCEL_DISTANCE` of a zero (z-plane)."""
    out = []
    poles = model.poles()
    for p in poles[poles.imag > 1e-9]:
        s = np.log(p) / model.te
        zeta = -s.real / abs(s)
        if zeta < ZETA_SPURIOUS and s.imag > band_edge:
            out.append(f'pole pair ζ = {zeta:.3g} at {s.imag:.0f} rad/s, beyond the excited '
                       f'band ({band_edge:.0f} rad/s)')
    zeros = np.roots(model.Bq) if model.nb > 1 else np.zeros(0)
    for p in poles:
        if zeros.size:
            d = float(np.min(np.abs(zeros - p)))
            if d < CANCEL_DISTANCE:
                out.append(f'pole {p:.4g} cancels a zero (distance {d:.2g})')
    return out


def _parsimonious(fits, n_est):
    """The candidate of least (na, nb) with fewer parameters than the best one (the least AIC
    among those without spurious dynamics), and at least its B coefficients, whose loss an
    F-test at :data:`F_LEVEL` finds not significantly larger; else the best.  Only poles are
    pruned: a B coefficient dropped biases the model where the excitation is weak, an extra
    pole pair is what the data cannot support.  Marks ``chosen`` and records each test
    (``versus_best``)."""
    ok = [(c, m) for c, m in fits if not c['flags']] or fits
    best_c, best_m = min(ok, key=lambda cm: cm[0]['aic'])
    chosen = (best_c, best_m)
    for c, m in sorted(ok, key=lambda cm: (cm[0]['na'], cm[0]['nb'])):
        dp = best_c['parameters'] - c['parameters']
        if dp <= 0 or c['nb'] < best_c['nb']:
            continue
        dof = max(n_est - best_c['parameters'], 1)
        f_stat = (c['ssr'] - best_c['ssr']) / dp / (best_c['ssr'] / dof)
        f_crit = float(stats.f.ppf(F_LEVEL, dp, dof))
        c['versus_best'] = {'F': float(f_stat), 'F_crit': f_crit}
        if f_stat < f_crit:
            chosen = (c, m)
            break
    for c, _m in fits:
        c['chosen'] = c is chosen[0]
    return chosen[1]


def _grid(te, n=400):
    return np.logspace(np.log10(0.1), np.log10(np.pi / te * (1 - 1e-6)), n)


def identify(data, order=None, nk_max=10, na_max=5, val_fraction=1 / 3, noise_order=0,
             margin=W3_MARGIN, floor=W3_FLOOR):
    """Identify from ``data``; ``order`` = (na, nb, nk) or None for the automatic choice."""
    n = len(data.y)
    n_est = int(round(n * (1 - val_fraction)))
    u, y = np.asarray(data.u, float), np.asarray(data.y, float)
    check_data(data, n_params=sum(order[:2]) + 2 * noise_order if order else 0)
    candidates = []
    if order is None:
        # delay and order from the first ORDER_SAMPLES estimation samples (the structure is
        # plain there; a long record then only costs the final fit)
        n_sel = min(n_est, ORDER_SAMPLES)
        nk, _ = select_delay(u, y, data.te, nk_max, n_sel, na_max)
        edge = excited_band(data)
        fits = []
        for na in range(1, na_max + 1):
            for nb in range(1, na + 1):
                try:
                    m = fit_pem(u, y, na, nb, nk, data.te, n_sel, noise_order)
                    continuous_equivalent(m)       # a candidate must have one
                except IdentificationError:
                    continue
                if np.any(np.abs(m.poles()) >= 1.0):
                    continue
                p = na + nb + 2 * noise_order
                ssr = m.sigma2 * max(n_sel - p, 1)
                cand = {'na': na, 'nb': nb, 'nk': nk, 'parameters': p,
                        'aic': float(n_sel * np.log(m.sigma2) + 2 * p), 'ssr': float(ssr),
                        'fit_pct': validate_model(m, u, y, n_est, noise_order)['fit_pct'],
                        'flags': spurious_dynamics(m, edge)}
                candidates.append(cand)
                fits.append((cand, m))
        if not fits:
            raise IdentificationError(f'no model order up to na = {na_max} fits this data')
        model = _parsimonious(fits, n_sel)
        if n_sel < n_est:
            model = fit_pem(u, y, model.na, model.nb, nk, data.te, n_est, noise_order)
    else:
        na, nb, nk = (int(v) for v in order)
        if not 1 <= nb <= na or nk < 1:
            raise IdentificationError(f'--order {na} {nb} {nk}: need 1 ≤ nb ≤ na and nk ≥ 1 '
                                      '(nb > na has no continuous equivalent under ZOH)')
        model = fit_pem(u, y, na, nb, nk, data.te, n_est, noise_order)
    if np.any(np.abs(model.poles()) >= 1.0):
        raise IdentificationError(f'{model.order_str()}: the identified model is unstable '
                                  f'(pole radius {np.max(np.abs(model.poles())):.4f})')
    val = validate_model(model, u, y, n_est, noise_order)
    num, den, delay = continuous_equivalent(model)
    w = _grid(data.te)
    band = model.band(w)
    ec, _ = continuous_error(model, num, den, w, delay)
    target = np.maximum(margin * (ec + band * (1 + ec)), floor)
    w3n, w3d = propose_w3(w, target, data.te)
    method = ('PEM, output-error noise model' if not noise_order else
              f'PEM, Box–Jenkins noise model of order {noise_order}') + \
        (', closed loop (direct)' if data.closed_loop else ', open loop')
    return Identification(model, val, num, den, w3n, w3d, w, band, ec, target, margin, method,
                          candidates, n_est, data, delay)


def parameter_yaml(ident, base, source='', rig=True):
    """ROS 2 parameter YAML: ``base`` (flat validated params) with the identified plant and
    the proposed W3; the experiment's excitation switched off.  With ``rig`` (the recording
    carries its plant: the simulated rig) the ``plant`` node section keeps the recording's
    plant; without, no such section is written (the recording does not say what the rig
    was)."""
    import yaml
    flat = dict(base)
    rig = {'num': list(flat['plant.num']), 'den': list(flat['plant.den']),
           'delay': int(flat.get('plant.delay', 0))} if rig else None
    flat.update(ident.plant_params())
    flat['model.num'], flat['model.den'] = [], []
    flat['hinf.w3.num'] = [float(v) for v in ident.w3_num]
    flat['hinf.w3.den'] = [float(v) for v in ident.w3_den]
    flat['scenario.excitation.shape'] = 'none'
    flat = {k: v for k, v in flat.items()
            if not (isinstance(v, float) and not np.isfinite(v))}
    tree = {}
    for key, val in sorted(flat.items()):
        node = tree
        parts = key.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = val
    m = ident.model
    head = (f'# Identified by rgpc identify from {source}\n'
            f'# {ident.method}; {m.order_str()}, Te = {m.te} s; validation fit '
            f'{ident.validation["fit_pct"]:.2f} %, residual tests '
            f'{"passed" if ident.validation["passed"] else "FAILED"}.\n'
            f'# plant.num/den: inverse ZOH of the discrete model (descending s); plant.delay: '
            'its nk - 1 samples of dead time.\n'
            f'# hinf.w3: covers {ident.margin} x the estimated relative model error '
            '(99 % parameter band + continuous representation error) up to pi/Te.\n'
            + ('# The `plant` section keeps the simulated rig (plant_node) on the recorded '
               'plant.\n' if rig else '# The recording does not say what the rig was: no `plant` '
               'section.\n'))
    doc = {'/**': {'ros__parameters': tree}}
    if rig:
        doc['plant'] = {'ros__parameters': {'plant': rig}}
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
