"""Designed control laws: their polynomials, frequency responses and runtime form.

Every law is described in the paper's convention (ascending powers of q⁻¹, sample time te)::

    S(q⁻¹) Δu(t) = T(q⁻¹) w(t + lead) − R(q⁻¹) y(t)

and, as ``implemented``, in the minimal u-form S'(q⁻¹) u(t) = T'(q⁻¹) w(t + lead) − R'(q⁻¹) y(t)
with common factors of (S·Δ, R, T) cancelled.  The feedback part is K = R/(ΔS), the
reference part F = T·z^lead/(ΔS), so that u = F w − K y.
"""

from dataclasses import dataclass, field

import numpy as np

from .polynomials import DELTA, common_roots, deflate_roots, evaluate, pmul, roots, strip
from .rst import RuntimeLaw

__all__ = ['Law', 'LAW_NAMES', 'SPEC_KEYS', 'minimal_form', 'spec_values', 'spec_names',
           'specs_from_values', 'verdict_name']

#: Names of the laws a design produces, in presentation order.
LAW_NAMES = ('primary', 'robustified', 'robustified_integral', 'hinf')
#: Keys of a runtime spec (:meth:`Law.runtime_spec`); the design service serves each law's
#: spec as the values ``<law>.<key>`` (:func:`spec_values` / :func:`specs_from_values`).
SPEC_KEYS = ('kind', 'lead', 'te', 'S', 'R', 'T', 'A', 'B', 'q_n', 'q_a', 'q_b', 'q_c', 'q_d',
             'q_drive')


def minimal_form(S_u, R, T, tol=1e-6):
    """Cancel the common roots of (S_u, R, T); return (S', R', T', cancelled_roots).

    Roots are matched within ``tol`` (relative); the quotients are normalised so S'[0] = 1.
    """
    S_u, R, T = (strip(np.asarray(p, float), 1e-15) for p in (S_u, R, T))
    com = common_roots([S_u, R, T], tol)
    if com.size:
        S_u, R, T = (deflate_roots(p, com) for p in (S_u, R, T))
    k = S_u[0]
    return S_u / k, R / k, T / k, com


@dataclass
class Law:
    """One designed law (see module docstring).

    ``kind`` is ``'rst'`` (runs its minimal polynomials) or ``'youla'`` (runs the primary
    RST plus the Youla filter ``q`` on the plant residual, with ``A``, ``B`` the plant).
    """

    name: str
    te: float
    R: np.ndarray
    S: np.ndarray
    T: np.ndarray
    lead: int
    kind: str = 'rst'
    base: tuple = None          #: (R0, S0, T0) of the primary law for kind 'youla'
    A: np.ndarray = None
    B: np.ndarray = None
    q: object = None            #: QParameter for kind 'youla'
    info: dict = field(default_factory=dict)
    implemented: tuple = None   #: (S', R', T') u-form, minimal
    cancelled: np.ndarray = None

    def __post_init__(self):
        if self.implemented is None:
            S_u = pmul(self.S, DELTA)
            s, r, t, com = minimal_form(S_u, self.R, self.T)
            self.implemented = (s, r, t)
            self.cancelled = com

    # -- frequency domain -------------------------------------------------------------------
    def _srt_at(self, z):
        """S(z), R(z), T(z) of u = (T w − R y)/S as the law runs (Youla: S = Δ·(S0 − Q·z⁻¹B),
        R = R0 + Δ·Q·A, T = T0, with Δ = 1 − z⁻¹); ``z`` a complex array."""
        if self.kind == 'youla':
            R0, S0, T0 = self.base
            Q = self.q.freqresp(z)
            delta = 1 - 1 / z
            return (delta * (evaluate(S0, z) - Q * evaluate(self.B, z) / z),
                    evaluate(R0, z) + delta * Q * evaluate(self.A, z), evaluate(T0, z))
        s, r, t = self.implemented
        return evaluate(s, z), evaluate(r, z), evaluate(t, z)

    def feedback(self, z):
        """K(z) with u = F w − K y."""
        s, r, _ = self._srt_at(np.asarray(z, dtype=complex))
        return r / s

    def reference(self, z):
        """F(z) with u = F w − K y (includes the preview z^lead)."""
        z = np.asarray(z, dtype=complex)
        s, _, t = self._srt_at(z)
        return t * z ** self.lead / s

    # -- runtime ------------------------------------------------------------------------------
    def runtime(self, u_min=-np.inf, u_max=np.inf, du_max=np.inf, anti_windup=True):
        """A fresh :class:`RuntimeLaw` for this law."""
        return RuntimeLaw.from_spec(self.runtime_spec(), u_min=u_min, u_max=u_max,
                                    du_max=du_max, name=self.name, anti_windup=anti_windup)

    def runtime_spec(self):
        """Plain arrays that rebuild the runtime law anywhere (what the design service sends):
        ``kind``, ``lead``, ``S``, ``R``, ``T`` (u-form as run) and, for 'youla', ``A``,
        ``B``, ``q_a``, ``q_b``, ``q_c``, ``q_d`` (flattened, row-major), ``q_n``, ``q_drive``."""
        spec = {'kind': self.kind, 'lead': int(self.lead), 'te': float(self.te)}
        if self.kind == 'youla':
            R0, S0, T0 = self.base
            spec.update(S=_lst(pmul(S0, DELTA)), R=_lst(R0), T=_lst(T0), A=_lst(self.A),
                        B=_lst(self.B), q_drive=self.q.drive)
            a, b, c, d = self.q.ss
            spec.update(q_n=int(a.shape[0]), q_a=_lst(np.ravel(a)), q_b=_lst(np.ravel(b)),
                        q_c=_lst(np.ravel(c)), q_d=_lst(np.ravel(d)))
        else:
            s, r, t = self.implemented
            spec.update(S=_lst(s), R=_lst(r), T=_lst(t))
        return spec

    def runtime_poles(self):
        """Poles (in z) of the law as it runs: roots of S' and, for Youla, the Q poles."""
        if self.kind == 'youla':
            _, S0, _ = self.base
            p = np.concatenate([roots(pmul(S0, DELTA)), np.asarray(self.q.poles)])
            return p
        return roots(self.implemented[0])

    def to_dict(self):
        """JSON-ready description (schema in doc/cli.md)."""
        s, r, t = self.implemented
        out = {'R': _lst(self.R), 'S': _lst(self.S), 'T': _lst(self.T), 'lead': int(self.lead),
               'implemented': {'R': _lst(r), 'S': _lst(s), 'T': _lst(t),
                               'cancelled_roots': _cplx(self.cancelled)},
               'runtime': self.kind}
        if self.q is not None:
            qn, qd = self.q.polys()
            out['Q'] = {'num': _lst(qn), 'den': _lst(qd), 'order': int(self.q.order),
                        'order_full': int(self.q.order_full), 'drive': self.q.drive,
                        'zeros': _cplx(self.q.zeros), 'poles': _cplx(self.q.poles),
                        'pole_radius': self.q.pole_radius()}
            R0, S0, T0 = self.base
            out['youla'] = {'R0': _lst(R0), 'S0': _lst(S0), 'T0': _lst(T0),
                            'A': _lst(self.A), 'B': _lst(self.B)}
        out.update(self.info)
        return out


def _lst(p):
    return [float(v) for v in np.asarray(p, float)]


def _cplx(r):
    if r is None:
        return []
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(r)]


# -- the runtime spec as served values (one encode / decode pair) -------------------------------
def spec_values(name, spec):
    """Law ``name``'s runtime spec as served values: ``{'<name>.<key>': value}``."""
    unknown = set(spec) - set(SPEC_KEYS)
    if unknown:
        raise KeyError(f'not runtime spec keys: {sorted(unknown)}')
    return {f'{name}.{key}': v for key, v in spec.items()}


def spec_names(laws=LAW_NAMES):
    """Every served value name a runtime spec of ``laws`` may have (what a client asks for)."""
    return [f'{law}.{key}' for law in laws for key in SPEC_KEYS]


def verdict_name(law):
    """Name of the served value carrying law ``law``'s verdict (JSON text,
    :func:`rgpc_ros.core.verify.verify_law`)."""
    return f'{law}.verdict'


def specs_from_values(values, laws=LAW_NAMES):
    """Law → runtime spec from served values (``{'<law>.<key>': value}``, absent or None
    for an unset name): a law is there when its ``kind`` is a string."""
    specs = {}
    for law in laws:
        spec = {key: values.get(f'{law}.{key}') for key in SPEC_KEYS}
        if isinstance(spec['kind'], str):
            specs[law] = {key: v for key, v in spec.items() if v is not None}
    return specs
