"""Figures and tables equivalent to the paper's Figs 3–6 and Table 1 (matplotlib, Agg).

Frequency axes are rad/s up to the Nyquist frequency π/Te; magnitudes in dB.
"""

import os

import numpy as np

from .analysis import frequency_grid, loop_responses

__all__ = ['PAPER_TABLE1', 'frequency_figures', 'time_figures', 'table1_markdown',
           'LAW_LABELS']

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


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _db(x):
    return 20 * np.log10(np.maximum(np.abs(x), 1e-300))


def frequency_figures(design, out_dir):
    """Write fig3_stability_robustness.png (Sc, 1/|W3|) and fig4_nominal_performance.png
    (Sd, 1/|W1|); return their paths."""
    plt = _plt()
    w = frequency_grid(design.te, 1500)
    paths = []
    for key, wkey, fname, title in (
            ('Sc', 'W3', 'fig3_stability_robustness.png', 'Fig. 3 — complementary sensitivity Sc'),
            ('Sd', 'W1', 'fig4_nominal_performance.png', 'Fig. 4 — sensitivity Sd')):
        fig, ax = plt.subplots(figsize=(8, 5))
        for name, law in design.laws.items():
            r = loop_responses(law, design.model, w, design.weights)
            color, ls = _STYLE.get(name, (None, '-'))
            ax.semilogx(w, _db(r[key]), color=color, ls=ls, label=LAW_LABELS.get(name, name))
        r = loop_responses(design.laws['primary'], design.model, w, design.weights)
        ax.semilogx(w, -_db(r[wkey]), color='gray', lw=2, alpha=0.6, label=f'1/|{wkey}|')
        ax.set_xlabel('ω [rad/s]  (Nyquist π/Te = %.0f rad/s)' % (np.pi / design.te))
        ax.set_ylabel('magnitude [dB]')
        ax.set_title(title)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
        lo = min(-60, np.min(_db(r[key])) - 5)
        ax.set_ylim(max(lo, -120), 30)
        path = os.path.join(out_dir, fname)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def time_figures(runs, out_dir, prefix=''):
    """Write fig5_outputs.png (y, w) and fig6_control.png (u) from {law: Signals}."""
    plt = _plt()
    paths = []
    for attr, fname, title, ylabel in (
            ('y', 'fig5_outputs.png', 'Fig. 5 — process outputs', 'y (actuator position)'),
            ('u', 'fig6_control.png', 'Fig. 6 — control signals', 'u')):
        fig, ax = plt.subplots(figsize=(8, 5))
        first = None
        for name, sig in runs.items():
            color, ls = _STYLE.get(name, (None, '-'))
            ax.plot(sig.t, getattr(sig, attr), color=color, ls=ls, lw=1,
                    label=LAW_LABELS.get(name, name))
            first = first or sig
        if attr == 'y' and first is not None:
            ax.plot(first.t, first.w, color='gray', lw=1.5, alpha=0.6, label='reference w')
            ax.set_ylim(-0.1, 1.6)
        if attr == 'u':
            ax.set_ylim(-80, 80)
        ax.set_xlabel('t [s]')
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        path = os.path.join(out_dir, prefix + fname)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


_ROWS = (('max_u2', 'max u²(t)', '{:.4g}'), ('band_min', 'y min under noise', '{:.4f}'),
         ('band_max', 'y max under noise', '{:.4f}'),
         ('error_before_load_pct', 'error before load step [%]', '{:.3f}'),
         ('error_after_load_pct', 'error after load step [%]', '{:.3f}'),
         ('overshoot_pct', 'overshoot [%]', '{:.2f}'))


def table1_markdown(metrics):
    """Markdown table of Table 1 metrics per law, with the paper's legible values beside."""
    names = list(metrics)
    head = '| metric | ' + ' | '.join(LAW_LABELS.get(n, n) for n in names) + ' |'
    lines = [head, '|' + '---|' * (len(names) + 1)]
    for key, label, fmt in _ROWS:
        cells = []
        for n in names:
            v = metrics[n].get(key)
            cell = fmt.format(v) if v is not None else '—'
            paper = PAPER_TABLE1.get(key, {}).get(n)
            if paper is not None:
                cell += f' (paper {paper:g})'
            cells.append(cell)
        lines.append(f'| {label} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)
