"""Stability margins equal python-control's ``stability_margins`` (issue 16, item 3).

Reference: ``control.stability_margins(..., returnall=True)`` on the same discrete loop.  Its
polynomial method finds z = ±1 only by numerical accident (they are always roots of its
crossing polynomial); here z = 1 and z = −1 count whenever L is real and negative there, so the
comparison uses the crossings strictly inside (0, π/Te) on both sides, then python-control's
own selection rule (|log GM| least, |PM| least, min |1 + L|).
"""

import warnings

import numpy as np
import pytest

import control as ct

from rgpc_ros.core.analysis import frequency_grid, margins

TE = 0.01


def _random_loop(rng):
    poles = []
    for _ in range(int(rng.integers(1, 4))):
        if rng.random() < 0.4:
            r, th = rng.uniform(0.3, 0.99), rng.uniform(0.05, 3.0)
            poles += [r * np.exp(1j * th), r * np.exp(-1j * th)]
        else:
            poles.append(rng.uniform(-0.9, 0.99))
    if rng.random() < 0.3:
        poles.append(1.0)                              # integrator
    zeros = [rng.uniform(-0.9, 1.5) for _ in range(int(rng.integers(0, len(poles))))]
    k = rng.uniform(0.05, 20) * rng.choice([1, -1])
    return ct.tf(k * np.real(np.poly(zeros)), np.polymul(np.real(np.poly(poles)), [1, 0]), TE)


def _close(a, b, rtol=1e-5):
    a = np.inf if a is None else a
    return (np.isinf(a) and np.isinf(b)) or abs(a - b) <= rtol * max(1.0, abs(b))


@pytest.mark.timeout(120)
@pytest.mark.parametrize('seed', range(60))
def test_margins_match_python_control(seed):
    loop = _random_loop(np.random.default_rng(seed))
    w = frequency_grid(TE, 2000)
    f = lambda ww: loop(np.exp(1j * np.asarray(ww) * TE))   # noqa: E731
    ours = margins(f(w), w, loop=f, w_nyquist=np.pi / TE)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        gm, pm, sm, w180, wc, ws = ct.stability_margins(loop, returnall=True)
    inner = (w180 > 1e-3) & (w180 < np.pi / TE * (1 - 1e-6))
    ref = sorted(zip(w180[inner], gm[inner]))
    mine = [(x, g) for x, g in ours['phase_crossings'] if 1e-3 < x < np.pi / TE * (1 - 1e-6)]
    assert len(mine) == len(ref)
    for (x, g), (xr, gr) in zip(mine, ref):
        assert _close(x, xr) and _close(g, gr)
    if len(pm):
        k = int(np.argmin(np.abs(pm)))
        assert _close(ours['phase_margin_deg'], pm[k]) and _close(ours['phase_margin_w'], wc[k])
    else:
        assert ours['phase_margin_deg'] is None
    assert _close(ours['modulus_margin'], float(np.min(sm)))
    # the selection rule on the crossings inside the band
    if mine and not any(x <= 1e-3 or x >= np.pi / TE * (1 - 1e-6)
                        for x, _ in ours['phase_crossings']):
        gref, _, _, _, _, _ = ct.stability_margins(loop)
        assert _close(ours['gain_margin'], gref)
        ups = [g for _, g in ref if g > 1]
        assert _close(ours['gain_margin_upper'], min(ups) if ups else np.inf)


@pytest.mark.timeout(60)
def test_default_plant_primary_gain_margin_is_python_controls():
    """The issue's loop: the default plant's primary GPC has three −180° crossings."""
    from rgpc_ros.core.config import load_yaml, validate
    from rgpc_ros.core.design import design_all
    from rgpc_ros.paths import config_path
    d = design_all(validate(load_yaml(config_path('default.yaml'))))
    law = d.laws['primary']
    an = d.analysis()['primary']
    s, r, _ = law.implemented
    num = np.convolve(d.sampled_plant.qB, r)   # ascending q⁻¹; equal lengths ≡ descending z
    den = np.convolve(d.sampled_plant.A, s)
    m = max(len(num), len(den))
    L = ct.tf(np.pad(num, (0, m - len(num))), np.pad(den, (0, m - len(den))), d.te)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        gm, pm, sm, wg, wp, _ = ct.stability_margins(L)
    assert len(an['phase_crossings']) >= 3
    assert an['gain_margin'] == pytest.approx(gm, rel=1e-5)
    assert an['gain_margin_w'] == pytest.approx(wg, rel=1e-5)
    assert an['gain_margin_db'] > 0                      # +5.8 dB, not the old −17 dB
    assert an['phase_margin_deg'] == pytest.approx(pm, rel=1e-5)
    assert an['modulus_margin'] == pytest.approx(sm, rel=1e-5)
