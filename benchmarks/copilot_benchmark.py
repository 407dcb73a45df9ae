"""Copilot benchmark: the copilot's test table over the folds of leave-one-series-out (or split seeds)
against its baselines, and the copilot node's per-point latency.

1. Tables (``--parts table``): for each held-out series (``--protocol loso --test-series 1 2 3``, the
   default) or split seed (``--protocol lifts --split-seeds 0 1 2``), the EEG decoder of that fold (from
   ``decoder_benchmark.py --decoders DIR``'s checkpoints, or trained here with the default recipe) and
   copilots trained for it on its split (training and validation lifts only), in the versions
   ``--versions`` (``now``, the default recipe; ``before``, thresholds calibrated on the paper's
   concatenated PCC with one critic tolerance), each for two sensor modes, trained and calibrated apart (one
   label model per seed): ``none`` (EEG only, classifier + critic: the BCI headline) and ``recorded``
   (the machine driven by the participant's recorded grasp, which tells it the true motion phase).
   Each is scored on the decoder's test lifts, on the accepted subset and on the executed trajectory
   (the last accepted point held), beside dropping the same fraction of points at random, at random
   within the same states (the copilot minus it with paired intervals over test lifts), and dropping a
   random share of each state (fraction-matched, or the whole state labelled "unmatched fraction")
   (``copilot_node.evaluate``). Every table names the sensor mode. Writes ``copilot_tables.json``
   (``--json``; per version, ``modes``: ``label_model`` of the ``none`` copilot and ``sensors`` of the
   ``recorded`` one; ``sensor_modes``: everything of each copilot), which ``benchmarks/readme_tables.py``
   turns into the README's table.
2. Latency (``--parts latency``): the default copilot node (sensor mode ``--latency-sensors``, default
   none) runs in its own process; this script plays
   the source (EEG, EMG, sensors, events from a replay plan of test lifts) and the decoder
   (HandEstimates from the offline predictions of the same checkpoint, each published as soon as the
   EEG chunk holding its window's last sample is out), at ``--speed`` times real time. Reported, per
   point: ``node``: from the HandEstimate's arrival to the verdict's publication, as the node
   measures it (its /diagnostics p50/p99: the wait for the sensors and EEG to reach the window, then
   the judgement); ``round_trip``: from this script publishing the HandEstimate to receiving the verdict
   (DDS both ways); ``compute``: one ``CopilotStream.judge`` call (label model + critic + machine),
   in-process.

Prints readable tables and a JSON document (also written to ``--out``/copilot_benchmark.json).

    python benchmarks/copilot_benchmark.py --parts table [--split-seeds 0 1 2] [--decoders DIR] [--quick]
    python benchmarks/copilot_benchmark.py --parts latency [--emg] [--lifts 3] [--speed 1.0] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

from bci_data.files import json_safe
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's pipeline package
from pipeline.processes import stop_process

import numpy as np


def _table(use_emg: bool, out: Path, sensor_mode: str = "none") -> tuple[dict, object, object, Path]:
    from copilot_node.copilot_checkpoint import load_copilot
    from copilot_node.copilot_lifts import load_copilot_lifts
    from copilot_node.default_models import ensure_default_copilot
    from copilot_node.evaluate import evaluate_copilot, format_table
    from bci_learning.checkpoint import load_decoder
    from bci_data.split import Split
    from bci_learning.default_models import ensure_default_decoder
    from bci_data.preprocessing import FilterSettings
    from bci_data.standin import default_dataset

    t0 = time.perf_counter()
    dec_path = ensure_default_decoder(use_emg)
    cop_path = ensure_default_copilot(use_emg, sensor_mode)
    setup_s = time.perf_counter() - t0
    decoder, copilot = load_decoder(dec_path), load_copilot(cop_path)
    split = Split.from_dict(decoder.meta["training"]["split"])
    settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
    lifts = load_copilot_lifts(default_dataset(), sorted({k[0] for k in split.test}), keys=split.test,
                               use_emg=decoder.uses_emg, settings=settings, progress=False)
    res = evaluate_copilot(copilot, decoder, lifts, progress=False,
                           out_dir=out / f"eval_{'eeg_emg' if use_emg else 'eeg'}_sensors_{sensor_mode}")
    print(f"\n=== default {'EEG+EMG' if use_emg else 'EEG'} decoder {decoder.model_id}, copilot "
          f"{copilot.copilot_id} of sensor mode {sensor_mode} (setup {setup_s:.0f} s) ===")
    print(format_table(res))
    res["setup_seconds"] = setup_s
    res["training_report"] = {k: copilot.meta["metrics"]["val"].get(k) for k in
                              ("label_model", "critic", "calibration", "stage_seconds", "train_seconds")}
    res["training_report"]["label_model"] = {k: v for k, v in res["training_report"]["label_model"].items()
                                             if k != "val_confusion"}
    return res, decoder, copilot, cop_path


#: The copilot versions compared in the tables: label -> CopilotTrainConfig overrides.
VERSIONS = {
    "before": {"calibration_objective": "pcc_concat_paper", "tolerance_by_state": False},
    "now": {},
}


def _keep_summary(s: dict) -> dict:
    """What the tables keep of one mode's evaluation."""
    b = s["baselines"]
    return {"sensor_mode": s["sensor_mode"], "sensor_mode_label": s["sensor_mode_label"],
            "mode_label": s["mode_label"], "n_lifts": s["n_lifts"], "n_points": s["n_points"],
            "retained_fraction": s["retained_fraction"], "thresholds": s["thresholds"],
            "unrely_fraction": s["unrely_fraction"], "unrely_only_rejected": s["unrely_only_rejected"],
            "ungated": b["ungated"], "gated": b["gated"], "gain": b["gain"],
            "random": b["random"], "state_matched_random": b["state_matched_random"],
            "whole_state": b["whole_state"], "executed": b.get("executed"), "paired": b.get("paired"),
            "verdict": b["verdict"],
            "label_model_balanced_accuracy": s["label_model"]["balanced_accuracy"],
            "machine_agreement_with_labels": s["machine_agreement_with_labels"]}


def bench_tables(args) -> dict:
    """Copilots of each split seed's EEG decoder, before and now, against their baselines on the test lifts."""
    from dataclasses import replace

    from copilot_node.copilot_checkpoint import save_copilot
    from copilot_node.copilot_lifts import load_copilot_lifts
    from copilot_node.default_models import recipe_config
    from copilot_node.evaluate import REPORT_MODES, evaluate_copilot, format_table
    from copilot_node.training import train_copilot
    from bci_learning.checkpoint import load_decoder
    from bci_data.series import load_lifts
    from bci_data.split import Split, leave_one_series_out
    from bci_learning.default_models import DEFAULT_RECIPE, SHUFFLED_N_TEST
    from bci_learning.training import TrainConfig, train_decoder
    from bci_data.preprocessing import FilterSettings
    from bci_data.standin import default_dataset

    root = Path(default_dataset())
    base = recipe_config(label_max_time_s=args.quick_label_time_s if args.quick else None,
                         critic_max_time_s=args.quick_critic_time_s if args.quick else None)
    seeds_out, t0 = [], time.perf_counter()

    def summary() -> dict:
        return {"data": "embedded stand-in", "protocol": args.protocol,
                "split_seeds": [e["split_seed"] for e in seeds_out],
                "split_seeds_asked": args.split_seeds, "quick": bool(args.quick),
                "target_retained_fraction": base.target_retained_fraction, "n_draws": args.draws,
                "n_boot": args.boot, "versions": {k: dict(v) for k, v in VERSIONS.items()},
                "seconds": time.perf_counter() - t0, "seeds": seeds_out}

    folds = [("loso", s) for s in args.test_series] if args.protocol == "loso" else \
        [("lifts", seed) for seed in args.split_seeds]
    for protocol, seed in folds:
        fold_dir = f"loso_series{seed}" if protocol == "loso" else f"split_seed{seed}"
        dec_path = None
        if args.decoders:
            cands = sorted(Path(args.decoders).glob(f"{fold_dir}/checkpoints/P1_cnn_attention.pt"))
            dec_path = cands[0] if cands else None
        if dec_path is None:
            d = DEFAULT_RECIPE
            print(f"[copilot_benchmark] {fold_dir}: training the EEG decoder (default recipe)", file=sys.stderr)
            recs = load_lifts(root, d["participants"], use_emg=False, progress=False)
            split = leave_one_series_out(recs, seed, n_val=d["n_val"], seed=args.split_seeds[0]) \
                if protocol == "loso" else None
            dec, _ = train_decoder(recs, TrainConfig(
                model=d["model"], window=d["window"], delay_samples=d["delay_samples"], step=d["step"],
                n_val=d["n_val"], n_test=SHUFFLED_N_TEST, split_seed=seed, seed=d["seed"], max_epochs=d["max_epochs"],
                patience=d["patience"], batch_size=d["batch_size"], lr=d["lr"], weight_decay=d["weight_decay"],
                max_time_s=args.quick_decoder_time_s if args.quick else d["max_time_s"]), progress=True,
                split=split, data_description={"root": str(root)})
            dec_path = dec.save(args.out / fold_dir / "decoder_eeg.pt")
        decoder = load_decoder(dec_path)
        split = Split.from_dict(decoder.meta["training"]["split"])
        settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
        lifts = load_copilot_lifts(root, sorted({k[0] for k in split.train + split.val + split.test}),
                                   use_emg=decoder.uses_emg, settings=settings, progress=False)
        by_key = {lift.key: lift for lift in lifts}
        test = [by_key[k] for k in split.test]
        entry = {"split_seed": seed, "protocol": protocol, "fold": seed, "decoder_id": decoder.model_id,
                 "decoder_checkpoint": Path(dec_path).name, "versions": {}}
        first, predictions = None, {}
        for version, over in {v: VERSIONS[v] for v in args.versions}.items():
            per_mode = {}
            for sensor_mode in REPORT_MODES:  # none (EEG only), recorded: each copilot trained for its mode
                cfg = replace(base, sensor_mode=sensor_mode, **over)
                print(f"[copilot_benchmark] {fold_dir}: copilot '{version}', sensor mode {sensor_mode}",
                      file=sys.stderr)
                # one label model per seed: versions and modes differ in the critic and the calibration only
                copilot, report = train_copilot([by_key[k] for k in split.train + split.val], decoder, cfg,
                                                split=split, progress=True, label_from=first,
                                                data_description={"root": str(root),
                                                                  "decoder_checkpoint": str(dec_path)})
                first = first or copilot
                save_copilot(args.out / fold_dir / f"copilot_{version}_{sensor_mode}.pt", copilot)
                res = evaluate_copilot(copilot, decoder, test, progress=False, n_draws=args.draws, n_boot=args.boot,
                                       seed=seed, predictions=predictions,
                                       out_dir=args.out / fold_dir / f"eval_{version}_{sensor_mode}")
                print(f"\n=== {fold_dir}, copilot '{version}' ({cfg.calibration_objective} calibration, "
                      f"{'per-state' if cfg.tolerance_by_state else 'one'} critic tolerance), sensor mode "
                      f"{sensor_mode} ===")
                print(format_table(res))
                per_mode[sensor_mode] = {
                    "critic_val_auc": report["critic"]["val_auc"],
                    "label_val_balanced_accuracy": report["label_model"]["val_balanced_accuracy"],
                    "calibration": report["calibration"],
                    "modes": {m: _keep_summary(res[m]) for m in res["machine_modes"]}}
            entry["versions"][version] = {
                "config": {"calibration_objective": cfg.calibration_objective,
                           "tolerance_by_state": cfg.tolerance_by_state},
                "label_val_balanced_accuracy": per_mode["none"]["label_val_balanced_accuracy"],
                # the README's two tables: the EEG-only copilot, and the recorded grasp's with its sensors
                "modes": {"label_model": per_mode["none"]["modes"]["label_model"],
                          "sensors": per_mode["recorded"]["modes"]["sensors"]},
                "sensor_modes": per_mode}
        seeds_out.append(entry)
        if args.json:  # what is done so far, so a long run that stops keeps its finished seeds
            _write_json(args.json, {**summary(), "complete": len(seeds_out) == len(folds)})
    return {**summary(), "complete": True}


def _write_json(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(payload), indent=1))




def _compute_latency(copilot, decoder, sel, settings) -> tuple:
    """In-process time of CopilotStream.judge per point (batch 1); also the predictions and windows."""
    import torch

    from bci_data.series import recording
    from copilot_node.copilot_lifts import recording_of_lifts
    from copilot_node.offline_gating import lift_windows
    from copilot_node.online_copilot import CopilotStream, DecodedPoint
    from eeg_source_node.replay_plan import ReplayPlan

    rec = recording_of_lifts(*sel, use_emg=decoder.uses_emg, settings=settings)
    ws = lift_windows(rec, copilot.window, copilot.delay_samples, copilot.step)
    pred = decoder.predict_m(ws.eeg, ws.emg)
    core = CopilotStream(copilot)
    pts = [DecodedPoint(int(lift - copilot.window + 1), int(lift), pred[i], copilot.decoder_id)
           for i, lift in enumerate(ws.last_sample)]
    times, k = [], 0
    with torch.no_grad():
        plan = ReplayPlan(recording(*sel), chunk_samples=10)
        for step in plan.iter_steps():
            c = step.chunks
            core.push_eeg(c["eeg"].data, c["eeg"].first_sample)
            if "emg" in c:
                core.push_emg(c["emg"].data, c["emg"].first_sample)
            core.push_sensors(c["sensors"].first_sample, c["sensors"].data, plan.streams["sensors"].channel_names)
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


def _start_copilot_node(copilot, cop_path: Path, out: Path) -> subprocess.Popen:
    """The copilot node as a process of its own on a fresh local ROS domain (this process joins it
    too), its output in ``out``/copilot_node_benchmark.log."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(1, 101)), PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    log = open(out / "copilot_node_benchmark.log", "w")
    return subprocess.Popen([sys.executable, "-m", "copilot_node.copilot_node", "--ros-args", "-p",
                             f"checkpoint:={cop_path}", "-p", f"sensor_mode:={copilot.sensor_mode}", "-p", "threads:=1",
                             "-p", "diagnostics_period_s:=0.5"],
                            env=env, stdout=log, stderr=subprocess.STDOUT)


class _LatencyDriver:
    """The benchmark's ROS node: publishers of the copilot's inputs (EEG, EMG when it fuses it, the
    grasp sensors unless EEG-only, events, the decoder's hand estimates), and what comes back: when
    each hand estimate was sent and its verdict received (perf_counter s, by window last sample), and
    the copilot node's diagnostics."""

    def __init__(self, copilot):
        import rclpy
        from bci_interfaces.msg import CopilotVerdict, HandEstimate, NeuroFrame, TrialEvent
        from diagnostic_msgs.msg import DiagnosticArray

        from bci_common.ros_common import EVENT_QOS, RESULT_QOS, SIGNAL_QOS, STATE_QOS

        rclpy.init()
        self.node = node = rclpy.create_node("copilot_benchmark_driver")
        from bci_common.stream_lock import draw_stream_id

        self.stream_id = draw_stream_id()  # one source: its frames carry one identity (bci_common.stream_lock)
        self.pubs = {"eeg": node.create_publisher(NeuroFrame, "/eeg/raw", SIGNAL_QOS),
                     "sensors": node.create_publisher(NeuroFrame, "/sensors/grasp", SIGNAL_QOS),
                     "events": node.create_publisher(TrialEvent, "/trial/events", EVENT_QOS),
                     "hand": node.create_publisher(HandEstimate, "/decoder/hand", RESULT_QOS)}
        if copilot.uses_emg:
            self.pubs["emg"] = node.create_publisher(NeuroFrame, "/emg/raw", SIGNAL_QOS)
        if copilot.sensor_mode == "none":  # an EEG-only copilot takes no sensor stream
            del self.pubs["sensors"]
        self.sent: dict[int, float] = {}
        self.got: dict[int, float] = {}
        self.diags: list[dict] = []
        node.create_subscription(CopilotVerdict, "/copilot/verdict",
                                 lambda m: self.got.setdefault(int(m.window_last_sample), time.perf_counter()),
                                 RESULT_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATE_QOS)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name == "copilot_node":
                self.diags.append({kv.key: kv.value for kv in st.values})

    def spin_for(self, seconds: float, timeout_sec: float, until=None) -> None:
        """Spin for ``seconds`` or until ``until()`` holds."""
        import rclpy

        end = time.perf_counter() + seconds
        while time.perf_counter() < end and not (until and until()):
            rclpy.spin_once(self.node, timeout_sec=timeout_sec)

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()


def _hand_estimate(copilot, last: int, y: np.ndarray, wall_ns: int):
    """The decoder's HandEstimate for the window ending at sample ``last``: prediction ``y`` (6,) m."""
    from bci_interfaces.msg import HandEstimate
    from bci_common.ros_common import ns_to_time_msg

    h = HandEstimate()
    h.header.stamp = ns_to_time_msg(int((last + copilot.delay_samples) * 2e6))
    h.header.frame_id = "way_eeg_gal"
    h.index.x, h.index.y, h.index.z = (float(v) for v in y[:3])
    h.thumb.x, h.thumb.y, h.thumb.z = (float(v) for v in y[3:])
    h.window_first_sample, h.window_last_sample = last - copilot.window + 1, last
    h.delay_s = copilot.delay_samples / 500.0
    h.source_wall_time = ns_to_time_msg(wall_ns)
    h.model_id = copilot.decoder_id
    h.uses_emg = copilot.uses_emg
    return h


def _publish_step(driver: _LatencyDriver, plan, step, wall_ns: int) -> None:
    """One replay step's signal chunks (those the copilot takes) and trial events."""
    from bci_interfaces.msg import TrialEvent
    from bci_common.ros_common import array_to_neuroframe

    for name, chunk in step.chunks.items():
        if name == "kinematics" or name not in driver.pubs:
            continue
        spec = plan.streams[name]
        driver.pubs[name].publish(array_to_neuroframe(chunk.data, first_sample=chunk.first_sample,
                                                      sampling_rate=spec.rate_hz, channel_names=spec.channel_names,
                                                      unit=spec.unit, stamp_ns=int(chunk.first_sample * 2e6),
                                                      source_wall_ns=wall_ns, stream_id=driver.stream_id))
    for ev in step.events:
        m = TrialEvent()
        m.event, m.event_name, m.sample_index = ev.event, ev.event_name, ev.sample_index
        driver.pubs["events"].publish(m)


def _replay_lift(driver: _LatencyDriver, copilot, sel, pred, ws, speed: float) -> None:
    """Replay the recording of ``sel`` at ``speed`` x real time, and with it the decoder's predictions
    ``pred`` of the windows ``ws`` once their last sample has been sent."""
    import rclpy
    from bci_data.series import recording
    from eeg_source_node.replay_plan import ReplayPlan

    plan = ReplayPlan(recording(*sel), chunk_samples=10)
    k = 0
    t_start = time.perf_counter()
    for step in plan.iter_steps():
        due = t_start + step.end_time_s / speed
        while time.perf_counter() < due:
            rclpy.spin_once(driver.node, timeout_sec=max(0.0, min(0.002, due - time.perf_counter())))
        wall = time.time_ns()
        _publish_step(driver, plan, step, wall)
        end = step.eeg_first_sample + step.eeg_n_samples
        while k < len(ws.last_sample) and ws.last_sample[k] < end:
            last = int(ws.last_sample[k])
            h = _hand_estimate(copilot, last, pred[k], wall)
            driver.sent[last] = time.perf_counter()
            driver.pubs["hand"].publish(h)
            k += 1


def _latency_summary(driver: _LatencyDriver, speed: float) -> dict:
    """Round trips (ms) of the hand estimates to their verdicts, and the node's own latency figures
    from its last diagnostics."""
    sent, got = driver.sent, driver.got
    rt = np.array([got[s] - sent[s] for s in sent if s in got]) * 1e3
    d = driver.diags[-1] if driver.diags else {}
    return {"points_sent": len(sent), "verdicts": len(got), "speed": speed,
            "round_trip_p50_ms": float(np.percentile(rt, 50)) if rt.size else None,
            "round_trip_p99_ms": float(np.percentile(rt, 99)) if rt.size else None,
            "node_p50_ms": float(d["latency_copilot_s_p50"]) * 1e3 if "latency_copilot_s_p50" in d else None,
            "node_p99_ms": float(d["latency_copilot_s_p99"]) * 1e3 if "latency_copilot_s_p99" in d else None,
            "end_to_end_p50_ms": float(d["latency_end_to_end_s_p50"]) * 1e3 if "latency_end_to_end_s_p50" in d
            else None,
            "unmatched_windows": d.get("unmatched_windows"), "late_events": d.get("late_events"),
            "retained_fraction": d.get("retained_fraction")}


def _node_latency(copilot, cop_path: Path, decoder, sel, pred, ws, speed: float, out: Path) -> dict:
    """The copilot node's latency over ROS: replay lift ``sel`` into a running copilot node with the
    decoder's predictions ``pred`` of windows ``ws``, and time each verdict."""
    from bci_common.ros_common import wait_for_subscribers

    proc = _start_copilot_node(copilot, cop_path, out)
    driver = _LatencyDriver(copilot)
    try:
        if not wait_for_subscribers(driver.node, driver.pubs.values(), 120.0):
            raise RuntimeError(f"copilot node did not subscribe; see {out / 'copilot_node_benchmark.log'}")
        _replay_lift(driver, copilot, sel, pred, ws, speed)
        driver.spin_for(30.0, 0.02, until=lambda: len(driver.got) >= len(driver.sent))
        driver.spin_for(1.5, 0.05)
    finally:
        driver.close()
        stop_process(proc, 20.0)
    return _latency_summary(driver, speed)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["table", "latency"], choices=["table", "latency"])
    ap.add_argument("--split-seeds", type=int, nargs="+", default=[0, 1, 2],
                    help="table: split seeds of the shuffled split (the first draws leave-one-series-out's validation)")
    ap.add_argument("--protocol", choices=("loso", "lifts"), default="loso",
                    help="table: leave one series out (each of --test-series; the headline) or the shuffled split")
    ap.add_argument("--test-series", type=int, nargs="+", default=[1, 2, 3], help="table, loso: held-out series")
    ap.add_argument("--versions", nargs="+", default=["now"], choices=list(VERSIONS),
                    help="table: copilot versions (now: the default recipe; before: the paper's calibration)")
    ap.add_argument("--decoders", type=Path, default=None,
                    help="table: decoder_benchmark.py's table folder (split_seed<N>/checkpoints/P1_cnn_attention.pt); "
                         "default: train each seed's EEG decoder here")
    ap.add_argument("--quick", action="store_true", help="table: short training budgets")
    ap.add_argument("--quick-decoder-time-s", type=float, default=60.0)
    ap.add_argument("--quick-label-time-s", type=float, default=25.0)
    ap.add_argument("--quick-critic-time-s", type=float, default=15.0)
    ap.add_argument("--draws", type=int, default=200, help="table: draws of the random baselines")
    ap.add_argument("--boot", type=int, default=1000, help="table: bootstrap resamples of the test lifts")
    ap.add_argument("--json", type=Path, default=None, help="table: also write its JSON here")
    ap.add_argument("--merge", type=Path, nargs="+", default=None,
                    help="table: instead of measuring, merge these tables' JSON (runs of other split seeds, e.g. run "
                         "side by side) into --json")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--emg", action="store_true", help="latency: also the EEG+EMG default decoder and its copilot")
    ap.add_argument("--lifts", type=int, default=3, help="latency: test lifts replayed (default 3)")
    ap.add_argument("--speed", type=float, default=1.0, help="latency: replay speed (default 1x)")
    ap.add_argument("--latency-sensors", choices=("none", "recorded", "robot"), default="none",
                    help="latency: the sensor mode of the copilot node timed (default none: EEG only)")
    ap.add_argument("--out", type=Path, default=Path("copilot_benchmark"), help="output folder")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(max(1, args.threads))
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads()}}
    if args.merge:
        if not args.json:
            ap.error("--merge needs --json (the merged file)")
        parts = [json.loads(Path(p).read_text()) for p in args.merge]
        keep = ("data", "quick", "target_retained_fraction", "n_draws", "n_boot", "versions")
        for k in keep:
            if any(p.get(k) != parts[0].get(k) for p in parts):
                raise SystemExit(f"cannot merge: the runs differ in {k!r}")
        seeds = sorted((e for p in parts for e in p["seeds"]), key=lambda e: e["split_seed"])
        if len({e["split_seed"] for e in seeds}) != len(seeds):
            raise SystemExit("cannot merge: a split seed appears in two runs")
        _write_json(args.json, {"machine": parts[0].get("machine", result["machine"]),
                                **{k: parts[0][k] for k in keep}, "split_seeds": [e["split_seed"] for e in seeds],
                                "split_seeds_asked": [e["split_seed"] for e in seeds],
                                "seconds": sum(p.get("seconds", 0.0) for p in parts),
                                "complete": all(p.get("complete", False) for p in parts), "seeds": seeds,
                                "merged_from": [Path(p).name for p in args.merge]})
        print(f"merged {len(parts)} runs ({len(seeds)} split seeds) into {args.json}", file=sys.stderr)
        return 0
    if "table" in args.parts:
        result["tables"] = bench_tables(args)
        if args.json:
            _write_json(args.json, {"machine": result["machine"], **result["tables"]})
            print(f"wrote {args.json}", file=sys.stderr)
    if "latency" in args.parts:
        result.update(bench_latency(args))
    (args.out / "copilot_benchmark.json").write_text(json.dumps(json_safe(result), indent=1, default=float))
    return 0


def bench_latency(args) -> dict:
    """The default copilot's table and its node's latency (part 2 of the module docstring)."""
    from bci_data.preprocessing import FilterSettings
    from bci_data.dataset import WayEegGal
    from bci_data.standin import default_dataset

    torch_threads = 1
    import torch

    torch.set_num_threads(torch_threads)
    result = {}
    for use_emg in ([False, True] if args.emg else [False]):
        key = "eeg_emg" if use_emg else "eeg"
        tables = {m: _table(use_emg, args.out, m) for m in dict.fromkeys(["none", "recorded", args.latency_sensors])}
        table, decoder, copilot, cop_path = tables[args.latency_sensors]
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
        result[key] = {"table": {sm: {m: _keep_summary(t[0][m]) for m in t[0]["machine_modes"]}
                                 for sm, t in tables.items()}, "latency_sensor_mode": args.latency_sensors,
                       "training_report": table["training_report"], "setup_seconds": table["setup_seconds"],
                       "latency": {"compute": compute, "node": node}}
        print(f"\nlatency ({'EEG+EMG' if use_emg else 'EEG'}, sensor mode {args.latency_sensors}; "
              f"{len(span)} lifts from a test lift on, replay at {args.speed:g}x):")
        print(f"  compute (judge, in-process)   p50 {compute['p50_ms']:6.2f} ms  p99 {compute['p99_ms']:6.2f} ms "
              f"({compute['points']} points)")
        for name in ("node", "round_trip"):
            p50, p99 = node.get(f"{name}_p50_ms"), node.get(f"{name}_p99_ms")
            if p50 is not None:
                print(f"  {name + (' (arrival -> verdict)' if name == 'node' else ' (hand -> verdict, DDS)'):30}"
                      f"p50 {p50:6.2f} ms  p99 {p99:6.2f} ms")
        print(f"  verdicts {node['verdicts']} of {node['points_sent']} points; unmatched {node['unmatched_windows']}; "
              f"late events {node['late_events']}")
    return result


if __name__ == "__main__":
    raise SystemExit(main())
