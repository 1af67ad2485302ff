"""The identification report (``rgpc identify --report DIR``): measured vs identified frequency
response with the 99 % band, the proposed 1/|W3| against the estimated relative error,
validation plots, and the design from the identified model closed around it (and around the
recording's own plant, which is the simulated rig when the experiment ran on plant_node; none
when the recording does not carry one: ``recorded`` None)."""

import os

import numpy as np

from .config import validate
from .design import design_all
from .errors import RgpcError
from .identify import etfe, w3_magnitude
from .plant import ContinuousPlant, discretize
from .polynomials import evaluate
from .report import _db, _plt, frequency_figures, report_directory, write_page

__all__ = ['write_report', 'closed_around']


def closed_around(design, plant):
    """Analysis of every served law of ``design`` closed around ``plant``
    (:class:`ContinuousPlant`)."""
    from .analysis import analyze_law
    model = discretize(plant, design.te)
    return {n: analyze_law(law, model, design.weights) for n, law in design.laws.items()}


def _save(fig, out_dir, name):
    path = os.path.join(out_dir, name)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def write_report(ident, base, recorded, out_dir, source=''):
    """Write figures and report.md into ``out_dir``; return the report's path.  ``base``: the
    flat parameters the identified plant replaces the plant of; ``recorded``: the
    recording's own parameters (its plant), or None."""
    report_directory(out_dir, '--report')
    m, te, w = ident.model, ident.model.te, ident.w
    g = m.freqresp(w)
    g_rig = None
    if recorded is not None:           # the recording says what the rig was
        rig = discretize(ContinuousPlant.from_params(recorded), te)
        z = np.exp(1j * w * te)
        g_rig = evaluate(rig.qB, z) / evaluate(rig.A, z)
    figs = [_frequency_response_figure(ident, g, g_rig, out_dir),
            _uncertainty_figure(ident, g, g_rig, out_dir),
            _validation_figure(ident, out_dir)]
    md = _summary(ident, source)
    design_md, design_figs = _design_section(ident, base, recorded, out_dir)
    return write_page(out_dir, md + design_md, figs + design_figs, heading=None)


def _frequency_response_figure(ident, g, g_rig, out_dir):
    """id_frequency_response.png: the measured response (Welch), the identified one with its
    99 % band, the recording's plant (``g_rig``, when known)."""
    plt = _plt()
    m, te, w = ident.model, ident.model.te, ident.w
    wm, gm, coh = etfe(ident.data)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    a1.semilogx(wm, _db(gm), '.', ms=3, color='gray', label='measured (Welch estimate)')
    a1.semilogx(w, _db(g), 'b', label=f'identified ({m.order_str()})')
    a1.fill_between(w, _db(np.abs(g) * np.maximum(1 - ident.band, 1e-6)),
                    _db(np.abs(g) * (1 + ident.band)), color='b', alpha=0.2, label='99 % band')
    if g_rig is not None:
        a1.semilogx(w, _db(g_rig), 'k--', lw=1, label="recording's plant.num/den")
    a1.set_ylabel('|G| [dB]')
    a1.legend(fontsize=8)
    a1.grid(True, which='both', alpha=0.3)
    a2.semilogx(wm, np.degrees(np.unwrap(np.angle(gm))), '.', ms=3, color='gray')
    a2.semilogx(w, np.degrees(np.unwrap(np.angle(g))), 'b')
    if g_rig is not None:
        a2.semilogx(w, np.degrees(np.unwrap(np.angle(g_rig))), 'k--', lw=1)
    a2.set_ylabel('phase [deg]')
    a2.set_xlabel(f'ω [rad/s] (Nyquist {np.pi / te:.0f})')
    a2.grid(True, which='both', alpha=0.3)
    return _save(fig, out_dir, 'id_frequency_response.png')


def _uncertainty_figure(ident, g, g_rig, out_dir):
    """id_uncertainty_w3.png: the relative band and error against the proposed |W3|."""
    plt = _plt()
    te, w = ident.model.te, ident.w
    w3 = w3_magnitude(ident.w3_num, ident.w3_den, w, te)
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.loglog(w, ident.band, 'b', label='99 % relative band r(ω)')
    ax.loglog(w, np.maximum(ident.cont_error, 1e-12), 'c', label='continuous-equivalent error')
    ax.loglog(w, ident.target, 'm', label=f'{ident.margin} × (e_c + r(1 + e_c))')
    if g_rig is not None:
        ax.loglog(w, np.abs(g - g_rig) / np.abs(g_rig), 'k--', lw=1,
                  label="|Ĝ − G_rec|/|G_rec| (recording's plant)")
    ax.loglog(w, w3, 'r', lw=2, label='proposed |W3|')
    ax.set_xlabel('ω [rad/s]')
    ax.set_title('relative model error and the proposed W3')
    ax.legend(fontsize=8)
    ax.grid(True, which='both', alpha=0.3)
    return _save(fig, out_dir, 'id_uncertainty_w3.png')


def _validation_figure(ident, out_dir):
    """id_validation.png: the model against the held-out data, the residual tests."""
    plt = _plt()
    m, te = ident.model, ident.model.te
    d = ident.data
    yhat = m.simulate(d.u)
    t = np.arange(len(d.y)) * te
    v = ident.validation
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 9))
    sl = slice(ident.n_est, None)
    a1.plot(t[sl], d.y[sl], color='gray', lw=0.7, label='measured y')
    a1.plot(t[sl], yhat[sl], 'b', lw=0.9, label=f'model (fit {v["fit_pct"]:.1f} %)')
    a1.set_xlabel('t [s] (held-out part)')
    a1.legend(fontsize=8)
    for ax, key, title in ((a2, 'whiteness', 'residual autocorrelation'),
                           (a3, 'input_residual', 'input–residual cross-correlation')):
        tv = v[key]
        ax.stem(tv['lags'], tv['r'], basefmt=' ')
        ax.axhline(tv['bound_99'], color='r', ls='--')
        ax.axhline(-tv['bound_99'], color='r', ls='--')
        ax.set_title(f'{title}: {"passed" if tv["passed"] else "FAILED"} (99 %)')
        ax.set_xlabel('lag [samples]')
    return _save(fig, out_dir, 'id_validation.png')


def _summary(ident, source):
    """The page's opening: method, order, validation, the identified plant and W3."""
    m, d, v = ident.model, ident.data, ident.validation
    return [f'# rgpc identify — {source}', '', f'Method: {ident.method}; order {m.order_str()};'
            f' {len(d.y)} samples, {ident.n_est} for estimation, the rest held out.', '',
            f'- validation fit: {v["fit_pct"]:.2f} %',
            f'- residual whiteness (Ljung–Box, 25 lags): {v["whiteness"]["ljung_box"]:.1f} vs '
            f'{v["whiteness"]["limit_99"]:.1f} at 99 % → '
            f'{"passed" if v["whiteness"]["passed"] else "FAILED"}',
            f'- input–residual (χ², lags 0–24): {v["input_residual"]["chi2"]:.1f} vs '
            f'{v["input_residual"]["limit_99"]:.1f} → '
            f'{"passed" if v["input_residual"]["passed"] else "FAILED"}',
            f'- plant.num = {[float(f"{c:.6g}") for c in ident.num]}',
            f'- plant.den = {[float(f"{c:.6g}") for c in ident.den]}',
            f'- plant.delay = {ident.delay} samples',
            f'- largest 99 % relative band: {100 * np.max(ident.band):.3g} % (at Nyquist side)',
            f'- proposed W3: num {[float(f"{c:.6g}") for c in ident.w3_num]}, den '
            f'{[float(f"{c:.6g}") for c in ident.w3_den]} (covers {ident.margin} × the '
            'estimated relative error up to π/Te)', '']


def _design_section(ident, base, recorded, out_dir):
    """The design from the identified model (``base`` with the identified plant and W3), its
    laws closed around that model and around the recording's plant: (markdown lines,
    figures)."""
    flat = dict(base)
    flat.update(ident.plant_params())
    flat.update({'model.num': [], 'model.den': [], 'hinf.w3.num': list(ident.w3_num),
                 'hinf.w3.den': list(ident.w3_den), 'scenario.excitation.shape': 'none'})
    try:
        des = design_all(validate(flat))
    except RgpcError as exc:
        return [f'Design from the identified model failed: {exc}', ''], []
    figs = frequency_figures(des, out_dir, prefix='id_')
    an_id = des.analysis()
    an_rec = closed_around(des, ContinuousPlant.from_params(recorded)) \
        if recorded is not None else None
    md = ['## Design from the identified model', '']
    if an_rec is None:
        md += ['The recording does not say what the rig was: the laws are closed around '
               'the identified model only.', '',
               '| law | max abs(W1·Sd) / abs(W3·Sc), identified model |', '|---|---|']
    else:
        md += ['| law | max abs(W1·Sd) / abs(W3·Sc), identified model | same, '
               "recording's plant | stable on the recording's plant |", '|---|---|---|---|']
    for n in des.laws:
        a = an_id[n]
        row = f'| {n} | {a["w1sd_peak"]:.4g} / {a["w3sc_peak"]:.4g} |'
        if an_rec is not None:
            b = an_rec[n]
            row += f' {b["w1sd_peak"]:.4g} / {b["w3sc_peak"]:.4g} | {b["stable"]} |'
        md.append(row)
    md.append('')
    return md, figs
