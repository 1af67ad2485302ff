"""One configuration format for the nodes and the CLI: ROS 2 parameter YAML.

A file holds ``<node or /**>: {ros__parameters: {...}}``; nested keys flatten to dotted names
(``gpc: {n2: 6}`` → ``gpc.n2``), exactly as rclpy reads them.  The design and scenario
parameters live under ``/**`` so every node and ``rgpc`` see the same values.

:data:`FIELDS` is the single table of parameters: name, type, default, allowed range and
meaning.  The CLI validates a file against it; the nodes declare their ROS parameters from
it (with descriptors carrying the same ranges).
"""

import dataclasses
from dataclasses import dataclass
import difflib
import math

import yaml

from .errors import ConfigError
from .plant import DISCRETIZATIONS

#: seconds each H∞ bisection may take (a user never waits on a hang): the default of every
#: solver entry point and of ``hinf.time_budget``
SOLVER_TIME_BUDGET = 10.0
#: the H∞ problems a design can solve: on the sampled loop (w-plane) or in continuous time
HINF_DOMAINS = ('sampled', 'continuous')

__all__ = ['Field', 'FIELDS', 'load_yaml', 'flatten', 'validate', 'defaults', 'FIELD_BY_NAME',
           'youla_rho', 'shipped_params', 'parameter_record', 'record_from']


@dataclass(frozen=True)
class Field:
    """One parameter: ``kind`` is double, integer, string, bool or double_array."""

    name: str
    kind: str
    default: object
    description: str
    lo: float = None
    hi: float = None
    choices: tuple = None
    optional: bool = False   #: an empty array means "absent"


_INF = math.inf
FIELDS = (
    Field('plant.num', 'double_array', [9000.0], 'true plant numerator, descending powers of s'),
    Field('plant.den', 'double_array', [1.0, 30.0, 700.0, 1000.0],
          'true plant denominator, descending powers of s'),
    Field('plant.te', 'double', 0.01, 'sample time Te in s', 1e-6, 100.0),
    Field('plant.delay', 'integer', 0,
          'dead time of the true plant in whole samples (u(t) acts from t + delay); the '
          'design model inherits it unless model.num is given', 0, 100),
    Field('model.num', 'double_array', [], 'design-model numerator (empty = plant.num)',
          optional=True),
    Field('model.den', 'double_array', [], 'design-model denominator (empty = plant.den)',
          optional=True),
    Field('model.extra_delay', 'integer', 0,
          'extra whole-sample delays of the model the GPC is designed on (on top of '
          'plant.delay when model.num is empty)', 0, 100),
    Field('model.discretization', 'string', 'zoh', 'sampling of the design model',
          choices=DISCRETIZATIONS),
    Field('gpc.n1', 'integer', 1, 'minimum prediction horizon N1', 1, 1000),
    Field('gpc.n2', 'integer', 6, 'maximum prediction horizon N2 (≥ N1)', 1, 1000),
    Field('gpc.nu', 'integer', 1, 'control horizon Nu (≤ N2)', 1, 1000),
    Field('gpc.lambda', 'double', 0.04, 'control-increment weight λ', 0.0, 1e12),
    Field('gpc.t_filter', 'double_array', [1.0], 'C/T filter polynomial, ascending q⁻¹'),
    Field('hinf.w1.num', 'double_array', [1 / 900, 0.0, 1.0], 'W1 numerator (descending s)'),
    Field('hinf.w1.den', 'double_array', [0.01, 0.02, 0.01], 'W1 denominator (descending s)'),
    Field('hinf.w2.num', 'double_array', [], 'W2 numerator; empty = no control weight',
          optional=True),
    Field('hinf.w2.den', 'double_array', [], 'W2 denominator; empty = 1', optional=True),
    Field('hinf.w3.num', 'double_array', [0.1, 1.0], 'W3 numerator (descending s)'),
    Field('hinf.w3.den', 'double_array', [3.16 / 300, 3.16], 'W3 denominator (descending s)'),
    Field('hinf.domain', 'string', 'sampled', 'problem that yields the served H∞ law',
          choices=HINF_DOMAINS),
    Field('hinf.regularize', 'double', 0.0,
          'ε: add W2 = ε to a continuous problem that is singular without W2 (0 = refuse)',
          0.0, 1e3),
    Field('hinf.weight_pole_shift', 'double', 0.0,
          'ε: move weight poles with Re ≥ −ε to −ε (0 = refuse unstable weights)', 0.0, 1e6),
    Field('hinf.axis_pole_shift', 'double', 0.01,
          'ε in rad/s: plant poles on the imaginary axis (integrators) move to Re = −ε inside '
          'the H∞ problems only; every law is verified on the true plant (0 = refuse them)',
          0.0, 1e3),
    Field('hinf.time_budget', 'double', SOLVER_TIME_BUDGET, 'seconds allowed to each H∞ bisection',
          0.01, 600.0),
    Field('youla.integral_time', 'double', 1.0,
          'time constant of the integral action of robustified_integral in s '
          '(ρ = exp(−Te/τ) in Δ′ = 1 − ρq⁻¹)', 1e-6, 1e6),
    Field('youla.rho', 'double', 0.0,
          'expert override of ρ in Δ′ = 1 − ρq⁻¹ (stable-Q design only); 0 = derive it from '
          'youla.integral_time', 0.0, 0.999999),
    Field('youla.gamma_margin', 'double', 0.01,
          'stable-Q controller taken at (1 + margin)·γ_opt for conditioning', 0.0, 1.0),
    Field('youla.q_order', 'integer', 12,
          'balanced-truncation order of the stable Q (0 = keep the full order)', 0, 200),
    Field('scenario.duration', 'double', 5.0, 'length of a run in s', 0.0, 1e6),
    Field('scenario.reference.amplitude', 'double', 1.0, 'reference step height', -1e9, 1e9),
    Field('scenario.reference.time', 'double', 0.0, 'reference step time in s', 0.0, 1e6),
    Field('scenario.disturbance.amplitude', 'double', 0.35,
          'load-disturbance step on the plant output', -1e9, 1e9),
    Field('scenario.disturbance.time', 'double', 1.5, 'load step time in s', 0.0, 1e6),
    Field('scenario.noise.variance', 'double', 0.001, 'variance of the measurement noise η',
          0.0, 1e6),
    Field('scenario.noise.start', 'double', 2.5, 'time the noise starts in s', 0.0, 1e6),
    Field('scenario.noise.seed', 'integer', 0, 'seed of the noise generator', 0, 2 ** 31 - 1),
    Field('scenario.excitation.shape', 'string', 'none',
          'identification excitation (core/excitation.py)', choices=('none', 'prbs', 'multisine')),
    Field('scenario.excitation.target', 'string', 'reference',
          'reference: added to the reference (closed loop, any law); command: the command '
          'itself (open loop, excitation_node)', choices=('reference', 'command')),
    Field('scenario.excitation.amplitude', 'double', 0.0, 'PRBS level / multisine peak',
          0.0, 1e9),
    Field('scenario.excitation.band', 'double', 0.0,
          'upper edge of the excited band in rad/s (0 = up to π/Te)', 0.0, 1e9),
    Field('scenario.excitation.start', 'double', 0.0, 'excitation start in s', 0.0, 1e6),
    Field('scenario.excitation.length', 'double', 0.0,
          'excitation length in s (0 = to the end of the run)', 0.0, 1e6),
    Field('scenario.excitation.seed', 'integer', 1, 'seed of the excitation', 0, 2 ** 31 - 1),
    Field('limits.u_min', 'double', -_INF, 'lowest command (−inf = none)', -_INF, _INF),
    Field('limits.u_max', 'double', _INF, 'highest command (inf = none)', -_INF, _INF),
    Field('limits.du_max', 'double', _INF, 'largest command change per sample (inf = none)',
          0.0, _INF),
    Field('limits.u_abs_max', 'double', 1e6, 'largest |u| a node accepts in a command '
          '(physical bound; a larger one is refused)', 1e-12, _INF),
    Field('limits.y_abs_max', 'double', 1e6, 'largest |y|, |d|, |η| a node accepts in a '
          'measurement or disturbance sample (physical bound; a larger one is refused)',
          1e-12, _INF),
)
FIELD_BY_NAME = {f.name: f for f in FIELDS}


def flatten(tree, prefix=''):
    """Nested dict → dotted names (as rclpy does for parameter files)."""
    out = {}
    for key, val in tree.items():
        name = f'{prefix}{key}'
        if isinstance(val, dict):
            out.update(flatten(val, name + '.'))
        else:
            out[name] = val
    return out


def load_yaml(path, node=None):
    """Read a ROS 2 parameter file; return the flattened parameters of ``/**`` (and ``node``).

    Raises ConfigError naming the file and the problem.
    """
    try:
        with open(path, encoding='utf-8') as fh:
            doc = yaml.safe_load(fh)
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read ({exc.strerror})') from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f':{mark.line + 1}:{mark.column + 1}' if mark is not None else ''
        what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ConfigError(f'{path}{where}: not valid YAML ({what})') from exc
    if not isinstance(doc, dict):
        raise ConfigError(f'{path}: expected a ROS 2 parameter file '
                          "('/**: {ros__parameters: {...}}')")
    flat = {}
    for section in ('/**', node):
        if section is None or section not in doc:
            continue
        body = doc[section]
        if not isinstance(body, dict) or 'ros__parameters' not in body:
            raise ConfigError(f"{path}: section {section!r} has no 'ros__parameters' key")
        flat.update(flatten(body['ros__parameters'] or {}))
    if '/**' not in doc and node is None:
        raise ConfigError(f"{path}: no '/**' section with the shared design parameters")
    return flat


def _check(field, value):
    n = field.name
    if field.kind == 'double':
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f'{n} = {value!r}: expected a number')
        value = float(value)
        if math.isnan(value):
            raise ConfigError(f'{n} = nan: expected a number')
    elif field.kind == 'integer':
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f'{n} = {value!r}: expected an integer')
    elif field.kind == 'string':
        if not isinstance(value, str):
            raise ConfigError(f'{n} = {value!r}: expected a string')
        if field.choices and value not in field.choices:
            raise ConfigError(f'{n} = {value!r}: allowed values are {", ".join(field.choices)}')
        return value
    elif field.kind == 'bool':
        if not isinstance(value, bool):
            raise ConfigError(f'{n} = {value!r}: expected true or false')
        return value
    elif field.kind == 'double_array':
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f'{n} = {value!r}: expected a list of numbers')
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f'{n} = {list(value)!r}: every entry must be a finite number')
            out.append(float(v))
        if not out and not field.optional:
            raise ConfigError(f'{n}: must not be empty')
        return out
    if field.lo is not None and not (field.lo <= value <= field.hi):
        raise ConfigError(f'{n} = {value!r}: allowed range is [{field.lo}, {field.hi}]')
    return value


def defaults():
    """Flat dict of every default."""
    return {f.name: (list(f.default) if isinstance(f.default, list) else f.default)
            for f in FIELDS}


def did_you_mean(name):
    """' (did you mean gpc.lambda?)' for a misspelled parameter name, or ''."""
    names = list(FIELD_BY_NAME)
    near = [f.name for f in FIELDS if f.name.split('.')[-1] == name.split('.')[-1]]
    near = near or difflib.get_close_matches(name, names, n=1, cutoff=0.75)
    return f' (did you mean {near[0]}?)' if near else ''


def validate(flat, strict=True):
    """Defaults overlaid with ``flat``, every value checked; unknown names are errors when
    ``strict``.  Returns the complete flat dict."""
    out = defaults()
    for name, value in flat.items():
        field = FIELD_BY_NAME.get(name)
        if field is None:
            if strict:
                raise ConfigError(f'{name}: unknown parameter{did_you_mean(name)}')
            continue
        out[name] = _check(field, value)
    _cross_checks(out)
    return out


def _cross_checks(p):
    if not p['gpc.n1'] <= p['gpc.n2']:
        raise ConfigError(f"gpc.n1 = {p['gpc.n1']}, gpc.n2 = {p['gpc.n2']}: need n1 ≤ n2")
    if not p['gpc.nu'] <= p['gpc.n2']:
        raise ConfigError(f"gpc.nu = {p['gpc.nu']}: need 1 ≤ nu ≤ n2 = {p['gpc.n2']}")
    if p['limits.u_min'] >= p['limits.u_max']:
        raise ConfigError(f"limits.u_min = {p['limits.u_min']}, limits.u_max = "
                          f"{p['limits.u_max']}: need u_min < u_max")
    if bool(p['model.num']) != bool(p['model.den']):
        raise ConfigError('model.num and model.den: give both or neither')
    if 0.0 < p['youla.rho'] < 0.5:
        raise ConfigError(f"youla.rho = {p['youla.rho']}: allowed are 0 (derive ρ from "
                          'youla.integral_time) or [0.5, 0.999999]')
    if p['plant.delay'] and p['hinf.domain'] == 'continuous':
        raise ConfigError(f"plant.delay = {p['plant.delay']} with hinf.domain = continuous: "
                          'the continuous H∞ problem has no dead time; use hinf.domain: '
                          'sampled (the dead time is then part of the problem)')
    if p['hinf.w2.den'] and not p['hinf.w2.num']:
        raise ConfigError('hinf.w2.den is set but hinf.w2.num is empty')


def youla_rho(p):
    """ρ of Δ′ = 1 − ρq⁻¹ in the stable-Q design, and where it came from.

    ``youla.rho`` > 0 wins (expert override); otherwise ρ = exp(−Te/τ) with
    τ = ``youla.integral_time``: the sampled image of a continuous mode with time constant τ,
    which is where the design puts the integrator it cannot place at z = 1.
    Returns ``(rho, source)``.
    """
    if p['youla.rho'] > 0.0:
        return float(p['youla.rho']), 'youla.rho'
    return math.exp(-p['plant.te'] / p['youla.integral_time']), 'youla.integral_time'


def shipped_params(name='paper.yaml'):
    """Validated flat parameters of a configuration file shipped in ``config/`` (e.g. the
    paper's experiment, ``paper.yaml``)."""
    from ..paths import config_path
    return validate(load_yaml(config_path(name)))


_PYTHON_TYPE = {'double': float, 'integer': int, 'string': str, 'bool': bool}


def parameter_record(prefix, exclude=None, names=None):
    """Class decorator (apply under ``@dataclass``): a field per parameter of :data:`FIELDS`
    whose name starts with ``prefix`` (and not with ``exclude``; scalars only), so a record
    and the table cannot disagree.

    The attribute is the name after ``prefix`` with dots as underscores
    (``scenario.reference.amplitude`` → ``reference_amplitude``) unless ``names`` maps the
    parameter to another; type and default are the table's.  These fields come first, in
    table order, then the ones the class declares.  :func:`record_from` fills them in.
    """
    def add_fields(cls):
        generated = {}
        for f in FIELDS:
            if f.name.startswith(prefix) and not (exclude and f.name.startswith(exclude)):
                attr = (names or {}).get(f.name) or f.name[len(prefix):].replace('.', '_')
                generated[attr] = _PYTHON_TYPE[f.kind]
                setattr(cls, attr, dataclasses.field(default=f.default,
                                                     metadata={'parameter': f.name}))
        cls.__annotations__ = {**generated, **cls.__dict__.get('__annotations__', {})}
        return cls
    return add_fields


def record_from(cls, p, **derived):
    """An instance of the :func:`parameter_record` dataclass ``cls`` from validated flat
    parameters ``p``; ``derived`` gives the fields the class declares itself."""
    return cls(**{f.name: p[f.metadata['parameter']] for f in dataclasses.fields(cls)
                  if 'parameter' in f.metadata}, **derived)
