"""Capture NeuroFrame topics (and trial events, diagnostics) into one .npz file, for checks and benchmarks.

Run::

    python -m bci_tools.capture --topics /eeg/raw /emg/raw --events --out capture.npz \\
        --until-samples /eeg/raw=4907 --timeout 60

For each NeuroFrame topic ``T`` (``/eeg/raw`` -> key prefix ``eeg_raw``) the file holds
``{prefix}_data`` (all samples, n x channels, float32, in arrival order), ``{prefix}_first_sample``,
``{prefix}_n_samples``, ``{prefix}_stamp_ns``, ``{prefix}_source_wall_ns`` and
``{prefix}_recv_wall_ns`` (one per message), ``{prefix}_flagged`` (sample indices, since the stream began, of flagged samples),
``{prefix}_channel_names``, ``{prefix}_unit``, ``{prefix}_rate_hz``, ``{prefix}_frame_id``. With
``--events``: ``events_event``, ``events_sample_index``, ``events_participant``, ``events_series``,
``events_lift``, ``events_weight_id``, ``events_weight_kg``, ``events_surface_id``, ``events_stamp_ns``.
With ``--diagnostics``: ``diagnostics_json`` (every status received, as JSON lines).

It stops when every ``--until-samples`` count is reached (and, with ``--until-done``, a diagnostics status
whose message starts with ``done`` or ``stopped`` arrived and nothing else for 0.5 s), after ``--idle-timeout`` s without a message
once one arrived, or after ``--timeout`` s; the exit code is 0 when the ``--until-*`` conditions were met,
2 otherwise. Subscriptions use the publishers' QoS (reliable, deep), so nothing is lost.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException

from bci_common.ros_common import EVENT_QOS, SIGNAL_QOS, STATE_QOS, neuroframe_to_array, time_msg_to_ns


def topic_key(topic: str) -> str:
    """Key prefix of a topic in the .npz file: '/eeg/raw' -> 'eeg_raw'."""
    return topic.strip("/").replace("/", "_")


class _NeuroFrameLog:
    def __init__(self):
        self.data, self.first, self.n, self.stamp, self.src, self.recv, self.flagged = [], [], [], [], [], [], []
        self.names, self.unit, self.rate, self.frame = (), "", 0.0, ""
        self.samples = 0

    def add(self, msg):
        self.recv.append(time.time_ns())
        self.data.append(neuroframe_to_array(msg).copy())
        self.first.append(int(msg.first_sample))
        self.n.append(int(msg.n_samples))
        self.stamp.append(time_msg_to_ns(msg.header.stamp))
        self.src.append(time_msg_to_ns(msg.source_wall_time))
        self.flagged.extend(int(msg.first_sample) + int(i) for i in msg.flagged_samples)
        self.names, self.unit, self.rate, self.frame = (tuple(msg.channel_names), msg.unit,
                                                        float(msg.sampling_rate), msg.header.frame_id)
        self.samples += int(msg.n_samples)

    def arrays(self, prefix: str) -> dict:
        n_ch = len(self.names)
        return {f"{prefix}_data": np.concatenate(self.data) if self.data else np.zeros((0, n_ch), np.float32),
                f"{prefix}_first_sample": np.asarray(self.first, np.int64),
                f"{prefix}_n_samples": np.asarray(self.n, np.int64),
                f"{prefix}_stamp_ns": np.asarray(self.stamp, np.int64),
                f"{prefix}_source_wall_ns": np.asarray(self.src, np.int64),
                f"{prefix}_recv_wall_ns": np.asarray(self.recv, np.int64),
                f"{prefix}_flagged": np.asarray(self.flagged, np.int64),
                f"{prefix}_channel_names": np.asarray(self.names, dtype=str),
                f"{prefix}_unit": np.asarray(self.unit),
                f"{prefix}_rate_hz": np.asarray(self.rate),
                f"{prefix}_frame_id": np.asarray(self.frame)}


def _parse_until(items) -> dict:
    out = {}
    for item in items or []:
        topic, sep, count = item.rpartition("=")
        if not sep or not topic or not count.isdigit():
            raise SystemExit(f"--until-samples expects TOPIC=COUNT (e.g. /eeg/raw=4907), got {item!r}")
        out[topic] = int(count)
    return out


_EVENT_FIELDS = ("event", "sample_index", "participant", "series", "lift", "weight_id", "weight_kg", "surface_id",
                 "stamp_ns")


def _parse_args(argv) -> tuple[argparse.Namespace, dict]:
    """The command line, and the ``--until-samples`` counts by topic (each topic among ``--topics``)."""
    ap = argparse.ArgumentParser(prog="python -m bci_tools.capture", description=__doc__.split("\n")[0])
    ap.add_argument("--topics", nargs="*", default=["/eeg/raw"], help="NeuroFrame topics to capture")
    ap.add_argument("--events", action="store_true", help="also capture /trial/events")
    ap.add_argument("--events-topic", default="/trial/events")
    ap.add_argument("--diagnostics", action="store_true", help="also capture /diagnostics")
    ap.add_argument("--out", required=True, help="output .npz file")
    ap.add_argument("--until-samples", nargs="*", default=[], metavar="TOPIC=COUNT",
                    help="stop once TOPIC delivered COUNT samples (all of them)")
    ap.add_argument("--until-done", action="store_true",
                    help="also wait for a diagnostics status saying the source is done (implies --diagnostics)")
    ap.add_argument("--idle-timeout", type=float, default=0.0,
                    help="s; stop after this long without a message, once one arrived (0 = never)")
    ap.add_argument("--timeout", type=float, default=120.0, help="s; stop after this long in any case")
    args = ap.parse_args(argv)
    until = _parse_until(args.until_samples)
    for t in until:
        if t not in args.topics:
            raise SystemExit(f"--until-samples names {t!r}, which is not among --topics {args.topics}")
    if args.until_done:
        args.diagnostics = True
    return args, until


class _Capture:
    """What the subscriptions receive: NeuroFrames per topic, trial events, diagnostics statuses, whether
    a source said it is done, and when the last message arrived (monotonic s, None before the first)."""

    def __init__(self, topics):
        self.logs = {t: _NeuroFrameLog() for t in topics}
        self.events: list = []
        self.diags: list[str] = []
        self.done_seen = False
        self.last_msg: float | None = None

    def on_frame(self, topic: str):
        def cb(msg):
            self.logs[topic].add(msg)
            self.last_msg = time.monotonic()
        return cb

    def on_event(self, msg) -> None:
        self.events.append((msg.event, msg.sample_index, msg.participant, msg.series, msg.lift, msg.weight_id,
                            msg.weight_kg, msg.surface_id, time_msg_to_ns(msg.header.stamp)))
        self.last_msg = time.monotonic()

    def on_diag(self, msg) -> None:
        for st in msg.status:
            self.diags.append(json.dumps({"name": st.name, "level": int.from_bytes(st.level, "little")
                                          if isinstance(st.level, bytes) else int(st.level),
                                          "message": st.message, "values": {kv.key: kv.value for kv in st.values}}))
            if st.message.startswith(("done", "stopped")):
                self.done_seen = True

    def subscribe(self, node, args: argparse.Namespace) -> list:
        """Subscriptions to the NeuroFrame topics, and the events and diagnostics when asked for."""
        from bci_interfaces.msg import NeuroFrame, TrialEvent
        from diagnostic_msgs.msg import DiagnosticArray

        subs = [node.create_subscription(NeuroFrame, t, self.on_frame(t), SIGNAL_QOS) for t in args.topics]
        if args.events:
            subs.append(node.create_subscription(TrialEvent, args.events_topic, self.on_event, EVENT_QOS))
        if args.diagnostics:
            subs.append(node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, STATE_QOS))
        return subs

    def satisfied(self, until: dict, until_done: bool) -> bool:
        """Every ``until`` count reached and (with ``until_done``) a done status followed by 0.5 s quiet:
        after "done", take what is still queued."""
        return (all(self.logs[t].samples >= n for t, n in until.items())
                and (not until_done or (self.done_seen and self.last_msg is not None
                                        and time.monotonic() - self.last_msg > 0.5)))

    def arrays(self, args: argparse.Namespace) -> dict:
        """The .npz file's arrays (see the module docstring)."""
        out = {}
        for t, log in self.logs.items():
            out.update(log.arrays(topic_key(t)))
        if args.events:
            ev = np.asarray(self.events, dtype=float).reshape(-1, 9)
            for i, k in enumerate(_EVENT_FIELDS):
                col = ev[:, i]
                out[f"events_{k}"] = col if k == "weight_kg" else np.asarray([e[i] for e in self.events], np.int64)
        if args.diagnostics:
            out["diagnostics_json"] = np.asarray(self.diags, dtype=str)
        return out


def _spin(node, capture: _Capture, args: argparse.Namespace, until: dict) -> int:
    """Spin until the ``--until-*`` conditions hold (0), the idle timeout or the timeout (2 when
    conditions were asked for; 0 otherwise once anything arrived)."""
    conditional = bool(until or args.until_done)
    t0 = time.monotonic()
    code = 2
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.05)
        if conditional and capture.satisfied(until, args.until_done):
            code = 0
            break
        now = time.monotonic()
        if now - t0 > args.timeout:
            print(f"capture: timeout after {args.timeout:g} s", file=sys.stderr)
            break
        if args.idle_timeout > 0 and capture.last_msg is not None and now - capture.last_msg > args.idle_timeout:
            if not conditional:
                code = 0
            break
    if not conditional and code == 2 and capture.last_msg is not None:
        code = 0
    return code


def main(argv=None) -> int:
    """Entry point: see the module docstring."""
    args, until = _parse_args(argv)
    rclpy.init()
    node = rclpy.create_node("capture")
    capture = _Capture(args.topics)
    capture.subscribe(node, args)  # the node holds the subscriptions
    code = 2
    try:
        code = _spin(node, capture, args, until)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0 if not (until or args.until_done) else code
    finally:
        np.savez(args.out, **capture.arrays(args))
        summary = {t: capture.logs[t].samples for t in args.topics}
        print(f"capture: {summary} samples, {len(capture.events)} events, {len(capture.diags)} diagnostics "
              f"-> {args.out}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
