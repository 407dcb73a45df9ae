"""Copilot benchmark: the test table of the default copilot, and the copilot node's per-point latency.

1. Test table: the default decoder and its default copilot on the embedded stand-in (trained on first
   use), scored on the decoder's test lifts: midpoint PCC and RMSE before and after gating, retained
   fraction overall and per state, for the state machine driven by the sensors and by the label model
   alone (``copilot_node.evaluate``). ``--emg`` adds the EEG+EMG default decoder.
2. Latency: the copilot node runs in its own process; this script plays the source (EEG, EMG,
   sensors, events from a replay plan of test lifts) and the decoder (HandEstimates from the offline
   predictions of the same checkpoint, each published as soon as the EEG chunk holding its window's
   last sample is out), at ``--speed`` times real time. Reported, per point:
   ``node``: from the HandEstimate's arrival to the verdict's publication, as the node measures it
   (its /diagnostics p50/p99, which include the ``event_grace_s`` wait, 20 ms by default);
   ``round_trip``: from this script publishing the HandEstimate to receiving the verdict (DDS both
   ways); ``compute``: one ``CopilotStream.judge`` call (label model + critic + machine), in-process.

Prints a readable table and a JSON document (also written to ``--out``/copilot_benchmark.json).

    python benchmarks/copilot_benchmark.py [--emg] [--lifts 3] [--speed 1.0] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def _table(use_emg: bool, out: Path) -> tuple[dict, object, object, Path]:
    from copilot_node.copilot_checkpoint import load_copilot
    from copilot_node.copilot_lifts import load_copilot_lifts
    from copilot_node.default_models import ensure_default_copilot
    from copilot_node.evaluate import evaluate_copilot, format_table
    from decoder_node.checkpoint import load_decoder
    from bci_data.split import Split
    from decoder_node.default_models import ensure_default_decoder
    from bci_data.preprocessing import FilterSettings
    from bci_data.standin import default_dataset

    t0 = time.perf_counter()
    dec_path = ensure_default_decoder(use_emg)
    cop_path = ensure_default_copilot(use_emg)
    setup_s = time.perf_counter() - t0
    decoder, copilot = load_decoder(dec_path), load_copilot(cop_path)
    split = Split.from_dict(decoder.meta["training"]["split"])
    settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
    lifts = load_copilot_lifts(default_dataset(), sorted({k[0] for k in split.test}), keys=split.test,
                               use_emg=decoder.uses_emg, settings=settings, progress=False)
    res = evaluate_copilot(copilot, decoder, lifts, out_dir=out / ("eval_eeg_emg" if use_emg else "eval_eeg"),
                           progress=False)
    print(f"\n=== default {'EEG+EMG' if use_emg else 'EEG'} decoder {decoder.model_id}, copilot "
          f"{copilot.copilot_id} (setup {setup_s:.0f} s) ===")
    print(format_table(res))
    res["setup_seconds"] = setup_s
    res["training_report"] = {k: copilot.meta["metrics"]["val"].get(k) for k in
                              ("label_model", "critic", "calibration", "stage_seconds", "train_seconds")}
    res["training_report"]["label_model"] = {k: v for k, v in res["training_report"]["label_model"].items()
                                             if k != "val_confusion"}
    return res, decoder, copilot, cop_path


def _compute_latency(copilot, decoder, sel, settings) -> tuple:
    """In-process time of CopilotStream.judge per point (batch 1); also the predictions and windows."""
    import torch

    from bci_data.series import recording
    from copilot_node.copilot_lifts import recording_of_lifts
    from copilot_node.offline_gating import lift_windows
    from copilot_node.online_copilot import CopilotStream, DecodedPoint
    from eeg_source_node.replay_plan import SENSOR_CHANNELS, ReplayPlan

    rec = recording_of_lifts(*sel, use_emg=decoder.uses_emg, settings=settings)
    ws = lift_windows(rec, copilot.window, copilot.delay_samples, copilot.step)
    pred = decoder.predict_m(ws.eeg, ws.emg)
    core = CopilotStream(copilot)
    pts = [DecodedPoint(int(l - copilot.window + 1), int(l), pred[i], copilot.decoder_id)
           for i, l in enumerate(ws.last_sample)]
    times, k = [], 0
    with torch.no_grad():
        for step in ReplayPlan(recording(*sel), chunk_samples=10).iter_steps():
            c = step.chunks
            core.push_eeg(c["eeg"].data, c["eeg"].first_sample)
            if "emg" in c:
                core.push_emg(c["emg"].data, c["emg"].first_sample)
            core.push_sensors(c["sensors"].first_sample, c["sensors"].data, SENSOR_CHANNELS)
            for ev in step.events:
                core.push_event(ev.event_name, ev.sample_index)
            while k < len(pts) and all(core.ready(pts[k])):
                t = time.perf_counter()
                core.judge(pts[k])
                times.append(time.perf_counter() - t)
                k += 1
    a = np.asarray(times) * 1e3
    return {"points": int(a.size), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean())}, pred, ws


def _node_latency(copilot, cop_path: Path, decoder, sel, pred, ws, speed: float, out: Path) -> dict:
    import rclpy
    from bci_interfaces.msg import CopilotVerdict, HandEstimate, NeuroFrame, TrialEvent
    from diagnostic_msgs.msg import DiagnosticArray

    from bci_common.ros_common import (EVENT_QOS, RESULT_QOS, SIGNAL_QOS, STATE_QOS, array_to_neuroframe,
                                            ns_to_time_msg, wait_for_subscribers)
    from bci_data.series import recording
    from eeg_source_node.replay_plan import SENSOR_CHANNELS, ReplayPlan

    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(1, 101)), PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    log = open(out / "copilot_node_benchmark.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "copilot_node.copilot_node", "--ros-args", "-p",
                             f"checkpoint:={cop_path}", "-p", "threads:=1", "-p", "diagnostics_period_s:=0.5"],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("copilot_benchmark_driver")
    pubs = {"eeg": node.create_publisher(NeuroFrame, "/eeg/raw", SIGNAL_QOS),
            "sensors": node.create_publisher(NeuroFrame, "/sensors/grasp", SIGNAL_QOS),
            "events": node.create_publisher(TrialEvent, "/trial/events", EVENT_QOS),
            "hand": node.create_publisher(HandEstimate, "/decoder/hand", RESULT_QOS)}
    if copilot.uses_emg:
        pubs["emg"] = node.create_publisher(NeuroFrame, "/emg/raw", SIGNAL_QOS)
    sent: dict[int, float] = {}
    got: dict[int, float] = {}
    diags = []
    node.create_subscription(CopilotVerdict, "/copilot/verdict",
                             lambda m: got.setdefault(int(m.window_last_sample), time.perf_counter()), RESULT_QOS)

    def on_diag(msg):
        for st in msg.status:
            if st.name == "copilot_node":
                diags.append({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, STATE_QOS)
    try:
        if not wait_for_subscribers(node, pubs.values(), 120.0):
            raise RuntimeError(f"copilot node did not subscribe; see {out / 'copilot_node_benchmark.log'}")
        plan = ReplayPlan(recording(*sel), chunk_samples=10)
        k = 0
        t_start = time.perf_counter()
        for step in plan.iter_steps():
            due = t_start + step.end_time_s / speed
            while time.perf_counter() < due:
                rclpy.spin_once(node, timeout_sec=max(0.0, min(0.002, due - time.perf_counter())))
            wall = time.time_ns()
            for name, chunk in step.chunks.items():
                if name == "kinematics" or name not in pubs:
                    continue
                spec = plan.streams[name]
                names = SENSOR_CHANNELS if name == "sensors" else spec.channel_names
                pubs[name].publish(array_to_neuroframe(chunk.data, first_sample=chunk.first_sample,
                                                       sampling_rate=spec.rate_hz, channel_names=names,
                                                       unit=spec.unit, stamp_ns=int(chunk.first_sample * 2e6),
                                                       source_wall_ns=wall))
            for ev in step.events:
                m = TrialEvent()
                m.event, m.event_name, m.sample_index = ev.event, ev.event_name, ev.sample_index
                pubs["events"].publish(m)
            end = step.eeg_first_sample + step.eeg_n_samples
            while k < len(ws.last_sample) and ws.last_sample[k] < end:
                last = int(ws.last_sample[k])
                h = HandEstimate()
                h.header.stamp = ns_to_time_msg(int((last + copilot.delay_samples) * 2e6))
                h.header.frame_id = "way_eeg_gal"
                y = pred[k]
                h.index.x, h.index.y, h.index.z = (float(v) for v in y[:3])
                h.thumb.x, h.thumb.y, h.thumb.z = (float(v) for v in y[3:])
                h.window_first_sample, h.window_last_sample = last - copilot.window + 1, last
                h.delay_s = copilot.delay_samples / 500.0
                h.source_wall_time = ns_to_time_msg(wall)
                h.model_id = copilot.decoder_id
                h.uses_emg = copilot.uses_emg
                sent[last] = time.perf_counter()
                pubs["hand"].publish(h)
                k += 1
        end_wait = time.perf_counter() + 30
        while len(got) < len(sent) and time.perf_counter() < end_wait:
            rclpy.spin_once(node, timeout_sec=0.02)
        t_diag = time.perf_counter() + 1.5
        while time.perf_counter() < t_diag:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    rt = np.array([got[s] - sent[s] for s in sent if s in got]) * 1e3
    d = diags[-1] if diags else {}
    return {"points_sent": len(sent), "verdicts": len(got), "speed": speed,
            "round_trip_p50_ms": float(np.percentile(rt, 50)) if rt.size else None,
            "round_trip_p99_ms": float(np.percentile(rt, 99)) if rt.size else None,
            "node_p50_ms": float(d["latency_copilot_s_p50"]) * 1e3 if "latency_copilot_s_p50" in d else None,
            "node_p99_ms": float(d["latency_copilot_s_p99"]) * 1e3 if "latency_copilot_s_p99" in d else None,
            "end_to_end_p50_ms": float(d["latency_end_to_end_s_p50"]) * 1e3 if "latency_end_to_end_s_p50" in d
            else None,
            "unmatched_windows": d.get("unmatched_windows"), "late_events": d.get("late_events"),
            "retained_fraction": d.get("retained_fraction")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--emg", action="store_true", help="also the EEG+EMG default decoder and its copilot")
    ap.add_argument("--lifts", type=int, default=3, help="test lifts replayed for the latency (default 3)")
    ap.add_argument("--speed", type=float, default=1.0, help="replay speed for the latency (default 1x)")
    ap.add_argument("--out", type=Path, default=Path("copilot_benchmark"), help="output folder")
    args = ap.parse_args(argv)
    import torch

    from bci_data.preprocessing import FilterSettings
    from bci_data.dataset import WayEegGal
    from bci_data.standin import default_dataset

    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"machine": {"cpus": os.cpu_count(), "torch_threads": 1}}
    for use_emg in ([False, True] if args.emg else [False]):
        key = "eeg_emg" if use_emg else "eeg"
        table, decoder, copilot, cop_path = _table(use_emg, args.out)
        ds = WayEegGal(default_dataset())
        from bci_data.split import Split

        # a span of consecutive lifts starting at the first test lift, as a replay plays it
        p, s, first = Split.from_dict(decoder.meta["training"]["split"]).test[0]
        n_series = len(ds.lifts(p, s))
        span = list(range(first, min(first + args.lifts, n_series + 1)))
        sel = (ds, p, s, span)
        settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
        compute, pred, ws = _compute_latency(copilot, decoder, sel, settings)
        node = _node_latency(copilot, cop_path, decoder, sel, pred, ws, args.speed, args.out)
        result[key] = {"table": {m: {k: table[m][k] for k in ("n_lifts", "n_points", "retained_fraction",
                                                              "before", "after", "retained_by_machine_state",
                                                              "unrely_fraction", "refused_transitions",
                                                              "machine_agreement_with_labels")}
                                 | {"label_model": {k: table[m]["label_model"][k] for k in
                                                    ("accuracy", "balanced_accuracy", "per_state_accuracy")}}
                                 for m in ("sensors", "label_model")},
                       "training_report": table["training_report"], "setup_seconds": table["setup_seconds"],
                       "latency": {"compute": compute, "node": node}}
        print(f"\nlatency ({'EEG+EMG' if use_emg else 'EEG'}; {len(span)} lifts from a test lift on, replay at {args.speed:g}x):")
        print(f"  compute (judge, in-process)   p50 {compute['p50_ms']:6.2f} ms  p99 {compute['p99_ms']:6.2f} ms "
              f"({compute['points']} points)")
        for name in ("node", "round_trip"):
            p50, p99 = node.get(f"{name}_p50_ms"), node.get(f"{name}_p99_ms")
            if p50 is not None:
                print(f"  {name + (' (arrival -> verdict)' if name == 'node' else ' (hand -> verdict, DDS)'):30}"
                      f"p50 {p50:6.2f} ms  p99 {p99:6.2f} ms")
        print(f"  verdicts {node['verdicts']} of {node['points_sent']} points; unmatched {node['unmatched_windows']}; "
              f"late events {node['late_events']}")
    (args.out / "copilot_benchmark.json").write_text(json.dumps(result, indent=1, default=float))
    print(json.dumps(result, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
