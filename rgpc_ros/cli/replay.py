"""``rgpc replay RUN [--json] [--report DIR] [--against B]``: Table 1 metrics and time-domain
figures rebuilt from a recording alone (an MCAP file or a rosbag2 directory, this package's
or a rig's: see doc/recordings.md), without ROS running.

The mapping options (:func:`add_mapping_arguments`) are shared with ``rgpc identify``: both
read the recording through the one reader, :func:`rgpc_ros.io.replay.load_run`."""


__all__ = ['add_parser', 'cmd_replay', 'add_mapping_arguments', 'load_from_args']


def add_mapping_arguments(r):
    """Where the loop's signals are in a recording, Te, and which run (replay and identify)."""
    from ..io.mapping import STATE_INTERFACES
    from ..io.replay import JITTER_LIMIT
    from ..interface import COMMAND, MEASUREMENT
    g = r.add_argument_group('recording', 'where the loop is in the recording (defaults: '
                             "this package's topics)")
    g.add_argument('--measurement', metavar='TOPIC[:JOINT]', default=MEASUREMENT,
                   help='sensor_msgs/JointState topic and joint of the measured output '
                   f'(default {MEASUREMENT})')
    g.add_argument('--state-interface', choices=STATE_INTERFACES, default='position',
                   help="what of the joint is y (default position)")
    g.add_argument('--command', metavar='TOPIC[:JOINT|INDEX]', default=COMMAND,
                   help='the command u: a JointState joint (effort; position if no effort) '
                   f'or a Float64MultiArray data[INDEX] (default {COMMAND})')
    g.add_argument('--reference', metavar='TOPIC[:INDEX]', default=None,
                   help='the reference w (Float64MultiArray data[INDEX], Float64 or a '
                   "JointState joint's position; default: the command's position)")
    g.add_argument('--te', type=float, metavar='SECONDS', default=None,
                   help='sampling period when the recording has no rgpc record (default: '
                   f'inferred from the stamps; jitter beyond {JITTER_LIMIT}·Te is refused)')
    g.add_argument('--run', type=int, metavar='N', default=None, dest='segment',
                   help='the run to analyse when the recording holds several (default: the '
                   'last)')


def load_from_args(path, args):
    """:func:`~rgpc_ros.io.replay.load_run` with the mapping options of ``args``."""
    from ..core.errors import RgpcError
    from ..io.mapping import LoopMapping, Source
    from ..io.replay import load_run
    try:
        mp = LoopMapping(measurement=Source.parse(args.measurement),
                         command=Source.parse(args.command),
                         reference=Source.parse(args.reference) if args.reference else None,
                         state_interface=args.state_interface)
    except RgpcError as exc:
        raise RgpcError(f'mapping: {exc}') from exc
    return load_run(path, mapping=mp, te=args.te, segment=args.segment)


def describe(run):
    """Lines saying how the recording was read (Te, jitter, runs, notes), for the user."""
    j = run.jitter.get('measurement', {})
    lines = [f'{run.samples} samples of {run.expected}, Te = {run.te:g} s ({run.te_source}'
             + (f'; jitter max {j["max"]:.2f}·Te, p99 {j["p99"]:.2f}·Te' if j.get('max')
                else '') + ')']
    if not run.has_record:
        lines.append('no rgpc record in the recording: Table 1 uses the default scenario '
                     'times; the plant is unknown')
    return lines + list(run.notes)


def run_document(run):
    """What ``--json`` says about how a recording was read."""
    return {'te': run.te, 'te_source': run.te_source, 'jitter_te': run.jitter,
            'rgpc_record': run.has_record, 'reference': run.reference,
            'runs': [vars(s) | {'window': list(s.window)} for s in run.segments],
            'run': run.segment, 'double_commands': run.double_commands,
            'applied_command_used': run.applied_replaced, 'notes': run.notes}


def add_parser(sub):
    r = sub.add_parser('replay', help='Table 1 metrics and figures from a recorded run')
    r.add_argument('run', help='recording (.mcap file or rosbag2 directory)')
    r.add_argument('--json', action='store_true', help='machine-readable output')
    r.add_argument('--report', metavar='DIR', help='write figures and report.md here')
    r.add_argument('--against', metavar='B.mcap', help='compare with a second recording')
    add_mapping_arguments(r)
    return r


def cmd_replay(args, out):
    from ..io.replay import compare_runs
    from ..core.report import report_directory, table1_markdown, time_figures, write_page
    a = load_from_args(args.run, args)
    runs = {_label(a, 'A'): a}
    if args.against:
        b = load_from_args(args.against, args)
        runs[_label(b, 'B') if _label(b, 'B') not in runs else _label(b, 'B') + ' (B)'] = b
    metrics = {name: r.metrics() for name, r in runs.items()}
    doc = {'runs': {name: {'path': r.path, 'law': r.law, 'samples': r.samples,
                           'expected_samples': r.expected, 'complete': r.complete,
                           'missing': {t: r.missing_count(t) for t in r.missing_ranges},
                           'missing_ranges': r.missing_ranges,
                           'gaps': r.gap_text(), 'messages_lost': r.lost,
                           'note': r.note, 'switches': r.switches,
                           'read': run_document(r),
                           'metrics': metrics[name]} for name, r in runs.items()}}
    if args.against:
        ra, rb = list(runs.values())
        doc['comparison'] = {k: {'a': v[0], 'b': v[1], 'b_minus_a': v[2]}
                             for k, v in compare_runs(ra, rb).items()}
    if args.report:
        report_directory(args.report, '--report')
        figs = time_figures({n: r.signals for n, r in runs.items()}, args.report)
        md = ['# rgpc replay', ''] + [f'- {n}: `{r.path}` ({r.samples} of {r.expected} '
                                      f'samples used; gaps: {r.gap_text()})'
                                      + (f' — {r.note}' if r.note else '')
                                      + ''.join(f'; {x}' for x in r.notes)
                                      for n, r in runs.items()]
        md += ['', table1_markdown(metrics)]
        doc['report'] = write_page(args.report, md, figs, heading=None)
    if args.json:
        return doc
    for name, r in runs.items():
        if r.note:
            print(f'{name}: {r.note}', file=out)
        if r.samples != r.expected or r.lost:
            print(f'{name}: {r.samples} of {r.expected} samples used; gaps: {r.gap_text()}',
                  file=out)
        for line in describe(r):
            print(f'{name}: {line}', file=out)
    print(table1_markdown(metrics), file=out)
    return None


def _label(run, fallback):
    return run.law or fallback
