"""copilot_node: a second thought on every decoded point (ROS glue around copilot_node.online_copilot).

Topic names are relative (a namespace applies; remap to move one).

Subscribes
    /decoder/hand   bci_interfaces/HandEstimate  (RESULT_SUB_QOS)  the points to judge
    /eeg/raw        bci_interfaces/NeuroFrame    (SIGNAL_QOS)  the copilot's own causally filtered EEG
    /emg/raw        bci_interfaces/NeuroFrame    (SIGNAL_QOS)  only for a copilot of an EEG+EMG decoder
    /sensors/grasp  bci_interfaces/NeuroFrame    (SIGNAL_QOS)  grip_force_n, load_force_n, object_height_m, and
                                                               the trigger channel trial_marker (the trial
                                                               events on their samples) when the source sends it
                                                               (subscribed only in sensor_mode recorded or
                                                               robot; for robot the runner remaps it to
                                                               /robot/touch, the simulated robot's touch)
    /trial/events   bci_interfaces/TrialEvent    (EVENT_QOS)   trial start/end, LED on/off (used only from a
                                                               sensor stream without trial_marker)
Publishes
    /copilot/verdict  bci_interfaces/CopilotVerdict  (RESULT_QOS)  one per decoded point
    /copilot/target   geometry_msgs/PointStamped     (RESULT_QOS)  accepted points only (stamp and frame
                                                                   of the HandEstimate)
    /diagnostics      diagnostic_msgs/DiagnosticArray (STATE_QOS)  state, mode, counters, latency
Parameters: see ``_PARAMS``.

Threads: what arrives is applied to :class:`~copilot_node.online_copilot.CopilotStream` in arrival
order, and every pending point whose streams have reached its window is judged. A copilot that keeps up
does it in the executor's thread as each message arrives (a decoded point, an event, and stream frames
of up to 100 ms of signal: 1x to 5x), when every earlier message has been applied and the judging
thread is idle; the hand-over to that thread cost each message the time the thread took to wake (0.5-0.8 ms
p50 at 1x). Otherwise (larger frames at a fast replay, a burst, the judging thread busy) the callback
queues the message and the judging thread applies the queue and judges the ready points in batches,
one forward pass for many, while the executor keeps taking messages. When nothing is waiting, whichever
thread did the work prescores the windows the EEG has completed (the networks' window part, see
:meth:`~copilot_node.online_copilot.CopilotStream.prescore`, a few at a time) while the decoder decodes
them, and steps the state machine through the sensor samples and events up to the next point's window
(:meth:`~copilot_node.online_copilot.CopilotStream.catch_up`), so a point is judged with the critic's
last layers and the machine's step on its label when it comes.
"""
from __future__ import annotations

import collections
import itertools
import queue
import threading
import time

import numpy as np
from bci_interfaces.msg import CopilotVerdict, HandEstimate, NeuroFrame, TrialEvent
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.node import Node

from bci_common.diagnostics import DiagnosticsCadence, RecentSamples
from bci_common.graph import DATASET_FRAME, EVENT_NAMES, ROBOT_BASE_FRAME, TOPICS
from bci_common.matching import EndpointMatches
from bci_common.node import ThrottledLog
from bci_common.stream_lock import GateSet, HandGate, StreamGate, graph_publishers
from bci_common.ros_common import (EVENT_QOS, RESULT_QOS, RESULT_SUB_QOS, SIGNAL_QOS, STATE_QOS, declare_parameters,
                                   diagnostic_array,
                                   ns_to_time_msg, run_node, time_msg_to_ns)

from .copilot_checkpoint import load_copilot
from .node_parameters import PARAMS
from .sensor_modes import (ROBOT_TOUCH_TOPIC, SENSOR_MODE_LABELS, SENSOR_ROBOT,
                           uses_sensors)
from .state_machine import MODE_LABEL_MODEL
from .online_copilot import REASON_FOREIGN_DECODER, CopilotStream, DecodedPoint

_PARAMS = PARAMS  # declared in copilot_node.node_parameters (importable without torch)


_PRESCORE_WINDOWS = 4  # windows prescored between two looks at the inbox
_INLINE_MAX_S = 0.1  # a stream frame of at most this much signal is applied in the executor's thread (1x-5x)


def _small_frame(msg) -> bool:
    return msg.n_samples <= _INLINE_MAX_S * msg.sampling_rate


class CopilotNode(Node):
    """The copilot node (see the module docstring)."""

    def __init__(self):
        super().__init__("copilot_node")
        p = declare_parameters(self, _PARAMS)  # types, ranges and choices checked there, naming what was given
        self.sensor_mode = p["sensor_mode"]
        import torch

        torch.set_num_threads(int(p["threads"]))
        ckpt = str(p["checkpoint"])
        if not ckpt:
            from .default_models import ensure_default_copilot

            self.get_logger().info(f"no checkpoint given: using the embedded default copilot of sensor mode "
                                   f"{self.sensor_mode} (trained on the stand-in on first use)")
            ckpt = str(ensure_default_copilot(use_emg=bool(p["use_emg"]), sensor_mode=self.sensor_mode))
        copilot = load_copilot(ckpt)
        copilot.check_sensor_mode(self.sensor_mode)  # raises SensorModeMismatch naming both modes
        if p["decoder_checkpoint"]:
            from bci_learning.checkpoint import read_decoder_id

            try:
                decoder_id = read_decoder_id(str(p["decoder_checkpoint"]))
            except ValueError as e:
                raise ValueError(f"parameter decoder_checkpoint: {e}") from e
            copilot.check_decoder(decoder_id)  # raises DecoderMismatch naming both ids
        sel = copilot.set_target_retained_fraction(float(p["target_retained_fraction"]))
        from bci_learning.runtime import check_runtime

        copilot.prepare_inference(log=lambda m: self.get_logger().warning(f"inference runtime: {m}"),
                                  runtime=check_runtime(p["runtime"]))
        self.sensor_timeout_s = float(p["sensor_timeout_s"])
        self.match_timeout_s = float(p["window_match_timeout_s"])
        self.max_batch = int(p["max_batch"])
        self.use_sensors = uses_sensors(self.sensor_mode)
        self._throttled_log = ThrottledLog(self.get_logger(), 2.0)
        self.core = CopilotStream(copilot, use_sensors=self.use_sensors, max_buffer_s=float(p["max_buffer_s"]),
                                  max_backlog_s=float(p["max_backlog_s"]), log=self._log)
        self._pending: collections.deque = collections.deque()
        self._latency_e2e = RecentSamples(1000)
        self._latency_proc = RecentSamples(1000)
        self._foreign_ids: set[str] = set()
        T = TOPICS
        self.matches = EndpointMatches()  # its endpoints' own matches, on /diagnostics (bci_common.matching)
        self.pub_verdict = self.matches.publisher(self, CopilotVerdict, T["verdict"], RESULT_QOS)
        self.pub_target = self.matches.publisher(self, PointStamped, T["target"], RESULT_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, T["diagnostics"], STATE_QOS)
        self._callback_errors = 0
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._seq = itertools.count(1)  # the callbacks' messages in arrival order (the executor's one thread)
        self._applied = 0  # the last of them applied to the stream (under the lock)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._arrival = (time.monotonic(), time.time_ns())
        self.gates = self._make_gates(copilot.uses_emg)
        g = self._guard
        # the streams first: messages that wait together are taken in the order the subscriptions were made,
        # and a point's streams are published before it
        self.matches.subscription(self, NeuroFrame, T["eeg"], g(self._on_eeg, T["eeg"], _small_frame), SIGNAL_QOS)
        if copilot.uses_emg:
            self.matches.subscription(self, NeuroFrame, T["emg"], g(self._on_emg, T["emg"], _small_frame), SIGNAL_QOS)
        self._sensor_sub = None
        if self.use_sensors:
            self._sensor_sub = self.matches.subscription(self, NeuroFrame, T["sensors"],
                                                         g(self._on_sensors, T["sensors"], _small_frame), SIGNAL_QOS)
        self.matches.subscription(self, TrialEvent, T["events"], g(self._on_event, T["events"], True), EVENT_QOS)
        self.matches.subscription(self, HandEstimate, T["hand"], g(self._on_hand, T["hand"], True), RESULT_SUB_QOS)
        self._diag = DiagnosticsCadence(float(p["diagnostics_period_s"]))
        self.create_timer(self._diag.period_s, self._diagnostics_timer)
        self._worker = threading.Thread(target=self._judging_loop, name="copilot_judging", daemon=True)
        self._worker.start()
        s = sel["sensors"] if self.use_sensors else sel["label_model"]
        sensor_topic = self._sensor_sub.topic_name if self._sensor_sub is not None else ""
        self.get_logger().info(
            f"copilot {copilot.copilot_id} for decoder {copilot.decoder_id} "
            f"({'EEG+EMG' if copilot.uses_emg else 'EEG'}) from {ckpt}; sensor mode {self.sensor_mode}: "
            f"{SENSOR_MODE_LABELS[self.sensor_mode]}"
            + (f", on {sensor_topic}" if sensor_topic else ": the label model alone drives the state machine")
            + f"; target retained {float(p['target_retained_fraction']):.2f} (validation: {s['val_retained']:.2f} "
            f"retained, PCC (mean of x,y,z) {s['val_pcc']:.3f}); thresholds {s['thresholds']}")
        if self.sensor_mode == SENSOR_ROBOT and not sensor_topic.rstrip("/").endswith(ROBOT_TOUCH_TOPIC):
            self.get_logger().warning(f"sensor mode robot, but the sensor subscription is {sensor_topic}: remap it "
                                      f"to the robot's touch (-r sensors/grasp:={ROBOT_TOUCH_TOPIC}; run_pipeline.py "
                                      f"does)")
        self._publisher_check = None
        if self.use_sensors:  # a start-up message while nothing publishes the sensor stream
            self._publisher_check = self.create_timer(5.0, self._check_sensor_publisher)

    def _make_gates(self, uses_emg: bool) -> GateSet:
        """One source per stream, every message checked before it touches the stream (bci_common.stream_lock);
        points in an unknown frame or with a non-finite coordinate are refused as the simulator refuses them."""
        T, pubs = TOPICS, graph_publishers(self)
        gates = GateSet(log=lambda _level, line: self.get_logger().error(line))
        bad = self.core._bad  # a frame refused is counted and logged as the stream's own refusals are
        gates.add("eeg", StreamGate(T["eeg"], unit="uV", publishers=pubs, on_refuse=bad))
        if uses_emg:
            gates.add("emg", StreamGate(T["emg"], publishers=pubs, on_refuse=bad))
        if self.use_sensors:
            gates.add("sensors", StreamGate(T["sensors"], publishers=pubs, on_refuse=bad))
        gates.add("hand", HandGate(T["hand"], (DATASET_FRAME, ROBOT_BASE_FRAME), publishers=pubs))
        return gates

    def _check_sensor_publisher(self) -> None:
        """Warn (every 5 s) while nothing publishes the sensor topic; stop looking once something does."""
        topic = self._sensor_sub.topic_name
        if self.count_publishers(topic) > 0:
            self._publisher_check.cancel()
            return
        what = ("the simulator's touch of the robot: grip_force_n, load_force_n, object_height_m on the EEG sample "
                "clock" if self.sensor_mode == SENSOR_ROBOT else "the source's recorded grasp")
        self.get_logger().warning(f"sensor mode {self.sensor_mode}: nothing publishes {topic} yet ({what}); "
                                  f"waiting for it: the state machine follows the label model until it comes")

    # ------------------------------------------------------------------ logging
    def _log(self, level: str, message: str) -> None:
        self._throttled_log(level, message)  # one of a kind per 2 s: the counters on /diagnostics carry the rest

    # ------------------------------------------------------------------ inputs
    def _guard(self, fn, what: str, here=None):
        """A callback that runs ``fn`` on the message (logging and counting an unexpected error instead of
        stopping the node): queued for the judging thread, or, where ``here`` allows it (True, or a
        predicate of the message), at once in the executor's thread when every earlier message has been
        applied and the judging thread is idle (its lock free), followed by the judging and the idle work
        the judging thread would have done. The order is the arrival order either way."""
        def cb(msg=None):
            seq, t_mono, t_wall = next(self._seq), time.monotonic(), time.time_ns()
            if here is not None and (here is True or here(msg)) and self._lock.acquire(blocking=False):
                try:
                    if self._applied == seq - 1:  # nothing before it waits in the inbox or the judging thread
                        self._take(seq, fn, what, msg, t_mono, t_wall)
                        self._apply(self._process, "judging", None)
                        if self._pending:  # a point waiting for a stream or a timeout: the judging thread's
                            self._inbox.put(None)  # next look at it comes in 5 ms, not 50
                        else:
                            self._idle_work()
                        return
                finally:
                    self._lock.release()
            self._inbox.put((seq, fn, what, msg, t_mono, t_wall))
        return cb

    def _take(self, seq: int, fn, what: str, msg, t_mono: float, t_wall: int) -> None:
        """Under the lock: apply the message of arrival number ``seq`` (the next one) to the stream."""
        self._applied = seq
        self._arrival = (t_mono, t_wall)
        self._apply(fn, what, msg)

    def _idle_work(self) -> None:
        """Under the lock, nothing waiting: score the windows the EEG completed before their points come,
        and step the machine through the sensor samples and events up to the next point's window."""
        self._apply(lambda: self.core.prescore(max_windows=_PRESCORE_WINDOWS), "prescoring", None)
        self._apply(self.core.catch_up, "catching up", None)

    def _apply(self, fn, what: str, msg):
        """``fn(msg)`` (``fn()`` without one) and its result; None, logged and counted, when it raises."""
        try:
            return fn(msg) if msg is not None else fn()
        except Exception as e:
            self._callback_errors += 1
            self._log("error", f"{what}: {type(e).__name__}: {e}")
            return None

    def _judging_loop(self) -> None:
        """The judging thread: apply what arrived, in order, then judge what is ready."""
        while not self._stop.is_set():
            # a message wakes the thread at once; without one it looks again in 5 ms while points wait (for
            # their timeouts), else in 50 ms (the stop flag): an idle copilot does not wake 200 times a second
            try:
                items = [self._inbox.get(timeout=0.005 if self._pending else 0.05)]
            except queue.Empty:
                items = []
            while True:
                try:
                    items.append(self._inbox.get_nowait())
                except queue.Empty:
                    break
            values = None
            with self._lock:
                for item in items:
                    if item is not None:  # (None: a wake-up, no message)
                        self._take(*item)
                self._apply(self._process, "judging", None)
                if not self._pending and self._diag.due():  # the graph's quiet time (DiagnosticsCadence):
                    values = self._apply(self._read_diagnostics, "diagnostics", None)  # sent without the lock
            if values is not None:
                self._apply(self._publish_diagnostics, "diagnostics", values)
            with self._lock:
                if self._inbox.empty():
                    self._idle_work()

    def close(self) -> None:
        """Stop the judging thread (called by run_node before destroying the node)."""
        self._stop.set()
        self._worker.join(timeout=2.0)

    def _on_eeg(self, msg: NeuroFrame) -> None:
        taken = self.gates["eeg"].admit(msg)  # None: refused or a resend, counted by the gate
        if taken is not None and taken.kind == "restart":  # a restarted source: its window ends come again
            self.gates["hand"].forget()
        if taken is not None:
            self.core.push_eeg(taken.data, taken.first_sample, list(msg.channel_names), float(msg.sampling_rate))

    def _on_emg(self, msg: NeuroFrame) -> None:
        taken = self.gates["emg"].admit(msg)
        if taken is not None:
            self.core.push_emg(taken.data, taken.first_sample, list(msg.channel_names), float(msg.sampling_rate))

    def _on_sensors(self, msg: NeuroFrame) -> None:
        taken = self.gates["sensors"].admit(msg)
        if taken is not None:
            self.core.push_sensors(taken.first_sample, taken.data, list(msg.channel_names), float(msg.sampling_rate))

    def _on_event(self, msg: TrialEvent) -> None:
        name = EVENT_NAMES.get(int(msg.event), msg.event_name)
        self.core.push_event(name, int(msg.sample_index))

    def _on_hand(self, msg: HandEstimate) -> None:
        if not self.gates["hand"].admit(msg):  # refused (NaN, unknown frame, another decoder) or a resend
            return
        y = np.array([msg.index.x, msg.index.y, msg.index.z, msg.thumb.x, msg.thumb.y, msg.thumb.z], np.float64)
        pt = DecodedPoint(int(msg.window_first_sample), int(msg.window_last_sample), y, str(msg.model_id),
                          time_msg_to_ns(msg.header.stamp), time_msg_to_ns(msg.source_wall_time))
        t_mono, t_wall = self._arrival
        hops = (msg.receive_time, msg.inference_start_time, msg.inference_end_time, msg.publish_time,
                ns_to_time_msg(t_wall))
        self._pending.append((pt, msg.header, t_mono, hops))

    # ------------------------------------------------------------------ judging
    def _process(self) -> None:
        """Judge every pending point whose streams have reached its window's last sample (or whose
        timeouts passed), in order; the ready ones in batches of at most ``max_batch``."""
        while self._pending:
            now = time.monotonic()
            batch, stale = [], False
            for pt, header, t_arrival, hops in self._pending:
                if len(batch) >= self.max_batch:
                    break
                waited = now - t_arrival
                eeg_ok, sens_ok = self.core.ready(pt)
                if not eeg_ok and waited < self.match_timeout_s:
                    break
                if not sens_ok and self.core.machine.sensors_live:
                    if waited < self.sensor_timeout_s:
                        break
                    if batch:  # judge what is ready first; the stale point opens the next batch
                        break
                    stale = True
                batch.append((pt, header, t_arrival, hops))
                if stale or not eeg_ok:
                    break  # a point judged on a timeout goes alone
            if not batch:
                return
            for _ in batch:
                self._pending.popleft()
            judge_start = ns_to_time_msg(time.time_ns())
            verdicts = self.core.judge_batch([b[0] for b in batch], sensors_stale=stale)
            for (pt, header, t_arrival, hops), verdict in zip(batch, verdicts):
                if verdict.reason == REASON_FOREIGN_DECODER and pt.model_id not in self._foreign_ids:
                    self._foreign_ids.add(pt.model_id)
                    self.get_logger().error(
                        f"points from decoder {pt.model_id}, but copilot {self.core.copilot.copilot_id} belongs to "
                        f"decoder {self.core.copilot.decoder_id}: none of them is accepted; start the copilot with a "
                        f"checkpoint trained for {pt.model_id}")
                self._publish(verdict, header, t_arrival, hops, judge_start, len(batch))
            self._diag.work()

    def _publish(self, v, header, t_arrival: float, hops, judge_start, batch_size: int) -> None:
        msg = CopilotVerdict()
        (msg.decoder_receive_time, msg.decoder_inference_start_time, msg.decoder_inference_end_time,
         msg.decoder_publish_time, msg.receive_time) = hops
        msg.judge_start_time = judge_start
        msg.batch_size = int(batch_size)
        msg.header = header
        msg.state = int(v.state)
        msg.state_name = v.state_name
        msg.classifier_state = int(v.classifier_state)
        probs = np.asarray(v.probabilities, np.float32)
        msg.state_probabilities = probs.tolist() if np.isfinite(probs).all() else []
        msg.unrely = bool(v.unrely)
        msg.confidence = float(v.confidence)
        msg.threshold = float(v.threshold)
        msg.accepted = bool(v.accepted)
        mid = v.point.midpoint_m
        msg.midpoint.x, msg.midpoint.y, msg.midpoint.z = float(mid[0]), float(mid[1]), float(mid[2])
        msg.window_last_sample = int(v.point.window_last_sample)
        msg.source_wall_time = ns_to_time_msg(v.point.source_wall_ns)
        now_ns = time.time_ns()
        msg.publish_time = ns_to_time_msg(now_ns)
        msg.latency_s = float((now_ns - v.point.source_wall_ns) * 1e-9) if v.point.source_wall_ns else float("nan")
        if v.accepted:
            tgt = PointStamped()
            tgt.header = header
            if not tgt.header.frame_id:
                tgt.header.frame_id = "way_eeg_gal"
            tgt.point = msg.midpoint
            self.pub_target.publish(tgt)
        self.pub_verdict.publish(msg)
        self._latency_proc.append(time.monotonic() - t_arrival)
        if v.point.source_wall_ns:
            self._latency_e2e.append(msg.latency_s)

    # ------------------------------------------------------------------ diagnostics
    def _diagnostics_timer(self) -> None:
        # the judging thread sends them in the quiet time between points as it takes the streams; this
        # timer, for a copilot that gets nothing, waits for the lock only while the values are read
        with self._lock:
            if not self._diag.due():
                return
            values = self._apply(self._read_diagnostics, "diagnostics", None)
        if values is not None:
            self._apply(self._publish_diagnostics, "diagnostics", values)

    def _read_diagnostics(self) -> tuple[dict, str]:
        """(the values for /diagnostics, the machine's mode), read under the lock."""
        d = self.core.diagnostics()
        d["pending_points"] = len(self._pending)
        d["callback_errors"] = self._callback_errors
        d["sensor_mode"] = self.sensor_mode
        d["window"] = self.core.copilot.window
        d.update(self.matches.diagnostics())
        gate_values, d["_gate_error"] = self.gates.diagnostics()
        d.update(gate_values)
        for name, q in (("latency_copilot_s", self._latency_proc), ("latency_end_to_end_s", self._latency_e2e)):
            pc = q.percentiles((50, 99))
            if pc is not None:
                d[f"{name}_p50"], d[f"{name}_p99"] = pc
        return d, self.core.mode

    def _publish_diagnostics(self, values: tuple[dict, str]) -> None:
        d, mode = values
        gate_error = d.pop("_gate_error", None)
        level, message = DiagnosticStatus.OK, (f"sensor mode {self.sensor_mode}: following the sensors"
                                               if self.use_sensors else
                                               "sensor mode none: EEG only, following the label model alone")
        if self.use_sensors and mode == MODE_LABEL_MODEL:
            level, message = DiagnosticStatus.WARN, (f"sensor mode {self.sensor_mode}: sensors silent, following "
                                                     f"the label model alone")
        if self._foreign_ids:
            level = DiagnosticStatus.ERROR
            message = (f"points from decoder {sorted(self._foreign_ids)} rejected: this copilot belongs to decoder "
                       f"{self.core.copilot.decoder_id}")
        if gate_error is not None:
            level, message = DiagnosticStatus.ERROR, gate_error
        self.pub_diag.publish(diagnostic_array(self, "copilot_node", d, level=level, message=message))


def main(args=None) -> int:
    return run_node(CopilotNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
