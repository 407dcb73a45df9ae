"""A node's log lines under a storm: one line per kind of message per period, the rest counted."""
from __future__ import annotations

import time

from bci_common.node import ThrottledLog, message_kind


class _Lines:
    """Collects what a logger was asked to print (the three severities the nodes use)."""

    def __init__(self):
        self.lines = []

    def error(self, m):
        self.lines.append(("error", m))

    def warning(self, m):
        self.lines.append(("warn", m))

    def info(self, m):
        self.lines.append(("info", m))


def test_messages_that_differ_only_in_numbers_are_one_kind():
    assert message_kind("no EEG window 1200..1449 (250 samples) in [0, 30000)") == \
        message_kind("no EEG window 51250..51499 (250 samples) in [21000, 51000)")
    assert message_kind("EEG gap before sample 10") != message_kind("EMG gap before sample 10")
    assert message_kind("latency 0.25 s, -3e-05 m") == "latency # s, # m"


def test_a_storm_of_one_kind_is_one_line_per_period_and_each_kind_gets_its_own():
    out = _Lines()
    log = ThrottledLog(out, period_s=0.2)
    for k in range(2000):  # a backlog of unmatched points, each with its own window
        log("warn", f"no EEG window {k * 50}..{k * 50 + 249} in the buffer: not accepted")
        log("error", f"/eeg/raw frame at sample {k}: 31 channels, expected 32")
    assert out.lines == [("warn", "no EEG window 0..249 in the buffer: not accepted"),
                         ("error", "/eeg/raw frame at sample 0: 31 channels, expected 32")]
    assert log.suppressed == 3998
    time.sleep(0.25)  # a period later the next one of a kind is printed again
    assert log("warn", "no EEG window 99..348 in the buffer: not accepted")
    assert log("info", "no EEG window 99..348 in the buffer: not accepted")  # another severity, another kind
    assert len(out.lines) == 4
