"""Decoder benchmark: the decoder node's latency on a live graph, and the within-participant table.

Parts (``--parts``, default both):

``node``
    The replay node and the decoder node run as separate processes over DDS (this run's own ROS
    domain); this process captures /decoder/hand. Reported: windows decoded against windows expected,
    and the latency from the source's publication of the chunk holding a window's last sample to the
    decoder's publication of its estimate (``HandEstimate.latency_s``; p50, p95, p99, max, ms), and to
    its arrival here. Default checkpoint: the default model (trained on the stand-in on first use).
``table``
    The within-participant table on the stand-in (or ``--data``) for each split seed (``--split-seeds``,
    default 0 1 2): the default CNN-attention model on EEG alone and on EEG+EMG (``--models`` adds
    others: ``paper``, the baselines' networks), beside the baselines on the same test lifts (the
    training-mean predictor, ridge regression on EEG, on EMG alone and on EEG+EMG), with the headline
    figures (midpoint PCC per axis, their mean, RMSE in cm, 95 % bootstrap intervals over test lifts;
    the paper's concatenated PCC under its name). Writes ``decoder_tables.json`` (``--json``), which
    ``benchmarks/readme_tables.py`` turns into the README's table, and the EEG models' checkpoints per
    seed (for ``copilot_benchmark.py --decoders``). ``--quick`` bounds each network's training to
    ``--quick-time-s`` (60 s).

Per-model costs (batch-1 inference latency, training throughput on synthetic batches) are measured
by ``benchmarks/decoder_models_benchmark.py``.

Usage::

    python benchmarks/decoder_benchmark.py --parts node --lifts 1 2 3 [--emg]
    python benchmarks/decoder_benchmark.py --parts table --split-seeds 0 1 2 [--quick] [--json FILE]

Prints a readable table and JSON (also written to ``--out``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import time
from pathlib import Path

from bci_data.files import json_safe
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's pipeline package
from pipeline.processes import stop_process  # noqa: E402

import numpy as np

REPO = Path(__file__).resolve().parents[1]




def _percentiles_ms(x) -> dict:
    x = np.asarray(x, dtype=np.float64) * 1e3
    if x.size == 0:
        return {"p50_ms": None, "p95_ms": None, "p99_ms": None, "max_ms": None}
    return {"p50_ms": float(np.percentile(x, 50)), "p95_ms": float(np.percentile(x, 95)),
            "p99_ms": float(np.percentile(x, 99)), "max_ms": float(x.max())}


def bench_node(a) -> dict:
    """Replay -> decoder node -> this process; latency of every decoded window."""
    import rclpy
    from bci_interfaces.msg import HandEstimate

    from bci_learning.checkpoint import load_decoder
    from decoder_node.online_decoder import decode_offline
    from bci_data.dataset import WayEegGal
    from bci_common.ros_common import RESULT_QOS, time_msg_to_ns

    checkpoint = a.checkpoint
    if not checkpoint:
        from bci_learning.default_models import ensure_default_decoder

        checkpoint = str(ensure_default_decoder(use_emg=a.emg))
    data = a.data
    if not data:
        from bci_data.standin import default_dataset

        data = str(default_dataset())
    dec = load_decoder(checkpoint)
    lifts = WayEegGal(data).lifts(a.participant, a.series, a.lifts)
    eeg = np.concatenate([lf.eeg_uv for lf in lifts])
    emg = np.concatenate([lf.emg for lf in lifts]) if dec.uses_emg else None
    expected = len(decode_offline(dec, eeg, emg).last_sample)
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.Random(os.getpid()).randint(1, 101)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    py = sys.executable
    dec_cmd = [py, "-m", "decoder_node.decoder_node", "--ros-args", "-p", f"checkpoint:={checkpoint}",
               "-p", f"use_emg:={'true' if dec.uses_emg else 'false'}", "-p", f"threads:={a.threads}"]
    topics = "[eeg/raw,emg/raw]" if dec.uses_emg else "[eeg/raw]"
    rep_cmd = [py, "-m", "eeg_source_node.replay_node", "--ros-args", "-p", f"data_folder:={data}",
               "-p", f"participant:={a.participant}", "-p", f"series:=[{a.series}]",
               "-p", f"lifts:=[{','.join(map(str, a.lifts))}]", "-p", f"speed:={a.speed}",
               "-p", f"wait_for_topics:={topics}", "-p", "wait_timeout_s:=120.0"]
    rclpy.init()
    node = rclpy.create_node("decoder_benchmark")
    hands, recv_latency = [], []

    def on_hand(msg):
        recv_latency.append((time.time_ns() - time_msg_to_ns(msg.source_wall_time)) / 1e9)
        hands.append(msg)

    node.create_subscription(HandEstimate, "decoder/hand", on_hand, RESULT_QOS)
    procs = []
    try:
        procs.append(subprocess.Popen(dec_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        deadline = time.monotonic() + 120
        while node.count_publishers("/decoder/hand") == 0 and time.monotonic() < deadline:
            if procs[0].poll() is not None:
                raise SystemExit(f"decoder node exited: {procs[0].stderr.read()[-2000:]}")
            rclpy.spin_once(node, timeout_sec=0.1)
        procs.append(subprocess.Popen(rep_cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        duration_s = eeg.shape[0] / 500.0 / (a.speed or 10.0)
        deadline = time.monotonic() + duration_s + 60
        while len(hands) < expected and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        for p in procs:
            stop_process(p, 10.0)
        node.destroy_node()
        rclpy.try_shutdown()
    lat = [h.latency_s for h in hands]
    return {"checkpoint": checkpoint, "model_id": dec.model_id, "uses_emg": dec.uses_emg, "speed": a.speed,
            "lifts": a.lifts, "windows_expected": expected, "windows_received": len(hands),
            "decoder_latency": _percentiles_ms(lat), "delivered_latency": _percentiles_ms(recv_latency)}


#: Columns of the printed table.
TABLE_COLUMNS = ["protocol", "fold", "participant", "model", "inputs", "pcc_x", "pcc_y", "pcc_z", "pcc_mean",
                 "pcc_mean_ci", "rmse_cm", "rmse_cm_ci", "floor_rmse_cm", "cue_template_pcc_mean", "residual_pcc_mean",
                 "residual_pcc_mean_ci", "rmse_ratio_template", "pcc_concat_paper", "n_windows", "train_s"]
#: What every row of the JSON keeps (the headline figures and their intervals; no per-output detail).
_KEEP = ("protocol", "fold", "split_seed", "test_series", "participant", "model", "inputs", "n_lifts", "n_windows",
         "train_s", "epochs", "n_params", "train_windows_per_s", "error", "per_lift_pcc_mean", "per_lift_keys")
#: The protocols of the table: leave one series out (the headline) and the seeded shuffle of lifts.
PROTOCOLS = ("loso", "lifts")
#: The pooled table's predictors, in order: (key in the rows' per-lift statistics or a model row, label).
_TEMPLATE_ROWS = (("floor", "training mean", "-"), ("cue", "cue-locked template", "time since LED-on"),
                  ("warped", "event-warped template", "the lift's own events"))


def _row_summary(r: dict) -> dict:
    from bci_learning.metrics import HEADLINE, RESIDUAL

    d = {k: r[k] for k in _KEEP if k in r}
    h = r.get("headline") or {}
    for k in HEADLINE + RESIDUAL + ("cue_template_pcc_mean", "warped_template_pcc_mean", "cue_template_rmse_cm",
                                    "minus_cue_pcc_mean_diff", "minus_cue_rmse_cm_diff"):
        for suffix in ("", "_lo", "_hi"):
            v = r.get(k + suffix, h.get(k + suffix))
            if v is not None:
                d[k + suffix] = v
    d.update({k: v for k, v in h.items() if k.startswith("floor_") or k.startswith("rmse_cm_gain")})
    return d


def pool_protocol(rows: list[dict], n_boot: int = 1000) -> list[dict]:
    """One row per predictor of a protocol's folds (split seeds or test series), its figures on the
    pooled test lifts of every fold with intervals over them (lifts and folds together), and each
    fold's PCC mean beside."""
    import numpy as np

    from bci_learning.metrics import pooled_timing_figures

    scored = [r for r in rows if "error" not in r and "lift_stats" in (r.get("headline") or {})]
    folds = sorted({r["fold"] for r in scored})
    out = []

    def pooled(stats_by_fold: dict, label: dict) -> dict:
        st = {k: np.concatenate([np.asarray(s[k]) for s in stats_by_fold.values()]) for k in stats_by_fold[folds[0]]}
        f = pooled_timing_figures(st)
        per_fold = {fold: pooled_timing_figures({k: np.asarray(v) for k, v in s.items()}, n_boot=0)["model_pcc_mean"]
                    for fold, s in stats_by_fold.items()}
        return {**label, **f, "fold_pcc_mean": [per_fold[k] for k in folds], "folds": folds}

    ref = {}  # per fold: the first model's statistics (the templates' and the floor's on the same windows)
    for r in scored:
        ref.setdefault(r["fold"], r["headline"]["lift_stats"])
    if set(ref) == set(folds):
        for key, label, inputs in _TEMPLATE_ROWS:
            # a template's residual against the cue-locked one: 0 for itself, the lift's own events' for the other
            st = {fold: {"model": ref[fold][key], "floor": ref[fold]["floor"], "cue": ref[fold]["cue"],
                         **({"residual": ref[fold][f"{key}_residual"]} if key != "cue" else {})} for fold in folds}
            row = pooled(st, {"model": label, "inputs": inputs})
            if key == "cue":
                row.update({"residual_pcc_mean": 0.0, "rmse_ratio_template": 1.0})
            out.append(row)
    model_stats = {}
    for (model, inputs) in dict.fromkeys((r["model"], r["inputs"]) for r in scored):
        st = {r["fold"]: r["headline"]["lift_stats"] for r in scored if (r["model"], r["inputs"]) == (model, inputs)}
        if set(st) == set(folds):
            out.append(pooled(st, {"model": model, "inputs": inputs}))
            model_stats[(model, inputs)] = np.concatenate([np.asarray(st[f]["model"]) for f in folds])
    return out, paired_differences(model_stats, n_boot)


#: Decoder A minus decoder B, paired over the same pooled test lifts: (A, B) by (model, inputs).
PAIRS = ((("cnn_attention", "EEG"), ("ridge", "EEG")), (("cnn_attention", "EEG+EMG"), ("ridge, EEG+EMG", "EEG+EMG")),
         (("cnn_attention", "EEG+EMG"), ("cnn_attention", "EEG")), (("ridge, EEG+EMG", "EEG+EMG"), ("ridge, EMG alone", "EMG")))


def paired_differences(model_stats: dict, n_boot: int = 1000) -> list[dict]:
    """The PCC mean and RMSE of decoder A minus decoder B for each pair of :data:`PAIRS` both present,
    with a paired bootstrap interval over the pooled test lifts."""
    from bci_learning.metrics import paired_bootstrap

    out = []
    for a, b in PAIRS:
        if a in model_stats and b in model_stats:
            d = paired_bootstrap(model_stats[a], model_stats[b], n_boot=n_boot, figures=("pcc_mean", "rmse_cm"))
            out.append({"a": f"{a[0]} ({a[1]})", "b": f"{b[0]} ({b[1]})", **d})
    return out


def _variants(base, models, seed: int):
    from dataclasses import replace

    return [(f"{m}{'_emg' if use_emg else ''}", replace(base, model=m, use_emg=use_emg, split_seed=seed))
            for m in models for use_emg in (False, True)]


def bench_table(a) -> dict:
    from bci_data.series import load_lifts
    from bci_data.split import leave_one_series_out
    from bci_learning.result_tables import format_table, write_table
    from bci_learning.experiments import run_within
    from bci_learning.training import TrainConfig

    data = a.data
    if not data:
        from bci_data.standin import default_dataset

        data = str(default_dataset())
    recs = load_lifts(data, a.participants, use_emg=True, progress=True)
    from bci_learning.default_models import DEFAULT_RECIPE as d, SHUFFLED_N_TEST

    # the default decoders' recipe (budgets shorter with --quick), unless overridden
    budget = a.quick_time_s if a.quick else (a.max_time_s if a.max_time_s is not None else d["max_time_s"])
    epochs = a.epochs if a.epochs is not None else (a.quick_epochs if a.quick else d["max_epochs"])
    base = TrainConfig(model=d["model"], window=d["window"], delay_samples=d["delay_samples"], step=d["step"],
                       n_val=d["n_val"], n_test=SHUFFLED_N_TEST, seed=d["seed"], max_epochs=epochs,
                       patience=a.patience if a.patience is not None else d["patience"],
                       batch_size=d["batch_size"], lr=a.lr if a.lr is not None else d["lr"],
                       weight_decay=d["weight_decay"], max_time_s=budget, evals_per_epoch=a.evals_per_epoch)
    models = a.models or ["cnn_attention"]
    series = sorted({r.series for r in recs})
    rows, t0 = [], time.perf_counter()
    folds = [("loso", s) for s in (a.test_series or series)] if "loso" in a.protocols else []
    folds += [("lifts", seed) for seed in a.split_seeds] if "lifts" in a.protocols else []
    for protocol, fold in folds:
        seed = a.split_seeds[0] if protocol == "loso" else fold
        split_of = (lambda rr, s=fold: leave_one_series_out(rr, s, n_val=base.n_val, seed=seed)) \
            if protocol == "loso" else None
        out = Path(a.out) / "table" / (f"loso_series{fold}" if protocol == "loso" else f"split_seed{fold}")
        fold_rows = run_within(recs, a.participants, _variants(base, models, seed), out,
                               data_desc={"root": data, "participants": a.participants, "protocol": protocol,
                                          "fold": fold},
                               save_checkpoints=True, progress=True, split_of=split_of,
                               extra_label=lambda label, cfg: {"model": cfg.model, "split_seed": cfg.split_seed},
                               baselines=True, plots=False)
        for r in fold_rows:
            r.update({"protocol": protocol, "fold": fold})
            r.setdefault("split_seed", seed)
            if protocol == "loso":
                r["test_series"] = fold
        write_table([{k: v for k, v in r.items() if k not in ("headline", "per_output")} for r in fold_rows],
                    out, "results")
        rows += fold_rows
    cols = [c for c in TABLE_COLUMNS if any(c in r for r in rows)]
    print(format_table(rows, cols, title="within-participant decoding per fold (test lifts; 95 % intervals over "
                                         "test lifts)"))
    pooled, pairs = {}, {}
    for p in a.protocols:
        pooled[p], pairs[p] = pool_protocol([r for r in rows if r["protocol"] == p])
    return {"data": "embedded stand-in" if not a.data else str(a.data), "participants": a.participants,
            "protocols": list(a.protocols), "split_seeds": a.split_seeds, "test_series": a.test_series or series,
            "quick": bool(a.quick), "max_time_s": budget, "max_epochs": epochs, "n_val": base.n_val,
            "n_test": base.n_test, "seconds": time.perf_counter() - t0,
            "rows": [_row_summary(r) for r in rows], "pooled": pooled, "paired": pairs}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["node", "table"], choices=["node", "table"])
    ap.add_argument("--data", default="", help="dataset folder (default: the embedded stand-in)")
    ap.add_argument("--checkpoint", default="", help="node part: checkpoint (default: the default model)")
    ap.add_argument("--emg", action="store_true", help="EEG+EMG models")
    ap.add_argument("--participant", type=int, default=1, help="node part: participant replayed")
    ap.add_argument("--series", type=int, default=1, help="node part: series replayed")
    ap.add_argument("--lifts", type=int, nargs="+", default=[1, 2, 3], help="node part: lifts replayed")
    ap.add_argument("--speed", type=float, default=1.0, help="node part: replay speed (0 = as fast as possible)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of the decoder node / training")
    ap.add_argument("--participants", type=int, nargs="+", default=[1], help="table part")
    ap.add_argument("--models", nargs="+", default=None,
                    help="table part: networks, each on EEG and on EEG+EMG (default cnn_attention); the baselines "
                         "are always added")
    ap.add_argument("--split-seeds", type=int, nargs="+", default=[0, 1, 2],
                    help="table part: split seeds of the shuffled split (and the first: the validation draw of "
                         "leave-one-series-out)")
    ap.add_argument("--protocols", nargs="+", default=list(PROTOCOLS), choices=PROTOCOLS,
                    help="table part: leave one series out (loso, the headline) and the seeded shuffle (lifts)")
    ap.add_argument("--test-series", type=int, nargs="+", default=None,
                    help="table part, loso: the held-out series (default every series)")
    ap.add_argument("--quick", action="store_true", help="table part: bound each network's training to --quick-time-s")
    ap.add_argument("--quick-time-s", type=float, default=60.0)
    ap.add_argument("--json", default="", help="table part: also write its JSON here (e.g. "
                                               "benchmarks/results/decoder_tables.json)")
    ap.add_argument("--epochs", type=int, default=None, help="table part: most epochs (default: the default recipe's)")
    ap.add_argument("--patience", type=int, default=None)
    ap.add_argument("--evals-per-epoch", type=int, default=1)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--max-time-s", type=float, default=None,
                    help="table part: training budget per network, s (default: the default recipe's)")
    ap.add_argument("--quick-epochs", type=int, default=2, help="table part: most epochs with --quick")
    ap.add_argument("--out", default="runs/decoder_benchmark")
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    result = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__,
                          "threads": a.threads, "load_avg": os.getloadavg()}}
    if "node" in a.parts:
        r = bench_node(a)
        result["node"] = r
        d, w = r["decoder_latency"], r["delivered_latency"]
        print(f"decoder node ({r['model_id']}, {'EEG+EMG' if r['uses_emg'] else 'EEG'}, replay speed {r['speed']}): "
              f"{r['windows_received']}/{r['windows_expected']} windows")
        print(f"  source publication -> decoder output:  p50 {d['p50_ms']:.2f} ms  p95 {d['p95_ms']:.2f} ms  "
              f"p99 {d['p99_ms']:.2f} ms  max {d['max_ms']:.2f} ms")
        print(f"  source publication -> arrival here:    p50 {w['p50_ms']:.2f} ms  p95 {w['p95_ms']:.2f} ms  "
              f"p99 {w['p99_ms']:.2f} ms  max {w['max_ms']:.2f} ms")
    if "table" in a.parts:
        result["table"] = bench_table(a)
        if a.json:
            Path(a.json).parent.mkdir(parents=True, exist_ok=True)
            Path(a.json).write_text(json.dumps(json_safe({"machine": result["machine"], **result["table"]}), indent=1))
            print(f"wrote {a.json}", file=sys.stderr)
    (Path(a.out) / "decoder_benchmark.json").write_text(json.dumps(json_safe(result), indent=1, default=str))
    if "table" not in a.parts:
        print(json.dumps(json_safe(result), indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
