"""The ``rgpc`` command: design, analyze, simulate and report from a ROS 2 parameter file.

Every subcommand takes ``--params FILE`` (default: the shipped ``config/paper.yaml``) and
``--set name=value`` overrides (YAML values, e.g. ``--set gpc.n2=8``), and prints text or,
with ``--json``, one JSON object (schema in doc/cli.md).  A user's mistake exits with code 2
and one line on stderr; no traceback.  Anything unexpected (a bug) exits with code
:data:`EXIT_INTERNAL` and one line naming the exception.  The verbs with options of their
own are modules of this package (:mod:`.replay`, :mod:`.identify`); :mod:`.demo` is the main
job behind ``scripts/demo``.
"""

import argparse
import json
import os
import re
import sys
import warnings

import numpy as np
import yaml

from ..core.config import FIELDS, load_yaml, validate
from ..core.design import design_all, limits_from, scenario_from
from ..core.errors import RgpcError
from ..core.laws import LAW_NAMES
from ..core.simulate import simulate, table1_metrics
from ..paths import config_path

__all__ = ['main', 'config_arguments', 'flat_params', 'DEFAULT_PARAMS', 'EXIT_USER',
           'EXIT_INTERNAL']

#: the configuration every command reads unless --params says otherwise (the paper's)
DEFAULT_PARAMS = 'paper.yaml'

#: exit code of a user's mistake (bad value, unreadable file, a design that cannot be made)
EXIT_USER = 2
#: exit code of an unexpected error inside rgpc (please report it)
EXIT_INTERNAL = 3
#: a number as the user writes it; YAML 1.1 reads 1e-12 (no dot) as a string
_NUMBER = re.compile(r'[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+')


def _numbers(v):
    """Strings in a --set value that are numbers in exponent form without a dot → float."""
    if isinstance(v, str) and _NUMBER.fullmatch(v.strip()):
        return float(v)
    if isinstance(v, list):
        return [_numbers(x) for x in v]
    return v


class UsageError(RgpcError):
    """Bad command line."""


def flat_params(args):
    """The parameters of ``--params`` with every ``--set`` applied (not yet validated: what
    the nodes are given), and the path."""
    path = args.params
    flat = load_yaml(path)
    for item in args.set or []:
        if '=' not in item:
            raise UsageError(f'--set {item!r}: expected name=value')
        name, value = item.split('=', 1)
        try:
            flat[name.strip()] = _numbers(yaml.safe_load(value))
        except yaml.YAMLError as exc:
            raise UsageError(f'--set {item!r}: value is not valid YAML') from exc
    return flat, path


def _params(args):
    """The validated parameters of ``--params`` with every ``--set`` applied, and the path."""
    flat, path = flat_params(args)
    p = validate(flat)
    _horizon_note(validate(load_yaml(path)), p)
    return p, path


def _horizon_note(before, after):
    """A note on stderr when ``--set`` changed Te but not the horizons counted in samples."""
    te0, te1 = before['plant.te'], after['plant.te']
    if te0 == te1 or after['gpc.n2'] != before['gpc.n2']:
        return
    n2 = round(before['gpc.n2'] * te0 / te1)
    print(f'rgpc: note: plant.te {te0:g} → {te1:g} s with gpc.n2 = {after["gpc.n2"]} changes '
          f'the prediction horizon N2·Te from {before["gpc.n2"] * te0 * 1e3:g} ms to '
          f'{after["gpc.n2"] * te1 * 1e3:g} ms; --set gpc.n2={max(n2, 1)} keeps it '
          '(scale gpc.n1 and gpc.nu alike)', file=sys.stderr)


def _laws(args, design=None):
    """The laws ``--law`` names (argparse checked them), else every served one."""
    if not getattr(args, 'law', None):
        return [n for n in LAW_NAMES if design is None or n in design.laws]
    return list(args.law)


def _require_served(design, names):
    for n in names:
        if n not in design.laws:
            raise UsageError(f'{n}: not served by this design: {design.failures.get(n, "")}')


def _fmt_poly(p):
    terms = []
    for k, c in enumerate(p):
        terms.append(f'{c:+.6g}' + ('' if k == 0 else f' q^-{k}'))
    return ' '.join(terms)


def _export(args, d, out):
    """``--export FORMAT --out FILE``: the exact state space and SOS of every law."""
    from ..core.export import export_document
    if not args.out:
        raise UsageError('--export needs --out FILE')
    doc = export_document(d)
    try:
        with open(args.out, 'w', encoding='utf-8') as fh:
            if args.export == 'json':
                json.dump(doc, fh, indent=1)
            else:
                yaml.safe_dump(doc, fh, sort_keys=False, width=100)
    except OSError as exc:
        raise UsageError(f'--out {args.out}: cannot write ({exc.strerror})') from exc
    if not args.json:
        print(f'wrote {args.out} ({args.export}: A, B, C, D and SOS of {", ".join(d.laws)})',
              file=out)


def _warn_polynomials(d):
    """One line on stderr when a law's direct-form polynomials are not the law that runs."""
    from ..core.export import POLYNOMIAL_WARNING
    bad = []
    for name, exp in d.exports().items():
        errs = [f'{f} {exp.accuracy[f]["max"]:.1e}' for f in ('paper', 'implemented')
                if exp.accuracy[f]['max'] > POLYNOMIAL_WARNING]
        if errs:
            bad.append(f'{name} ({", ".join(errs)})')
    if bad:
        print(f'rgpc design: warning: direct-form polynomials deviate from the running law by '
              f'more than {POLYNOMIAL_WARNING:g} (max |ΔSd|, |ΔSc|, |ΔGc|): {"; ".join(bad)}; '
              'export the state space instead (rgpc design --export json|yaml)',
              file=sys.stderr)


def cmd_design(args, out):
    if args.export and not args.out:   # before the design, which takes seconds
        raise UsageError('--export needs --out FILE')
    p, _ = _params(args)
    d = design_all(p)
    doc = d.to_dict()
    _warn_polynomials(d)
    if args.export:
        _export(args, d, out)
    if args.json:
        return doc
    print(f'Te = {d.te} s; polynomials ascend in q^-1; S(q^-1) Δu(t) = T(q^-1) w(t+lead) − '
          'R(q^-1) y(t)', file=out)
    for name, why in d.failures.items():
        print(f'\n[{name}]  not served: {why}', file=out)
    for name, law in d.laws.items():
        ld = doc['laws'][name]
        print(f'\n[{name}]  lead = {ld["lead"]}, runs as: {ld["runtime"]}', file=out)
        for key in ('R', 'S', 'T'):
            print(f'  {key} = {_fmt_poly(ld[key])}', file=out)
        imp = ld['implemented']
        print(f'  implemented (S u = T w − R y): orders S {len(imp["S"]) - 1}, '
              f'R {len(imp["R"]) - 1}, T {len(imp["T"]) - 1}; cancelled '
              f'{len(imp["cancelled_roots"])} common root(s)', file=out)
        if 'gamma' in ld:
            print(f'  γ = {ld["gamma"]:.6g}', file=out)
        if name == 'hinf':
            cg = ld.get('continuous_gamma')
            print(f'  continuous-design γ: {cg:.6g}' if cg else
                  f'  continuous design: {ld.get("continuous_note", "")}', file=out)
        _print_verdict(ld, out)
        if 'Q' in ld:
            q = ld['Q']
            print(f'  Q: order {q["order"]} (full {q["order_full"]}), driven by {q["drive"]}, '
                  f'pole radius {q["pole_radius"]:.5f}', file=out)
            print(f'  Q num = {_fmt_poly(q["num"])}', file=out)
            print(f'  Q den = {_fmt_poly(q["den"])}', file=out)
        acc = ld['accuracy']
        print(f'  accuracy (max |ΔSd|, |ΔSc|, |ΔGc| vs the running law): paper R, S, T '
              f'{acc["paper"]["max"]:.1e}, implemented {acc["implemented"]["max"]:.1e}, '
              f'state space (order {ld["state_space"]["order"]}) '
              f'{acc["state_space"]["max"]:.1e}, SOS {acc["sos"]["max"]:.1e}', file=out)
    return None


def _print_verdict(ld, out):
    """One verdict line per law (core/verify.py), then its warnings."""
    from ..core.verify import verdict_text
    v = ld.get('verdict')
    if not v:
        return
    print(f'  verdict: {verdict_text(v)}', file=out)
    if 'axis_pole_shift' in ld:
        print(f'  note: {ld["axis_pole_shift"]["note"]}', file=out)
    for w in v.get('warnings', []):
        print(f'  warning: {w}', file=out)


def cmd_analyze(args, out):
    p, _ = _params(args)
    d = design_all(p)
    an = d.analysis()
    names = _laws(args, d)
    _require_served(d, names)
    doc = {'te': d.te, 'laws': {n: an[n] for n in names}, 'failures': dict(d.failures)}
    if args.json:
        return doc
    keys = [('sd_peak', '‖Sd‖∞'), ('sd_peak_w', '  at ω [rad/s]'),
            ('sd_peak_w_warped', '  warped ω'), ('sc_peak', '‖Sc‖∞'), ('sc_peak_w', '  at ω'),
            ('w1sd_peak', 'max|W1·Sd|'), ('w3sc_peak', 'max|W3·Sc|'),
            ('mixed_peak', 'mixed peak'), ('gain_margin_db', 'gain margin [dB]'),
            ('phase_margin_deg', 'phase margin [deg]'), ('modulus_margin', 'modulus margin'),
            ('disk_margin', 'disk margin α'), ('disk_gain_margin_db', '  disk GM [±dB]'),
            ('disk_phase_margin_deg', '  disk PM [±deg]'),
            ('closed_loop_pole_radius', 'closed-loop pole radius'),
            ('max_tracking_difference', 'max|Gc − Gc0|')]
    print(f'{"":26s}' + ''.join(f'{n:>22s}' for n in names), file=out)
    for key, label in keys:
        row = ''
        for n in names:
            v = doc['laws'][n].get(key)
            row += f'{v:22.6g}' if isinstance(v, float) else f'{"—":>22s}'
        print(f'{label:26s}{row}', file=out)
    return None


def _runs(d, names, p):
    sc = scenario_from(p)
    lim = limits_from(p)
    return {n: simulate(d.laws[n], d.plant, d.te, sc, lim) for n in names}, sc


def cmd_simulate(args, out):
    p, _ = _params(args)
    d = design_all(p)
    names = _laws(args, d)
    _require_served(d, names)
    runs, sc = _runs(d, names, p)
    metrics = {n: table1_metrics(s, sc) for n, s in runs.items()}
    if args.csv:
        _write_csv(args.csv, runs)
    if args.json:
        return {'te': d.te, 'seed': sc.seed, 'laws': metrics}
    from ..core.report import table1_markdown
    print(table1_markdown(metrics, p), file=out)
    return None


def _write_csv(path, runs):
    cols = ['t']
    data = []
    first = next(iter(runs.values()))
    data.append(first.t)
    cols += ['w', 'd', 'eta']
    data += [first.w, first.d, first.eta]
    for n, s in runs.items():
        cols += [f'y_{n}', f'u_{n}']
        data += [s.y, s.u]
    try:
        np.savetxt(path, np.column_stack(data), delimiter=',', header=','.join(cols),
                   comments='', fmt='%.10g')
    except OSError as exc:
        raise UsageError(f'--csv {path}: cannot write ({exc.strerror})') from exc


def cmd_report(args, out):
    from ..core.report import (frequency_figures, frequency_markdown, loop_figures,
                              margins_markdown, parameters_markdown, report_directory,
                              table1_markdown, time_figures, write_page)
    p, path = _params(args)
    report_directory(args.out, '--out')          # before the design's seconds, not after
    d = design_all(p)
    names = list(d.laws)
    runs, sc = _runs(d, names, p)
    metrics = {n: table1_metrics(s, sc) for n, s in runs.items()}
    figs = (frequency_figures(d, args.out) + time_figures(runs, args.out)
            + loop_figures(d, args.out))
    an = d.analysis()
    md = [f'# rgpc report — {os.path.basename(path)}', '',
          f'Te = {d.te} s, seed {sc.seed}.', '', '## Table 1', '', table1_markdown(metrics, p),
          '', '## Frequency domain', '', frequency_markdown({n: an[n] for n in names})]
    md += ['', '## Margins (L = G·K on the analysis plant)', '', margins_markdown(an)]
    rows = None
    if 'robustified_integral' in d.laws:
        from ..core.tradeoff import integral_time_tradeoff, tradeoff_figure, tradeoff_markdown
        rows = integral_time_tradeoff(d)
        figs.append(tradeoff_figure(rows, args.out))
        md += ['', '## robustified_integral: integral time constant trade-off', '',
               tradeoff_markdown(rows)]
    md += ['', '## Effective parameters', '', parameters_markdown(p)]
    rpath = write_page(args.out, md, figs)
    if args.json:
        return {'report': rpath, 'figures': figs, 'laws': metrics,
                'integral_time_tradeoff': rows}
    print(f'wrote {rpath} and {len(figs)} figures', file=out)
    return None


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad command line reported like every other mistake: one line, exit 2."""

    def error(self, message):
        raise UsageError(f'{message} (see {self.prog} --help)')


def config_arguments():
    """The parent parser every command that reads a configuration shares (the demo too):
    ``--params FILE`` and repeatable ``--set NAME=VALUE``."""
    p = _Parser(add_help=False)
    p.add_argument('--params', default=config_path(DEFAULT_PARAMS), metavar='FILE',
                   help='ROS 2 parameter YAML')
    p.add_argument('--set', action='append', metavar='NAME=VALUE', default=[],
                   help='override one parameter, value in YAML (repeatable)')
    return p


def _version():
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version('rgpc_ros')
    except PackageNotFoundError:       # running from a source tree that is not installed
        return 'unknown (not installed)'


def build_parser():
    fmt = argparse.ArgumentDefaultsHelpFormatter
    ap = _Parser(prog='rgpc', description=__doc__.split('\n')[0],
                                 formatter_class=fmt)
    ap.add_argument('--version', action='version', version=f'%(prog)s {_version()}')
    sub = ap.add_subparsers(dest='cmd', required=True)
    cfg = config_arguments()

    def command(name, func, help, laws=False):
        sp = sub.add_parser(name, help=help, parents=[cfg], formatter_class=fmt)
        sp.add_argument('--json', action='store_true', help='machine-readable output')
        if laws:
            sp.add_argument('--law', action='append', choices=LAW_NAMES,
                            help='only these laws (repeatable; default: every served law)')
        sp.set_defaults(func=func)
        return sp

    g = command('design', cmd_design, "every law's R, S, T, γ, Q and exact state space")
    g.add_argument('--export', choices=('json', 'yaml'),
                   help='write every law as state space (A, B, C, D) and SOS to --out')
    g.add_argument('--out', help='file for --export')
    command('analyze', cmd_analyze, 'peaks, margins, poles, tracking invariance', laws=True)
    s = command('simulate', cmd_simulate, "the paper's scenario and Table 1 metrics", laws=True)
    s.add_argument('--csv', help='write the time series to this CSV file')
    r = command('report', cmd_report, 'figures like Figs 3–7 and a markdown report')
    r.add_argument('--out', required=True, help='output directory')
    pa = sub.add_parser('params', help='every parameter: value, default, type, range, meaning',
                        parents=[cfg], formatter_class=fmt)
    pa.add_argument('--json', action='store_true', help='machine-readable output')
    pa.set_defaults(func=cmd_params)
    from . import identify, replay
    replay.add_parser(sub).set_defaults(func=replay.cmd_replay)
    identify.add_parser(sub).set_defaults(func=identify.cmd_identify)
    return ap


def cmd_params(args, out):
    """``rgpc params``: the one table of parameters (core/config.py), as text or JSON: each
    field's type, range and meaning, its default (what a field left out of a file gets) and
    the value that runs with ``--params`` and ``--set`` (default: the shipped paper.yaml)."""
    p, path = _params(args)
    rows = []
    for f in FIELDS:
        rng = None
        if f.choices:
            rng = list(f.choices)
        elif f.lo is not None:
            rng = [f.lo, f.hi]
        rows.append({'name': f.name, 'type': f.kind, 'default': f.default, 'value': p[f.name],
                     'range': rng, 'meaning': f.description})
    if args.json:
        return {'params': path, 'parameters': rows}
    print(f'values from {path} (--params; a field it leaves out takes the default)', file=out)
    for r in rows:
        rng = ('' if r['range'] is None else ' one of ' + ', '.join(r['range'])
               if isinstance(r['range'][0], str) else f' in [{r["range"][0]}, {r["range"][1]}]')
        shown = (f'{r["value"]!r}' if r['value'] == r['default']
                 else f'{r["value"]!r} (default {r["default"]!r})')
        print(f'{r["name"]:32s} {r["type"]:12s} {shown}{rng}\n'
              f'{"":32s} {r["meaning"]}', file=out)
    return None


def main(argv=None, out=None):
    out = out or sys.stdout
    warnings.filterwarnings('ignore', module='scipy.signal')
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        print(f'rgpc: error: {_one_line(exc)}', file=sys.stderr)
        return EXIT_USER
    try:
        doc = args.func(args, out)
    except RgpcError as exc:
        print(f'rgpc {args.cmd}: error: {_one_line(exc)}', file=sys.stderr)
        return EXIT_USER
    except BrokenPipeError:
        raise                          # the reader went away (`rgpc params | head`)
    except Exception as exc:  # noqa: BLE001 - one line and a distinct code, not a traceback
        print(f'rgpc {args.cmd}: internal error: {type(exc).__name__}: {_one_line(exc)}',
              file=sys.stderr)
        return EXIT_INTERNAL
    if doc is not None:
        json.dump(doc, out, indent=1, default=_json_default)
        out.write('\n')
    return 0


def _one_line(exc):
    """The first non-empty line of an exception's message (solver messages run to many)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, complex):
        return [o.real, o.imag]
    raise TypeError(f'not JSON serializable: {type(o).__name__}')


if __name__ == '__main__':
    sys.exit(main())


def main_exit():
    """Console-script entry point."""
    try:
        code = main()
        sys.stdout.flush()
    except BrokenPipeError:          # e.g. `rgpc design | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        code = 0
    sys.exit(code)
