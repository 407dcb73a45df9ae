"""The writer side of a node's matches: which subscriptions its publishers deliver to, for /diagnostics.

What the ROS graph shows (``ros2 topic info -v``, ``get_subscriptions_info_by_topic``) is each
participant's announcement; that a publisher has matched a new subscription is a separate step of DDS
discovery, done by the publisher's own participant, and messages it publishes before that step never
reach the new subscription (volatile durability). A restarted copilot may be in the graph a second or
more before the decoder's writer delivers to it. So the nodes of the data path put their publishers'
own match counts on /diagnostics, under the key ``matched <topic>`` with the value ``current/total``
(subscriptions matched now / ever matched), and their subscriptions' under ``matched_by <topic>``
(publishers the node's reader has matched: it drops what comes from a writer it has not matched yet),
and the runner waits on those numbers.
"""
from __future__ import annotations

import threading

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

__all__ = ["EndpointMatches", "MATCHED_KEY_PREFIX", "MATCHED_BY_KEY_PREFIX", "parse_matched"]

#: /diagnostics key prefix: ``matched /decoder/hand`` = ``"2/3"``
MATCHED_KEY_PREFIX = "matched "
#: /diagnostics key prefix of a subscription's matched publishers: ``matched_by /decoder/hand`` = ``"1/2"``
MATCHED_BY_KEY_PREFIX = "matched_by "


class EndpointMatches:
    """Match counts of a node's publishers (writer side) and subscriptions (reader side), from their matched events.

    ``pub = matches.publisher(node, T, topic, qos)`` instead of ``node.create_publisher``, then
    ``values.update(matches.diagnostics())`` in the node's /diagnostics.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._counts: dict[str, tuple[int, int]] = {}
        self._sub_counts: dict[str, tuple[int, int]] = {}

    def publisher(self, node, msg_type, topic: str, qos):
        """``node.create_publisher(msg_type, topic, qos)`` whose matches are counted under its resolved
        topic name (the namespace and remappings applied, as the graph shows it)."""
        name: list[str] = []

        def on_matched(info) -> None:  # runs in the node's executor, after the publisher exists
            with self._lock:
                self._counts[name[0]] = (int(info.current_count), int(info.total_count))

        pub = node.create_publisher(msg_type, topic, qos, event_callbacks=PublisherEventCallbacks(matched=on_matched))
        name.append(pub.topic_name)
        with self._lock:
            self._counts.setdefault(pub.topic_name, (0, 0))
        return pub

    def subscription(self, node, msg_type, topic: str, callback, qos):
        """``node.create_subscription(msg_type, topic, callback, qos)`` whose matched publishers are counted
        (reader side) under its resolved topic name."""
        name: list[str] = []

        def on_matched(info) -> None:
            with self._lock:
                self._sub_counts[name[0]] = (int(info.current_count), int(info.total_count))

        sub = node.create_subscription(msg_type, topic, callback, qos,
                                       event_callbacks=SubscriptionEventCallbacks(matched=on_matched))
        name.append(sub.topic_name)
        with self._lock:
            self._sub_counts.setdefault(sub.topic_name, (0, 0))
        return sub

    def counts(self) -> dict[str, tuple[int, int]]:
        """topic -> (current, total) matched subscriptions."""
        with self._lock:
            return dict(self._counts)

    def subscription_counts(self) -> dict[str, tuple[int, int]]:
        """topic -> (current, total) publishers matched by the node's subscription on it."""
        with self._lock:
            return dict(self._sub_counts)

    def diagnostics(self) -> dict[str, str]:
        """The /diagnostics key/values: ``matched <topic>`` (publishers) and ``matched_by <topic>``
        (subscriptions) -> ``current/total``."""
        with self._lock:
            pubs, subs = dict(self._counts), dict(self._sub_counts)
        out = {f"{MATCHED_KEY_PREFIX}{t}": f"{c}/{n}" for t, (c, n) in sorted(pubs.items())}
        out.update({f"{MATCHED_BY_KEY_PREFIX}{t}": f"{c}/{n}" for t, (c, n) in sorted(subs.items())})
        return out


def parse_matched(values: dict, prefix: str = MATCHED_KEY_PREFIX) -> dict[str, tuple[int, int]]:
    """The ``matched <topic>`` entries (or another prefix's) of one /diagnostics status ->
    {topic: (current, total)}."""
    out = {}
    for key, value in values.items():
        if not key.startswith(prefix):
            continue
        try:
            cur, tot = (int(x) for x in str(value).split("/"))
        except ValueError:
            continue
        out[key[len(prefix):]] = (cur, tot)
    return out
