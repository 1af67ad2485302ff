"""design_server: computes every law from its parameters and serves them.

* Designs at start and again whenever its parameters are changed through the standard
  parameter services (``ros2 param set /design_server gpc.n2 8``).  A change whose design
  fails is refused through SetParametersResult with the reason; the laws already served stay.
* ``/rgpc/get_law`` (rcl_interfaces/srv/GetParameters) serves the laws as typed values:
  names ``version``, ``laws`` and ``<law>.<key>`` with keys from
  :meth:`rgpc_ros.core.laws.Law.runtime_spec` (``kind``, ``lead``, ``te``, ``S``, ``R``,
  ``T``, ``A``, ``B``, ``q_n``, ``q_a`` …) plus ``<law>.paper.R/S/T`` (paper convention) and
  ``<law>.gamma``; the exact export ``<law>.state_space.{n,te,lead,inputs,output,A,B,C,D}``
  (inputs [w(t+lead), y(t)], output u(t); matrices row-major), ``<law>.sos.{w,y}`` and
  ``<law>.accuracy.{paper,implemented,state_space,sos}``.  Unknown names come back as
  PARAMETER_NOT_SET.
* ``/rgpc/redesign`` (std_srvs/Trigger) re-runs the design: success and message.
* ``/rgpc/design`` (std_msgs/String, latched) announces each design: JSON with version,
  laws, γ and the design time.
"""

import json
import time

import numpy as np
from rclpy.node import Node
from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
from rcl_interfaces.srv import GetParameters
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..core.config import validate
from ..core.design import design_all
from ..core.errors import RgpcError
from ..interface import DESIGN, GET_LAW, REDESIGN
from . import parameters, runtime
from .qos import LATCHED_QOS

__all__ = ['DesignServer', 'to_parameter_value', 'main']

DESIGN_FIELDS = parameters.fields_with_prefix('plant.', 'model.', 'gpc.', 'hinf.', 'youla.')


def to_parameter_value(v):
    """Python value → rcl_interfaces/ParameterValue (typed arrays for lists)."""
    pv = ParameterValue()
    if isinstance(v, bool):
        pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, v
    elif isinstance(v, int):
        pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, v
    elif isinstance(v, float):
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, v
    elif isinstance(v, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, v
    elif isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v) and v:
        pv.type, pv.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, list(v)
    elif isinstance(v, (list, tuple)):
        pv.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        pv.double_array_value = [float(x) for x in v]
    return pv


def _export_values(name, exp):
    """``<law>.state_space.*`` (A, B, C, D row-major, n, te, lead, inputs, output),
    ``<law>.sos.w`` / ``<law>.sos.y`` (rows of 6, flattened) and ``<law>.accuracy.<form>``
    (max deviation of Sd, Sc, Gc from the running law) of :mod:`rgpc_ros.core.export`."""
    from ..core.export import INPUTS, OUTPUT
    pre = f'{name}.state_space.'
    out = {pre + 'n': exp.order, pre + 'te': float(exp.te), pre + 'lead': int(exp.lead),
           pre + 'inputs': list(INPUTS), pre + 'output': OUTPUT}
    for key, m in (('A', exp.a), ('B', exp.b), ('C', exp.c), ('D', exp.d)):
        out[pre + key] = [float(x) for x in np.ravel(m)]
    for key, inp in (('w', INPUTS[0]), ('y', INPUTS[1])):
        out[f'{name}.sos.{key}'] = [float(x) for x in np.ravel(exp.sos[inp])]
    for form, acc in exp.accuracy.items():
        out[f'{name}.accuracy.{form}'] = float(acc['max'])
    return out


class DesignServer(Node):
    """See module docstring.  Constructor kwargs go to ``Node``."""

    def __init__(self, name='design_server', **kwargs):
        super().__init__(name, **kwargs)
        self._ready = False
        self.add_on_set_parameters_callback(self._on_set)
        parameters.declare_fields(self, DESIGN_FIELDS)
        self.version = 0
        self.values = {}               # name → python value served
        self.last_error = ''
        self.design = None
        self.pub = self.create_publisher(String, DESIGN, LATCHED_QOS)
        self.create_service(GetParameters, GET_LAW, self._on_get)
        self.create_service(Trigger, REDESIGN, self._on_redesign)
        self._ready = True
        try:
            self._commit(self._design(parameters.flat_params(self, DESIGN_FIELDS)))
        except RgpcError as exc:
            self.last_error = str(exc)
            self.get_logger().error(f'initial design failed, nothing served: {exc}')

    def _design(self, flat):
        t0 = time.perf_counter()
        d = design_all(validate(flat, strict=False))
        d.seconds['wall'] = time.perf_counter() - t0
        return d

    def _commit(self, d):
        values = {}
        for name, law in d.laws.items():
            spec = law.runtime_spec()
            for key, v in spec.items():
                values[f'{name}.{key}'] = v
            values[f'{name}.paper.R'] = [float(x) for x in law.R]
            values[f'{name}.paper.S'] = [float(x) for x in law.S]
            values[f'{name}.paper.T'] = [float(x) for x in law.T]
            g = law.info.get('gamma')
            if g is not None:
                values[f'{name}.gamma'] = float(g)
            values.update(_export_values(name, d.exports()[name]))
        self.version += 1
        values['version'] = self.version
        values['laws'] = list(d.laws)
        self.values = values
        self.design = d
        self.last_error = ''
        summary = {'version': self.version, 'laws': list(d.laws), 'failures': d.failures,
                   'gamma': {n: law.info.get('gamma') for n, law in d.laws.items()},
                   'seconds': round(d.seconds.get('wall', 0.0), 4)}
        self.pub.publish(String(data=json.dumps(summary)))
        self.get_logger().info(f'design {self.version} served in {summary["seconds"]} s')
        for name, why in d.failures.items():
            self.get_logger().warning(f'{name} not served: {why}')

    def _on_set(self, params):
        if not self._ready:
            return SetParametersResult(successful=True)
        flat = parameters.flat_params(self, DESIGN_FIELDS)
        for prm in params:
            if prm.name not in DESIGN_FIELDS:
                continue
            v = prm.value
            flat[prm.name] = [float(x) for x in v] if hasattr(v, '__len__') and \
                not isinstance(v, str) else v
        try:
            d = self._design(flat)
        except RgpcError as exc:
            self.last_error = str(exc)
            self.get_logger().warning(f'parameter change refused: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        self._commit(d)
        return SetParametersResult(successful=True)

    def _on_get(self, request, response):
        response.values = [to_parameter_value(self.values[n]) if n in self.values
                           else ParameterValue() for n in request.names]
        return response

    def _on_redesign(self, request, response):
        try:
            self._commit(self._design(parameters.flat_params(self, DESIGN_FIELDS)))
            response.success, response.message = True, f'design {self.version}'
        except RgpcError as exc:
            self.last_error = str(exc)
            response.success, response.message = False, str(exc)
        return response


def main(args=None):
    runtime.run([DesignServer], args)


if __name__ == '__main__':
    main()
