"""``rgpc identify RUN [--order NA NB NK | --auto] [--out FILE.yaml] [--json] [--report DIR]``:
a discrete model, its validation, continuous equivalent, uncertainty band and a proposed W3
from a recorded identification experiment (method: :mod:`rgpc_ros.core.identify`).

The recording is read by the one reader (:func:`rgpc_ros.io.replay.load_run`, mapping
options shared with ``rgpc replay``; doc/recordings.md): u(k) = the applied command, y(k) =
the measured output and, in closed loop, the reference w(k).  What the experiment was is said,
never assumed: the recording's ``rgpc`` record (``scenario.excitation.*``), else
``--open-loop`` / ``--closed-loop``, else ``--params`` when it describes an excitation, else
inferred when unambiguous (a reference that varies: closed loop; none, or a constant one:
open loop, the excitation on the command) and printed.
"""

import os

import numpy as np

__all__ = ['add_parser', 'cmd_identify', 'data_from_run', 'experiment_of']


def add_parser(sub):
    from .replay import add_mapping_arguments
    r = sub.add_parser('identify', help='identify the plant and propose W3 from a recorded '
                       'identification experiment')
    r.add_argument('run', help='recording (.mcap file or rosbag2 directory) of an '
                   'identification experiment')
    g = r.add_mutually_exclusive_group()
    g.add_argument('--order', nargs=3, type=int, metavar=('NA', 'NB', 'NK'),
                   help='model orders: A degree, B coefficients, delay in samples')
    g.add_argument('--auto', action='store_true', help='delay and orders from the data '
                   '(the default when --order is not given)')
    e = r.add_mutually_exclusive_group()
    e.add_argument('--open-loop', dest='loop', action='store_const', const='open',
                   help='the excitation was on the command (when the recording does not say)')
    e.add_argument('--closed-loop', dest='loop', action='store_const', const='closed',
                   help='a controller closed the loop, the excitation on the reference')
    r.add_argument('--out', metavar='FILE.yaml', help='write a ROS 2 parameter file with the '
                   'identified plant and the proposed W3')
    r.add_argument('--params', metavar='BASE.yaml', help='take every other parameter from '
                   'this file (default: the recording\'s own parameters); without an rgpc '
                   'record its scenario.excitation and limits describe the experiment')
    r.add_argument('--noise-order', type=int, default=0, metavar='N',
                   help='Box–Jenkins noise model order (0 = output error)')
    r.add_argument('--json', action='store_true', help='machine-readable output')
    r.add_argument('--report', metavar='DIR', help='write figures and report.md here')
    add_mapping_arguments(r)
    return r


def _varies(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size < 2:
        return False
    scale = max(float(np.max(np.abs(x))), 1e-300)
    return int(np.sum(np.abs(np.diff(x)) > 1e-9 * scale)) >= 10


def experiment_of(run, loop=None, params=None):
    """(closed loop?, the excitation in words, how it is known) of a run's experiment."""
    p = run.params if run.has_record else (params or {})
    shape = p.get('scenario.excitation.shape', 'none')
    target = p.get('scenario.excitation.target', 'reference')
    if run.has_record:
        closed = not (shape != 'none' and target == 'command')
        how = "the recording's rgpc record"
    elif loop is not None:
        closed, how = loop == 'closed', f'--{loop}-loop'
    elif shape != 'none':
        closed, how = target != 'command', '--params'
    else:
        w = run.signals.w
        if _varies(w):
            closed, how = True, 'inferred: the reference varies'
        else:
            closed = False
            how = ('inferred: ' + ('no reference in the recording' if run.reference == 'none'
                                   else 'the reference is constant') +
                   ', the excitation is on the command; --closed-loop to say otherwise')
    if shape != 'none' and (run.has_record or how == '--params'):
        exc = f'{shape} on the {target}'
    else:
        exc = 'on the reference' if closed else 'on the command'
    return closed, exc, how


def data_from_run(run, loop=None, params=None):
    """:class:`~rgpc_ros.core.identify.IdData` from a :class:`~rgpc_ros.io.replay.Run`;
    IdentificationError for lost samples (gaps in the run, not a late start)."""
    from ..core.identify import IdData, IdentificationError
    s = run.signals
    te = run.te
    k = np.rint(s.t / te).astype(np.int64) - run.first_k
    closed, exc, how = experiment_of(run, loop, params)
    lost_ref = closed and not np.all(np.isfinite(s.w))
    if k.size and (k[0] != 0 or np.any(np.diff(k) != 1) or run.expected != len(k)
                   or lost_ref):
        gaps = [r for rs in run.missing_ranges.values() for r in rs]
        first = min(a for a, _b in gaps) if gaps else int(np.flatnonzero(~np.isfinite(
            s.w))[0]) if lost_ref else 0
        n_lost = run.expected - len(k) + (int(np.sum(~np.isfinite(s.w))) if lost_ref else 0)
        raise IdentificationError(
            f'lost samples: {n_lost} of {run.expected} samples have no measurement or '
            f'no command (first missing k = {first}); '
            + (run.note + '; ' if run.note else '') + 'record the experiment again')
    p = run.params if run.has_record else (params or {})
    limits = (p.get('limits.u_min', -np.inf), p.get('limits.u_max', np.inf))
    data = IdData(u=np.asarray(s.u, float), y=np.asarray(s.ym, float), te=te,
                  r=np.asarray(s.w, float) if closed else None, limits=limits,
                  excitation=exc)
    data.known_by = how
    return data


def cmd_identify(args, out):
    from ..core.config import load_yaml, validate
    from ..core.errors import RgpcError
    from ..core.identify import identify, parameter_yaml
    from .replay import describe, load_from_args, run_document
    run = load_from_args(args.run, args)
    user = validate(load_yaml(args.params)) if args.params else None
    data = data_from_run(run, args.loop, user)
    ident = identify(data, order=tuple(args.order) if args.order else None,
                     noise_order=args.noise_order)
    base = user if user is not None else dict(run.params)
    recorded = run.params if run.has_record else None
    doc = {'run': args.run, 'samples': len(data.y), 'excitation': data.excitation,
           'closed_loop': data.closed_loop, 'experiment_known_by': data.known_by,
           'read': run_document(run), 'recorded_plant': recorded is not None,
           **ident.to_dict()}
    if args.out:
        text = parameter_yaml(ident, base, source=os.path.basename(args.run),
                              rig=recorded is not None)
        try:
            d = os.path.dirname(os.path.abspath(args.out))
            os.makedirs(d, exist_ok=True)
            with open(args.out, 'w', encoding='utf-8') as fh:
                fh.write(text)
        except OSError as exc:
            raise RgpcError(f'--out {args.out}: cannot write ({exc.strerror})') from exc
        doc['out'] = args.out
    if args.report:
        from ..core.identify_report import write_report
        doc['report'] = write_report(ident, base, recorded, args.report, args.run)
    if args.json:
        return doc
    m = ident.model
    v = ident.validation
    for line in describe(run):
        print(f'{args.run}: {line}', file=out)
    print(f'{args.run}: {len(data.y)} samples, excitation {data.excitation}, '
          f'{"closed" if data.closed_loop else "open"} loop ({data.known_by})', file=out)
    how = 'given' if args.order else (f'the simplest that fits as well (AIC, F-test); '
                                      f'{len(ident.candidates)} candidates in --json')
    print(f'method: {ident.method}; order {m.order_str()} ({how})', file=out)
    print(f'  A = {np.array2string(m.A, precision=6)}', file=out)
    print(f'  B = {np.array2string(m.carima_B, precision=6)}  (q^-1 B/A, ascending q^-1)',
          file=out)
    print(f'validation on the last {v["samples"]} samples: fit {v["fit_pct"]:.2f} %, '
          f'residual whiteness {"passed" if v["whiteness"]["passed"] else "FAILED"} '
          f'(Ljung–Box {v["whiteness"]["ljung_box"]:.1f} < {v["whiteness"]["limit_99"]:.1f}), '
          f'input–residual {"passed" if v["input_residual"]["passed"] else "FAILED"} '
          f'(χ² {v["input_residual"]["chi2"]:.1f} < {v["input_residual"]["limit_99"]:.1f})',
          file=out)
    print(f'plant.num = {[float(f"{c:.6g}") for c in ident.num]}', file=out)
    print(f'plant.den = {[float(f"{c:.6g}") for c in ident.den]}', file=out)
    print(f'plant.delay = {ident.delay}', file=out)
    print(f'uncertainty: 99 % band up to {100 * np.max(ident.band):.3g} % relative; '
          f'continuous-equivalent error up to {100 * np.max(ident.cont_error):.3g} %', file=out)
    print(f'proposed W3 (covers {ident.margin} × the estimated relative error): num = '
          f'{[float(f"{c:.6g}") for c in ident.w3_num]}, den = '
          f'{[float(f"{c:.6g}") for c in ident.w3_den]}', file=out)
    for key in ('out', 'report'):
        if key in doc:
            print(f'wrote {doc[key]}', file=out)
    return None
