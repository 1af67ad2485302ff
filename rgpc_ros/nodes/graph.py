"""What the ROS graph says about a node's peers: whether a writer has matched the readers it
must reach before its first sample (a sample written before a match is never delivered)."""

import time

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

__all__ = ['wait_matched', 'can_match', 'full_name']


def full_name(info):
    """'/ns/node' of a graph endpoint (``TopicEndpointInfo``)."""
    return info.node_namespace.rstrip('/') + '/' + info.node_name


def can_match(writer_qos, reader_qos):
    """Whether a reader's durability and reliability can match a writer's: a transient-local
    reader never matches a volatile writer, a reliable reader never a best-effort one (the
    policies the loop's endpoints differ in; ``rclpy.qos.qos_check_compatible`` cannot be used
    on graph profiles, whose unset deadline reads as a deadline).  For readers seen in the
    graph (their profiles as the middleware reports them)."""
    if writer_qos.durability == DurabilityPolicy.VOLATILE and \
            reader_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        return False
    return not (writer_qos.reliability == ReliabilityPolicy.BEST_EFFORT and
                reader_qos.reliability == ReliabilityPolicy.RELIABLE)


def wait_matched(node, publisher, topic, peers_of=None, listeners_of=None, timeout=2.0):
    """Before a node's first sample on a volatile topic: wait (at most ``timeout`` s) until
    every node that publishes ``peers_of`` (the one that asked, e.g. the plant) shows a
    subscription on ``topic`` in this node's graph, and every subscription the graph shows
    there has matched ``publisher`` — a sample written before its writer matched a reader is
    never delivered to that reader.  Matching runs in the middleware's threads, so a short
    poll inside a callback is enough.  ``listeners_of``: every other node subscribing to that
    topic (a recorder of the loop) must show a subscription on ``topic`` too — but not the
    other writers of ``topic`` (another commander listens to the measurement, not to the
    commands: a take_over controller waited 10 s for it, its loop stalled; a node that writes
    the commands and reads them too may miss the first ones).  A subscription
    whose QoS can never match the publisher's (:func:`can_match`) is not waited for.  Returns
    whether that was reached."""
    t_end = time.monotonic() + timeout
    while True:
        subs = [i for i in node.get_subscriptions_info_by_topic(topic)
                if can_match(publisher.qos_profile, i.qos_profile)]
        have = {full_name(i) for i in subs}
        want = {full_name(i) for i in node.get_publishers_info_by_topic(peers_of)} \
            if peers_of else set()
        if listeners_of:
            want |= {full_name(i) for i in node.get_subscriptions_info_by_topic(listeners_of)} \
                - {full_name(i) for i in node.get_publishers_info_by_topic(topic)} \
                - {node.get_fully_qualified_name()}
        if (want <= have and publisher.get_subscription_count() >= len(subs)) \
                or time.monotonic() > t_end:
            return want <= have and publisher.get_subscription_count() >= len(subs)
        time.sleep(0.005)
