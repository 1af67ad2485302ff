"""What every rgpc node shares: local-only discovery, QoS by name, topic names, parameter
declaration from the one table in :mod:`rgpc_ros.core.config`, message helpers and the
``main`` wrapper."""

import math
import os

#: Domain used by the node entry points when ROS_DOMAIN_ID is not set (README: "Domains").
DEFAULT_DOMAIN_ID = '42'


def ensure_local_discovery():
    """Keep DDS discovery on this machine unless the user explicitly chose otherwise.

    Must run before ``rclpy.init``.  ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST and
    ROS_DOMAIN_ID to :data:`DEFAULT_DOMAIN_ID`; values already in the environment win (that is
    how a multi-machine user opts out, see the README).
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', DEFAULT_DOMAIN_ID)


ensure_local_discovery()

from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,  # noqa: E402
                                ParameterDescriptor, ParameterType)

from ..core.config import FIELD_BY_NAME  # noqa: E402

# -- topics and services (README: "Topics, services, parameters") ---------------------------
MEASUREMENT = '/rgpc/measurement'     #: sensor_msgs/JointState, plant → controller
COMMAND = '/rgpc/command'             #: sensor_msgs/JointState, controller → plant
DISTURBANCE = '/rgpc/disturbance'     #: sensor_msgs/JointState, disturbance → plant
TICK = '/rgpc/tick'                   #: std_msgs/Header, plant → disturbance (sample clock)
DIAGNOSTICS = '/rgpc/diagnostics'     #: diagnostic_msgs/DiagnosticArray
DESIGN = '/rgpc/design'               #: std_msgs/String (JSON summary), latched
GET_LAW = '/rgpc/get_law'             #: rcl_interfaces/srv/GetParameters
REDESIGN = '/rgpc/redesign'           #: std_srvs/Trigger

#: joint names inside the JointState messages
Y_MEASURED, Y_TRUE, ACTUATOR = 'actuator_measured', 'actuator_true', 'actuator'
D_NAME, ETA_NAME = 'load_disturbance', 'measurement_noise'

# -- QoS, defined once by name ---------------------------------------------------------------
#: Samples of the loop: nothing may be dropped or overwritten unread.  Reliable + keep-all: a
#: sample stays in the writer until every matched reader has acknowledged it, so a lagging
#: subscriber (the recorder under load) slows the publisher instead of losing samples; Fast
#: DDS bounds the queue by its resource limits (5000 samples by default), beyond which a
#: publish blocks (README: "Recording and replay").  ``depth`` is unused under keep-all.
LOOP_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_ALL, durability=DurabilityPolicy.VOLATILE)
#: Disturbance samples, published ahead of the loop in windows: the same guarantee.
WINDOW_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_ALL, durability=DurabilityPolicy.VOLATILE)
#: The current design: late joiners must get the last one.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

_TYPES = {'double': Parameter.Type.DOUBLE, 'integer': Parameter.Type.INTEGER,
          'string': Parameter.Type.STRING, 'bool': Parameter.Type.BOOL,
          'double_array': Parameter.Type.DOUBLE_ARRAY}


def descriptor(field, read_only=False):
    """ParameterDescriptor carrying the field's meaning and range (rclpy enforces ranges)."""
    desc = ParameterDescriptor(name=field.name, description=field.description,
                               read_only=read_only)
    desc.type = {'double': ParameterType.PARAMETER_DOUBLE,
                 'integer': ParameterType.PARAMETER_INTEGER,
                 'string': ParameterType.PARAMETER_STRING,
                 'bool': ParameterType.PARAMETER_BOOL,
                 'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY}[field.kind]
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


def flat_params(node, names):
    """Current values of ``names`` as a flat dict (unset arrays → [])."""
    from rclpy.exceptions import ParameterUninitializedException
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


def fields_with_prefix(*prefixes):
    return [n for n in FIELD_BY_NAME if any(n.startswith(p) for p in prefixes)]


def stamp_of(k, te):
    """builtin_interfaces/Time of sample k (exact in nanoseconds)."""
    from builtin_interfaces.msg import Time
    ns = int(round(k * te * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def sample_of(stamp, te):
    """Sample index of a stamp."""
    return int(round((stamp.sec + stamp.nanosec * 1e-9) / te))


def wait_matched(node, publisher, topic, peers_of=None, timeout=2.0):
    """Before a node's first sample on a volatile topic: wait (at most ``timeout`` s) until
    every node that publishes ``peers_of`` (the one that asked, e.g. the plant) shows a
    subscription on ``topic`` in this node's graph, and every subscription the graph shows
    there has matched ``publisher`` — a sample written before its writer matched a reader is
    never delivered to that reader.  Matching runs in the middleware's threads, so a short
    poll inside a callback is enough.  Returns whether that was reached."""
    import time

    def name(info):
        return (info.node_namespace.rstrip('/') + '/' + info.node_name)

    t_end = time.monotonic() + timeout
    while True:
        subs = node.get_subscriptions_info_by_topic(topic)
        have = {name(i) for i in subs}
        want = {name(i) for i in node.get_publishers_info_by_topic(peers_of)} \
            if peers_of else set()
        if (want <= have and publisher.get_subscription_count() >= len(subs)) \
                or time.monotonic() > t_end:
            return want <= have and publisher.get_subscription_count() >= len(subs)
        time.sleep(0.005)


def make_executor(kind='events'):
    """The executor the loop runs on: rclpy's EventsExecutor (fastest here) or single-threaded."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


def spin_while_ok(executor, until=None, context=None):
    """Spin until the context shuts down (Ctrl-C, SIGTERM) or ``until()`` is true.

    rclpy's EventsExecutor.spin() does not return after shutdown on Jazzy (it keeps one core
    busy and ignores SIGTERM, seen here), so every node spins with bounded spin_once calls.
    """
    import rclpy
    while rclpy.ok(context=context) and not (until and until()):
        try:
            executor.spin_once(timeout_sec=0.1)
        except Exception:  # noqa: BLE001
            # SIGTERM/Ctrl-C shut the context down under a running callback (its publish
            # fails): that is a shutdown, not an error.  Anything else is raised.
            if rclpy.ok(context=context):
                raise
            break


def run(node_factories, args=None, executor='events'):
    """Start rclpy, build the nodes, spin until Ctrl-C/SIGTERM, then shut down cleanly."""
    import rclpy
    rclpy.init(args=args)
    nodes = []
    ex = None
    try:
        nodes = [f() for f in node_factories]
        ex = make_executor(executor)
        for n in nodes:
            ex.add_node(n)
        spin_while_ok(ex)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        shutdown(nodes, ex)
        rclpy.try_shutdown()


def shutdown(nodes, executor=None):
    """Close (recorders finish their file), destroy every node, shut the executor down."""
    for n in nodes:
        close = getattr(n, 'close', None)
        if close:
            close()
        n.destroy_node()
    if executor is not None:
        executor.shutdown()
