"""``rgpc identify RUN.mcap [--order NA NB NK | --auto] [--out FILE.yaml] [--json]
[--report DIR]``: a discrete model, its validation, continuous equivalent, uncertainty band and
a proposed W3 from a recorded identification experiment (method: :mod:`rgpc_ros.core.identify`).

What is read from the recording: the applied command u(k) = ``/rgpc/command`` effort, the
measured output y(k) = ``/rgpc/measurement`` position of joint ``actuator_measured`` (y + η),
and, in closed loop, the reference w(k) = ``/rgpc/command`` position; the ``rgpc`` metadata
record's parameters say whether the excitation was on the command (open loop) or on the
reference (closed loop), Te and the actuator limits.
"""

import os

import numpy as np

__all__ = ['add_parser', 'cmd_identify', 'data_from_run']


def add_parser(sub):
    r = sub.add_parser('identify', help='identify the plant and propose W3 from a recorded '
                       'identification experiment')
    r.add_argument('run', help='recording (.mcap) of an identification experiment')
    g = r.add_mutually_exclusive_group()
    g.add_argument('--order', nargs=3, type=int, metavar=('NA', 'NB', 'NK'),
                   help='model orders: A degree, B coefficients, delay in samples')
    g.add_argument('--auto', action='store_true', help='delay and orders from the data '
                   '(the default when --order is not given)')
    r.add_argument('--out', metavar='FILE.yaml', help='write a ROS 2 parameter file with the '
                   'identified plant and the proposed W3')
    r.add_argument('--params', metavar='BASE.yaml', help='take every other parameter from '
                   'this file (default: the recording\'s own parameters)')
    r.add_argument('--noise-order', type=int, default=0, metavar='N',
                   help='Box–Jenkins noise model order (0 = output error)')
    r.add_argument('--json', action='store_true', help='machine-readable output')
    r.add_argument('--report', metavar='DIR', help='write figures and report.md here')
    return r


def data_from_run(run):
    """:class:`~rgpc_ros.core.identify.IdData` from a :class:`~rgpc_ros.core.replay.Run`;
    IdentificationError for lost samples."""
    from .core.identify import IdData, IdentificationError
    p, s = run.params, run.signals
    te = p['plant.te']
    k = np.rint(s.t / te).astype(int)
    expected = int(k[-1]) + 1 if k.size else 0
    if k.size and (k[0] != 0 or np.any(np.diff(k) != 1)):
        gaps = np.flatnonzero(np.diff(k) != 1)
        first = 0 if k[0] != 0 else int(k[gaps[0]] + 1)
        raise IdentificationError(
            f'lost samples: {expected - len(k)} of {expected} samples have no measurement or '
            f'no command (first missing k = {first}); '
            + (run.note + '; ' if run.note else '') + 'record the experiment again')
    shape = p.get('scenario.excitation.shape', 'none')
    target = p.get('scenario.excitation.target', 'reference')
    closed = not (shape != 'none' and target == 'command')
    return IdData(u=np.asarray(s.u, float), y=np.asarray(s.ym, float), te=te,
                  r=np.asarray(s.w, float) if closed else None,
                  limits=(p['limits.u_min'], p['limits.u_max']),
                  excitation=f'{shape} on the {target}' if shape != 'none' else 'none')


def cmd_identify(args, out):
    from .core.config import load_yaml, validate
    from .core.errors import RgpcError
    from .core.identify import identify, parameter_yaml
    from .core.replay import load_run
    run = load_run(args.run)
    data = data_from_run(run)
    ident = identify(data, order=tuple(args.order) if args.order else None,
                     noise_order=args.noise_order)
    base = validate(load_yaml(args.params)) if args.params else dict(run.params)
    doc = {'run': args.run, 'samples': len(data.y), 'excitation': data.excitation,
           'closed_loop': data.closed_loop, **ident.to_dict()}
    if args.out:
        text = parameter_yaml(ident, base, source=os.path.basename(args.run))
        try:
            d = os.path.dirname(os.path.abspath(args.out))
            os.makedirs(d, exist_ok=True)
            with open(args.out, 'w', encoding='utf-8') as fh:
                fh.write(text)
        except OSError as exc:
            raise RgpcError(f'--out {args.out}: cannot write ({exc.strerror})') from exc
        doc['out'] = args.out
    if args.report:
        from .core.identify_report import write_report
        doc['report'] = write_report(ident, base, run.params, args.report, args.run)
    if args.json:
        return doc
    m = ident.model
    v = ident.validation
    print(f'{args.run}: {len(data.y)} samples, excitation {data.excitation}, '
          f'{"closed" if data.closed_loop else "open"} loop', file=out)
    print(f'method: {ident.method}; order {m.order_str()} '
          f'({"chosen by AIC" if not args.order else "given"})', file=out)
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
