"""The per-sample JointState messages as bytes (see :mod:`rgpc_ros.cdr`): subscribed raw,
read with the fast decoder, and through rclpy's deserializer when that one does not take
them (another CDR encoding): either way the node gets an object with the message's fields."""

import functools

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ..cdr import CdrError, JointStateLayout, decode_joint_state
from ..interface import ACTUATOR, Y_MEASURED, Y_TRUE

__all__ = ['MEASUREMENT_LAYOUT', 'COMMAND_LAYOUT', 'command_layout', 'joint_state']

#: /rgpc/measurement as the plant sends it (interface table): frame 'actuator'
MEASUREMENT_LAYOUT = JointStateLayout([Y_MEASURED, Y_TRUE], 'actuator', n_position=2,
                                      n_effort=2)


@functools.lru_cache(maxsize=8)
def command_layout(identity=''):
    """/rgpc/command as a commander sends it: ``identity`` in header.frame_id
    (:mod:`rgpc_ros.nodes.commander`), position [w], effort [u]."""
    return JointStateLayout([ACTUATOR], identity, n_position=1, n_effort=1)


#: /rgpc/command without a commander identity (a rig's own publisher)
COMMAND_LAYOUT = command_layout('')


def joint_state(data, layout=None):
    """The JointState in ``data`` (CDR bytes of a raw subscription), or None when the bytes
    are no JointState at all (truncated, another type, garbage: the caller refuses them as
    ``malformed``); ``layout``: the JointStateLayout the loop's own publisher packs it with
    (read fastest)."""
    if layout is not None:
        msg = layout.unpack(data)
        if msg is not None:
            return msg
    try:
        return decode_joint_state(data)
    except CdrError:
        pass
    try:
        return deserialize_message(bytes(data), JointState)
    except Exception:  # noqa: BLE001 - rclpy raises RMWError (a RuntimeError) for bad CDR
        return None
