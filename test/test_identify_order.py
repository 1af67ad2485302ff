"""Order selection prefers the simpler model (issue 21 item 6): third-order plants, seeded
open-loop PRBS experiments simulated here with python-control's c2d (independent of the
package), identified with `--auto`: na = 3 every time, no spurious lightly damped pole pair,
and the candidates' figures say why (AIC, loss, F-test against the best, flags).

Plants: the paper's G(s) = 9000/(s³ + 30 s² + 700 s + 1000) and a hold-out never used while
the selection was written, G(s) = 10000/((s + 4)(s² + 20 s + 500))."""

import control
import numpy as np
import pytest
from scipy import signal

from rgpc_ros.core.identify import IdData, identify

pytestmark = pytest.mark.timeout(600)

PLANTS = {'paper': control.tf([9000.0], [1.0, 30.0, 700.0, 1000.0]),
          'holdout': control.tf([10000.0], np.polymul([1.0, 4.0], [1.0, 20.0, 500.0]))}
TE = 0.01


def experiment(plant, seed, n=4001, amplitude=0.5):
    rng = np.random.default_rng(seed)
    u = amplitude * np.repeat(rng.integers(0, 2, n // 4 + 1) * 2.0 - 1.0, 4)[:n]
    gd = control.c2d(plant, TE, 'zoh')
    num, den = np.ravel(gd.num[0][0]), np.ravel(gd.den[0][0])
    y = signal.lfilter(np.concatenate([np.zeros(len(den) - len(num)), num]), den, u)
    return IdData(u=u, y=y + rng.normal(0.0, np.sqrt(0.001), n), te=TE)


#: (plant, seed, PRBS amplitude): at ±0.15 (fit 80 %) Akaike's criterion alone takes na = 5,
#: nb = 3 for the paper's plant with seed 4 (checked by hand: this test then fails)
CASES = [('paper', 0, 0.5), ('paper', 1, 0.5), ('paper', 4, 0.15),
         ('holdout', 0, 0.5), ('holdout', 1, 0.5), ('holdout', 2, 0.5)]


@pytest.mark.parametrize('name, seed, amplitude', CASES)
def test_third_order_plant_identified_with_na_3(name, seed, amplitude):
    ident = identify(experiment(PLANTS[name], seed, amplitude=amplitude))
    m = ident.model
    s = np.log(m.poles().astype(complex)) / TE
    zeta = -s.real / np.abs(s)
    print(f'{name} seed {seed}: {m.order_str()}, fit {ident.validation["fit_pct"]:.2f} %, '
          f'min ζ {zeta.min():.3f}, {len(ident.candidates)} candidates')
    assert m.na == 3, (m.order_str(), [c for c in ident.candidates if c['chosen']])
    assert zeta.min() > 0.3                          # the true poles: ζ 0.45–1; no spurious
    chosen = [c for c in ident.candidates if c['chosen']]
    assert len(chosen) == 1 and not chosen[0]['flags']
    # the figures behind the choice: every candidate has its AIC, loss and flags
    assert all({'aic', 'ssr', 'fit_pct', 'flags', 'parameters'} <= set(c)
               for c in ident.candidates)
    # the frequency response within 5 % of the true plant up to 30 rad/s
    w = np.logspace(-1, np.log10(30.0), 50)
    z = np.exp(1j * w * TE)
    g0 = control.c2d(PLANTS[name], TE, 'zoh')(z)
    assert np.max(np.abs(m.freqresp(w) - g0) / np.abs(g0)) < 0.05


def test_spurious_dynamics_are_named():
    """Issue 21's example: the pole pair −0.96 ± 266j (ζ 0.004) added to the paper's plant is
    named (beyond the excited band of the PRBS), and so is a pole that cancels a zero."""
    from rgpc_ros.core.identify import PemModel, excited_band, spurious_dynamics
    data = experiment(PLANTS['paper'], 0)
    edge = excited_band(data)
    gd = control.c2d(PLANTS['paper'], TE, 'zoh')
    a3 = np.ravel(gd.den[0][0])
    b3 = np.ravel(gd.num[0][0])
    p = np.exp((-0.96 + 266j) * TE)
    pair = np.real(np.poly([p, np.conj(p)]))
    light = PemModel(A=np.polymul(a3, pair), Bq=np.polymul(b3, [1.0]), nk=1, te=TE,
                     cov=np.eye(1), sigma2=1.0)
    flags = spurious_dynamics(light, edge)
    assert len(flags) == 1 and 'ζ = 0.0036' in flags[0] and '266 rad/s' in flags[0], flags
    cancel = PemModel(A=np.polymul(a3, [1.0, -0.5]), Bq=np.polymul(b3, [1.0, -0.51]), nk=1,
                      te=TE, cov=np.eye(1), sigma2=1.0)
    assert any('cancels a zero' in f for f in spurious_dynamics(cancel, edge))
    truth = PemModel(A=a3, Bq=b3, nk=1, te=TE, cov=np.eye(1), sigma2=1.0)
    assert spurious_dynamics(truth, edge) == []
    assert 150 < edge < 266, edge            # the PRBS (4-sample bits): 95 % of its power
