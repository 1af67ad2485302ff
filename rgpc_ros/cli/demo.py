"""The main job: the paper's experiment over ROS, recorded, replayed and reported.

For each law (primary GPC, the paper's robustified GPC, the integral-action robustified GPC,
H∞) the whole loop runs over real rclpy/Fast DDS — in lock-step by default, in real time with
``--real-time`` — recorded to ``runs/<timestamp>/<law>.mcap``.  The report is then rebuilt
from the recordings alone (``rgpc replay``'s code) plus the frequency analysis of the design:
``runs/<timestamp>/report.md`` with Table 1 beside the paper's legible values, Figs 3–6 as
PNG, and one line per claim of the paper saying whether it is reproduced.
"""

import argparse
import os
import sys
import time

import numpy as np

from ..core.config import validate
from ..core.errors import RgpcError
from ..core.laws import LAW_NAMES
from ..domains import claim_domain_id, exit_if_security_unavailable

__all__ = ['main', 'run_law', 'claims']


def run_law(flat, law, path, real_time=False, timeout=120.0, watchers=()):
    """Run one law over ROS with the recorder on; return (samples, wall seconds, the
    plant's counters).  ``watchers``: nodes the plant waits for besides the recorder (the
    live view: every run reaches it from k = 0)."""
    from ..nodes.loop import LoopRun
    mode = 'real_time' if real_time else 'lock_step'
    try:
        with LoopRun(flat, law=law, mode=mode, watchers=watchers,
                     recorder={'path': path, 'metadata': {'law': law, 'mode': mode}}) as run:
            run.run(timeout)
            return len(run.log), run.wall, run.stats
    except RgpcError as exc:
        raise RgpcError(f'{law}: {exc}') from exc


def _sample_indices(run):
    """Sample index k of every sample of a replayed run (t = k·Te, its own Te)."""
    return np.round(run.signals.t / run.params['plant.te']).astype(int)


def claims(analysis, runs):
    """(claim, reproduced?, evidence) lines from the analysis and the replayed runs."""
    out = []
    a = analysis
    m = {n: r.metrics() for n, r in runs.items()}
    if 'primary' in runs:
        p0 = runs['primary']
        for n in ('robustified', 'robustified_integral'):
            if n in runs:
                # compare sample by sample on the samples both runs have (by sample time)
                r = runs[n]
                _, i, j = np.intersect1d(_sample_indices(r), _sample_indices(p0),
                                         return_indices=True)
                pre = r.signals.t[i] < r.scenario.disturbance_time
                used = int(np.count_nonzero(pre))
                dy = float(np.max(np.abs(r.signals.y[i][pre] - p0.signals.y[j][pre]))) \
                    if used else float('nan')
                ok = used > 0 and dy < 1e-6 and a[n]['max_tracking_difference'] < 1e-9
                out.append((f'{n}: tracking identical to the primary GPC', ok,
                            f'max |y − y_primary| before the load step {dy:.2e} over {used} '
                            f'common samples; max |Gc1 − Gc0| = '
                            f'{a[n]["max_tracking_difference"]:.1e}'))
    out.append(('primary GPC violates the robust-stability bound |W3·Sc| < 1',
                not a['primary']['w3sc_below_1_everywhere'],
                f'max |W3·Sc0| = {a["primary"]["w3sc_peak"]:.3g}; ‖Sc0‖∞ = '
                f'{a["primary"]["sc_peak"]:.3f} at {a["primary"]["sc_peak_w"]:.1f} rad/s '
                f'(warped {a["primary"]["sc_peak_w_warped"]:.1f}; paper 5.894 at 202.6)'))
    for n in [x for x in ('robustified', 'robustified_integral', 'hinf') if x in a]:
        out.append((f'{n}: robust stability |W3·Sc| < 1 and performance |W1·Sd| < 1 at every '
                    'frequency', a[n]['w3sc_below_1_everywhere'] and
                    a[n]['w1sd_below_1_everywhere'],
                    f'max |W3·Sc| = {a[n]["w3sc_peak"]:.3f}, max |W1·Sd| = '
                    f'{a[n]["w1sd_peak"]:.3f}'))
    if 'robustified' in a and 'hinf' in a:
        out.append(('robustified GPC has the H∞ controller\'s Sd and Sc',
                    abs(a['robustified']['sd_peak'] - a['hinf']['sd_peak']) < 1e-6 and
                    abs(a['robustified']['sc_peak'] - a['hinf']['sc_peak']) < 1e-6,
                    f'‖Sd‖∞ {a["robustified"]["sd_peak"]:.4f} vs {a["hinf"]["sd_peak"]:.4f}'))

    def used(n, mask=None):
        r = runs[n]
        k = len(r.signals.t) if mask is None else int(np.count_nonzero(mask(r)))
        return f'{k} of {r.expected} samples'

    def noisy_mask(r):
        return r.signals.t >= r.scenario.noise_start - 1e-12
    if 'primary' in m:
        noisy = m['primary']['band_max'] is not None      # the run reaches the noise
        bp = m['primary']['band_max'] - m['primary']['band_min'] if noisy else None
        for n in ('robustified', 'robustified_integral'):
            if n in m and noisy and m[n]['band_max'] is not None:
                b = m[n]['band_max'] - m[n]['band_min']
                out.append((f'{n}: narrower output band under noise than the primary GPC',
                            b < bp, f'{b:.4f} vs {bp:.4f} (under noise: '
                            f'{used(n, noisy_mask)} vs {used("primary", noisy_mask)})'))
            if n in m:
                out.append((f'{n}: lower control energy than the primary GPC',
                            m[n]['max_u2'] < m['primary']['max_u2'],
                            f'max u² {m[n]["max_u2"]:.4g} vs {m["primary"]["max_u2"]:.4g} '
                            f'({used(n)} vs {used("primary")})'))
    if 'robustified' in m:
        out.append(('robustified (paper route): a steady error remains after the load step '
                    '(Q has a pole at z = 1)', m['robustified']['error_after_load_pct'] > 0.05,
                    f'{m["robustified"]["error_after_load_pct"]:.3f} % (paper 1.04 %; '
                    f'{used("robustified")})'))
    if 'robustified_integral' in a:
        out.append(('robustified_integral keeps integral action (|Sd| → 0 at low frequency)',
                    a['robustified_integral']['sd_at_w_min'] < 1e-3,
                    f'|Sd(1e-3 rad/s)| = {a["robustified_integral"]["sd_at_w_min"]:.1e}'))
    return out


def _report(out_dir, design, runs, walls, real_time):
    from ..core.report import (frequency_figures, frequency_markdown, loop_figures,
                              margins_markdown, table1_markdown, time_figures, write_page)
    analysis = design.analysis()
    metrics = {n: r.metrics() for n, r in runs.items()}
    figs = frequency_figures(design, out_dir) + time_figures(
        {n: r.signals for n, r in runs.items()}, out_dir) + loop_figures(design, out_dir)
    cl = claims(analysis, runs)
    md = ['# rgpc_ros — the paper\'s experiment over ROS 2', '',
          f'Mode: {"real time" if real_time else "lock-step"}; Te = {design.te} s; '
          f'seed {next(iter(runs.values())).scenario.seed}. Every time-domain number below '
          'is rebuilt from the MCAP recordings alone.', '', '## Runs', '',
          '| law | recording | samples used (of the run\'s) | gaps | wall time [s] |',
          '|---|---|---|---|---|']
    for n, r in runs.items():
        md.append(f'| {n} | `{os.path.basename(r.path)}` | {r.samples} of {r.expected} | '
                  f'{r.gap_text()} | {walls[n]:.3f} |')
    if any(not r.complete for r in runs.values()):
        md += ['', 'Some runs have gaps (in real time a late or missing sample is normal): '
               'Table 1, Figs 5–6 and the claims use the samples that have both a measurement '
               'and a command, by sample time; each claim says how many.']
    md += ['', '## Table 1 (paper values in brackets where legible)', '',
           table1_markdown(metrics, design.params), '',
           'The paper\'s noise realization is unknown: compare bands and ratios, not digits. '
           'Its "1.04 %" steady error is the paper-route law\'s loss of integral action.', '',
           '## Frequency domain (Figs 3–4)', '', frequency_markdown(analysis), '',
           '## Margins (L = G·K on the analysis plant; Figs 8–9)', '',
           margins_markdown(analysis)]
    q = design.q_report
    md += ['', f'H∞ γ (sampled problem) = {design.laws["hinf"].info["gamma"]:.4f}' + (
        f'; robustified_integral γ = {q["gamma"]:.4f} (Q order {q["order"]} of '
        f'{q["order_full"]}).' if q else '.')]
    md += [f'- {n} not served: {why}' for n, why in design.failures.items()]
    if 'robustified_integral' in design.laws:       # what a faster integral action costs
        from ..core.tradeoff import integral_time_tradeoff, tradeoff_figure, tradeoff_markdown
        rows = integral_time_tradeoff(design)
        figs.append(tradeoff_figure(rows, out_dir))
        md += ['', '## Integral time constant of robustified_integral (offline design)', '',
               tradeoff_markdown(rows)]
    md += ['', '## Does the paper\'s claim hold?', '']
    for text, ok, ev in cl:
        md.append(f'- {"✅ reproduced" if ok else "❌ not reproduced"} — {text}: {ev}')
    md += ['', '## Figures', '', 'Figs 5–6 plot the samples each run has: ' + ', '.join(
        f'{n} {r.samples} of {r.expected}' for n, r in runs.items()) + '.']
    return write_page(out_dir, md, figs, heading=None), metrics, cl


def _parser():
    from . import config_arguments
    ap = argparse.ArgumentParser(prog='rgpc-demo', description=__doc__.split('\n')[0],
                                 parents=[config_arguments()],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument('--out', default='runs', help='parent directory of the run folder')
    ap.add_argument('--duration', type=float, help='override scenario.duration [s]')
    ap.add_argument('--real-time', action='store_true', help='wall-clock sampling at Te')
    ap.add_argument('--law', action='append', choices=LAW_NAMES, help='only these laws')
    ap.add_argument('--live', nargs='?', type=int, const=8765, metavar='PORT',
                    help='serve the runs to Foxglove/Lichtblick on ws://127.0.0.1:PORT '
                         '(doc/live-view.md; best with --real-time)')
    return ap


def _run_laws(flat, laws, out_dir, real_time, watchers=()):
    """Each law's loop over ROS, recorded into ``out_dir``/<law>.mcap and read back from the
    recording alone: ({law: Run}, {law: wall seconds})."""
    from ..io.replay import load_run
    runs, walls = {}, {}
    for i, law in enumerate(laws, 1):
        path = os.path.join(out_dir, f'{law}.mcap')
        print(f'[{i}/{len(laws)}] {law}: running the loop over ROS '
              f'({"real time" if real_time else "lock-step"}) …', flush=True)
        n, wall, stats = run_law(flat, law, path, real_time, watchers=watchers)
        walls[law] = wall
        extra = ''
        if real_time:
            p = np.asarray(stats['periods'])
            extra = (f', late commands {stats["late_commands"]}, period p99 '
                     f'{np.percentile(p, 99) * 1e3:.2f} ms')
        print(f'      {n} samples in {wall:.2f} s ({n / wall:.0f} steps/s){extra} → {path}',
              flush=True)
        runs[law] = load_run(path)
        if not runs[law].complete:
            print(f'      recording: {runs[law].samples} of {runs[law].expected} samples; '
                  f'gaps: {runs[law].gap_text()}', flush=True)
    return runs, walls


def main(argv=None):
    args = _parser().parse_args(argv)
    exit_if_security_unavailable('demo')
    t_start = time.monotonic()
    # DDS discovery on this machine, on a domain of this run's own unless the user chose one
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_DOMAIN_ID' not in os.environ:      # (claimed only when it is used)
        os.environ['ROS_DOMAIN_ID'] = str(claim_domain_id())
    stop_live = None
    try:
        watchers = ()
        if args.live is not None:
            from ..nodes.live_view import NODE_NAME, start_in_thread
            stop_live = start_in_thread(args.live)
            watchers = (NODE_NAME,)        # every run reaches the view from k = 0
            print(f'live view: connect Foxglove or Lichtblick to ws://127.0.0.1:{args.live} '
                  '(layout: config/foxglove-layout.json)', flush=True)
        from . import flat_params
        flat, _ = flat_params(args)
        if args.duration is not None:
            flat['scenario.duration'] = args.duration
        params = validate(flat)
        from ..core.design import design_all
        design = design_all(params)
        out_dir = os.path.join(args.out, time.strftime('%Y%m%d-%H%M%S'))
        os.makedirs(out_dir, exist_ok=True)
        laws = [n for n in (args.law or list(LAW_NAMES)) if n in design.laws]
        for n, why in design.failures.items():
            print(f'{n}: not served by this design — {why}', flush=True)
        runs, walls = _run_laws(flat, laws, out_dir, args.real_time, watchers)
        print('writing the report …', flush=True)
        report, metrics, cl = _report(out_dir, design, runs, walls, args.real_time)
    except RgpcError as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 2
    finally:
        if stop_live is not None:
            stop_live()
    from ..core.report import table1_markdown
    print()
    print(table1_markdown(metrics, params))
    print()
    for text, ok, ev in cl:
        print(f'{"OK  " if ok else "FAIL"} {text}: {ev}')
    print(f'\nreport: {report}  ({time.monotonic() - t_start:.1f} s in all)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
