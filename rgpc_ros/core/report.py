"""Figures and tables equivalent to the paper's Figs 3–6 and Table 1 (matplotlib, Agg), and
the loop's Bode and Nyquist plots with its margins.

Frequency axes are rad/s up to the Nyquist frequency π/Te; magnitudes in dB.  Axis limits come
from the data shown (any plant, any scale); the paper's Table 1 values are printed beside ours
only when the configuration is the paper's (:func:`is_paper_configuration`).
"""

import os

import numpy as np

from .analysis import frequency_grid, loop_responses
from .errors import RgpcError

__all__ = ['PAPER_TABLE1', 'frequency_figures', 'time_figures', 'loop_figures',
           'table1_markdown', 'frequency_markdown', 'margins_markdown', 'parameters_markdown',
           'is_paper_configuration', 'LAW_LABELS', 'REPORT_PAGE', 'report_directory',
           'write_page']

#: the page every report writes beside its figures
REPORT_PAGE = 'report.md'

#: Legible values of the paper's Table 1 (primary GPC, robustified GPC, H∞).
PAPER_TABLE1 = {
    'max_u2': {'primary': 6335.0, 'robustified': 29.53, 'hinf': 12.74},
    'band_min': {'primary': 0.8437, 'robustified': 0.9698, 'hinf': 0.9802},
    'band_max': {'primary': 1.141, 'robustified': 1.013, 'hinf': 1.024},
    'error_after_load_pct': {'primary': 0.0, 'robustified': 1.04, 'hinf': 1.04},
}

LAW_LABELS = {'primary': 'primary GPC', 'robustified': 'robustified GPC (paper, Q from K∞)',
              'robustified_integral': 'robustified GPC (stable Q, integral)', 'hinf': 'H∞'}
_STYLE = {'primary': ('tab:red', '-'), 'robustified': ('tab:blue', '-'),
          'robustified_integral': ('tab:green', '--'), 'hinf': ('black', ':')}
#: Figs 3, 4: (loop response, the weight whose inverse bounds it, file, title)
_SENSITIVITY_FIGURES = (
    ('Sc', 'W3', 'fig3_stability_robustness.png', 'Fig. 3 — complementary sensitivity Sc'),
    ('Sd', 'W1', 'fig4_nominal_performance.png', 'Fig. 4 — sensitivity Sd'))
#: Figs 5, 6: (signal of Signals, file, title, y label)
_SIGNAL_FIGURES = (
    ('y', 'fig5_outputs.png', 'Fig. 5 — process outputs', 'y (actuator position)'),
    ('u', 'fig6_control.png', 'Fig. 6 — control signals', 'u'))


def report_directory(path, option):
    """``path``, created if need be; ``option`` names it in the error (e.g. '--out')."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise RgpcError(f'{option} {path}: cannot create ({exc.strerror})') from exc
    return path


def write_page(out_dir, lines, figures=(), heading='Figures'):
    """Write REPORT_PAGE into ``out_dir``: the markdown ``lines``, then a link to each figure
    (its file beside the page), under ``## heading`` (no heading: None).  Returns its path."""
    md = list(lines)
    if figures:
        md += ['', f'## {heading}', ''] if heading else ['']
        md += [f'![{os.path.basename(f)}]({os.path.basename(f)})' for f in figures]
    path = os.path.join(out_dir, REPORT_PAGE)
    try:
        with open(path, 'w', encoding='utf-8') as fh:
            fh.write('\n'.join(md) + '\n')
    except OSError as exc:
        raise RgpcError(f'{path}: cannot write ({exc.strerror})') from exc
    return path


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _db(x):
    return 20 * np.log10(np.maximum(np.abs(x), 1e-300))


def _save(plt, fig, ax, out_dir, fname, title, xlabel, ylabel):
    """Title, labels, grid and legend of one figure; write it as PNG, return the path."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    path = os.path.join(out_dir, fname)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_laws(plot, curves, **line):
    """``plot(x, y, …)`` of each law's curve, ``curves`` = {law: (x, y)}, in the law's colour,
    line style and label; return the y arrays shown."""
    for name, (x, y) in curves.items():
        color, ls = _STYLE.get(name, (None, '-'))
        plot(x, y, color=color, ls=ls, label=LAW_LABELS.get(name, name), **line)
    return [y for _x, y in curves.values()]


def _limits(values, pad=0.05):
    """(lo, hi) around the finite values shown, padded by ``pad`` of their span."""
    v = np.concatenate([np.ravel(x) for x in values])
    v = v[np.isfinite(v)]
    if not v.size:
        return -1.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo or max(abs(hi), 1.0)
    return lo - pad * span, hi + pad * span


def is_paper_configuration(params):
    """Whether ``params`` describe the paper's experiment (plant, design model, GPC tuning,
    weights and scenario as config/paper.yaml has them): only then are the paper's printed
    values comparable."""
    from .config import shipped_params
    paper = shipped_params('paper.yaml')
    keys = [k for k in paper if k.split('.')[0] in ('plant', 'model', 'gpc', 'hinf')
            or k.startswith('scenario.') and k != 'scenario.duration']
    return all(params.get(k) == paper[k] for k in keys)


def frequency_figures(design, out_dir, prefix=''):
    """Write fig3_stability_robustness.png (Sc, 1/|W3|) and fig4_nominal_performance.png
    (Sd, 1/|W1|), their names after ``prefix``; return their paths."""
    plt = _plt()
    w = frequency_grid(design.te, 1500)
    responses = {name: loop_responses(law, design.sampled_plant, w, design.weights)
                 for name, law in design.laws.items()}
    weight_responses = next(iter(responses.values()))     # W1, W3: the same for every law
    paths = []
    for key, wkey, fname, title in _SENSITIVITY_FIGURES:
        fig, ax = plt.subplots(figsize=(8, 5))
        shown = _plot_laws(ax.semilogx, {name: (w, _db(resp[key]))
                                         for name, resp in responses.items()})
        bound = -_db(weight_responses[wkey])
        ax.semilogx(w, bound, color='gray', lw=2, alpha=0.6, label=f'1/|{wkey}|')
        lo, hi = _limits(shown + [bound])
        ax.set_ylim(max(lo, -120), hi + 5)          # below −120 dB nothing is legible
        paths.append(_save(plt, fig, ax, out_dir, prefix + fname, title,
                           'ω [rad/s]  (Nyquist π/Te = %.0f rad/s)' % (np.pi / design.te),
                           'magnitude [dB]'))
    return paths


def time_figures(runs, out_dir):
    """Write fig5_outputs.png (y, w) and fig6_control.png (u) from {law: Signals}; the axes
    fit the signals shown."""
    plt = _plt()
    paths = []
    for attr, fname, title, ylabel in _SIGNAL_FIGURES:
        fig, ax = plt.subplots(figsize=(8, 5))
        shown = _plot_laws(ax.plot, {name: (sig.t, getattr(sig, attr))
                                     for name, sig in runs.items()}, lw=1)
        first = next(iter(runs.values()), None)
        if attr == 'y' and first is not None:
            ax.plot(first.t, first.w, color='gray', lw=1.5, alpha=0.6, label='reference w')
            shown.append(first.w)
        if shown:
            ax.set_ylim(*_limits(shown))
        paths.append(_save(plt, fig, ax, out_dir, fname, title, 't [s]', ylabel))
    return paths


def loop_figures(design, out_dir):
    """Write fig8_loop_bode.png (|L|, ∠L and |K| of every law) and fig9_nyquist.png (L around
    −1, with the unit circle); return their paths.  L = G·K on the analysis plant."""
    plt = _plt()
    w = frequency_grid(design.te, 1500)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    fig_n, ax_n = plt.subplots(figsize=(6, 6))
    for name, law in design.laws.items():
        r = loop_responses(law, design.sampled_plant, w)
        color, ls = _STYLE.get(name, (None, '-'))
        L = r['G'] * r['K']
        label = LAW_LABELS.get(name, name)
        ax_m.semilogx(w, _db(L), color=color, ls=ls, label=f'|L| {label}')
        ax_m.semilogx(w, _db(r['K']), color=color, ls=ls, lw=0.8, alpha=0.5,
                      label=f'|K| {label}')
        ax_p.semilogx(w, np.degrees(np.unwrap(np.angle(L))), color=color, ls=ls, label=label)
        ax_n.plot(L.real, L.imag, color=color, ls=ls, label=label)
        ax_n.plot(L.real, -L.imag, color=color, ls=ls, lw=0.6, alpha=0.5)
    ax_m.axhline(0, color='gray', lw=0.8)
    ax_p.axhline(-180, color='gray', lw=0.8)
    ax_m.set_ylabel('magnitude [dB]')
    ax_m.grid(True, which='both', alpha=0.3)
    ax_m.legend(fontsize=6, ncol=2)
    ax_m.set_title('Loop L = G·K and controller K (Bode)')
    paths = [_save(plt, fig, ax_p, out_dir, 'fig8_loop_bode.png', '',
                   'ω [rad/s]  (Nyquist π/Te = %.0f rad/s)' % (np.pi / design.te),
                   'phase of L [deg]')]
    t = np.linspace(0, 2 * np.pi, 400)
    ax_n.plot(np.cos(t) - 1, np.sin(t), color='gray', lw=0.8, ls=':', label='|1 + L| = 1')
    ax_n.plot([-1], [0], 'k+', ms=12)
    ax_n.set_xlim(-4, 2)
    ax_n.set_ylim(-3, 3)
    ax_n.set_aspect('equal')
    paths.append(_save(plt, fig_n, ax_n, out_dir, 'fig9_nyquist.png',
                       'Nyquist plot of L (around −1)', 'Re L', 'Im L'))
    return paths


def frequency_markdown(analysis):
    """Markdown table of the peaks of every law (‖Sd‖∞, ‖Sc‖∞ with their frequencies, the
    weighted peaks, the closed-loop pole radius)."""
    lines = ['| law | ‖Sd‖∞ | ‖Sc‖∞ | max abs(W1·Sd) | max abs(W3·Sc) | closed-loop pole radius |',
             '|---|---|---|---|---|---|']
    for n, a in analysis.items():
        lines.append(f'| {n} | {a["sd_peak"]:.4g} at {a["sd_peak_w"]:.4g} rad/s | '
                     f'{a["sc_peak"]:.4g} at {a["sc_peak_w"]:.4g} rad/s | {a["w1sd_peak"]:.4g} | '
                     f'{a["w3sc_peak"]:.4g} | {a["closed_loop_pole_radius"]:.5f} |')
    return '\n'.join(lines)


def parameters_markdown(params):
    """The effective parameters of a run (defaults included) as a YAML block."""
    import yaml
    return '```yaml\n' + yaml.safe_dump(dict(sorted(params.items())), sort_keys=False,
                                         width=100) + '```'


def _disk_cells(a):
    if a.get('disk_margin') is None:
        return '— | — | —'
    return (f'{a["disk_margin"]:.3f} ({a["disk_margin_w"]:.4g} rad/s) | '
            f'{a["disk_gain_margin_db"]:.2f} | {a["disk_phase_margin_deg"]:.1f}')


def margins_markdown(analysis):
    """Markdown table of the margins of every law (python-control's conventions; the disk
    margin is the balanced one, skew 0: the gain may change by ±GM dB and the phase by ±PM
    degrees at the same time)."""
    def db(v):
        return '∞' if v is None else f'{v:.2f}'
    lines = ['| law | gain margin [dB] (at ω) | lower GM [dB] | upper GM [dB] | phase margin '
             '[deg] (at ω) | modulus margin min abs(1 + L) | disk margin α (at ω) | '
             'disk GM [±dB] | disk PM [±deg] |', '|---|---|---|---|---|---|---|---|---|']
    for n, a in analysis.items():
        gw, pw = a.get('gain_margin_w'), a.get('phase_margin_w')
        pm = a.get('phase_margin_deg')
        lines.append(
            f'| {n} | {db(a.get("gain_margin_db"))}' + (f' ({gw:.4g} rad/s)' if gw else '')
            + f' | {db(a.get("gain_margin_lower_db"))} | {db(a.get("gain_margin_upper_db"))} | '
            + ('—' if pm is None else f'{pm:.1f}') + (f' ({pw:.4g} rad/s)' if pw else '')
            + f' | {a.get("modulus_margin", float("nan")):.3f} | '
            + _disk_cells(a) + ' |')
    return '\n'.join(lines)


_ROWS = (('max_u2', 'max u²(t)', '{:.4g}'), ('band_min', 'y min under noise', '{:.4f}'),
         ('band_max', 'y max under noise', '{:.4f}'),
         ('error_before_load_pct', 'error before load step [%]', '{:.3f}'),
         ('error_after_load_pct', 'error after load step [%]', '{:.3f}'),
         ('overshoot_pct', 'overshoot [%]', '{:.2f}'))


def table1_markdown(metrics, params=None):
    """Markdown table of Table 1 metrics per law; the paper's legible values beside them when
    ``params`` is the paper's configuration (:func:`is_paper_configuration`)."""
    paper_values = params is not None and is_paper_configuration(params)
    names = list(metrics)
    head = '| metric | ' + ' | '.join(LAW_LABELS.get(n, n) for n in names) + ' |'
    lines = [head, '|' + '---|' * (len(names) + 1)]
    for key, label, fmt in _ROWS:
        cells = []
        for n in names:
            v = metrics[n].get(key)
            cell = fmt.format(v) if v is not None else '—'
            paper = PAPER_TABLE1.get(key, {}).get(n) if paper_values else None
            if paper is not None:
                cell += f' (paper {paper:g})'
            cells.append(cell)
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)
