"""pipeline_monitor: the run's own rclpy node. Watches the graph come up and records what it produced.

It subscribes to the graph's outputs (and the true kinematics), so run_pipeline.py can report online
accuracy, the copilot's retained fraction, latency and counters without touching any other node. Each
decoded point, verdict and true-hand sample goes to a file as it comes (pipeline.window_record, in
``record_dir``), not to a list in memory: the monitor's memory stays flat over a run of any length.
"""
from __future__ import annotations

import collections
import shutil
import tempfile
import threading
import time
from pathlib import Path
from dataclasses import dataclass, field

import numpy as np
import rclpy
from bci_interfaces.msg import CopilotVerdict, HandEstimate, NeuroFrame, TrialEvent
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.node import Node

from bci_common.graph import DATASET_FRAME, ROBOT_BASE_FRAME
from bci_common.matching import EndpointMatches
from bci_common.stream_lock import GateSet, HandGate, StreamGate, graph_publishers
from bci_common.validation import check_point
from bci_common.ros_common import (EVENT_QOS, RESULT_SUB_QOS, SIGNAL_QOS, STATE_QOS, time_msg_to_ns)

from .sample_table import SampleTable
from .window_record import WindowRecord

MIDPOINT_CHANNELS = (("Px2", "Px3"), ("Py2", "Py3"), ("Pz2", "Pz3"))
#: windows whose verdicts the monitor remembers, to skip one judged again after a restart (a restart
#: resends at most the source's history, 30 s: 300 windows at 10 per second)
VERDICT_WINDOWS_KEPT = 4096


class RecentSet:
    """A set of the last `size` items added (older ones forgotten): constant memory over any run."""

    def __init__(self, size: int):
        self._items: set = set()
        self._order: collections.deque = collections.deque()
        self._size = int(size)

    def __contains__(self, item) -> bool:
        return item in self._items

    def clear(self) -> None:
        self._items.clear()
        self._order.clear()

    def add(self, item) -> None:
        if item in self._items:
            return
        self._items.add(item)
        self._order.append(item)
        if len(self._order) > self._size:
            self._items.discard(self._order.popleft())


@dataclass
class Recording:
    """Everything the monitor saw, as plain arrays and lists (thread-safe snapshot via copy())."""

    eeg_samples: int = 0
    eeg_chunks: int = 0
    eeg_gaps: int = 0
    eeg_next_sample: int | None = None
    eeg_segments: list = field(default_factory=list)      # contiguous stretches [first_sample, end_sample)
    eeg_samples_lost: int = 0                             # samples skipped by forward jumps of first_sample
    eeg_gap_wall_s: list = field(default_factory=list)    # (wall s of the last chunk before, of the first after)
    last_eeg_wall_s: float | None = None
    eeg_longest_silence_s: tuple = (0.0, None)            # (longest s between two chunks' arrival, wall s it ended)
    # in a snapshot (while the monitor runs they are in its WindowRecord's files, not here):
    true_mid: SampleTable = field(default_factory=SampleTable)  # EEG sample index -> (x, y, z) m
    hands: list = field(default_factory=list)             # one dict per /decoder/hand (HAND_FIELDS)
    verdicts: list = field(default_factory=list)          # one dict per /copilot/verdict (VERDICT_FIELDS)
    targets: int = 0
    diagnostics: dict = field(default_factory=dict)       # status name -> {key: value}
    diagnostics_level: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    first_wall_s: float | None = None


# what the monitor records of each /decoder/hand and /copilot/verdict (a row of pipeline.window_record's
# HAND_DTYPE and VERDICT_DTYPE, in this order)
HAND_FIELDS = ("last", "delay_s", "mid", "index", "thumb", "latency_s", "stamp_ns", "source_wall_ns", "recv_wall_ns",
               "batch_size")
VERDICT_FIELDS = ("last", "state", "state_name", "classifier_state", "confidence", "threshold", "accepted", "unrely",
                  "mid", "latency_s", "stamp_ns", "recv_wall_ns", "hops_ns", "batch_size")


class PipelineMonitor(Node):
    """The run's monitor node; ``record_dir`` is where its per-window record goes (see
    pipeline.window_record; default: a temporary folder, removed by :meth:`destroy_node`)."""

    def __init__(self, name: str = "pipeline_monitor", record_dir: Path | str | None = None):
        super().__init__(name)
        self.rec = Recording()
        self._lock = threading.Lock()
        self._own_record_dir = record_dir is None
        self.record = WindowRecord(tempfile.mkdtemp(prefix="pipeline_monitor_") if record_dir is None else record_dir)
        self.matches = EndpointMatches()  # its readers' own matches (a restarted node's new writers)
        # what it counts is the graph's own stream: one source per topic, every message checked first
        self.gates = GateSet(log=lambda _level, line: self.get_logger().error(line))
        self.gates.add("eeg", StreamGate("/eeg/raw", publishers=graph_publishers(self)))
        self.gates.add("kinematics", StreamGate("/kinematics/true", publishers=graph_publishers(self)))
        self.gates.add("hand", HandGate("/decoder/hand", (DATASET_FRAME, ROBOT_BASE_FRAME),
                                        publishers=graph_publishers(self)))
        self.targets_refused = 0
        self.last_hand_sample: int | None = None  # the newest window end decoded and judged (a restart's resend)
        self.last_verdict_sample: int | None = None
        self.recoveries: list[str] = []  # what restarted nodes were sent again (pipeline.recovery)
        # a verdict per window: one judged again after a restart is skipped (the recent windows only: bounded)
        self._verdict_windows = RecentSet(VERDICT_WINDOWS_KEPT)
        self.verdicts_repeated = 0
        self.matches.subscription(self, NeuroFrame, "/eeg/raw", self._on_eeg, SIGNAL_QOS)
        self.matches.subscription(self, NeuroFrame, "/kinematics/true", self._on_kin, SIGNAL_QOS)
        self.matches.subscription(self, HandEstimate, "/decoder/hand", self._on_hand, RESULT_SUB_QOS)
        self.matches.subscription(self, CopilotVerdict, "/copilot/verdict", self._on_verdict, RESULT_SUB_QOS)
        self.matches.subscription(self, PointStamped, "/copilot/target", self._on_target, RESULT_SUB_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATE_QOS)
        self.matches.subscription(self, TrialEvent, "/trial/events", self._on_event, EVENT_QOS)
        self._kin_idx = None

    # ---- callbacks -------------------------------------------------------------------------------
    def _on_eeg(self, msg):
        with self._lock:
            taken = self.gates["eeg"].admit(msg)
            if taken is None:  # refused or a resend: counted by the gate
                return
            if taken.kind == "restart":  # a restarted source: its windows' ends come again, as new windows
                self.gates["hand"].forget()
                self._verdict_windows.clear()
            r = self.rec
            if r.first_wall_s is None:
                r.first_wall_s = time.time()
            first, end = taken.first_sample, taken.first_sample + int(taken.data.shape[0])
            now = time.time()
            if r.eeg_next_sample is not None and first != r.eeg_next_sample:
                r.eeg_gaps += 1
                r.eeg_samples_lost += max(0, first - r.eeg_next_sample)
                r.eeg_gap_wall_s.append((r.last_eeg_wall_s, now))
                r.eeg_segments.append([first, end])
            elif r.eeg_segments:
                r.eeg_segments[-1][1] = end
            else:
                r.eeg_segments.append([first, end])
            if r.last_eeg_wall_s is not None and now - r.last_eeg_wall_s > r.eeg_longest_silence_s[0]:
                r.eeg_longest_silence_s = (now - r.last_eeg_wall_s, now)
            r.last_eeg_wall_s = now
            r.eeg_next_sample = end
            r.eeg_samples += end - first
            r.eeg_chunks += 1

    def _on_kin(self, msg):
        names = list(msg.channel_names)
        try:
            cols = [(names.index(a), names.index(b)) for a, b in MIDPOINT_CHANNELS]
        except ValueError:
            return
        with self._lock:
            taken = self.gates["kinematics"].admit(msg)
        if taken is None:
            return
        data = taken.data
        mid = np.stack([(data[:, a] + data[:, b]) / 2.0 for a, b in cols], axis=1)
        with self._lock:
            self.record.add_true_mid(int(taken.first_sample), mid)

    def _on_hand(self, msg):
        with self._lock:
            if not self.gates["hand"].admit(msg):
                return
        rec = (int(msg.window_last_sample), float(msg.delay_s), (msg.midpoint.x, msg.midpoint.y, msg.midpoint.z),
               (msg.index.x, msg.index.y, msg.index.z), (msg.thumb.x, msg.thumb.y, msg.thumb.z),
               float(msg.latency_s), time_msg_to_ns(msg.header.stamp), time_msg_to_ns(msg.source_wall_time),
               time.time_ns(), int(msg.batch_size))
        with self._lock:
            self.record.add_hand(rec)
            self.last_hand_sample = rec[0]

    def _on_verdict(self, msg):
        rec = (int(msg.window_last_sample), int(msg.state), msg.state_name, int(msg.classifier_state),
               float(msg.confidence), float(msg.threshold), bool(msg.accepted), bool(msg.unrely),
               (msg.midpoint.x, msg.midpoint.y, msg.midpoint.z), float(msg.latency_s),
               time_msg_to_ns(msg.header.stamp), time.time_ns(),
               tuple(time_msg_to_ns(t) for t in (
                   msg.source_wall_time, msg.decoder_receive_time, msg.decoder_inference_start_time,
                   msg.decoder_inference_end_time, msg.decoder_publish_time, msg.receive_time,
                   msg.judge_start_time, msg.publish_time)),
               int(msg.batch_size))
        with self._lock:
            if rec[0] in self._verdict_windows:
                self.verdicts_repeated += 1
                return
            self._verdict_windows.add(rec[0])
            self.record.add_verdict(rec)
            self.last_verdict_sample = max(rec[0], self.last_verdict_sample or 0)

    def _on_target(self, msg):
        with self._lock:
            if check_point(msg.point, msg.header.frame_id, (DATASET_FRAME, ROBOT_BASE_FRAME)) is not None:
                self.targets_refused += 1
                return
            self.rec.targets += 1

    def _on_diag(self, msg):
        with self._lock:
            for st in msg.status:
                self.rec.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}
                lvl = st.level
                self.rec.diagnostics_level[st.name] = lvl[0] if isinstance(lvl, (bytes, bytearray)) else int(lvl)

    def _on_event(self, msg):
        with self._lock:
            self.rec.events.append(dict(event=msg.event_name, sample=int(msg.sample_index),
                                        participant=int(msg.participant), series=int(msg.series),
                                        lift=int(msg.lift)))

    # ---- queries --------------------------------------------------------------------------------
    def counts(self) -> dict:
        with self._lock:
            r = self.rec
            return dict(eeg_samples=r.eeg_samples, hands=self.record.hand_summary.n,
                        verdicts=self.record.verdict_summary.n, targets=r.targets)

    def refusals(self) -> dict:
        """What the monitor's own gates refused and whom they named ({key: value}, as on /diagnostics)."""
        with self._lock:
            values, _ = self.gates.diagnostics()
            values["targets_refused"] = self.targets_refused
            values["verdicts_resent_skipped"] = self.verdicts_repeated
            return values

    def snapshot(self) -> Recording:
        """A copy of what was recorded, its hands and verdicts read back from the record as dicts
        (HAND_FIELDS, VERDICT_FIELDS) and its true midpoint as a SampleTable (for the report, at the end)."""
        import copy

        with self._lock:
            snap = copy.deepcopy(self.rec)
            snap.hands = self.record.read_hands()
            snap.verdicts = self.record.read_verdicts()
            snap.true_mid = self.record.read_true_mid()
            return snap

    def destroy_node(self):
        """Close the record's files (and remove them when they were in a temporary folder)."""
        with self._lock:
            self.record.close()
        if self._own_record_dir:
            shutil.rmtree(self.record.folder, ignore_errors=True)
        return super().destroy_node()

    def diagnostics_value(self, status_prefix: str, key: str):
        """The latest value of `key` in the newest status whose name starts with status_prefix (or None)."""
        with self._lock:
            for name, values in self.rec.diagnostics.items():
                if name.startswith(status_prefix) and key in values:
                    return values[key]
        return None

    def forget_diagnostics(self, status_prefix: str) -> None:
        """Drop what a node said last (after it restarted, its old state no longer holds)."""
        with self._lock:
            for name in [n for n in self.rec.diagnostics if n.startswith(status_prefix)]:
                del self.rec.diagnostics[name]

    def publisher_matches(self, topic: str) -> dict[str, tuple[int, int]]:
        """{status name: (current, total)}: the matches the publishers of `topic` report on /diagnostics
        (their writers' own, see bci_common.matching)."""
        from bci_common.matching import parse_matched

        with self._lock:
            out = {}
            for name, values in self.rec.diagnostics.items():
                m = parse_matched(values).get(topic)
                if m is not None:
                    out[name] = m
            return out

    def diagnostics_statuses(self) -> dict[str, dict[str, str]]:
        """{status name: {key: value}}: what every node said last on /diagnostics."""
        with self._lock:
            return {n: dict(v) for n, v in self.rec.diagnostics.items()}

    def reader_matches(self, topic: str) -> tuple[int, int] | None:
        """(current, total) publishers this monitor's own subscription on `topic` has matched (or None)."""
        return self.matches.subscription_counts().get(topic)

    def node_names(self) -> set[str]:
        return {n for n, _ns in self.get_node_names_and_namespaces()}

    def subscription_gids(self, topic: str, node_name: str) -> set[bytes]:
        """Endpoint ids of `node_name`'s subscriptions on `topic` (a restarted node's are new)."""
        return {bytes(i.endpoint_gid) for i in self.get_subscriptions_info_by_topic(topic)
                if i.node_name == node_name}

    def subscriber_nodes(self, topic: str) -> set[str]:
        return {i.node_name for i in self.get_subscriptions_info_by_topic(topic)}


def spin_until(node, predicate, timeout_s: float, period_s: float = 0.05) -> bool:
    """Spin `node` until predicate() is true or the timeout passes; returns predicate()."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        rclpy.spin_once(node, timeout_sec=period_s)
    return bool(predicate())
