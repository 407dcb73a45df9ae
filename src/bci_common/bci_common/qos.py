"""QoS profiles of the graph's topics (see each package's README for which topic uses which)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["SIGNAL_QOS", "SIGNAL_PUB_QOS", "RESULT_QOS", "RESULT_SUB_QOS", "EVENT_QOS", "STATE_QOS", "CLOCK_QOS",
           "QOS_DESCRIPTIONS"]

#: Signal streams (/eeg/raw, /emg/raw, /kinematics/true, /sensors/grasp), for subscriptions: reliable and
#: keep-all, so a subscriber that is slower than the source loses nothing: samples wait in its queue, and
#: when that is full (Fast DDS: 5000 chunks) it refuses more, which holds back a replay played as fast as
#: possible until the subscriber catches up (a keep-last queue would drop the oldest chunks instead).
SIGNAL_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_ALL)
#: Signal streams, for the sources' publishers: reliable, keep-last 2000 chunks (40 s of EEG at 20 ms a
# : chunk at 1x; the replay's chunks grow with its speed, so about 40 s of wall time) kept for retransmission. A live source
# never blocks on a stuck subscriber; the replay, played as
#: fast as possible, waits for acknowledgements well before 2000 chunks are in flight.
SIGNAL_PUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                            history=HistoryPolicy.KEEP_LAST, depth=2000)
#: Derived per-window outputs (/decoder/hand, /copilot/verdict, /copilot/target, ...), for publishers:
#: reliable, keep last 1000 (2 s of windows at 50x kept for retransmission).
RESULT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST, depth=1000)
#: The same outputs, for subscriptions: keep last 20000 (20 s of windows at 100x, 2000 s at 1x; a few
#: MB), memory used only while the subscriber is behind. A copilot on a saturated machine falls thousands
#: of points behind the decoder at a fast replay: at depth 1000 its queue dropped the oldest at 50x
#: (47-1581 of the whole stand-in's 11862 points in a run), at 5000 it dropped 2497 at 100x once it judged
#: every point (max_backlog_s); at 20000 it takes them all once it catches up.
RESULT_SUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                            history=HistoryPolicy.KEEP_LAST, depth=20000)
#: /trial/events: reliable, and latched (transient local) so a late joiner gets the recent events.
EVENT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                       history=HistoryPolicy.KEEP_LAST, depth=100)
#: State streams (/joint_states, /arm/ee_pose, /diagnostics): latest value matters.
STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                       history=HistoryPolicy.KEEP_LAST, depth=50)
#: /clock: reliable (works with best-effort and reliable subscribers), the latest value matters.
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                       history=HistoryPolicy.KEEP_LAST, depth=10)

#: The profiles in words, for the READMEs' topic tables.
QOS_DESCRIPTIONS = {
    "SIGNAL_QOS": "reliable, volatile, keep all",
    "SIGNAL_PUB_QOS": "reliable, volatile, keep last 2000",
    "RESULT_QOS": "reliable, volatile, keep last 1000",
    "RESULT_SUB_QOS": "reliable, volatile, keep last 5000",
    "EVENT_QOS": "reliable, transient local, keep last 100",
    "STATE_QOS": "reliable, volatile, keep last 50",
    "CLOCK_QOS": "reliable, volatile, keep last 10",
}
