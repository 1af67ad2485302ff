"""``rgpc replay RUN.mcap [--json] [--report DIR] [--against B.mcap]``: Table 1 metrics and
time-domain figures rebuilt from a recording alone, without ROS running."""

import os

__all__ = ['add_parser', 'cmd_replay']


def add_parser(sub):
    r = sub.add_parser('replay', help='Table 1 metrics and figures from a recorded MCAP run')
    r.add_argument('run', help='recording (.mcap)')
    r.add_argument('--json', action='store_true', help='machine-readable output')
    r.add_argument('--report', metavar='DIR', help='write figures and report.md here')
    r.add_argument('--against', metavar='B.mcap', help='compare with a second recording')
    return r


def cmd_replay(args, out):
    from .core.errors import RgpcError
    from .core.replay import compare_runs, load_run
    from .core.report import table1_markdown, time_figures
    a = load_run(args.run)
    runs = {_label(a, 'A'): a}
    if args.against:
        b = load_run(args.against)
        runs[_label(b, 'B') if _label(b, 'B') not in runs else _label(b, 'B') + ' (B)'] = b
    metrics = {name: r.metrics() for name, r in runs.items()}
    doc = {'runs': {name: {'path': r.path, 'law': r.law, 'samples': r.samples,
                           'expected_samples': r.expected, 'complete': r.complete,
                           'missing': {t: len(ks) for t, ks in r.missing.items()},
                           'gaps': r.gap_text(), 'messages_lost': r.lost,
                           'note': r.note, 'switches': r.switches,
                           'metrics': metrics[name]} for name, r in runs.items()}}
    if args.against:
        ra, rb = list(runs.values())
        doc['comparison'] = {k: {'a': v[0], 'b': v[1], 'b_minus_a': v[2]}
                             for k, v in compare_runs(ra, rb).items()}
    if args.report:
        try:
            os.makedirs(args.report, exist_ok=True)
        except OSError as exc:
            raise RgpcError(f'--report {args.report}: cannot create ({exc.strerror})') from exc
        figs = time_figures({n: r.signals for n, r in runs.items()}, args.report)
        md = ['# rgpc replay', ''] + [f'- {n}: `{r.path}` ({r.samples} of {r.expected} '
                                      f'samples used; gaps: {r.gap_text()})'
                                      + (f' — {r.note}' if r.note else '')
                                      for n, r in runs.items()]
        md += ['', table1_markdown(metrics), ''] + [f'![{os.path.basename(f)}]'
                                                     f'({os.path.basename(f)})' for f in figs]
        with open(os.path.join(args.report, 'report.md'), 'w', encoding='utf-8') as fh:
            fh.write('\n'.join(md) + '\n')
        doc['report'] = os.path.join(args.report, 'report.md')
    if args.json:
        return doc
    for name, r in runs.items():
        if r.note:
            print(f'{name}: {r.note}', file=out)
        if r.samples != r.expected or r.lost:
            print(f'{name}: {r.samples} of {r.expected} samples used; gaps: {r.gap_text()}',
                  file=out)
    print(table1_markdown(metrics), file=out)
    return None


def _label(run, fallback):
    return run.law or fallback
