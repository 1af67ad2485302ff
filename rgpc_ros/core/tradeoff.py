"""What a faster integral action costs: robustified_integral against ``youla.integral_time``.

For each integral time constant τ (s) the stable-Q law (Eq. 22) is designed with
ρ = exp(−Te/τ) on the primary law of a finished design, then measured on the analysis plant:
mixed-sensitivity peak, max |W1·Sd|, max |W3·Sc| (every grid frequency), the load error
1 s after the load step (noise-free copy of the scenario, % of the reference step) and
max u² over the scenario as configured (seeded noise).
"""

import math
import os
from dataclasses import replace

import numpy as np

from .analysis import analyze_law, frequency_grid
from .design import _youla_law, scenario_from
from .errors import DesignError
from .simulate import simulate, table1_metrics
from .youla import q_mixed_sensitivity

__all__ = ['integral_times', 'load_error_pct', 'integral_time_tradeoff', 'tradeoff_markdown',
           'tradeoff_figure']

#: Columns of the table: key, header, format.
COLUMNS = (('integral_time', 'τ [s]', '{:.3g}'), ('rho', 'ρ', '{:.5f}'),
           ('mixed_peak', 'mixed peak', '{:.4f}'), ('w1sd_peak', 'max abs(W1·Sd)', '{:.4f}'),
           ('w3sc_peak', 'max abs(W3·Sc)', '{:.4f}'),
           ('load_error_pct', 'error 1 s after load [%]', '{:.4f}'),
           ('max_u2', 'max u²', '{:.4g}'))


def integral_times(te, default, n=9):
    """τ from 20·Te to 1000·Te (log-spaced, 3 significant digits) plus the default."""
    grid = [float(f'{v:.3g}') for v in np.geomspace(20 * te, 1000 * te, n)]
    return sorted(set(grid) | {float(default)})


def load_error_pct(law, plant, te, scenario, after=1.0):
    """|w − y| in % of the reference step, ``after`` s after the load step, without noise."""
    sc = replace(scenario, noise_variance=0.0,
                 duration=max(scenario.duration, scenario.disturbance_time + after + te))
    sig = simulate(law, plant, te, sc)
    k = int(round((scenario.disturbance_time + after) / te))
    return float(abs(sig.w[k] - sig.y[k]) / abs(scenario.reference_amplitude or 1.0) * 100)


def integral_time_tradeoff(design, times=None):
    """Rows (dicts, keys of :data:`COLUMNS` plus ``bounds_met``, ``default``, ``error``) for
    each τ in ``times`` (default :func:`integral_times`), on ``design``'s primary law."""
    p = design.params
    te = design.te
    default = p['youla.integral_time']
    times = integral_times(te, default) if times is None else times
    prim = design.laws['primary']
    base = (prim.R, prim.S, prim.T)
    m = design.sampled_plant
    sc = scenario_from(p)
    w = frequency_grid(te, 800)
    rows = []
    for tau in times:
        rho = math.exp(-te / tau)
        row = {'integral_time': float(tau), 'rho': rho,
               'default': bool(abs(tau - default) <= 1e-12 * default)}
        try:
            q, rep = q_mixed_sensitivity(prim.R, prim.S, m.A, m.B, design.weights, te, rho=rho,
                                         order=p['youla.q_order'],
                                         time_budget=p['hinf.time_budget'],
                                         margin=p['youla.gamma_margin'],
                                         axis_shift=p['hinf.axis_pole_shift'])
            law = _youla_law('robustified_integral', te, base, prim.lead, m, q, {})
        except DesignError as exc:
            row['error'] = str(exc)
            rows.append(row)
            continue
        a = analyze_law(law, m, design.weights, w)
        row.update(mixed_peak=a['mixed_peak'], w1sd_peak=a['w1sd_peak'],
                   w3sc_peak=a['w3sc_peak'], stable=a['stable'],
                   bounds_met=a['w1sd_below_1_everywhere'] and a['w3sc_below_1_everywhere'],
                   load_error_pct=load_error_pct(law, design.plant, te, sc),
                   max_u2=table1_metrics(simulate(law, design.plant, te, sc), sc)['max_u2'])
        rows.append(row)
    return rows


def tradeoff_markdown(rows):
    """Markdown table; the default row is marked, a row that could not be designed says why."""
    head = '| ' + ' | '.join(h for _, h, _ in COLUMNS) + ' | both bounds < 1 |'
    lines = [head, '|' + '---|' * (len(COLUMNS) + 1)]
    for r in rows:
        if 'error' in r:
            lines.append(f'| {r["integral_time"]:.3g} | {r["rho"]:.5f} | not designed: '
                         f'{r["error"]} |' + ' |' * (len(COLUMNS) - 2))
            continue
        cells = [fmt.format(r[k]) for k, _, fmt in COLUMNS]
        if r['default']:
            cells[0] = f'**{cells[0]} (default)**'
        lines.append('| ' + ' | '.join(cells) + f' | {"yes" if r["bounds_met"] else "NO"} |')
    return '\n'.join(lines)


def tradeoff_figure(rows, out_dir, fname='fig7_integral_time_tradeoff.png'):
    """Robustness peaks (left) and load error, max u² (right) against τ; default marked."""
    from .report import _plt
    plt = _plt()
    ok = [r for r in rows if 'error' not in r]
    tau = np.array([r['integral_time'] for r in ok])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for key, label, style in (('mixed_peak', 'mixed peak', 'k-o'),
                              ('w1sd_peak', 'max |W1·Sd|', 'b-s'),
                              ('w3sc_peak', 'max |W3·Sc|', 'r-^')):
        ax1.semilogx(tau, [r[key] for r in ok], style, ms=4, label=label)
    ax1.axhline(1.0, color='gray', ls='--', lw=1, label='bound 1')
    ax2.loglog(tau, [max(r['load_error_pct'], 1e-12) for r in ok], 'g-o', ms=4,
               label='error 1 s after the load step [%]')
    ax2.axhline(0.01, color='g', ls=':', lw=1, label='0.01 %')
    ax3 = ax2.twinx()
    ax3.semilogx(tau, [r['max_u2'] for r in ok], 'm--', lw=1, label='max u² (right axis)')
    ax3.set_ylabel('max u²')
    ax3.set_ylim(0, 1.2 * max(r['max_u2'] for r in ok))   # from 0: a flat column looks flat
    for r in ok:
        if r['default']:
            for ax in (ax1, ax2):
                ax.axvline(r['integral_time'], color='orange', lw=2, alpha=0.6,
                           label=f'default τ = {r["integral_time"]:g} s')
    ax1.set_xlabel('integral time constant τ [s]  (ρ = exp(−Te/τ))')
    ax2.set_xlabel('integral time constant τ [s]')
    ax1.set_title('robustness: faster integral action costs peak')
    ax2.set_title('load rejection and control effort')
    for ax in (ax1, ax2):
        ax.grid(True, which='both', alpha=0.3)
    ax1.legend(fontsize=8)
    h2, l2 = ax2.get_legend_handles_labels()
    h3, l3 = ax3.get_legend_handles_labels()
    ax2.legend(h2 + h3, l2 + l3, fontsize=8)
    fig.tight_layout()
    path = os.path.join(out_dir, fname)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
