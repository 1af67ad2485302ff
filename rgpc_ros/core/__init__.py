"""Numerical core of rgpc_ros: GPC, H∞, Youla robustification, analysis and simulation.

Pure numpy/scipy/python-control; never imports rclpy.  Conventions used everywhere:
polynomials in q⁻¹ are ascending coefficient arrays; continuous transfer functions descend
in s; times in s; frequencies in rad/s; the RST law is S(q⁻¹)Δu(t) = T(q⁻¹)w(t+lead) −
R(q⁻¹)y(t).
"""

import importlib

# light (numpy only), and ``simulate`` must name the function, not its submodule
from .simulate import Scenario, Signals, limits_from, scenario_from, simulate, table1_metrics

#: public name → the submodule that defines it; imported on first use (PEP 562), so a node that
#: needs one submodule (the controller: rst, switching) does not pay for python-control's and
#: scipy.signal's import (seconds per process)
_HOMES = {'FIELDS': 'config', 'load_yaml': 'config', 'shipped_params': 'config',
          'validate': 'config', 'Design': 'design', 'design_all': 'design',
          'ConfigError': 'errors',
          'DesignError': 'errors', 'InfeasibleProblemError': 'errors', 'RgpcError': 'errors',
          'SingularProblemError': 'errors', 'SolverTimeoutError': 'errors',
          'LAW_NAMES': 'laws', 'Law': 'laws', 'RuntimeLaw': 'rst'}


def __getattr__(name):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'.{home}', __name__), name)
    globals()[name] = value
    return value


__all__ = ['FIELDS', 'load_yaml', 'shipped_params', 'validate', 'Design', 'design_all',
           'limits_from', 'scenario_from', 'ConfigError', 'DesignError', 'InfeasibleProblemError',
           'RgpcError', 'SingularProblemError', 'SolverTimeoutError', 'LAW_NAMES', 'Law',
           'RuntimeLaw', 'Scenario', 'Signals', 'simulate', 'table1_metrics']
