"""The loop's ROS interface, in one place and without rclpy: topic and service names, the
joint names inside the messages, what each message carries, and sample index ↔ stamp.

Every message of the loop is stamped with its sample: sample k is stamped k·Te seconds of
the loop's time (exact in integer nanoseconds), so any reader — a node, ``rgpc replay``,
Foxglove — aligns the signals by stamp.  Message layout (doc/ros-interface.md: "Topics, services,
parameters"):

========================  =======================  =========================================
topic                     type                     fields
========================  =======================  =========================================
``/rgpc/measurement``     sensor_msgs/JointState   name [Y_MEASURED, Y_TRUE]; position [y_m, y];
                                                   effort [u(k−1), u(k−1)] (held by the actuator)
``/rgpc/command``         sensor_msgs/JointState   name [ACTUATOR]; position [w(k)]; effort [u(k)]
``/rgpc/disturbance``     sensor_msgs/JointState   a window of n ≥ 1 samples from the stamp's k:
                                                   name [D_NAME, ETA_NAME] × n; position
                                                   [d(k), η(k), d(k+1), η(k+1), …]
``/rgpc/tick``            std_msgs/Header          stamp of sample k (the plant's sample clock,
                                                   every ``tick_every`` samples)
``/clock``                rosgraph_msgs/Clock      the loop's time (lock-step, every
                                                   ``clock_every`` samples)
``/rgpc/diagnostics``     diagnostic_msgs/         the nodes' counters
                          DiagnosticArray
``/rgpc/design``          std_msgs/String          JSON summary of the served design (latched)
========================  =======================  =========================================
"""

__all__ = ['MEASUREMENT', 'COMMAND', 'DISTURBANCE', 'TICK', 'CLOCK', 'DIAGNOSTICS', 'DESIGN',
           'GET_LAW', 'REDESIGN', 'PARAMETER_EVENTS', 'Y_MEASURED', 'Y_TRUE', 'ACTUATOR',
           'D_NAME', 'ETA_NAME', 'PLANT_STATUS', 'PLANT_HOLDER_KEY', 'TOPIC_TYPES',
           'LATCHED_TOPICS', 'STAMPED_TYPES',
           'stamp_ns', 'stamp_parts', 'sample_of_ns', 'stamp_of', 'set_stamp', 'sample_of']

# -- topics and services -----------------------------------------------------------------------
MEASUREMENT = '/rgpc/measurement'     #: plant → controller
COMMAND = '/rgpc/command'             #: controller → plant
DISTURBANCE = '/rgpc/disturbance'     #: disturbance → plant
TICK = '/rgpc/tick'                   #: plant → disturbance (sample clock)
CLOCK = '/clock'                      #: plant → everyone (lock-step time)
DIAGNOSTICS = '/rgpc/diagnostics'     #: nodes → operators
DESIGN = '/rgpc/design'               #: design server → controller, latched
PARAMETER_EVENTS = '/parameter_events'
GET_LAW = '/rgpc/get_law'             #: rcl_interfaces/srv/GetParameters
REDESIGN = '/rgpc/redesign'           #: std_srvs/srv/Trigger
#: the plant's DiagnosticStatus on /rgpc/diagnostics, and its key naming the commander that
#: holds the actuator (a controller reads it before it joins)
PLANT_STATUS, PLANT_HOLDER_KEY = 'rgpc/plant', 'commander'

# -- joint names inside the JointState messages ------------------------------------------------
Y_MEASURED, Y_TRUE, ACTUATOR = 'actuator_measured', 'actuator_true', 'actuator'
D_NAME, ETA_NAME = 'load_disturbance', 'measurement_noise'

#: topic → message type of everything the loop publishes (what the recorder takes by default)
TOPIC_TYPES = {
    MEASUREMENT: 'sensor_msgs/msg/JointState',
    COMMAND: 'sensor_msgs/msg/JointState',
    DISTURBANCE: 'sensor_msgs/msg/JointState',
    TICK: 'std_msgs/msg/Header',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    DESIGN: 'std_msgs/msg/String',
    PARAMETER_EVENTS: 'rcl_interfaces/msg/ParameterEvent',
}
#: topics whose last message a late joiner gets (transient local)
LATCHED_TOPICS = frozenset({DESIGN})
#: types whose serialized form starts with a builtin_interfaces/Time stamp
STAMPED_TYPES = frozenset({'sensor_msgs/msg/JointState', 'std_msgs/msg/Header',
                           'rosgraph_msgs/msg/Clock', 'diagnostic_msgs/msg/DiagnosticArray',
                           'rcl_interfaces/msg/ParameterEvent'})

_NS = 1_000_000_000


def stamp_ns(k, te):
    """Stamp of sample ``k`` in integer nanoseconds (k·Te, rounded once)."""
    return int(round(k * te * _NS))


def sample_of_ns(ns, te):
    """Sample index of a stamp given in nanoseconds (nearest sample)."""
    return int(round(ns / (te * _NS)))


def stamp_parts(k, te):
    """(sec, nanosec) of the stamp of sample ``k``."""
    return divmod(stamp_ns(k, te), _NS)


def stamp_of(k, te):
    """builtin_interfaces/Time of sample ``k`` (exact in nanoseconds)."""
    from builtin_interfaces.msg import Time
    sec, nanosec = stamp_parts(k, te)
    return Time(sec=sec, nanosec=nanosec)


def set_stamp(stamp, k, te):
    """Write the stamp of sample ``k`` into an existing builtin_interfaces/Time (the nodes'
    per-sample path: no message built)."""
    stamp.sec, stamp.nanosec = stamp_parts(k, te)


def sample_of(stamp, te):
    """Sample index of a stamp (anything with ``sec`` and ``nanosec``)."""
    return sample_of_ns(stamp.sec * _NS + stamp.nanosec, te)
