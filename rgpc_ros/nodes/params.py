"""ROS 2 parameter YAML → rclpy ``Parameter`` overrides (for in-process nodes and tests)."""

from rclpy.parameter import Parameter

from ..core.config import load_yaml

__all__ = ['overrides_from_yaml', 'overrides_from_flat']


def overrides_from_flat(flat):
    """Flat {name: value} → [Parameter]; lists become double arrays."""
    out = []
    for name, v in flat.items():
        if isinstance(v, (list, tuple)):
            v = [float(x) for x in v]
            out.append(Parameter(name, Parameter.Type.DOUBLE_ARRAY, v))
        else:
            out.append(Parameter(name, value=v))
    return out


def overrides_from_yaml(path, node=None):
    """The ``/**`` (and ``node``) parameters of a file as overrides."""
    return overrides_from_flat(load_yaml(path, node))
