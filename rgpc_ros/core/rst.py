"""The runtime control law: one sample in, one command out.

A law runs in the u-form of the RST structure, optionally with a Youla correction::

    S(q⁻¹) u(t) = T(q⁻¹) w(t + lead) − R(q⁻¹) y(t) − v(t)
    v(t) = Qf(q⁻¹) x(t),   x = ε or Δε,   ε(t) = A(q⁻¹) y(t) − B(q⁻¹) u(t − 1)

Polynomials ascend in q⁻¹; S[0] ≠ 0.  For the primary GPC S = S0·Δ; for the robustified laws
(S, R, T) = (S0Δ, R0, T0) and Q carries the robustification (the Youla form: tracking is the
primary law's by construction and no high-order polynomial products are formed).

Actuator limits: the command is clipped to [u_min, u_max] and its rate to |Δu| ≤ du_max per
sample; the law's memory holds the *applied* command (the realizable-form anti-windup), so the
integrator cannot wind up while the actuator is saturated.

State lives in plain Python lists for speed (one update is a few µs).
"""

import copy
import math

import numpy as np

__all__ = ['RuntimeLaw']


class _StateSpaceFilter:
    """Discrete SISO filter x⁺ = a x + b u, y = c x + d u, one sample at a time."""

    def __init__(self, ss):
        a, b, c, d = (np.asarray(v, dtype=float) for v in ss)
        self.a, self.b, self.c = a, b.reshape(-1), c.reshape(-1)
        self.d = float(np.asarray(d).reshape(-1)[0]) if np.size(d) else 0.0
        self.reset()

    def reset(self):
        self.x = np.zeros(self.a.shape[0])

    def step(self, u):
        x = self.x
        y = float(self.c @ x) + self.d * u
        self.x = self.a @ x + self.b * u
        return y


class RuntimeLaw:
    """Run a designed law sample by sample (see module docstring for the equations).

    Parameters
    ----------
    S, R, T : array-like
        u-form polynomials, ascending powers of q⁻¹.
    lead : int
        T acts on w(t + lead − k); the caller passes w(t + lead) to :meth:`step`.
    q_ss, q_drive, A, B : optional
        Youla filter as a discrete state space (a, b, c, d), what drives it ('eps' or
        'delta_eps'), and the plant polynomials of ε = A y − B u(t−1).
    u_min, u_max, du_max : float
        Actuator limits (±inf for none).
    anti_windup : bool
        True (default): the memory holds the applied, limited command.  False: the naive law
        that remembers its own unlimited output (winds up; kept for comparison).
    observer : array-like, optional
        Observer polynomial Ao (ascending q⁻¹) of the conditioned (latent) form.

    Examples
    --------
    A proportional-integral law Δu(t) = 2 (w(t) − y(t)) − 1.5 (w(t − 1) − y(t − 1)), i.e.
    S = 1 − q⁻¹, R = T = 2 − 1.5 q⁻¹:

    >>> rt = RuntimeLaw(S=[1.0, -1.0], R=[2.0, -1.5], T=[2.0, -1.5])
    >>> rt.step(0.0, 1.0), rt.step(0.5, 1.0)
    (2.0, 1.5)
    """

    def __init__(self, S, R, T, lead=0, q_ss=None, q_drive=None, A=None, B=None,
                 u_min=-math.inf, u_max=math.inf, du_max=math.inf, name='law',
                 anti_windup=True, observer=None):
        self.name = name
        self.anti_windup = bool(anti_windup)
        self.S = [float(v) for v in S]
        self.R = [float(v) for v in R]
        self.T = [float(v) for v in T]
        self.lead = int(lead)
        if self.S[0] == 0:
            raise ValueError('RuntimeLaw: S[0] must be non-zero')
        self.q = _StateSpaceFilter(q_ss) if q_ss is not None else None
        self.q_drive = q_drive
        self.A = [float(v) for v in A] if A is not None else [1.0]
        self.B = [float(v) for v in B] if B is not None else [0.0]
        self.u_min, self.u_max, self.du_max = float(u_min), float(u_max), float(du_max)
        ny = max(len(self.R), len(self.A) if self.q else 1)
        nu = max(len(self.S), (len(self.B) + 1) if self.q else 1)
        self._y = [0.0] * ny            # y(t), y(t−1), …  (index 0 = newest)
        self._u = [0.0] * nu            # u(t−1), u(t−2), …  (index 0 = newest)
        self._w = [0.0] * len(self.T)   # w(t+lead), w(t+lead−1), …
        self._eps_prev = 0.0
        self.saturated = False
        self._applied = 0.0
        self._maps = {}                 # observer polynomial → its tracking_map
        self.set_observer(observer)

    @classmethod
    def from_spec(cls, spec, u_min=-math.inf, u_max=math.inf, du_max=math.inf, name='law',
                  anti_windup=True):
        """Build from :meth:`rgpc_ros.core.laws.Law.runtime_spec` (plain lists)."""
        q_ss = None
        if spec['kind'] == 'youla':
            n = int(spec['q_n'])
            q_ss = (np.reshape(spec['q_a'], (n, n)), np.reshape(spec['q_b'], (n, 1)),
                    np.reshape(spec['q_c'], (1, n)), np.reshape(spec['q_d'], (1, 1)))
        elif spec['kind'] != 'rst':
            raise ValueError(f"unknown law kind {spec['kind']!r}")
        return cls(spec['S'], spec['R'], spec['T'], spec['lead'], q_ss=q_ss,
                   q_drive=spec.get('q_drive'), A=spec.get('A'), B=spec.get('B'),
                   u_min=u_min, u_max=u_max, du_max=du_max, name=name,
                   anti_windup=anti_windup)

    # -- memory ---------------------------------------------------------------------------
    @property
    def history_needed(self):
        """Samples of u, y, w history :meth:`seed` needs for an exact start (Q transients
        aside, which decay with the Q poles)."""
        return max(len(self._y), len(self._u), len(self._w))

    def seed(self, u_hist, y_hist, w_hist):
        """Initialise the memory from past signals, oldest first, ending at t − 1.

        ``u_hist`` are applied commands u(…, t−1); ``y_hist`` measurements y(…, t−1);
        ``w_hist`` the references the law saw, w(…, t−1+lead).  Shorter histories are
        padded with their oldest value; the Youla filter is re-run over the whole history.
        """
        u_hist = [float(v) for v in u_hist]
        y_hist = [float(v) for v in y_hist]
        w_hist = [float(v) for v in w_hist]
        n = max(len(u_hist), len(y_hist))
        if self.q is not None:
            self.q.reset()
            self._eps_prev = 0.0
            pad_u = [u_hist[0] if u_hist else 0.0] * (n - len(u_hist)) + u_hist
            pad_y = [y_hist[0] if y_hist else 0.0] * (n - len(y_hist)) + y_hist
            for t in range(n):
                eps = 0.0
                for i, a in enumerate(self.A):
                    if t - i >= 0:
                        eps += a * pad_y[t - i]
                    else:
                        eps += a * pad_y[0]
                for i, b in enumerate(self.B):
                    k = t - 1 - i
                    eps -= b * (pad_u[k] if k >= 0 else pad_u[0])
                self._drive_q(eps)
        self._u = _fill(self._u, u_hist)
        self._y = _fill(self._y, y_hist)
        self._w = _fill(self._w, w_hist)

    def set_observer(self, ao):
        """Use the observer polynomial ``ao`` (monic, ascending q⁻¹) for the transfer.

        While the law does not drive the actuator (:meth:`track`, :meth:`hold`,
        :meth:`applied`), it runs in the observer form of Åström & Wittenmark::

            Ao v(t) = T w(t + lead) − R y(t) − Qx(t) + (Ao − S) u(t)

        with u the command really applied and v its own output; the mismatch e = v − u
        then decays with the roots of Ao.  Driving the actuator (u = v) it is exactly the
        served law again after deg Ao samples.  ``None``: Ao = 1 (memory = applied u).
        """
        ao = [1.0] if ao is None else [float(v) for v in ao]
        if abs(ao[0] - 1.0) > 1e-12:
            raise ValueError('RuntimeLaw: the observer polynomial must be monic (Ao[0] = 1)')
        self._ao = ao[1:] or [0.0]
        self._e = [0.0] * len(self._ao)      # e(t−1), e(t−2), … with e = v − u applied
        self._v = 0.0

    @property
    def observer(self):
        """Ao, ascending q⁻¹."""
        return [1.0] + list(self._ao)

    # -- the tracking recursion as a linear map -------------------------------------------------
    def memory(self):
        """The law's memory as one flat list: y(t), y(t−1), …; w(t+lead), …; u(t−1), …;
        e(t−1), …; ε(t−1); v(t); the applied command; the Youla filter's state — what
        :meth:`track` maps linearly (:meth:`tracking_map`)."""
        z = self._y + self._w + self._u + self._e + [self._eps_prev, self._v, self._applied]
        if self.q is not None:
            z += self.q.x.tolist()
        return z

    def set_memory(self, z):
        """Take the memory ``z`` (the layout of :meth:`memory`)."""
        z = [float(v) for v in z]
        i = 0
        for attr in ('_y', '_w', '_u', '_e'):
            n = len(getattr(self, attr))
            setattr(self, attr, z[i:i + n])
            i += n
        self._eps_prev, self._v, self._applied = z[i:i + 3]
        if self.q is not None:
            self.q.x = np.array(z[i + 3:])

    def tracking_map(self, observer=None):
        """(F, G): one :meth:`track` as z⁺ = F z + G [y, w(t + lead), u applied], z =
        :meth:`memory`, with the law's observer polynomial (or ``observer``, without setting
        it).  Exact: track is linear in the memory and its inputs — the limits act only on
        the command :meth:`step` returns, which the applied one replaces (only
        :attr:`saturated` is not in z).  Probed column by column on a copy (≈ 0.1–0.5 ms), then
        kept per observer."""
        ao = self.observer if observer is None else [float(v) for v in observer]
        key = tuple(ao)
        if key not in self._maps:
            probe = copy.deepcopy(self)
            probe.set_observer(ao)
            n = len(probe.memory())
            F, G = np.empty((n, n)), np.empty((n, 3))
            for j in range(n + 3):
                unit = [0.0] * (n + 3)
                unit[j] = 1.0
                probe.set_memory(unit[:n])
                probe.track(*unit[n:])
                (F[:, j] if j < n else G[:, j - n])[:] = probe.memory()
            self._maps[key] = (F, G)
        return self._maps[key]

    def track(self, y, w_lead, u_applied):
        """One sample while another source drives the actuator: compute this law's own
        command v(t) (returned, not applied) and remember that ``u_applied`` was applied."""
        self.step(y, w_lead)
        v = self._v
        self.applied(u_applied)
        return v

    def applied(self, u):
        """The actuator received ``u`` at the last sample instead of what :meth:`step`
        returned: condition the memory on it (the mismatch goes through Ao)."""
        u = float(u)
        self._e[0] = self._v - u
        self._u[0] = u
        self._applied = u

    def condition(self, u_hist, y_hist, w_hist):
        """Initialise from past signals (oldest first, ending at t − 1, as :meth:`seed`):
        start at rest at the oldest sample, then :meth:`track` every sample."""
        u_hist, y_hist, w_hist = (list(map(float, h)) for h in (u_hist, y_hist, w_hist))
        n = min(len(u_hist), len(y_hist), len(w_hist))
        if n == 0:
            return
        u_hist, y_hist, w_hist = u_hist[-n:], y_hist[-n:], w_hist[-n:]
        self.seed(u_hist[:1], y_hist[:1], w_hist[:1])
        self._e = [0.0] * len(self._e)
        for u, y, w in zip(u_hist[1:], y_hist[1:], w_hist[1:]):
            self.track(y, w, u)

    def _drive_q(self, eps):
        if self.q_drive == 'eps':
            x = eps
        else:
            x = eps - self._eps_prev
        self._eps_prev = eps
        return self.q.step(x)

    # -- one sample ------------------------------------------------------------------------
    def step(self, y, w_lead):
        """Compute and return u(t) from y(t) and w(t + lead); updates the memory."""
        ys = self._y
        ys.insert(0, float(y))
        ys.pop()
        ws = self._w
        ws.insert(0, float(w_lead))
        ws.pop()
        us = self._u
        acc = _add_products(0.0, self.T, ws)
        acc = _add_products(acc, self.R, ys, -1.0)
        acc = _add_products(acc, self.S[1:], us, -1.0)
        if self.q is not None:
            eps = _add_products(_add_products(0.0, self.A, ys), self.B, us, -1.0)
            acc -= self._drive_q(eps)
        u = acc / self.S[0]
        es = self._e
        if es[0] or any(es):
            u = _add_products(u, self._ao, es, -1.0)
        return self._apply_limits(u)

    def _apply_limits(self, u):
        prev = self._applied if not self.anti_windup else self._u[0]
        lim = u
        if lim - prev > self.du_max:
            lim = prev + self.du_max
        elif prev - lim > self.du_max:
            lim = prev - self.du_max
        if lim > self.u_max:
            lim = self.u_max
        elif lim < self.u_min:
            lim = self.u_min
        self.saturated = lim != u
        self._v = u
        self._applied = lim
        us = self._u
        us.insert(0, lim if self.anti_windup else u)
        us.pop()
        es = self._e
        es.insert(0, 0.0)
        es.pop()
        return lim

    def hold(self, u):
        """Advance one sample with ``u`` applied and no new measurement (y, w repeated).

        Used while the measurement is bad: the memory stays consistent with what the
        actuator really received, so the law resumes without a bump.
        """
        self.track(self._y[0], self._w[0], u)
        return float(u)

    @property
    def last_y(self):
        """The last measurement the law used."""
        return self._y[0]

    @property
    def last_u(self):
        """The last command sent to the actuator."""
        return self._applied if not self.anti_windup else self._u[0]


def _add_products(acc, coeffs, values, sign=1.0):
    """acc + sign·Σ cᵢ·vᵢ, added term by term in order (sign ±1: the same rounding as
    ``acc ±= c * v`` in a loop, so every run of a law is bit for bit the same)."""
    for c, v in zip(coeffs, values):
        acc += sign * c * v
    return acc


def _fill(buf, hist):
    """Newest-first buffer of len(buf) from an oldest-first history (padded with its oldest)."""
    n = len(buf)
    rev = list(reversed(hist))[:n]
    pad = rev[-1] if rev else 0.0
    return rev + [pad] * (n - len(rev))
