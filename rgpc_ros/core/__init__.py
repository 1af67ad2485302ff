"""Numerical core of rgpc_ros: GPC, H∞, Youla robustification, analysis and simulation.

Pure numpy/scipy/python-control; never imports rclpy.  Conventions used everywhere:
polynomials in q⁻¹ are ascending coefficient arrays; continuous transfer functions descend
in s; times in s; frequencies in rad/s; the RST law is S(q⁻¹)Δu(t) = T(q⁻¹)w(t+lead) −
R(q⁻¹)y(t).
"""

from .config import FIELDS, load_yaml, shipped_params, validate
from .errors import (ConfigError, DesignError, InfeasibleProblemError, RgpcError,
                     SingularProblemError, SolverTimeoutError)
from .laws import LAW_NAMES, Law
from .rst import RuntimeLaw
from .simulate import Scenario, Signals, limits_from, scenario_from, simulate, table1_metrics

#: the names of :mod:`.design`, imported on first use (PEP 562): it brings python-control and
#: scipy.signal (seconds per process), which a node that runs laws does not need
_DESIGN_NAMES = ('Design', 'design_all')


def __getattr__(name):
    if name in _DESIGN_NAMES:
        from . import design
        return getattr(design, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


__all__ = ['FIELDS', 'load_yaml', 'shipped_params', 'validate', 'Design', 'design_all',
           'limits_from', 'scenario_from', 'ConfigError', 'DesignError', 'InfeasibleProblemError',
           'RgpcError', 'SingularProblemError', 'SolverTimeoutError', 'LAW_NAMES', 'Law',
           'RuntimeLaw', 'Scenario', 'Signals', 'simulate', 'table1_metrics']
