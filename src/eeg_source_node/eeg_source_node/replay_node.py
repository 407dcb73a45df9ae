"""Replay node: streams a span of a WAY-EEG-GAL series (or the stand-in's) onto the graph's topics, paced in
real time: the continuous series (HS) as an amplifier delivers it, from the first selected lift to
the last, each sample once (``eeg_source_node.replay_plan``; the playing thread is
``eeg_source_node.player``).

Run::

    python -m eeg_source_node.replay_node --ros-args -p participant:=1 -p series:=[1] -p lifts:=[1,2] \\
        -p speed:=1.0 -p data_folder:=/data/way-eeg-gal
    python -m eeg_source_node.replay_node --ros-args -p recording:=session.xdf -p channel_map:=lab.yaml

With ``recording`` set it plays a lab's own file instead (XDF, or one MNE reads: EDF, BDF, BrainVision,
FIF), read by ``eeg_source_node.recording_file`` through its channel map into the same kind of recording,
so the same plan, player and publishers play it; a stream the file lacks (kinematics, EMG, sensors) has no
publisher.

Publishes (QoS from :mod:`bci_common.qos`; every name relative, so a namespace applies, except /clock,
which ROS time sources read by its absolute name):

================  ===============================  ==============  ==============================
topic             type                             QoS             what
================  ===============================  ==============  ==============================
/eeg/raw          bci_interfaces/NeuroFrame        SIGNAL_PUB_QOS  32 EEG channels, uV, 500 Hz
/emg/raw          bci_interfaces/NeuroFrame        SIGNAL_PUB_QOS  5 EMG channels, as stored, 4 kHz
/kinematics/true  bci_interfaces/NeuroFrame        SIGNAL_PUB_QOS  45 kin columns, SI, 500 Hz
/sensors/grasp    bci_interfaces/NeuroFrame        SIGNAL_PUB_QOS  grip_force_n, load_force_n,
                                                                   object_height_m, trial_marker,
                                                                   500 Hz
/trial/events     bci_interfaces/TrialEvent        EVENT_QOS       trial start/end, LED on/off
/clock            rosgraph_msgs/Clock              reliable, 10    replay time (for use_sim_time)
/diagnostics      diagnostic_msgs/DiagnosticArray  STATE_QOS       counters, NaN-flagged samples,
                                                                   lateness
================  ===============================  ==============  ==============================

Chunks grow with the speed (``scale_chunks_with_speed``, on by default), so that about
``1000 / chunk_ms`` chunks a second leave at any speed instead of ``speed`` times as many: a step holds
``chunk_ms`` of signal (20 ms = 10 EEG samples) up to 1x, ``chunk_ms x ceil(speed)`` above 1x, at most
``max_chunk_ms`` (1000 ms); as fast as possible (speed 0) every step holds ``max_chunk_ms``. A change
of ``speed`` while playing applies from the next step. The samples, events and ``first_sample``
counters are those of the fixed-size replay; only how they are grouped into messages changes
(``replay_plan.scaled_chunk_samples``).

Signal streams are reliable and volatile; the publishers keep the last 2000 chunks for retransmission
(2000 x the chunk length: 40 s of EEG up to 1x, and at every speed with ``scale_chunks_with_speed``
false; ``40 x ceil(speed)`` s of EEG above 1x until the chunks reach ``max_chunk_ms``, so about 40 s of
wall time either way; ``2000 x max_chunk_ms``, 2000 s of EEG by default, from there and as fast as
possible), and subscribers use SIGNAL_QOS (keep-all), so a subscriber that is slow loses nothing.
Every published sample is the file's sample, in order; ``first_sample`` counts each stream's samples
from the start of the replay, contiguous across lifts, series and repeats (a folder with WS files only
jumps over the samples no window holds). ``header.stamp`` is the replay time of the chunk's first
sample (``start_time_s`` + sample / rate); ``source_wall_time`` is the wall clock at publication. A
chunk is published when its last sample is due (as an amplifier sends it), so at 1x the replay behaves
like live acquisition. Kinematics and sensors have frame_id ``way_eeg_gal``. A sample holding NaN is
published as it is, its row listed in ``flagged_samples`` and counted on /diagnostics.

Trial events are published on /trial/events and, sample-aligned as an amplifier delivers triggers, in
the last channel of /sensors/grasp, ``trial_marker`` (``bci_common.graph.MARKER_CHANNEL``): 0 on every
sample but those where events fall, which hold ``bci_common.graph.marker_value`` of their codes
(``bci_common.graph.marker_events`` reads it back; several events may share a sample).

Services: ``~/start`` (Trigger: start, or start again after a stop, the sample counters continuing),
``~/stop`` (Trigger), ``~/pause`` (SetBool: true pauses, false resumes), ``~/resume`` (Trigger),
``~/resend`` (bci_interfaces/Resend: publish again the frames held from an EEG sample on, for a node that
restarted; ``history_s`` of signal is held). Every frame carries the source's ``stream_id``, drawn at
start (bci_common.stream_lock).
The ``speed`` parameter can be changed while the replay runs.

Speed 0 plays as fast as possible without outrunning reliable delivery: every ``ack_every_chunks``
chunks (``max_chunk_ms`` each, unless ``scale_chunks_with_speed`` is false) the node waits until every
matched subscriber has acknowledged all it was sent, so no chunk leaves the publisher's history
unacknowledged; a keep-all subscriber that falls behind stops acknowledging once its queue is full,
which holds the replay back to its pace. (With Fast DDS the node sets its writers' heartbeat to 10 ms,
through a profile file, unless one is configured already: acknowledgements then come within 10 ms
instead of the default 3 s.)
"""
from __future__ import annotations

import threading
import time

import rclpy
from bci_interfaces.msg import NeuroFrame, TrialEvent
from bci_interfaces.srv import Resend
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from bci_data.dataset import WayEegGal
from eeg_source_node.pacing import validate_speed
from eeg_source_node.player import Player
from bci_common.graph import SIGNAL_TOPICS, TOPICS as GRAPH_TOPICS
from bci_common.history import FrameHistory, fill_resend_response
from bci_common.matching import EndpointMatches
from bci_common.parameters import coerce_value, parameter_specs
from bci_common.stream_lock import draw_stream_id
from bci_common.ros_common import (CLOCK_QOS, EVENT_QOS, SIGNAL_PUB_QOS, STATE_QOS, array_to_neuroframe,
                                   declare_parameters, diagnostic_array, ns_to_time_msg, run_node)
from bci_data.series import recording
from bci_data.standin import default_dataset
from eeg_source_node.replay_plan import ReplayPlan, chunk_samples_for, scaled_chunk_samples

#: stream name in replay_plan.ReplayPlan -> topic (relative, so a namespace or remapping applies)
TOPICS = SIGNAL_TOPICS

_PARAMS = {
    "data_folder": ("", "Folder of the WAY-EEG-GAL dataset (P1/ .. P12/ with HS_Px_Sy.mat, WS_Px_Sy.mat, "
                        "Px_AllLifts.mat; WS files alone also play); empty = the embedded synthetic stand-in, "
                        "generated on first use"),
    "recording": ("", "A lab's own recording to play instead of WAY-EEG-GAL: XDF, or a file MNE reads (EDF, BDF, "
                      "BrainVision .vhdr, FIF, ...); participant, series and lifts then do not apply. '' = "
                      "WAY-EEG-GAL (data_folder)"),
    "channel_map": ("", "YAML channel map of the recording: which of its channels feed the decoder's 32 EEG and 5 "
                        "EMG inputs, their units, its event texts as trial events (eeg_source_node.recording_file); "
                        "'' = the inputs' own names, V from MNE, the events' own names"),
    "recording_needs_emg": (False, "Refuse a recording without the 5 EMG inputs at 4 kHz (an EEG+EMG decoder)"),
    "participant": (1, "Participant to replay (1..12)", {"range": (1, 1000)}),
    "series": ([1], "Series to replay, in order (integer or list, 1..9)", {"range": (1, 1000)}),
    "lifts": ([], "Consecutive lifts (1-based within each series): the series is streamed from the first one's "
                  "first sample to the last one's last, each sample once; empty = the whole series",
              {"type": "integer[]", "range": (1, 100_000)}),
    "speed": (1.0, "Speed factor: 1 = real time, 10 = ten times faster, 0.5 = half; 0 = as fast as "
                   "possible without outrunning reliable delivery. Can be changed while running", {"range": (0.0, None)}),
    "chunk_ms": (20.0, "Chunk length, ms of signal (rounded to whole EEG samples: 20 ms = 10 samples at "
                       "500 Hz; EMG chunks hold 8 x as many samples), at speeds up to 1x; grown with the "
                       "speed when scale_chunks_with_speed is true", {"positive": True, "range": (None, 60_000.0)}),
    "max_chunk_ms": (1000.0, "Longest chunk, ms of signal (>= chunk_ms; rounded to whole EEG samples): the "
                             "cap on chunks grown with the speed, and the chunk length as fast as possible "
                             "(speed 0). Unused when scale_chunks_with_speed is false",
                     {"positive": True, "range": (None, 60_000.0)}),
    "scale_chunks_with_speed": (True, "Grow the chunks with the speed factor: chunk_ms x ceil(speed) ms of "
                                      "signal above 1x (so about 1000 / chunk_ms chunks leave per second of "
                                      "wall time at any speed), at most max_chunk_ms, and max_chunk_ms at "
                                      "speed 0; the next chunk follows a speed change. false = chunk_ms at "
                                      "every speed"),
    "repeat": (1, "Passes over the selection (0 = forever); sample counters continue across passes",
               {"range": (0, None)}),
    "start_paused": (False, "Wait for ~/start (or ~/pause false) before streaming"),
    "history_s": (30.0, "s of signal (every stream) held to publish again on ~/resend, for a node that restarted",
                  {"range": (0.0, 3600.0)}),
    "wait_for_subscribers": (1, "Subscribers each topic of wait_for_topics must have matched before "
                                "streaming starts; every published topic also waits until it has matched the "
                                "subscribers the ROS graph shows on it (0 = do not wait)", {"range": (0, 1000)}),
    "wait_for_topics": (["eeg/raw"], "Topics whose subscribers are waited for before streaming"),
    "wait_timeout_s": (0.0, "s; stop waiting for subscribers after this and stream anyway with a warning "
                            "(0 = wait as long as it takes)", {"range": (0.0, None)}),
    "exit_when_done": (True, "Exit (code 0) when the replay is done or stopped"),
    "start_time_s": (-1.0, "s since the epoch; replay time of the first sample (header stamps, /clock); "
                           "negative = the wall clock when streaming starts"),
    "publish_clock": (True, "Publish the replay time on /clock"),
    "ack_every_chunks": (100, "As fast as possible (speed 0): wait for the subscribers' acknowledgements "
                             "every this many chunks", {"range": (1, 1_000_000)}),
    "ack_timeout_s": (10.0, "s; a subscriber that has not acknowledged after this is reported on "
                            "/diagnostics (and waited for again)", {"range": (0.0, None)}),
    "diagnostics_period_s": (1.0, "s between /diagnostics messages", {"range": (0.01, 3600.0)}),
}


def _chunk_lengths_ms(chunk_ms, max_chunk_ms) -> tuple[float, float]:
    """Check the parameters ``chunk_ms`` (> 0 ms) and ``max_chunk_ms`` (>= chunk_ms); both in ms, finite."""
    if isinstance(chunk_ms, bool) or not isinstance(chunk_ms, (int, float)) or not 0 < chunk_ms < float("inf"):
        raise ValueError(f"parameter 'chunk_ms' must be > 0 ms (and finite), got {chunk_ms}")
    number = not isinstance(max_chunk_ms, bool) and isinstance(max_chunk_ms, (int, float))
    if not number or not chunk_ms <= float(max_chunk_ms) < float("inf"):  # NaN fails the comparison too
        raise ValueError(f"parameter 'max_chunk_ms' must be a finite number of ms >= chunk_ms "
                         f"({chunk_ms:g} ms), got {max_chunk_ms!r}")
    max_chunk_ms = float(max_chunk_ms)
    return chunk_ms, max_chunk_ms


#: the speed's declaration, for a change while running (``ros2 param set``)
_SPEED_SPEC = next(s for s in parameter_specs(_PARAMS) if s.name == "speed")


class ReplayNode(Node):
    """Streams the selected lifts; see the module docstring for topics, parameters and services."""

    def __init__(self):
        super().__init__("replay_node")
        # dynamic typing: 'series' takes an integer or a list, numbers an integer or a double; each value is
        # brought to its declared type and checked against its declared range there, naming what was given
        p = declare_parameters(self, _PARAMS, dynamic_typing=True)
        self.data_folder = str(p["data_folder"] or "")
        self.recording_path = str(p["recording"] or "")
        self.channel_map_path = str(p["channel_map"] or "")
        self.recording_needs_emg = p["recording_needs_emg"]
        self.participant = p["participant"]
        self.series = p["series"]
        if not self.series:
            raise ValueError("parameter 'series' is empty: give at least one series (e.g. [1])")
        self.lift_numbers = p["lifts"] or []
        self.chunk_ms, self.max_chunk_ms = _chunk_lengths_ms(p["chunk_ms"], p["max_chunk_ms"])
        self.scale_chunks = p["scale_chunks_with_speed"]
        self.repeat = p["repeat"]
        try:
            speed = validate_speed(p["speed"])
        except ValueError as e:
            raise ValueError(f"parameter 'speed': {e}") from None
        self.start_paused = p["start_paused"]
        self.min_subscribers = p["wait_for_subscribers"]
        self.wait_topics = [str(t) for t in (p["wait_for_topics"] or [])]
        self.wait_timeout_s = p["wait_timeout_s"]
        self.exit_when_done = p["exit_when_done"]
        self.start_time_s = p["start_time_s"]
        self.publish_clock = p["publish_clock"]
        self.ack_every = p["ack_every_chunks"]
        self.ack_timeout_s = p["ack_timeout_s"]
        diag_period_s = p["diagnostics_period_s"]

        rec = self._load_recording()
        base = chunk_samples_for(self.chunk_ms, rec.eeg_rate_hz)
        self.max_chunk_samples = max(base, chunk_samples_for(self.max_chunk_ms, rec.eeg_rate_hz))
        self.plan = ReplayPlan(rec, base, self.repeat)
        self.sources = list(rec.sources)
        del rec

        self.matches = EndpointMatches()  # its endpoints' own matches, on /diagnostics (bci_common.matching)
        # a stream the recording lacks (a lab's file without EMG, kinematics or sensors) has no publisher
        self.pubs = {s: self.matches.publisher(self, NeuroFrame, t, SIGNAL_PUB_QOS) for s, t in TOPICS.items()
                     if s in self.plan.streams}
        self.event_pub = self.matches.publisher(self, TrialEvent, GRAPH_TOPICS["events"], EVENT_QOS)
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if self.publish_clock else None
        self.diag_pub = self.create_publisher(DiagnosticArray, GRAPH_TOPICS["diagnostics"], STATE_QOS)
        self._wait_pubs = []
        by_topic = {t: pub for t, pub in zip(TOPICS.values(), self.pubs.values())}
        by_topic[GRAPH_TOPICS["events"]] = self.event_pub
        for t in self.wait_topics:
            key = t.lstrip("/")
            if key not in by_topic:
                raise ValueError(f"parameter 'wait_for_topics': {t!r} is not published by this node; "
                                 f"expected some of {sorted(by_topic)}")
            self._wait_pubs.append((t, by_topic[key]))
        self._all_pubs = list(by_topic.values())
        # the source's identity (every frame carries it) and its recent frames, for a restarted node
        self.stream_id = draw_stream_id()
        self.history = FrameHistory(self.plan.eeg_rate_hz, p["history_s"])
        self._publish_lock = threading.Lock()  # the player's thread publishes; ~/resend, in the executor's, too

        # the streaming thread and its state
        self.player = Player(self.plan, speed=speed, publish=self._publish_step, start_paused=self.start_paused,
                             exit_when_done=self.exit_when_done, wait_ready=self._wait_for_subscribers,
                             wait_acked=self._wait_acked, on_done=self._finish, on_exit=self._on_player_exit,
                             on_error=self._on_player_error, log=self.get_logger().info,
                             on_pass_start=self._on_pass_start, ack_every=self.ack_every,
                             chunk_samples=self._chunk_samples if self.scale_chunks else None)
        self.clock = self.player.clock
        self.counts = {s: 0 for s in TOPICS}
        self.flagged = {s: 0 for s in TOPICS}
        self.chunks_published = 0
        self.last_chunk_samples = 0
        self.events_published = 0
        self.ack_waits_slow = 0
        self.current_lift = (0, 0, 0)
        self.replay_time_s = 0.0
        self.origin_ns = 0
        self.exit_code = 0

        self.create_service(Trigger, "~/start", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(SetBool, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/resume", self._srv_resume)
        self.create_service(Resend, "~/resend", self._srv_resend)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(diag_period_s, self._publish_diagnostics)

        per_pass = self.plan.samples_per_pass()
        what = (f"recording {self.recording_path} ({', '.join(self.sources)}; streams {sorted(self.plan.streams)})"
                if self.recording_path else
                f"participant {self.participant}, series {self.series} ({', '.join(self.sources)})")
        self.get_logger().info(
            f"replaying {what}, "
            f"{self.plan.n_lifts} lift(s) ({self.plan.duration_per_pass_s():.1f} s, {per_pass['eeg']} EEG / "
            f"{per_pass['emg']} EMG samples a pass) x {self.repeat or 'forever'} at "
            f"{'as fast as possible' if speed == 0 else f'{speed:g}x'}; {self._chunk_rule()}")
        self.player.run_in_thread()

    # ------------------------------------------------------------------ set-up
    def _load_recording(self):
        if self.recording_path:
            from bci_data.dataset import EEG_CHANNELS, EEG_RATE_HZ, EMG_CHANNELS, EMG_RATE_HZ
            from eeg_source_node.recording_file import load_channel_map, read_recording_file

            return read_recording_file(self.recording_path, load_channel_map(self.channel_map_path),
                                       eeg_channels=EEG_CHANNELS, eeg_rate_hz=EEG_RATE_HZ, emg_channels=EMG_CHANNELS,
                                       emg_rate_hz=EMG_RATE_HZ, need_emg=self.recording_needs_emg)
        root = self.data_folder if self.data_folder else default_dataset()
        return recording(WayEegGal(root), self.participant, self.series, self.lift_numbers or None)

    def _chunk_samples(self, speed: float) -> int:
        """EEG samples of the next step at ``speed`` (the player asks before each step)."""
        return scaled_chunk_samples(speed, self.plan.chunk_samples, self.max_chunk_samples)

    def _chunk_rule(self) -> str:
        """The chunk size rule, in words, for the start-up log."""
        c, rate = self.plan.chunk_samples, self.plan.eeg_rate_hz
        ms = 1e3 * c / rate
        if not self.scale_chunks:
            return (f"chunks of {c} EEG samples ({ms:g} ms of signal) at every speed "
                    f"(scale_chunks_with_speed false)")
        top = self.max_chunk_samples
        return (f"chunks of {c} EEG samples ({ms:g} ms of signal) up to 1x, {c} x ceil(speed) above 1x "
                f"(about {rate / c:g} chunks a second of wall time up to {top / c:g}x), at most {top} samples "
                f"({1e3 * top / rate:g} ms, max_chunk_ms), {top} as fast as possible (speed 0); "
                f"a speed change applies from the next chunk")

    # ------------------------------------------------------------------ services and parameters
    def _srv_start(self, request, response):
        response.success, response.message = self.player.start()
        return response

    def _srv_stop(self, request, response):
        response.success, response.message = self.player.stop()
        return response

    def _srv_pause(self, request, response):
        self.player.set_paused(bool(request.data))
        response.success, response.message = True, "paused" if request.data else "resumed"
        return response

    def _srv_resume(self, request, response):
        self.player.set_paused(False)
        response.success, response.message = True, "resumed"
        return response

    def _srv_resend(self, request, response):
        """Publish again every frame held from EEG sample ``from_sample`` on (a restarted node's missed ones)."""
        with self._publish_lock:
            r = self.history.resend(int(request.from_sample), lambda stream, msg: self.pubs[stream].publish(msg))
        said = fill_resend_response(response, r)
        self.get_logger().info(f"~/resend from {int(request.from_sample)}: {said}")
        return response

    def _on_set_parameters(self, params):
        for prm in params:
            if prm.name == "speed":
                try:
                    speed = validate_speed(coerce_value(_SPEED_SPEC, prm.value))
                except ValueError as e:
                    return SetParametersResult(successful=False, reason=str(e))
                self.player.set_speed(speed)
            elif prm.name in _PARAMS:
                return SetParametersResult(successful=False,
                                           reason=f"parameter {prm.name!r} is read at start-up only")
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ called by the player's thread
    def _unmatched(self) -> list[tuple[str, int, int]]:
        """(topic, matched, wanted) of each publisher that has matched fewer subscriptions than the ROS
        graph shows on its topic, or, for wait_for_topics, than wait_for_subscribers: a subscriber seen
        in the graph but not yet matched would begin its buffer later than the others."""
        out = []
        waited = {id(pub) for _, pub in self._wait_pubs}
        for pub in self._all_pubs:
            want = self.count_subscribers(pub.topic_name)
            if id(pub) in waited:
                want = max(want, self.min_subscribers)
            n = pub.get_subscription_count()
            if n < want:
                out.append((pub.topic_name, n, want))
        return out

    def _wait_for_subscribers(self) -> None:
        if self.min_subscribers <= 0 or not self._wait_pubs:
            return
        t0 = time.monotonic()
        last_log = t0
        while not self.player.shutdown:
            missing = self._unmatched()
            if not missing:
                return
            now = time.monotonic()
            if self.wait_timeout_s > 0 and now - t0 >= self.wait_timeout_s:
                self.get_logger().warning(
                    f"streaming without the awaited subscribers after {self.wait_timeout_s:g} s: "
                    + ", ".join(f"{t} has {n} of {want}" for t, n, want in missing))
                return
            if now - last_log >= 5.0:
                self.get_logger().info("waiting for subscribers: " + ", ".join(
                    f"{t} has {n} of {want}" for t, n, want in missing))
                last_log = now
            time.sleep(0.02)

    def _on_player_error(self, message: str) -> None:
        if not self.context.ok():
            return  # the node is shutting down (Ctrl-C): publishers are gone, nothing failed
        self.get_logger().error(message)
        self.exit_code = 1

    def _on_pass_start(self, passes_started: int) -> None:
        if self.start_time_s >= 0:
            self.origin_ns = int(round(self.start_time_s * 1e9))
        elif passes_started == 1:
            self.origin_ns = time.time_ns()

    def _on_player_exit(self) -> None:
        rclpy.try_shutdown(context=self.context)

    def _publish_step(self, step) -> None:
        with self._publish_lock:
            self._publish_step_locked(step)

    def _publish_step_locked(self, step) -> None:
        wall_ns = time.time_ns()
        for stream, chunk in step.chunks.items():
            spec = self.plan.streams[stream]
            stamp_ns = self.origin_ns + int(round(chunk.first_sample * 1e9 / spec.rate_hz))
            msg = array_to_neuroframe(chunk.data, first_sample=chunk.first_sample, sampling_rate=spec.rate_hz,
                                      channel_names=spec.channel_names, unit=spec.unit, stamp_ns=stamp_ns,
                                      frame_id=spec.frame_id, source_wall_ns=wall_ns, stream_id=self.stream_id)
            self.pubs[stream].publish(msg)
            self.history.add(stream, msg)
            self.counts[stream] += chunk.n_samples
            self.flagged[stream] += len(msg.flagged_samples)
        for ev in step.events:
            msg = TrialEvent()
            msg.header.stamp = ns_to_time_msg(self.origin_ns + int(round(ev.sample_index * 1e9
                                                                         / self.plan.eeg_rate_hz)))
            msg.header.frame_id = ""
            msg.event = ev.event
            msg.event_name = ev.event_name
            msg.sample_index = ev.sample_index
            msg.participant, msg.series, msg.lift = ev.participant, ev.series, ev.lift
            msg.weight_id, msg.weight_kg, msg.surface_id = ev.weight_id, ev.weight_kg, ev.surface_id
            msg.source_wall_time = ns_to_time_msg(wall_ns)
            self.event_pub.publish(msg)
            self.events_published += 1
            self.current_lift = (ev.participant, ev.series, ev.lift)
        self.replay_time_s = step.end_time_s
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=ns_to_time_msg(
                self.origin_ns + int(round(step.end_time_s * 1e9)))))
        self.chunks_published += 1
        self.last_chunk_samples = step.eeg_n_samples

    def _wait_acked(self, timeout_s: float | None = None) -> bool:
        """Block until every matched subscriber of each signal publisher acknowledged what it was sent."""
        timeout_s = self.ack_timeout_s if timeout_s is None else timeout_s
        all_ok = True
        for pub in list(self.pubs.values()) + [self.event_pub]:
            while not self.player.shutdown and pub.get_subscription_count() > 0:
                if pub.wait_for_all_acked(Duration(seconds=timeout_s)):
                    break
                self.ack_waits_slow += 1
                all_ok = False
                if self.player.stop_requested:
                    break
        return all_ok

    def _finish(self, state: str) -> None:
        self._wait_acked(timeout_s=max(self.ack_timeout_s, 1.0))
        self._publish_diagnostics(final=True)
        self.get_logger().info(
            f"replay {state}: {self.chunks_published} chunks, {self.counts['eeg']} EEG and "
            f"{self.counts['emg']} EMG samples, {sum(self.flagged.values())} NaN-flagged samples, lateness "
            f"mean {1e3 * self.clock.stats.mean_s:.3f} ms, worst {self._worst_ms():.3f} ms")
        if self.exit_when_done:
            # let the last diagnostics reach their subscribers before the process ends
            self.diag_pub.wait_for_all_acked(Duration(seconds=2.0))

    # ------------------------------------------------------------------ diagnostics
    def _worst_ms(self) -> float:
        return 1e3 * self.clock.stats.worst_s if self.clock.stats.n_chunks else 0.0

    def _publish_diagnostics(self, final: bool = False) -> None:
        if self.player.shutdown and not final:
            return
        state = self.player.state
        values = {
            "state": state,
            "participant": self.participant,
            "series": ",".join(str(s) for s in self.series),
            "current_lift": "%d/%d/%d" % self.current_lift,
            "speed": self.clock.speed,
            "chunks_published": self.chunks_published,
            "chunk_eeg_samples": self.last_chunk_samples,
            "eeg_samples": self.counts["eeg"],
            "emg_samples": self.counts["emg"],
            "kinematics_samples": self.counts["kinematics"],
            "sensors_samples": self.counts["sensors"],
            "events_published": self.events_published,
            "nan_flagged_samples": sum(self.flagged.values()),
            "nan_flagged_eeg_samples": self.flagged["eeg"],
            "nan_flagged_emg_samples": self.flagged["emg"],
            "nan_flagged_kinematics_samples": self.flagged["kinematics"],
            "nan_flagged_sensors_samples": self.flagged["sensors"],
            "replay_time_s": self.replay_time_s,
            "lateness_mean_ms": 1e3 * self.clock.stats.mean_s,
            "lateness_worst_ms": self._worst_ms(),
            "lateness_last_ms": 1e3 * self.clock.stats.last_s,
            "slow_acknowledgements": self.ack_waits_slow,
            "eeg_subscribers": self.pubs["eeg"].get_subscription_count(),
            **self.matches.diagnostics(),
        }
        nan = values["nan_flagged_samples"]
        level = DiagnosticStatus.WARN if nan or self.ack_waits_slow else DiagnosticStatus.OK
        message = state if not final else f"{state}: {self.counts['eeg']} EEG samples published"
        if nan:
            message += f"; {nan} samples with NaN flagged"
        self.diag_pub.publish(diagnostic_array(self, "eeg_source_node: replay", values, level=level,
                                               message=message))

    def close(self) -> None:
        """Stop the streaming thread (called by run_node before the node is destroyed)."""
        self.player.close()


#: Fast DDS sends its reliable writers' heartbeats every 3 s by default, and a subscriber acknowledges
#: only on a heartbeat, so waiting for acknowledgements (as fast as possible) would stall for up to 3 s
#: at a time. The replay's writers announce every 10 ms instead.
_FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="bci_replay_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def _use_fast_heartbeats() -> None:
    """Point Fast DDS at a profile with 10 ms heartbeats, unless the user configured Fast DDS already."""
    import os
    import tempfile

    if os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") not in ("rmw_fastrtps_cpp",
                                                                          "rmw_fastrtps_dynamic_cpp"):
        return
    if os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return
    path = os.path.join(tempfile.gettempdir(), f"bci_replay_fastdds_{os.getuid()}.xml")
    try:
        with open(path, encoding="utf-8") as f:
            current = f.read()
    except OSError:
        current = None
    if current != _FASTDDS_PROFILE:
        tmp = f"{path}.{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(_FASTDDS_PROFILE)
        os.replace(tmp, path)
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path


def main(args=None) -> int:
    """Entry point: ``python -m eeg_source_node.replay_node --ros-args -p ...``."""
    _use_fast_heartbeats()
    return run_node(ReplayNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
