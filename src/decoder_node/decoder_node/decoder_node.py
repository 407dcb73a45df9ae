"""Decoder node: decodes the hand (index, thumb, midpoint) from streamed EEG (and EMG) in real time.

Run::

    python -m decoder_node.decoder_node --ros-args -p checkpoint:=/path/model.pt -p threads:=1

With no checkpoint it uses the default model trained on the embedded stand-in (trained on first
use, cached afterwards; ``use_emg`` picks the EEG-only or the EEG+EMG one).

=================  ===============================  ===========  ===========================================
topic              type                             QoS          what
=================  ===============================  ===========  ===========================================
/eeg/raw (sub)     bci_interfaces/NeuroFrame        SIGNAL_QOS   raw EEG chunks (uV, the checkpoint's channels and rate)
/emg/raw (sub)     bci_interfaces/NeuroFrame        SIGNAL_QOS   raw EMG chunks, only when the checkpoint fuses EMG
/decoder/hand      bci_interfaces/HandEstimate      RESULT_QOS   one per window (every `step` EEG samples)
/decoder/midpoint  geometry_msgs/PointStamped       RESULT_QOS   the same window's midpoint, frame way_eeg_gal
/diagnostics       diagnostic_msgs/DiagnosticArray  STATE_QOS    windows, gaps, NaN windows, rejected frames, latency p50/p99
=================  ===============================  ===========  ===========================================

Stamps: ``header.stamp`` = stream time of the window's last sample (the frame's stamp + sample
offset / rate) + the checkpoint's delay; ``source_wall_time`` = the ``source_wall_time`` of the EEG
frame that held the window's last sample; ``latency_s`` = wall clock at publication minus it. The
per-hop stamps (wall clock): ``receive_time`` (the node took that frame), ``inference_start_time`` and
``inference_end_time`` (the model's batch; ``batch_size`` windows in it), ``publish_time``.

All the signal processing is in :mod:`decoder_node.online_decoder` (ROS-free, the same code as
:func:`decoder_node.online_decoder.decode_offline`); this file is ROS glue.
"""
from __future__ import annotations

import queue
import threading
import time

from rclpy.node import Node

from bci_common.diagnostics import DiagnosticsCadence, RecentSamples
from bci_common.graph import DATASET_FRAME, TOPICS
from bci_common.history import EstimateHistory
from bci_common.matching import EndpointMatches
from bci_common.node import ThrottledLog
from bci_common.stream_lock import GateSet, StreamGate, graph_publishers
from bci_common.ros_common import (RESULT_QOS, SIGNAL_QOS, STATE_QOS, declare_parameters, diagnostic_array,
                                   ns_to_time_msg, run_node, time_msg_to_ns)

_RUNTIME_LABELS = {"onnx": "ONNX Runtime", "torchscript": "TorchScript (traced)", "eager": "eager PyTorch"}
_INLINE_MAX_WINDOWS = 4  # at most this many windows decoded in the executor's thread (a node that keeps up)

_PARAMS = {
    "checkpoint": ("", "Path of the decoder checkpoint (.pt with its .json beside it); empty = the default "
                       "model trained on the embedded stand-in (trained on first use into $BCI_CACHE_DIR/models)"),
    "use_emg": (False, "Fuse EMG (/emg/raw) with EEG: selects the default EEG+EMG model; with an explicit "
                       "checkpoint it must agree with whether that checkpoint uses EMG"),
    "step": (0, "Hop between decoded windows, EEG samples (0 = the checkpoint's step, 50 = every 100 ms at 500 Hz)",
             {"range": (0, 100_000)}),
    "device": ("cpu", "Torch device for inference ('cpu', 'cuda', 'cuda:0')"),
    "runtime": ("onnx", "inference runtime of the network: 'onnx' (exported at start and served by ONNX Runtime, "
                        "one thread; the least CPU per window), 'torchscript' (traced and frozen) or 'eager' "
                        "(PyTorch); one whose outputs differ from PyTorch's by more than 1e-5, or that is not "
                        "installed, falls back to the next with a warning",
                {"choices": ("onnx", "torchscript", "eager")}),
    "threads": (1, "Torch CPU threads for inference", {"range": (1, 256)}),
    "max_batch": (32, "Most windows run in one inference batch when the node has fallen behind (past about 64 a "
                      "window costs more, not less: the batch's buffers no longer fit the caches)",
                  {"range": (1, 100_000)}),
    "frame_id": (DATASET_FRAME, "frame_id of the published estimates (the dataset's tracker frame)"),
    "diagnostics_period_s": (1.0, "s between /diagnostics messages", {"range": (0.01, 3600.0)}),
}


class DecoderNode(Node):
    """ROS glue around :class:`decoder_node.online_decoder.StreamingDecoder`."""

    def __init__(self):
        super().__init__("decoder_node")
        import torch
        from bci_interfaces.msg import HandEstimate, NeuroFrame
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped

        from bci_learning.checkpoint import CheckpointError, load_decoder
        from .online_decoder import StreamingDecoder

        p = declare_parameters(self, _PARAMS)  # types and ranges checked there, naming what was given
        step, max_batch = p["step"], p["max_batch"]
        torch.set_num_threads(p["threads"])
        try:
            device = torch.device(p["device"])
        except RuntimeError as e:
            raise ValueError(f"parameter 'device' {p['device']!r} is not a torch device: {e}") from e
        path = p["checkpoint"]
        if not path:
            from bci_learning.default_models import ensure_default_decoder

            self.get_logger().info(f"no checkpoint given: using the default {'EEG+EMG' if p['use_emg'] else 'EEG'} "
                                   "model (trained on the embedded stand-in on first use)")
            path = str(ensure_default_decoder(use_emg=bool(p["use_emg"])))
        decoder = load_decoder(path)
        if decoder.uses_emg != bool(p["use_emg"]):
            raise CheckpointError(
                f"parameter use_emg is {str(bool(p['use_emg'])).lower()} but checkpoint {path} "
                f"{'fuses EMG' if decoder.uses_emg else 'is EEG-only'}; set use_emg:="
                f"{str(decoder.uses_emg).lower()} or choose another checkpoint")
        decoder.to(device)
        decoder.prepare_inference(log=lambda m: self.get_logger().warning(f"inference runtime: {m}"),
                                  runtime=p["runtime"])
        self.checkpoint_path = str(path)
        self.stream = StreamingDecoder(decoder, step=step or None)
        self.decoder = decoder
        self.frame_id = p["frame_id"]
        self.max_batch = max_batch
        self._HandEstimate, self._PointStamped = HandEstimate, PointStamped
        self.matches = EndpointMatches()  # its endpoints' own matches, on /diagnostics (bci_common.matching)
        self.hand_pub = self.matches.publisher(self, HandEstimate, TOPICS["hand"], RESULT_QOS)
        self.mid_pub = self.matches.publisher(self, PointStamped, TOPICS["midpoint"], RESULT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], STATE_QOS)
        self._throttled_log = ThrottledLog(self.get_logger(), 5.0)
        self.gates = self._make_gates()
        self.matches.subscription(self, NeuroFrame, TOPICS["eeg"], self._on_eeg, SIGNAL_QOS)
        if decoder.uses_emg:
            self.matches.subscription(self, NeuroFrame, TOPICS["emg"], self._on_emg, SIGNAL_QOS)
        # the estimates published lately, to publish again for a copilot that restarted (~/resend)
        self.history = EstimateHistory(600)
        self._publish_lock = threading.Lock()
        from bci_interfaces.srv import Resend
        self.create_service(Resend, "~/resend", self._srv_resend)
        self._jobs: queue.Queue = queue.Queue()
        self._outstanding = 0  # windows queued for the inference thread or held by it
        self._outstanding_lock = threading.Lock()
        self._inline_batches = 0  # batches decoded in the executor's thread
        self._latency_s = RecentSamples(5000)
        self._published = 0
        self._batches = 0
        self._max_batch_seen = 0
        self._rejections_at_last_diag = 0
        self._gaps_at_last_diag = 0
        self._nan_at_last_diag = 0
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._infer_loop, name="decoder_inference", daemon=True)
        self._worker.start()
        self._diag = DiagnosticsCadence(float(p["diagnostics_period_s"]))
        self.create_timer(self._diag.period_s, self._diagnostics_timer)
        self.get_logger().info(
            f"decoding with {decoder.model_id} ({'EEG+EMG' if decoder.uses_emg else 'EEG'}; window "
            f"{decoder.window} samples, delay {decoder.meta['delay_s']:.3f} s, step {self.stream.step}) on {device}"
            f", on {_RUNTIME_LABELS[decoder.runtime]}")

    # ------------------------------------------------------------------ input
    def _make_gates(self) -> GateSet:
        """One source per stream, every frame checked (and against the checkpoint) before it reaches the
        filters (bci_common.stream_lock); a refusal is counted as a rejected frame and logged."""
        from bci_learning.checkpoint import CheckpointMismatch

        def fits(check):
            def expect(msg):
                try:
                    check(list(msg.channel_names), float(msg.sampling_rate))
                except (CheckpointMismatch, ValueError) as e:
                    return "checkpoint_mismatch", str(e)
                return None
            return expect

        def refused(text: str) -> None:
            self.stream.reject(text)
            self._throttled_log("error", f"frame refused: {text}")

        gates = GateSet(log=lambda _level, line: self.get_logger().error(line))
        gates.add("eeg", StreamGate(TOPICS["eeg"], unit="uV", publishers=graph_publishers(self),
                                    expect=fits(self.stream.check_eeg), on_refuse=refused))
        if self.decoder.uses_emg:
            gates.add("emg", StreamGate(TOPICS["emg"], publishers=graph_publishers(self),
                                        expect=fits(self.stream.check_emg), on_refuse=refused))
        return gates

    def _refuse(self, topic: str, err: Exception) -> None:
        self._throttled_log("error", f"{topic}: frame refused: {err}")  # one of a kind per 5 s

    def _internal_error(self, topic: str, err: Exception) -> None:
        self.stream.reject(f"{topic}: internal error {type(err).__name__}: {err}; streams reset")
        self.stream.reset()
        self.get_logger().error(f"{topic}: internal error {type(err).__name__}: {err}; streams reset")

    def _on_eeg(self, msg) -> None:
        from bci_learning.checkpoint import CheckpointMismatch

        received_ns = time.time_ns()
        taken = self.gates["eeg"].admit(msg)
        if taken is None:  # refused or a resend: counted by the gate, nothing else changes
            return
        stamp_ns = time_msg_to_ns(msg.header.stamp) + int(round(taken.row_offset * 1e9 / float(msg.sampling_rate)))
        try:
            jobs = self.stream.push_eeg(taken.data, taken.first_sample, stamp_ns=stamp_ns,
                                        source_wall_ns=time_msg_to_ns(msg.source_wall_time),
                                        channel_names=msg.channel_names, fs_hz=float(msg.sampling_rate),
                                        unit=msg.unit, receive_wall_ns=received_ns)
        except (CheckpointMismatch, ValueError) as e:
            self._refuse("/eeg/raw", e)
            return
        except Exception as e:
            self._internal_error("/eeg/raw", e)
            return
        if jobs:
            self._dispatch(jobs)
        elif self._diag.due():  # a frame that completed no window: the graph's quiet time (DiagnosticsCadence)
            self._publish_diagnostics()

    def _on_emg(self, msg) -> None:
        from bci_learning.checkpoint import CheckpointMismatch

        taken = self.gates["emg"].admit(msg)
        if taken is None:  # refused or a resend: counted by the gate, nothing else changes
            return
        try:
            jobs = self.stream.push_emg(taken.data, taken.first_sample, channel_names=msg.channel_names,
                                        fs_hz=float(msg.sampling_rate), unit=msg.unit)
        except (CheckpointMismatch, ValueError) as e:
            self._refuse("/emg/raw", e)
            return
        except Exception as e:
            self._internal_error("/emg/raw", e)
            return
        if jobs:
            self._dispatch(jobs)
        elif self._diag.due():  # a frame that completed no window: the graph's quiet time (DiagnosticsCadence)
            self._publish_diagnostics()

    # ------------------------------------------------------------------ inference and output
    def _dispatch(self, jobs: list) -> None:
        """Decode `jobs` (from the executor's thread): at once, in this thread, when nothing is waiting
        for the inference thread and they are few (a node that keeps up: no hand-over between threads,
        which cost a window about a millisecond of waiting for the other thread to wake and take the
        interpreter); else queued for the inference thread, which takes what is waiting in batches. Only
        this thread adds jobs, and only when the inference thread holds none, so the order holds."""
        with self._outstanding_lock:
            inline = self._outstanding == 0 and len(jobs) <= _INLINE_MAX_WINDOWS
            if not inline:
                self._outstanding += len(jobs)
                self._jobs.put(jobs)
        if inline:
            self._infer_and_publish(jobs)
            self._inline_batches += 1

    def _infer_and_publish(self, batch: list) -> None:
        try:
            estimates = self.stream.infer(batch)
        except Exception as e:
            self.stream.reject(f"inference failed: {type(e).__name__}: {e}")
            self.get_logger().error(f"inference failed on {len(batch)} windows: {e}")
            return
        self._batches += 1
        self._max_batch_seen = max(self._max_batch_seen, len(batch))
        for est in estimates:
            self._publish(est)
        self._diag.work()

    def _infer_loop(self) -> None:
        pending: list = []
        while not self._stop.is_set():
            if not pending:
                try:
                    pending.extend(self._jobs.get(timeout=0.1))
                except queue.Empty:
                    continue
            while True:  # take everything that is waiting: one batch when behind
                try:
                    pending.extend(self._jobs.get_nowait())
                except queue.Empty:
                    break
            batch, pending = pending[:self.max_batch], pending[self.max_batch:]
            try:
                self._infer_and_publish(batch)
            finally:
                with self._outstanding_lock:
                    self._outstanding -= len(batch)

    def _publish(self, est) -> None:
        from geometry_msgs.msg import Point

        j = est.job
        hand = self._HandEstimate()
        hand.header.stamp = ns_to_time_msg(j.stamp_ns)
        hand.header.frame_id = self.frame_id
        i, t, m = (float(v) for v in est.index_m), (float(v) for v in est.thumb_m), (float(v) for v in est.midpoint_m)
        hand.index = Point(x=next(i), y=next(i), z=next(i))
        hand.thumb = Point(x=next(t), y=next(t), z=next(t))
        hand.midpoint = Point(x=next(m), y=next(m), z=next(m))
        hand.window_first_sample = int(j.first_sample)
        hand.window_last_sample = int(j.last_sample)
        hand.delay_s = float(self.decoder.meta["delay_s"])
        hand.source_wall_time = ns_to_time_msg(j.source_wall_ns)
        hand.model_id = self.decoder.model_id
        hand.uses_emg = self.decoder.uses_emg
        hand.receive_time = ns_to_time_msg(j.receive_wall_ns)
        hand.inference_start_time = ns_to_time_msg(est.inference_start_ns)
        hand.inference_end_time = ns_to_time_msg(est.inference_end_ns)
        hand.batch_size = int(est.batch_size)
        now_ns = time.time_ns()
        hand.publish_time = ns_to_time_msg(now_ns)
        latency_s = (now_ns - j.source_wall_ns) / 1e9
        hand.latency_s = float(latency_s)
        pt = self._PointStamped()
        pt.header = hand.header
        pt.point = hand.midpoint
        with self._publish_lock:
            self.hand_pub.publish(hand)
            self.mid_pub.publish(pt)
            self.history.add(j.last_sample, hand, pt)
        self._latency_s.append(latency_s)
        self._published += 1

    def _srv_resend(self, request, response):
        """Publish again the estimates held whose window ends at ``from_sample`` or later."""
        def again(hand, pt):
            self.hand_pub.publish(hand)
            self.mid_pub.publish(pt)

        with self._publish_lock:
            r = self.history.resend(int(request.from_sample) - 1, again)
        response.success = r.not_held == 0
        response.resent_from, response.samples_not_held, response.messages_resent = r.first, r.not_held, r.messages
        response.message = f"{r.messages} estimates sent again from window end {r.first}" + (
            f"; {r.not_held} samples of windows before it no longer held" if r.not_held else "")
        self.get_logger().info(f"~/resend from {int(request.from_sample)}: {response.message}")
        return response

    def _diagnostics_timer(self) -> None:
        if self._diag.due():
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        c = self.stream.counters
        lat = self._latency_s.percentiles((50, 99))
        values = {
            "model_id": self.decoder.model_id, "checkpoint": self.checkpoint_path,
            "uses_emg": self.decoder.uses_emg, "runtime": self.decoder.runtime, "step": self.stream.step,
            "window": self.stream.window,
            "windows": self._published, "windows_pending": self._outstanding,
            "inline_batches": self._inline_batches,
            "windows_nan_skipped": c.windows_nan_skipped, "windows_dropped_overflow": c.windows_dropped_overflow,
            "gaps": c.eeg_gaps + c.emg_gaps, **c.to_dict(),
            "inference_batches": self._batches, "max_batch": self._max_batch_seen,
            "latency_p50_ms": lat[0] * 1e3 if lat is not None else float("nan"),
            "latency_p99_ms": lat[1] * 1e3 if lat is not None else float("nan"),
            **self.matches.diagnostics(),
        }
        gate_values, gate_error = self.gates.diagnostics()
        values.update(gate_values)
        level, message = DiagnosticStatus.OK, "ok"
        if gate_error is not None and self.gates.has_foreign:
            level, message = DiagnosticStatus.ERROR, gate_error
        elif c.rejected_frames > self._rejections_at_last_diag:
            level, message = DiagnosticStatus.ERROR, f"frames refused: {c.last_rejection}"
        elif (c.eeg_gaps + c.emg_gaps + c.stream_restarts > self._gaps_at_last_diag
              or c.windows_nan_skipped > self._nan_at_last_diag):
            level, message = DiagnosticStatus.WARN, "gap, restart or NaN samples in the input (see counters)"
        self._rejections_at_last_diag = c.rejected_frames
        self._gaps_at_last_diag = c.eeg_gaps + c.emg_gaps + c.stream_restarts
        self._nan_at_last_diag = c.windows_nan_skipped
        self.diag_pub.publish(diagnostic_array(self, "decoder_node", values, level=level, message=message))

    def close(self) -> None:
        """Stop the inference thread (called by run_node before destroying the node)."""
        self._stop.set()
        self._worker.join(timeout=2.0)


def main(args=None) -> int:
    return run_node(DecoderNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
