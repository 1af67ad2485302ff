"""The per-sample JointState messages as bytes (see :mod:`rgpc_ros.cdr`): subscribed raw,
read with the fast decoder, and through rclpy's deserializer when that one does not take
them (another CDR encoding): either way the node gets an object with the message's fields."""

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ..cdr import CdrError, JointStateLayout, decode_joint_state

__all__ = ['JointStateLayout', 'joint_state']


def joint_state(data):
    """The JointState in ``data`` (CDR bytes of a raw subscription)."""
    try:
        return decode_joint_state(data)
    except CdrError:
        return deserialize_message(data, JointState)
