"""What the runner waits for before it starts the replay or resumes it after a restart: the endpoints'
own matches as the nodes report them on /diagnostics (run_pipeline._unmatched_endpoints), read by the
real monitor node from real DiagnosticArray messages."""
from __future__ import annotations

import pytest

from pipeline.supervision import _our_subscriptions, _unmatched_endpoints

pytestmark = pytest.mark.ros


@pytest.fixture
def monitor(ros_domain):
    import rclpy

    from pipeline.monitor import PipelineMonitor

    rclpy.init()
    node = PipelineMonitor()
    yield node
    node.destroy_node()
    rclpy.shutdown()


def _report(monitor, status: str, values: dict) -> None:
    """A node's /diagnostics as the monitor receives it."""
    from bci_common.diagnostics import diagnostic_array

    monitor._on_diag(diagnostic_array(monitor, status, values))


def test_the_start_waits_for_every_writer_to_match_the_graphs_subscriptions(monitor):
    import time

    import rclpy
    from bci_interfaces.msg import NeuroFrame

    from bci_common.qos import SIGNAL_PUB_QOS

    want = {"/eeg/raw": {"pipeline_monitor"}}
    # the monitor's own /eeg/raw subscription is in the graph: the source's writer must count it
    assert _our_subscriptions(monitor, "/eeg/raw") == 1
    assert "no matches yet" in _unmatched_endpoints(monitor, want)["/eeg/raw"]
    # no publisher yet: the monitor's own reader has matched none, whatever the source reports
    why = _unmatched_endpoints(monitor, want, require_reports=False)["/eeg/raw"]
    assert why == "the monitor's reader has matched no publisher"
    src = rclpy.create_node("test_source")
    src.create_publisher(NeuroFrame, "/eeg/raw", SIGNAL_PUB_QOS)
    deadline = time.monotonic() + 30
    while (monitor.reader_matches("/eeg/raw") or (0, 0))[0] < 1 and time.monotonic() < deadline:
        rclpy.spin_once(monitor, timeout_sec=0.05)
    assert monitor.reader_matches("/eeg/raw") == (1, 1)
    # a publisher of a user's own that reports nothing is not waited for once the grace is over
    assert _unmatched_endpoints(monitor, want, require_reports=False) == {}
    _report(monitor, "eeg_source_node: replay", {"matched /eeg/raw": "0/0"})
    why = _unmatched_endpoints(monitor, want, require_reports=False)["/eeg/raw"]
    assert "eeg_source_node: replay's writer has 0 of 1" in why
    _report(monitor, "eeg_source_node: replay", {"matched /eeg/raw": "1/1"})
    assert _unmatched_endpoints(monitor, want) == {}
    src.destroy_node()


def test_a_restarted_node_is_back_only_with_its_own_endpoints_matched(monitor):
    own = {"/decoder/hand": None, "/copilot/verdict": None}
    assert _unmatched_endpoints(monitor, own, node="copilot_node") == {"*": "no /diagnostics from copilot_node yet"}
    _report(monitor, "copilot_node", {"matched_by /decoder/hand": "0/0", "matched /copilot/verdict": "0/0"})
    why = _unmatched_endpoints(monitor, own, node="copilot_node")
    assert "copilot_node's reader has matched no publisher" in why["/decoder/hand"]
    assert "copilot_node's writer has 0 of 1" in why["/copilot/verdict"]  # the monitor's verdict reader
    _report(monitor, "copilot_node", {"matched_by /decoder/hand": "1/1", "matched /copilot/verdict": "1/1"})
    assert _unmatched_endpoints(monitor, own, node="copilot_node") == {}
