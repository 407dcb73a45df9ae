"""The writer- and reader-side match counts the nodes put on /diagnostics (bci_common.matching), over real DDS:
a subscriber in another process is counted once its publisher has matched it, and a second one raises
the total even while the first is still counted (a killed node's reader lingers until its lease ends)."""
from __future__ import annotations

import sys
import time

import pytest

from bci_common.matching import MATCHED_BY_KEY_PREFIX, parse_matched

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

_SUBSCRIBER = """
import os, sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node("match_probe_sub")
n.create_subscription(String, "probe/topic", lambda m: None, 10)
print("up", flush=True)
t = time.monotonic()
while time.monotonic() - t < 300 and not os.path.exists(sys.argv[1]):
    rclpy.spin_once(n, timeout_sec=0.05)
n.destroy_node(); rclpy.shutdown()
"""


def _start_subscriber(procs, name, stop_file):
    """A subscriber in its own process, until `stop_file` exists (then it leaves cleanly)."""
    return procs.start(name, [sys.executable, "-c", _SUBSCRIBER, str(stop_file)])


def _why(procs, name) -> str:
    """What a subscriber process said, if it ended (a crash instead of a missed match)."""
    proc = procs.group.procs[name].popen
    if proc.poll() is None:
        return "subscriber still running"
    return f"subscriber exited {proc.returncode}: {procs.text(name)[-2000:]}"


def _spin_until(node, pred, timeout_s):
    import rclpy

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not pred():
        rclpy.spin_once(node, timeout_sec=0.05)
    return pred()


def test_a_publisher_reports_the_subscriptions_it_has_matched_itself(node_processes, tmp_path):
    import rclpy
    from std_msgs.msg import String

    from bci_common.matching import EndpointMatches

    rclpy.init()
    try:
        node = rclpy.create_node("match_probe_pub")
        m = EndpointMatches()
        pub = m.publisher(node, String, "probe/topic", 10)
        m.subscription(node, String, "probe/topic", lambda msg: None, 10)
        assert pub.topic_name == "/probe/topic"
        # its own subscription in the same process: matched on both sides
        assert _spin_until(node, lambda: m.counts()["/probe/topic"] == (1, 1), 20), m.counts()
        assert _spin_until(node, lambda: m.subscription_counts()["/probe/topic"] == (1, 1), 20)
        procs = node_processes
        _start_subscriber(procs, "long_sub", tmp_path / "stop_long")
        try:
            assert _spin_until(node, lambda: m.counts()["/probe/topic"] == (2, 2), 60), (m.counts(),
                                                                                       _why(procs, "long_sub"))
            _start_subscriber(procs, "short_sub", tmp_path / "stop_short")
            assert _spin_until(node, lambda: m.counts()["/probe/topic"] == (3, 3), 60), (m.counts(),
                                                                                       _why(procs, "short_sub"))
            (tmp_path / "stop_short").touch()
            procs.wait("short_sub", 60)
            # the one that left is no longer matched; the total still counts it
            assert _spin_until(node, lambda: m.counts()["/probe/topic"] == (2, 3), 30), (m.counts(),
                                                                                       _why(procs, "long_sub"))
        finally:
            procs.stop()
        d = m.diagnostics()
        assert parse_matched(d) == {"/probe/topic": m.counts()["/probe/topic"]}
        assert parse_matched(d, MATCHED_BY_KEY_PREFIX) == {"/probe/topic": (1, 1)}
        node.destroy_node()
    finally:
        rclpy.shutdown()


def test_parse_matched_skips_what_is_not_a_count():
    values = {"matched /a": "2/5", "matched /b": "n/a", "matched_by /a": "1/1", "windows": "12"}
    assert parse_matched(values) == {"/a": (2, 5)}
    assert parse_matched(values, MATCHED_BY_KEY_PREFIX) == {"/a": (1, 1)}
