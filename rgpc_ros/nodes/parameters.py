"""ROS 2 parameters of the nodes: declared from the one table in :mod:`rgpc_ros.core.config`
(descriptor with meaning and range, so rclpy enforces ranges), node-local parameters, the
current values as a flat dict, and flat dicts / YAML as rclpy ``Parameter`` overrides."""

import difflib
import math

from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from ..core.config import FIELD_BY_NAME, validate

__all__ = ['descriptor', 'declare_fields', 'node_param', 'current_values', 'fields_with_prefix',
           'shared_params', 'diagnostics_period', 'realtime_priority', 'overrides_from_flat',
           'command_line_overrides', 'unknown_override_lines', 'warn_unknown_overrides']

_PARAMETER_TYPE = {'double': ParameterType.PARAMETER_DOUBLE,
                   'integer': ParameterType.PARAMETER_INTEGER,
                   'string': ParameterType.PARAMETER_STRING,
                   'bool': ParameterType.PARAMETER_BOOL,
                   'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY}


def descriptor(field, read_only=False):
    """ParameterDescriptor carrying the field's meaning and range (rclpy enforces ranges)."""
    desc = ParameterDescriptor(name=field.name, description=field.description,
                               read_only=read_only, type=_PARAMETER_TYPE[field.kind])
    if field.kind == 'double' and field.lo is not None and math.isfinite(field.lo) \
            and math.isfinite(field.hi):
        desc.floating_point_range = [FloatingPointRange(from_value=float(field.lo),
                                                        to_value=float(field.hi), step=0.0)]
    if field.kind == 'integer' and field.lo is not None:
        desc.integer_range = [IntegerRange(from_value=int(field.lo), to_value=int(field.hi),
                                           step=1)]
    if field.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(field.choices)
    return desc


def declare_fields(node, names, read_only=False):
    """Declare the shared parameters ``names`` (from core.config.FIELDS) on ``node``."""
    for name in names:
        f = FIELD_BY_NAME[name]
        if f.kind == 'double_array' and not f.default:
            node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY,
                                   descriptor(f, read_only))
        else:
            node.declare_parameter(name, f.default, descriptor(f, read_only))


def node_param(node, name, default, description, choices=None, read_only=True):
    """Declare a node-local parameter and return its value.

    ``choices`` go into the descriptor and a starting value outside them is refused with
    the allowed values (run-time changes of a writable parameter are the node's on-set
    callback's to check).
    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices:
        desc.additional_constraints = 'one of: ' + ', '.join(choices)
    value = node.declare_parameter(name, default, desc).value
    if choices and value not in choices:
        raise ValueError(f'{name} = {value!r}: allowed values are {", ".join(choices)}')
    return value


def current_values(node, names):
    """Current values of ``names`` as a flat dict (unset arrays → [])."""
    out = {}
    for name in names:
        try:
            v = node.get_parameter(name).value
        except ParameterUninitializedException:
            v = None
        if v is None:
            v = []
        elif isinstance(v, (list, tuple)) or type(v).__name__ == 'array':
            v = [float(x) for x in v]
        out[name] = v
    return out


def shared_params(node, names):
    """Declare the shared fields ``names`` read-only on ``node`` and return their values
    validated (:func:`rgpc_ros.core.config.validate`; the other fields at their defaults)."""
    declare_fields(node, names, read_only=True)
    return validate(current_values(node, names), strict=False)


def diagnostics_period(node, te):
    """Declare ``diagnostics_period`` and return it in samples (0: one second of loop time,
    at sample time ``te`` s)."""
    period = int(node_param(node, 'diagnostics_period', 0, 'samples between diagnostics '
                            'messages; 0 = one second of the loop\'s time'))
    return period if period > 0 else max(1, int(round(1.0 / te)))


def realtime_priority(node):
    """Declare ``realtime_priority`` and return it (doc/ros-interface.md, "Two loop modes")."""
    return int(node_param(node, 'realtime_priority', 0, 'real time: SCHED_FIFO priority of '
                          'this process\'s threads (0 = normal scheduling; doc/ros-interface.md)'))


def fields_with_prefix(*prefixes):
    """Names of the shared fields that start with one of ``prefixes``."""
    return [n for n in FIELD_BY_NAME if any(n.startswith(p) for p in prefixes)]


def overrides_from_flat(flat):
    """Flat {name: value} → [Parameter]; lists become double arrays (the shared fields and
    any list with a float), integer arrays when every entry is an integer."""
    out = []
    for name, v in flat.items():
        if isinstance(v, (list, tuple)):
            f = FIELD_BY_NAME.get(name)
            if f is None and v and all(isinstance(x, int) and not isinstance(x, bool)
                                       for x in v):
                out.append(Parameter(name, Parameter.Type.INTEGER_ARRAY, [int(x) for x in v]))
                continue
            out.append(Parameter(name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in v]))
        else:
            out.append(Parameter(name, value=v))
    return out


#: parameters rclpy gives every node, and prefixes rclpy reads without a declaration
_RCLPY_PREFIXES = ('qos_overrides.',)


def command_line_overrides(argv, node_name=None):
    """Names of the parameters set by ``-p``/``--param name:=value`` in the ``--ros-args``
    parts of ``argv`` (rcl's syntax), in order; a node-qualified ``-p node:name:=value`` counts
    only for ``node_name`` (its base name or fully qualified).  Parameter files are not read:
    one file usually serves every node, each taking what it declares."""
    out, in_ros, it = [], False, iter(argv or [])
    for arg in it:
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg in ('-p', '--param'):
            rule = next(it, '')
            name = rule.split(':=', 1)[0]
            if ':' in name:
                node, name = name.split(':', 1)
                if node_name is None or node not in (node_name, node_name.rsplit('/', 1)[-1]):
                    continue
            if name and name not in out:
                out.append(name)
    return out


def unknown_override_lines(overrides, declared):
    """One warning line per override name not in ``declared``, with a did-you-mean
    (difflib's closest declared name, if any is close)."""
    declared = sorted(set(declared))
    lines = []
    for name in overrides:
        if name in declared or name.startswith(_RCLPY_PREFIXES):
            continue
        near = difflib.get_close_matches(name, declared, n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ''
        lines.append(f"unknown parameter '{name}'{hint}: the -p override does nothing")
    return lines


def warn_unknown_overrides(nodes, argv):
    """Warn once, on the first node's log, for each ``-p`` override of ``argv`` that no node
    of ``nodes`` (the nodes of one process) declares; returns the lines."""
    if not nodes:
        return []
    names, declared = [], set()
    for n in nodes:
        names += [x for x in command_line_overrides(argv, n.get_fully_qualified_name())
                  if x not in names]
        declared.update(n.list_parameters([], 0).names)     # depth 0: every name
    lines = unknown_override_lines(names, declared)
    for line in lines:
        nodes[0].get_logger().warning(line)
    return lines
