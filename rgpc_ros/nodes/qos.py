"""QoS of every rgpc topic, defined once by name, and the one way to pick a profile.

The loop's per-sample topics (measurement, command) are decided per mode, on purpose
(:func:`loop_qos`, doc/multi-host.md): lock-step needs every sample, in order, so writers and
readers are reliable keep-all; real time needs the newest sample, so the loop's readers are
best effort keep-last :data:`REAL_TIME_DEPTH` (a backlog — a partition, a frozen peer — is never
queued for them, and one lost datagram never holds back the samples behind it until a
heartbeat repairs it), while the writers stay reliable keep-last :data:`REAL_TIME_HISTORY`,
so that a recorder (reliable) is repaired what it missed and the writer never blocks."""

import yaml
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..interface import LATCHED_TOPICS

__all__ = ['LOOP_QOS', 'WINDOW_QOS', 'LATCHED_QOS', 'RECORD_DEPTH', 'REAL_TIME_DEPTH',
           'REAL_TIME_HISTORY', 'loop_qos', 'qos_for', 'offered_is_latched']

#: Samples of the loop: nothing may be dropped or overwritten unread.  Reliable + keep-all: a
#: sample stays in the writer until every matched reader has acknowledged it, so a lagging
#: subscriber (the recorder under load) slows the publisher instead of losing samples; Fast
#: DDS bounds the queue by its resource limits (5000 samples by default), beyond which a
#: publish blocks (doc/recording.md).  ``depth`` is unused under keep-all.
LOOP_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_ALL, durability=DurabilityPolicy.VOLATILE)
#: Real time: samples a loop reader (controller, plant) holds untaken — the newest second of
#: them: the controller answers only the newest and learns from the others (counted stale); a
#: flood of copies from a foreign publisher must not push the plant's own samples out before
#: the reader takes them (a depth of 4 lost most of them to 20 000 copies, and a lost sample
#: is one the laws can only guess)
REAL_TIME_DEPTH = 100
#: Real time: samples a loop writer keeps for its reliable readers (a recorder) to repair —
#: 10 s at Te = 10 ms; beyond that the oldest is overwritten, never waited for
REAL_TIME_HISTORY = 1000
_REAL_TIME_READER = QoSProfile(depth=REAL_TIME_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                               history=HistoryPolicy.KEEP_LAST,
                               durability=DurabilityPolicy.VOLATILE)
_REAL_TIME_WRITER = QoSProfile(depth=REAL_TIME_HISTORY, reliability=ReliabilityPolicy.RELIABLE,
                               history=HistoryPolicy.KEEP_LAST,
                               durability=DurabilityPolicy.VOLATILE)
#: Disturbance samples, published ahead of the loop in windows: the same guarantee.
WINDOW_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_ALL, durability=DurabilityPolicy.VOLATILE)
#: The current design: late joiners must get the last one.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Queue depth of the recorder's subscriptions and the player's publishers.
RECORD_DEPTH = 1000


def loop_qos(mode, reader):
    """The profile of a loop endpoint on /rgpc/measurement or /rgpc/command in ``mode``
    ('lock_step': :data:`LOOP_QOS` both ways; 'real_time': best effort keep-last
    :data:`REAL_TIME_DEPTH` for a ``reader``, reliable keep-last :data:`REAL_TIME_HISTORY` for
    a writer)."""
    if mode != 'real_time':
        return LOOP_QOS
    return _REAL_TIME_READER if reader else _REAL_TIME_WRITER


def qos_for(topic=None, latched=None):
    """The profile a recorder subscribes with / a player publishes with on ``topic``:
    :data:`LATCHED_QOS` for a latched topic (by name, or ``latched=True`` when the recording
    says so), otherwise reliable keep-last :data:`RECORD_DEPTH`."""
    if latched is None:
        latched = topic in LATCHED_TOPICS
    if latched:
        return LATCHED_QOS
    return QoSProfile(depth=RECORD_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_ALL, durability=DurabilityPolicy.VOLATILE)


def offered_is_latched(offered_qos_profiles):
    """Whether a channel's rosbag2 ``offered_qos_profiles`` YAML offers transient-local
    durability (integer enum 1, rosbag2 metadata version 8)."""
    try:
        profiles = yaml.safe_load(offered_qos_profiles or '') or []
    except yaml.YAMLError:
        return False
    return any(isinstance(p, dict) and p.get('durability') in (1, 'transient_local')
               for p in profiles)
