"""Live acquisition: a Lab Streaming Layer inlet publishing the same topics as the replay.

Run (an amplifier's LSL outlet of type EEG; optionally an EMG outlet and a marker stream)::

    python -m eeg_source_node.lsl_source_node --ros-args -p eeg_stream_type:=EEG \\
        -p emg_stream_name:=MyEMG -p markers_stream_name:=TaskMarkers

Swapping the replay for this node is all a lab changes to run the graph live: it publishes (relative
names: a namespace applies, remapping moves one)

================  ==========================  ==============  ==================================
topic             type                        QoS             what
================  ==========================  ==============  ==================================
/eeg/raw          bci_interfaces/NeuroFrame   SIGNAL_PUB_QOS  the 32 EEG channels by name, uV,
                                                              500 Hz
/emg/raw          bci_interfaces/NeuroFrame   SIGNAL_PUB_QOS  the 5 EMG channels by name, 4 kHz
                                                              (optional)
/kinematics/true  bci_interfaces/NeuroFrame   SIGNAL_PUB_QOS  a tracker stream's channels, 500 Hz
                                                              (optional; default Px1..Pz4, m)
/sensors/grasp    bci_interfaces/NeuroFrame   SIGNAL_PUB_QOS  grip_force_n, load_force_n,
                                                              object_height_m, 500 Hz (optional)
/trial/events     bci_interfaces/TrialEvent   EVENT_QOS       from a marker stream (optional)
/diagnostics      diagnostic_msgs/...         STATE_QOS       samples, gaps, NaN-flagged samples,
                                                              latency
================  ==========================  ==============  ==================================

Each stream is resolved by name and/or type, and must have the expected nominal rate and a channel
label (``desc/channels/channel/label``) for each expected channel; channels are taken by name in the
graph's order (extra channels are ignored), and a stream that does not fit is refused with an error
saying what differs (exit code 1). ``<kind>_stream_channels`` maps other labels onto the graph's names.
EEG and EMG are scaled to microvolts from the channels' unit metadata (or ``<kind>_unit_scale``).

Acquisition starts once every subscriber of the graph is matched: each publisher must have matched
as many subscriptions as the ROS graph shows on its topic (and at least ``wait_for_subscribers`` on
/eeg/raw), so no node's buffer begins later than another's. With ``start_paused`` it first waits for a
call of ``~/start`` (std_srvs/Trigger), as the replay does; run_pipeline.py calls it once the whole graph
is up. Until then no sample is pulled from the outlets, and ``first_sample`` 0 is the first sample
acquired after the match.

``first_sample`` counts each stream's samples from the first one received, contiguous; a jump of the
LSL timestamps by more than ``gap_threshold_s`` is a gap, counted on /diagnostics and shown as a jump in
``first_sample``. ``header.stamp`` is the sample's LSL timestamp, corrected for the outlet's clock offset
(LSL clock synchronisation and de-jittering), on the wall clock. ``source_wall_time`` = publication.

Marker strings are ``trial_start``, ``led_on``, ``led_off`` or ``trial_end``, optionally followed by
``key=value`` pairs (``participant``, ``series``, ``lift``, ``weight_id``, ``surface_id``), e.g.
``"trial_start participant=1 series=2 lift=3 weight_id=2 surface_id=1"``; the event's ``sample_index``
is the EEG sample nearest to the marker's timestamp, and it is published once the EEG stream has reached
that time (at most 2 s after the marker arrived).
"""
from __future__ import annotations

import threading
import time

import numpy as np
from rclpy.node import Node

from eeg_source_node.lsl_inlet import (LslStreamError, Rechunker, StreamRequirement, check_stream,
                                       lsl_to_wall_offset_s, resolve_stream)
from bci_common.graph import DATASET_FRAME, EVENT_CODES as _EVENT_CODES, EVENT_NAMES, SENSOR_CHANNELS, SIGNAL_TOPICS
from bci_common.graph import TOPICS as GRAPH_TOPICS
from bci_common.history import FrameHistory, fill_resend_response
from bci_common.matching import EndpointMatches
from bci_common.stream_lock import draw_stream_id
from bci_common.ros_common import (EVENT_QOS, SIGNAL_PUB_QOS, STATE_QOS, array_to_neuroframe,
                                   declare_parameters, diagnostic_array, ns_to_time_msg, run_node)

TOPICS = SIGNAL_TOPICS


def _defaults():
    from bci_data.dataset import (EEG_CHANNELS, EEG_RATE_HZ, EMG_CHANNELS, EMG_RATE_HZ,
                                         KIN_POSITION_COLUMNS, KIN_RATE_HZ)
    return {
        "eeg": ("EEG", list(EEG_CHANNELS), EEG_RATE_HZ, "uV", ""),
        "emg": ("", list(EMG_CHANNELS), EMG_RATE_HZ, "uV", ""),
        "kinematics": ("", list(KIN_POSITION_COLUMNS), KIN_RATE_HZ, "SI", DATASET_FRAME),
        "sensors": ("", list(SENSOR_CHANNELS), KIN_RATE_HZ, "SI", DATASET_FRAME),
    }


def parameters() -> dict:
    """The node's parameters, ``name -> (default, description[, options])`` (see bci_common.parameters)."""
    d = _defaults()
    params = {}

    def declare(name, default, description, type_name=None, **options):
        if type_name is not None:
            options["type"] = type_name
        params[name] = (default, description, options) if options else (default, description)

    for kind, (type_default, channels, rate, _, _) in d.items():
        label = kind.upper() if kind in ("eeg", "emg") else kind
        declare(f"{kind}_stream_name", "", f"LSL name of the {label} stream ('' = any name)")
        declare(f"{kind}_stream_type", type_default,
                f"LSL type of the {label} stream" + (" (a stream is required)" if kind == "eeg" else
                                                     "; the stream is used when its name or type is set"))
        declare(f"{kind}_channels", channels, f"Channel names published on /{TOPICS[kind]}, in order")
        declare(f"{kind}_stream_channels", [],
                f"Labels in the LSL stream carrying {kind}_channels, in the same order ([] = the same names)",
                "string[]")
        declare(f"{kind}_rate_hz", rate, f"Hz; nominal rate the {label} stream must have", positive=True)
        declare(f"{kind}_unit_scale", 0.0, "Factor from the stream's values to the published unit "
                                          "(0 = from the channels' unit metadata: V, mV or uV to uV)")
    declare("markers_stream_name", "", "LSL name of a marker stream for /trial/events ('' = none)")
    declare("markers_stream_type", "", "LSL type of the marker stream ('' = any, when a name is given)")
    declare("participant", 0, "Participant reported on /trial/events when the markers do not say")
    declare("resolve_timeout_s", 10.0, "s to wait for each stream to be found", positive=True)
    declare("chunk_ms", 20.0, "ms of samples per published chunk (at most; a late partial chunk goes out)",
            positive=True, range=(None, 60_000.0))
    declare("gap_threshold_s", 0.1, "s; a jump of the LSL timestamps by more than this is a gap", positive=True)
    declare("wait_for_subscribers", 1, "Subscribers /eeg/raw must have before acquisition starts "
                                       "(0 = do not wait)", range=(0, 1000))
    declare("wait_timeout_s", 0.0, "s; start anyway after this (0 = wait as long as it takes)", range=(0.0, None))
    declare("start_paused", False, "Wait for ~/start before acquiring (then for the graph's subscribers)")
    declare("diagnostics_period_s", 1.0, "s between /diagnostics messages", range=(0.01, 3600.0))
    declare("history_s", 30.0, "s of signal (every stream) held to publish again on ~/resend, for a node that "
                               "restarted", positive=True, range=(None, 3600.0))
    return params


class LslSourceNode(Node):
    """Resolves the LSL streams, checks them, and publishes them; see the module docstring."""

    def __init__(self):
        super().__init__("lsl_source_node")
        self.matches = EndpointMatches()  # its endpoints' own matches, on /diagnostics (bci_common.matching)
        self.streams = {}
        d = _defaults()

        values = declare_parameters(self, parameters(), dynamic_typing=True)
        g = values.__getitem__
        timeout_s = float(g("resolve_timeout_s"))
        chunk_ms = float(g("chunk_ms"))
        gap_s = float(g("gap_threshold_s"))
        self.min_subscribers = int(g("wait_for_subscribers"))
        self.wait_timeout_s = float(g("wait_timeout_s"))
        self.default_participant = int(g("participant"))
        self._start_requested = threading.Event()
        if not g("start_paused"):
            self._start_requested.set()

        import pylsl
        from bci_interfaces.msg import NeuroFrame, TrialEvent
        from diagnostic_msgs.msg import DiagnosticArray
        self._TrialEvent = TrialEvent
        flags = pylsl.proc_clocksync | pylsl.proc_dejitter | pylsl.proc_monotonize | pylsl.proc_threadsafe
        for kind, (_, _, _, unit, frame) in d.items():
            name, stype = str(g(f"{kind}_stream_name") or ""), str(g(f"{kind}_stream_type") or "")
            if kind != "eeg" and not name and not stype:
                continue
            stream_channels = tuple(c for c in (g(f"{kind}_stream_channels") or []) if c)
            req = StreamRequirement(kind=kind, name=name, type=stype, channels=tuple(g(f"{kind}_channels")),
                                    rate_hz=float(g(f"{kind}_rate_hz")),
                                    stream_channels=stream_channels,
                                    unit_scale=float(g(f"{kind}_unit_scale")))
            info = resolve_stream(req, timeout_s)
            inlet = pylsl.StreamInlet(info, max_buflen=360, recover=True, processing_flags=flags)
            layout = check_stream(inlet.info(timeout=timeout_s), req)
            n_chunk = max(1, int(round(chunk_ms * 1e-3 * layout.rate_hz)))
            self.streams[kind] = {
                "inlet": inlet, "layout": layout, "unit": unit, "frame": frame,
                "rechunker": Rechunker(n_chunk, layout.rate_hz, gap_threshold_s=gap_s,
                                       max_wait_s=2 * chunk_ms * 1e-3),
                "pub": self.matches.publisher(self, NeuroFrame, TOPICS[kind], SIGNAL_PUB_QOS),
                "samples": 0, "chunks": 0, "flagged": 0, "last_rx": None, "latency_s": float("nan"),
            }
            self.get_logger().info(
                f"{kind}: LSL stream {layout.stream_name!r} ({layout.source_id or 'no source id'}), "
                f"{layout.rate_hz:g} Hz, {len(layout.channels)} of its {layout.n_stream_channels} channels "
                f"mapped by name, x{layout.scale:g} to {unit}"
                + (f"; ignored: {layout.ignored_labels}" if layout.ignored_labels else ""))
        self.markers = None
        m_name, m_type = str(g("markers_stream_name") or ""), str(g("markers_stream_type") or "")
        if m_name or m_type:
            req = StreamRequirement(kind="markers", name=m_name, type=m_type, channels=(), rate_hz=0.0)
            info = resolve_stream(req, timeout_s)
            inlet = pylsl.StreamInlet(info, max_buflen=360, recover=True, processing_flags=flags)
            full = inlet.info(timeout=timeout_s)
            if full.channel_format() != pylsl.cf_string:
                raise LslStreamError(f"markers stream {full.name()!r}: channel format is not string; "
                                     f"expected string markers such as 'led_on'")
            self.markers = {"inlet": inlet, "events": 0, "unknown": 0}
        self._pending_markers: list = []  # (text, LSL time, arrival): published once the EEG reaches them
        self.event_pub = self.matches.publisher(self, TrialEvent, GRAPH_TOPICS["events"], EVENT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, GRAPH_TOPICS["diagnostics"], STATE_QOS)
        self.create_timer(float(g("diagnostics_period_s")),
                          self._publish_diagnostics)
        self.offset_s = lsl_to_wall_offset_s()
        from std_srvs.srv import Trigger
        from std_srvs.srv import SetBool
        from bci_interfaces.srv import Resend
        self.create_service(Trigger, "~/start", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        # a node that restarts: the runner holds the acquisition (the inlets keep what the amplifier sends, up
        # to their 360 s) and has the frames it missed published again from the history
        self.stream_id = draw_stream_id()
        self.history = FrameHistory(float(g("eeg_rate_hz")), float(g("history_s")))
        self._publish_lock = threading.Lock()
        self._paused = threading.Event()
        self.create_service(SetBool, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/resume", self._srv_resume)
        self.create_service(Resend, "~/resend", self._srv_resend)
        self.state = "waiting for ~/start" if not self._start_requested.is_set() else "waiting for subscribers"
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._run, name="lsl", daemon=True)]
        self._threads[0].start()

    def _srv_pause(self, request, response):
        """Hold (true) or resume (false) the acquisition: held, nothing is pulled from the inlets."""
        (self._paused.set if request.data else self._paused.clear)()
        response.success, response.message = True, "paused" if request.data else "resumed"
        return response

    def _srv_resume(self, request, response):
        self._paused.clear()
        response.success, response.message = True, "resumed"
        return response

    def _srv_resend(self, request, response):
        """Publish again every frame held from EEG sample ``from_sample`` on (a restarted node's missed ones)."""
        with self._publish_lock:
            r = self.history.resend(int(request.from_sample), lambda kind, msg: self.streams[kind]["pub"].publish(msg))
        said = fill_resend_response(response, r)
        self.get_logger().info(f"~/resend from {int(request.from_sample)}: {said}")
        return response

    def _srv_start(self, request, response):
        response.success = not self._start_requested.is_set()
        response.message = "started" if response.success else "already started"
        self._start_requested.set()
        return response

    def _srv_stop(self, request, response):
        """End acquisition at a chunk every subscriber has: stop pulling, then wait (up to 2 s per topic)
        until each matched subscriber acknowledged what was published. A reliable writer that is gone
        cannot resend, so a subscriber that was behind (a slower process on a busy machine) would
        otherwise lose the last chunks the others got; the runner calls it before stopping the graph."""
        from rclpy.duration import Duration

        self._stop_acquiring()
        self.state = "stopped"
        late = [pub.topic_name for pub in [s["pub"] for s in self.streams.values()] + [self.event_pub]
                if pub.get_subscription_count() > 0 and not pub.wait_for_all_acked(Duration(seconds=2.0))]
        eeg = self.streams["eeg"]["samples"] if "eeg" in self.streams else 0
        response.success = not late
        response.message = (f"stopped after {eeg} EEG samples; "
                            + (f"not acknowledged within 2 s on {', '.join(late)}" if late
                               else "every subscriber acknowledged them"))
        return response

    def _stop_acquiring(self) -> None:
        """End the acquisition thread (at most 2 s): nothing is pulled or published after it."""
        self._stop.set()
        for t in self._threads:
            if t.is_alive() and t is not threading.current_thread():
                t.join(timeout=2.0)

    def _unmatched(self) -> list[str]:
        """Topics whose publisher has matched fewer subscriptions than the graph shows (or than awaited)."""
        out = []
        for kind, s in self.streams.items():
            pub = s["pub"]
            want = self.count_subscribers(pub.topic_name)
            if kind == "eeg":
                want = max(want, self.min_subscribers)
            if pub.get_subscription_count() < want:
                out.append(f"{pub.topic_name} {pub.get_subscription_count()} of {want}")
        return out

    # ------------------------------------------------------------------ acquisition
    def _run(self) -> None:
        while not self._start_requested.wait(0.1):
            if self._stop.is_set():
                return
        self.state = "waiting for subscribers"
        t0 = last_log = time.monotonic()
        while self._unmatched():
            if self._stop.is_set():
                return
            now = time.monotonic()
            if self.wait_timeout_s > 0 and now - t0 > self.wait_timeout_s:
                self.get_logger().warning(f"acquiring without the awaited subscribers after "
                                          f"{self.wait_timeout_s:g} s: {', '.join(self._unmatched())}")
                break
            if now - last_log > 5.0:
                self.get_logger().info(f"waiting for subscribers: {', '.join(self._unmatched())}")
                last_log = now
            time.sleep(0.02)
        for s in self.streams.values():
            s["inlet"].open_stream(timeout=10.0)
        if self.markers:
            self.markers["inlet"].open_stream(timeout=10.0)
        self.state = "acquiring"
        self.get_logger().info("acquiring")
        last_offset = time.monotonic()
        while not self._stop.is_set():
            busy = False
            if self._paused.is_set():
                time.sleep(0.005)
                continue
            for kind, s in self.streams.items():
                data, ts = s["inlet"].pull_chunk(timeout=0.0, max_samples=4096)
                now = time.monotonic()
                if ts:
                    busy = True
                    s["last_rx"] = now
                    arr = np.asarray(data, dtype=np.float32)[:, s["layout"].columns]
                    if s["layout"].scale != 1.0:
                        arr = arr * np.float32(s["layout"].scale)
                    chunks = s["rechunker"].push(arr, np.asarray(ts), now)
                else:
                    chunks = s["rechunker"].flush_due(now)
                for c in chunks:
                    self._publish_chunk(kind, s, c)
            if self.markers:
                samples, ts = self.markers["inlet"].pull_chunk(timeout=0.0)
                now = time.monotonic()
                for sample, t in zip(samples, ts):
                    busy = True
                    self._pending_markers.append((str(sample[0]), float(t), now))
                self._publish_due_markers(now)
            if time.monotonic() - last_offset > 1.0:  # follow the wall clock's adjustments
                self.offset_s = 0.9 * self.offset_s + 0.1 * lsl_to_wall_offset_s()
                last_offset = time.monotonic()
            if not busy:
                time.sleep(0.002)

    def _publish_chunk(self, kind, s, chunk) -> None:
        lay = s["layout"]
        stamp_ns = int(round((chunk.first_timestamp_s + self.offset_s) * 1e9))
        msg = array_to_neuroframe(chunk.data, first_sample=chunk.first_sample, sampling_rate=lay.rate_hz,
                                  channel_names=lay.channels, unit=s["unit"], stamp_ns=stamp_ns,
                                  frame_id=s["frame"], stream_id=self.stream_id)
        with self._publish_lock:
            s["pub"].publish(msg)
            self.history.add(kind, msg)
        s["samples"] += chunk.data.shape[0]
        s["chunks"] += 1
        s["flagged"] += len(msg.flagged_samples)
        last_sample_time_s = chunk.first_timestamp_s + (chunk.data.shape[0] - 1) / lay.rate_hz + self.offset_s
        s["latency_s"] = time.time() - last_sample_time_s

    def _publish_due_markers(self, now: float) -> None:
        """Publish the markers whose time the EEG stream has reached (or that waited over 2 s)."""
        eeg_ts = self.streams["eeg"]["rechunker"].last_timestamp_s
        keep = []
        for text, t, arrived in self._pending_markers:
            if (eeg_ts is not None and eeg_ts >= t) or now - arrived > 2.0:
                self._publish_marker(text, t)
            else:
                keep.append((text, t, arrived))
        self._pending_markers = keep

    def _publish_marker(self, text: str, lsl_ts: float) -> None:
        parts = text.split()
        code = _EVENT_CODES.get(parts[0].lower()) if parts else None
        if code is None:
            self.markers["unknown"] += 1
            self.get_logger().warning(f"marker {text!r} ignored; expected one of {sorted(_EVENT_CODES)}")
            return
        fields = {}
        for p in parts[1:]:
            k, _, v = p.partition("=")
            try:
                fields[k] = float(v)
            except ValueError:
                pass
        msg = self._TrialEvent()
        msg.header.stamp = ns_to_time_msg(int(round((lsl_ts + self.offset_s) * 1e9)))
        msg.event, msg.event_name = code, EVENT_NAMES[code]
        msg.sample_index = self.streams["eeg"]["rechunker"].sample_index_at(lsl_ts)
        msg.participant = int(fields.get("participant", self.default_participant))
        msg.series = int(fields.get("series", 0))
        msg.lift = int(fields.get("lift", 0))
        msg.weight_id = int(fields.get("weight_id", 0))
        from bci_data.dataset import WEIGHT_KG
        msg.weight_kg = float(fields.get("weight_kg", WEIGHT_KG.get(msg.weight_id, 0.0)))
        msg.surface_id = int(fields.get("surface_id", 0))
        msg.source_wall_time = ns_to_time_msg(time.time_ns())
        self.event_pub.publish(msg)
        self.markers["events"] += 1

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        values = {"state": self.state}
        stale = []
        now = time.monotonic()
        for kind, s in self.streams.items():
            r = s["rechunker"]
            values.update({f"{kind}_stream": s["layout"].stream_name, f"{kind}_samples": s["samples"],
                           f"{kind}_chunks": s["chunks"], f"{kind}_gaps": r.gaps,
                           f"{kind}_missed_samples": r.missed_samples,
                           f"{kind}_nan_flagged_samples": s["flagged"],
                           f"{kind}_latency_ms": 1e3 * s["latency_s"]})
            if self.state == "acquiring" and (s["last_rx"] is None or now - s["last_rx"] > 2.0):
                stale.append(kind)
        if self.markers:
            values.update({"events": self.markers["events"], "unknown_markers": self.markers["unknown"]})
        values["clock_offset_s"] = self.offset_s
        values.update(self.matches.diagnostics())
        gaps = sum(s["rechunker"].gaps for s in self.streams.values())
        flagged = sum(s["flagged"] for s in self.streams.values())
        level = DiagnosticStatus.WARN if (stale or gaps or flagged) else DiagnosticStatus.OK
        message = self.state + (f"; no samples for 2 s from {stale}" if stale else "") + \
            (f"; {gaps} gaps" if gaps else "") + (f"; {flagged} NaN-flagged samples" if flagged else "")
        self.diag_pub.publish(diagnostic_array(self, "eeg_source_node: lsl", values, level=level,
                                               message=message))

    def close(self) -> None:
        """Stop acquisition and close the inlets (run_node calls it before destroying the node)."""
        self._stop_acquiring()
        for s in list(self.streams.values()) + ([self.markers] if self.markers else []):
            try:
                s["inlet"].close_stream()
            except Exception:
                pass


def main(args=None) -> int:
    """Entry point: ``python -m eeg_source_node.lsl_source_node --ros-args -p ...``."""
    return run_node(LslSourceNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
