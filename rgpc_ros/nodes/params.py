"""ROS 2 parameter YAML → rclpy ``Parameter`` overrides (for in-process nodes and tests)."""

from rclpy.parameter import Parameter

from ..core.config import FIELD_BY_NAME, load_yaml

__all__ = ['overrides_from_yaml', 'overrides_from_flat']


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


def overrides_from_yaml(path, node=None):
    """The ``/**`` (and ``node``) parameters of a file as overrides."""
    return overrides_from_flat(load_yaml(path, node))
