"""Training and evaluation commands: within- and cross-participant decoding, and the paper's experiments.

Usage (``--data`` defaults to the embedded stand-in; every command prints its table and writes
``results.csv``, ``results.json`` and PNG plots into ``--out``)::

    python -m bci_learning.experiments train --participants 1 --model cnn_attention [--emg] --out runs/p1
    python -m bci_learning.experiments evaluate --checkpoint runs/p1/checkpoints/P1_cnn_attention.pt
    python -m bci_learning.experiments cross --train-participants 1 --test-participants 2
    python -m bci_learning.experiments compare --participants 1 2 [--models cnn_attention paper eegnet ...]
    python -m bci_learning.experiments window-sweep --participants 1 --windows 50 100 250 500 1000
    python -m bci_learning.experiments delay-sweep --participants 1 --delays-ms 100 200 300 400 500 600 700
    python -m bci_learning.experiments ablation --participants 1
    python -m bci_learning.experiments loso --participants 1 --model ridge [--test-series 1 2]

Protocol (docs/design.md): per participant a seeded shuffle of the lifts, ``--n-val`` (30) validation and
``--n-test`` (30) test lifts, the rest for training; normalisation fitted on the training lifts; Adam
on MSE; early stopping and model selection on the validation MSE; test lifts scored once.
Each lift is its owned samples of the continuously filtered series (``bci_data.series``), so no
sample lies in two sets. ``loso`` is the stricter protocol beside it: leave-one-series-out, each
series in turn the test set (``bci_data.split.leave_one_series_out``).

Every table gives the headline figures on the index-thumb midpoint (PCC per axis, their mean, RMSE in
cm, with 95 % bootstrap intervals over test lifts; the paper's concatenated PCC only under that name)
and, per participant, its baselines on the same test lifts: the training-mean predictor, ridge
regression on EEG alone, on EMG alone and on EEG+EMG (``--no-baselines`` leaves them out).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Sequence


from bci_data.series import LiftRecord, load_lifts
from bci_data.split import Split, leave_one_series_out, lift_key, split_lifts
from .timing_baselines import TimingBaselines
from .result_tables import TEMPLATE_LABELS, floor_row, format_table, template_row, metrics_row, plot_bars, plot_sweep, plot_trajectories, write_table
from .training import TrainConfig, evaluate_records, mean_predictor_on, train_decoder

__all__ = ["ALL_MODELS", "ABLATIONS", "BASELINES", "baseline_variants", "inputs_label", "run_within", "run_cross",
           "run_leave_one_series_out", "main"]

#: The model comparison: the default, the paper's sizes, the baselines and ridge regression.
ALL_MODELS = ("cnn_attention", "paper", "eegnet", "deepconvnet", "eegtcnet", "transformer", "ridge")
#: Ablations of the CNN-attention network: label -> build_model overrides.
ABLATIONS = {
    "full": {},
    "no_se": {"use_se": False},
    "no_attention": {"use_attention": False},
    "single_kernel": {"branch_kernels": [7]},
}

#: The baselines of every table: label -> how a ridge baseline differs from the table's config (None:
#: the training-mean predictor, which needs no training).
BASELINES = {
    "training mean": None,
    "ridge": {"use_emg": False, "model_overrides": {}},
    "ridge, EMG alone": {"use_emg": True, "model_overrides": {"use_eeg": False, "emg_feature": "rms"}},
    "ridge, EEG+EMG": {"use_emg": True, "model_overrides": {"emg_feature": "rms"}},
}

_COLUMNS = ("participant", "model", "inputs", "pcc_x", "pcc_y", "pcc_z", "pcc_mean", "pcc_mean_ci", "rmse_cm",
            "rmse_cm_ci", "floor_rmse_cm", "cue_template_pcc_mean", "residual_pcc_mean", "residual_pcc_mean_ci",
            "rmse_ratio_template", "pcc_concat_paper", "floor_pcc_concat_paper", "n_windows")


def inputs_label(cfg: TrainConfig) -> str:
    """'EEG', 'EMG' or 'EEG+EMG': what a configuration's decoder reads."""
    if not cfg.use_emg:
        return "EEG"
    return "EMG" if cfg.model_overrides.get("use_eeg") is False else "EEG+EMG"


def baseline_variants(cfg: TrainConfig, *, with_emg: bool = True) -> list[tuple[str, TrainConfig | None]]:
    """The baselines of a table whose models use `cfg`: (label, config or None for the training mean).

    Ridge variants keep `cfg`'s window, delay, step and split; those reading EMG are left out when
    `with_emg` is False (lifts loaded without EMG)."""
    out = []
    for label, over in BASELINES.items():
        if over is None:
            out.append((label, None))
        elif over["use_emg"] and not with_emg:
            continue
        else:
            out.append((label, replace(cfg, model="ridge", use_emg=over["use_emg"],
                                       model_overrides=dict(over["model_overrides"]))))
    return out


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _n_params(decoder) -> int:
    return int(sum(p.numel() for p in decoder.net.parameters() if p.requires_grad))


def _train_one(records: Sequence[LiftRecord], cfg: TrainConfig, *, label: dict, out_dir: Path, tag: str,
               data_desc: dict, save_checkpoint: bool, progress: bool, split: Split | None = None,
               test_records: Sequence[LiftRecord] | None = None, plots: bool = True) -> dict:
    t0 = time.perf_counter()
    decoder, result = train_decoder(records, cfg, split=split, data_description=data_desc, progress=progress,
                                    desc=tag)
    wall = time.perf_counter() - t0
    metrics = decoder.meta["metrics"]
    if test_records is not None:  # cross-participant: score on another participant's lifts
        train_keys = set(decoder_split(decoder).train)
        metrics["test"] = evaluate_records(decoder, test_records,
                                           timing=TimingBaselines.fit([r for r in records if r.key in train_keys]))
        metrics["test_mean_predictor"] = mean_predictor_on(decoder, test_records)
    test = metrics["test"]
    tr = decoder.meta["training"]
    row = metrics_row({**label, "inputs": inputs_label(cfg)}, test, {
        "val_pcc_mean_axis": metrics["val"]["pcc_mean_axis"],
        "n_params": _n_params(decoder),
        "train_windows": tr["n_train_windows"],
        "epochs": tr.get("epochs_run", 0), "best_epoch": tr.get("best_epoch", 0),
        "train_windows_per_s": tr.get("train_windows_per_s", float("nan")),
        "train_s": wall,
    })
    row["per_output"] = test["per_output"]
    row["headline"] = test["headline"]
    ck = None
    if save_checkpoint:
        ck = decoder.save(out_dir / "checkpoints" / f"{tag}.pt")
        row["checkpoint"] = str(ck)
    # trajectories of the test lifts
    recs = test_records if test_records is not None else [r for r in records if r.key in set(decoder_split(decoder).test)]
    if recs and plots:
        _, pred, true, idx = evaluate_records(decoder, recs, return_predictions=True)
        plot_trajectories(pred, true, idx.lift_of, [lift_key(k) for k in idx.lift_keys],
                          out_dir / f"trajectories_{tag}.png", step_s=cfg.step / recs[0].eeg_rate_hz,
                          title=f"{tag}: test midpoint PCC x/y/z {test['pcc_x']:.2f}/{test['pcc_y']:.2f}/{test['pcc_z']:.2f}, "
                                f"RMSE {test['rmse_cm_overall']:.2f} cm (training mean "
                                f"{test['headline']['floor_rmse_cm']:.2f} cm)")
    return row


def _delay_samples(delay_ms: float, rate_hz: float) -> int:
    n = delay_ms * 1e-3 * rate_hz
    if delay_ms < 0 or abs(n - round(n)) > 1e-6:
        raise SystemExit(f"--delay-ms {delay_ms} is not a whole number (>= 0) of samples at {rate_hz} Hz")
    return int(round(n))


def decoder_split(decoder) -> Split:
    return Split.from_dict(decoder.meta["training"]["split"])


def _config_from_args(a, rate_hz: float, **over) -> TrainConfig:
    cfg = TrainConfig(model=a.model if hasattr(a, "model") else "cnn_attention", use_emg=a.emg, window=a.window,
                      delay_samples=_delay_samples(a.delay_ms, rate_hz), step=a.step, n_val=a.n_val,
                      n_test=a.n_test, split_seed=a.split_seed, seed=a.seed, max_epochs=a.epochs,
                      patience=a.patience, batch_size=a.batch_size, lr=a.lr, weight_decay=a.weight_decay,
                      max_time_s=a.max_time_s, evals_per_epoch=a.evals_per_epoch, device=a.device)
    return replace(cfg, **over)


def _records(a, participants) -> tuple[list[LiftRecord], dict]:
    root = a.data
    if not root:
        from bci_data.standin import default_dataset

        root = str(default_dataset())
    # EMG is always loaded: the EMG-alone and EEG+EMG baselines read it (EEG-only models ignore it)
    recs = load_lifts(root, participants, series=a.series, use_emg=True, progress=not a.no_progress)
    if a.max_lifts:
        by_p: dict = {}
        for r in recs:
            by_p.setdefault(r.participant, []).append(r)
        recs = [r for p in sorted(by_p) for r in by_p[p][:a.max_lifts]]
    desc = {"root": str(root), "participants": list(participants), "series": a.series or "all",
            "n_lifts": len(recs)}
    return recs, desc


def run_within(records: Sequence[LiftRecord], participants: Sequence[int], variants: Sequence[tuple[str, TrainConfig]],
               out_dir: Path, *, data_desc: dict, save_checkpoints: bool = True, progress: bool = True,
               extra_label=None, baselines: bool = True, plots: bool = True,
               split_of=None) -> list[dict]:
    """Train and test each (label, config) within each participant; returns one row per pair, then (with
    `baselines`) the baselines' rows per participant (:data:`BASELINES`, on the first variant's config).
    `split_of(participant_records) -> Split` fixes the split (e.g. leave one series out); default the
    configuration's seeded shuffle."""
    rows = []
    for p in participants:
        recs = [r for r in records if r.participant == p]
        if not recs:
            raise ValueError(f"no lifts of participant {p} were loaded")
        split = split_of(recs) if split_of is not None else None
        for label, cfg in variants:
            tag = f"P{p}_{label}"
            _log(f"== {tag}: {len(recs)} lifts")
            lab = {"participant": p, "model": label}
            if extra_label:
                lab.update(extra_label(label, cfg))
            try:
                row = _train_one(recs, cfg, label=lab, out_dir=out_dir, tag=tag, data_desc=data_desc,
                                 save_checkpoint=save_checkpoints, progress=progress, plots=plots, split=split)
            except ValueError as e:  # e.g. a window too short for an architecture: report it, go on
                _log(f"   {tag} failed: {e}")
                row = {**lab, "error": str(e)}
            rows.append(row)
        if baselines and variants:
            rows += _baseline_rows(recs, p, variants[0][1], out_dir, data_desc=data_desc, progress=progress,
                                   scored=[r for r in rows if r.get("participant") == p and "headline" in r],
                                   plots=plots, split=split)
    return rows


def _baseline_rows(recs: Sequence[LiftRecord], p: int, cfg: TrainConfig, out_dir: Path, *, data_desc: dict,
                   progress: bool, scored: Sequence[dict], split: Split | None = None,
                   test_records: Sequence[LiftRecord] | None = None, label: dict | None = None,
                   plots: bool = True) -> list[dict]:
    """Rows of the baselines of one participant's table (same split and test lifts as its models)."""
    with_emg = all(r.emg is not None for r in recs)
    rows = []
    for name, bcfg in baseline_variants(cfg, with_emg=with_emg):
        lab = {**(label or {"participant": p}), "model": name}
        if bcfg is None:
            continue
        _log(f"== P{p} baseline: {name}")
        try:
            rows.append(_train_one(recs, bcfg, label=lab, out_dir=out_dir,
                                   tag=f"P{p}_baseline_{name.replace(', ', '_').replace(' ', '_').replace('+', '_')}",
                                   data_desc=data_desc, save_checkpoint=False, progress=progress, split=split,
                                   test_records=test_records, plots=plots))
        except ValueError as e:
            _log(f"   baseline {name} failed: {e}")
            rows.append({**lab, "error": str(e)})
    ref = next((r for r in list(scored) + rows if "headline" in r), None)
    if ref is not None:  # the training mean and the timing baselines on the same test windows as the models
        base = {**(label or {"participant": p}), "inputs": "-"}
        head = ref.get("headline") or {}
        rows[:0] = [floor_row({**base, "model": "training mean"}, ref)] + \
            [template_row({**base, "model": TEMPLATE_LABELS[n], "inputs": "time since LED-on" if n == "cue" else
                           "the lift's own events"}, ref, n) for n in ("cue", "warped") if f"{n}_template_pcc_mean" in head]
    return rows


def run_cross(records: Sequence[LiftRecord], train_participants: Sequence[int], test_participants: Sequence[int],
              cfg: TrainConfig, out_dir: Path, *, data_desc: dict, save_checkpoints: bool, progress: bool,
              baselines: bool = True) -> list[dict]:
    """Train on `train_participants` (their lifts: n_val validation, the rest training), test on each of
    `test_participants` (all their lifts)."""
    overlap = set(train_participants) & set(test_participants)
    if overlap:
        raise ValueError(f"participants {sorted(overlap)} are both trained and tested on; cross-participant "
                         "decoding needs disjoint sets")
    train_recs = [r for r in records if r.participant in set(train_participants)]
    split = split_lifts(train_recs, n_val=cfg.n_val, n_test=0, seed=cfg.split_seed)
    rows = []
    for q in test_participants:
        test_recs = [r for r in records if r.participant == q]
        if not test_recs:
            raise ValueError(f"no lifts of participant {q} were loaded")
        tag = f"train{'-'.join(map(str, train_participants))}_test{q}_{cfg.model}"
        lab = {"train_participants": "+".join(map(str, train_participants)), "participant": q, "model": cfg.model}
        model_row = _train_one(train_recs, replace(cfg, n_test=0), label=lab, out_dir=out_dir, tag=tag,
                               data_desc=data_desc, save_checkpoint=save_checkpoints, progress=progress, split=split,
                               test_records=test_recs)
        rows.append(model_row)
        if baselines:
            rows += _baseline_rows(train_recs, q, replace(cfg, n_test=0), out_dir, data_desc=data_desc,
                                   progress=progress, scored=[model_row], split=split, test_records=test_recs,
                                   label={k: v for k, v in lab.items() if k != "model"})
    return rows


def run_leave_one_series_out(records: Sequence[LiftRecord], participants: Sequence[int], cfg: TrainConfig,
                             out_dir: Path, *, data_desc: dict, test_series: Sequence[int] | None = None,
                             save_checkpoints: bool = True, progress: bool = True,
                             baselines: bool = True) -> list[dict]:
    """Leave-one-series-out within each participant: every lift of one series is the test set, a seeded
    ``cfg.n_val`` lifts of the other series validate, the rest train; each series in turn (or
    `test_series`). Returns one row per (participant, test series), each followed (with `baselines`) by
    its baselines' rows on the same test lifts (training mean, timing templates, ridge)."""
    rows = []
    for p in participants:
        recs = [r for r in records if r.participant == p]
        if not recs:
            raise ValueError(f"no lifts of participant {p} were loaded")
        present = sorted({r.series for r in recs})
        for s in (list(test_series) if test_series else present):
            if s not in present:
                raise ValueError(f"participant {p} has no series {s}; series loaded: {present}")
            split = leave_one_series_out(recs, s, n_val=cfg.n_val, seed=cfg.split_seed)
            tag = f"P{p}_S{s}_{cfg.model}"
            _log(f"== {tag}: test series {s} ({len(split.test)} lifts), {len(split.train)} training lifts")
            lab = {"participant": p, "test_series": s, "model": cfg.model}
            row = _train_one(recs, cfg, label=lab, out_dir=out_dir, tag=tag, data_desc=data_desc,
                             save_checkpoint=save_checkpoints, progress=progress, split=split)
            rows.append(row)
            if baselines:
                rows += _baseline_rows(recs, p, cfg, out_dir, data_desc=data_desc, progress=progress, scored=[row],
                                       split=split, label={"participant": p, "test_series": s})
    return rows


def _finish(rows: list[dict], out_dir: Path, title: str, columns=_COLUMNS, extra_json=None) -> None:
    print(format_table(rows, [c for c in columns if any(c in r for r in rows)] + (["error"] if any("error" in r for r in rows) else []),
                       title=title))
    csv_p, json_p = write_table(rows, out_dir, "results", extra_json=extra_json)
    print(f"\nwritten: {csv_p}, {json_p} and PNG plots in {out_dir}")


def _add_common(sp: argparse.ArgumentParser, participants_default=(1,)) -> None:
    sp.add_argument("--data", default="", help="WAY-EEG-GAL folder (P1/ ..); default: the embedded stand-in")
    sp.add_argument("--participants", type=int, nargs="+", default=list(participants_default))
    sp.add_argument("--series", type=int, nargs="+", default=None, help="series to load (default: all)")
    sp.add_argument("--max-lifts", type=int, default=0, help="use only the first N lifts per participant (quick runs)")
    sp.add_argument("--emg", action="store_true", help="fuse EMG with EEG")
    sp.add_argument("--window", type=int, default=250, help="window, samples (default 250 = 0.5 s)")
    sp.add_argument("--delay-ms", type=float, default=200.0, help="target delay after the window's last sample, ms")
    sp.add_argument("--step", type=int, default=50, help="hop between windows, samples")
    sp.add_argument("--n-val", type=int, default=30, help="validation lifts per participant")
    sp.add_argument("--n-test", type=int, default=30, help="test lifts per participant")
    sp.add_argument("--split-seed", type=int, default=0)
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--epochs", type=int, default=30, help="most epochs")
    sp.add_argument("--patience", type=int, default=5, help="evaluations without improvement before stopping")
    sp.add_argument("--evals-per-epoch", type=int, default=1)
    sp.add_argument("--batch-size", type=int, default=64)
    sp.add_argument("--lr", type=float, default=1e-3)
    sp.add_argument("--weight-decay", type=float, default=1e-4)
    sp.add_argument("--max-time-s", type=float, default=None, help="training time budget per model, s")
    sp.add_argument("--device", default="cpu")
    sp.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")
    sp.add_argument("--out", default="", help="output folder (default runs/<command>-<time>)")
    sp.add_argument("--no-checkpoints", action="store_true", help="do not save the trained checkpoints")
    sp.add_argument("--no-progress", action="store_true", help="no progress bars")
    sp.add_argument("--no-baselines", action="store_true",
                    help="leave out the baselines (training mean, ridge on EEG, EMG alone, EEG+EMG)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m bci_learning.experiments", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    sp = sub.add_parser("train", help="train one model within each participant, test on its test lifts")
    _add_common(sp)
    sp.add_argument("--model", default="cnn_attention", choices=ALL_MODELS)
    sp = sub.add_parser("evaluate", help="score a checkpoint (its test lifts, or all lifts of --participants)")
    sp.add_argument("--checkpoint", required=True)
    sp.add_argument("--data", default="")
    sp.add_argument("--participants", type=int, nargs="+", default=None,
                    help="score all lifts of these participants (default: the checkpoint's test lifts)")
    sp.add_argument("--series", type=int, nargs="+", default=None)
    sp.add_argument("--max-lifts", type=int, default=0)
    sp.add_argument("--threads", type=int, default=0)
    sp.add_argument("--out", default="")
    sp.add_argument("--no-progress", action="store_true")
    sp = sub.add_parser("cross", help="train on some participants, test on others")
    _add_common(sp)
    sp.add_argument("--train-participants", type=int, nargs="+", required=True)
    sp.add_argument("--test-participants", type=int, nargs="+", required=True)
    sp.add_argument("--model", default="cnn_attention", choices=ALL_MODELS)
    sp = sub.add_parser("compare", help="the model comparison within each participant")
    _add_common(sp)
    sp.add_argument("--models", nargs="+", default=list(ALL_MODELS), choices=ALL_MODELS)
    sp = sub.add_parser("window-sweep", help="window lengths from 50 to 1000 samples")
    _add_common(sp)
    sp.add_argument("--model", default="cnn_attention", choices=ALL_MODELS)
    sp.add_argument("--windows", type=int, nargs="+", default=[50, 100, 250, 500, 1000])
    sp = sub.add_parser("delay-sweep", help="target delays from 100 to 700 ms")
    _add_common(sp)
    sp.add_argument("--model", default="cnn_attention", choices=ALL_MODELS)
    sp.add_argument("--delays-ms", type=float, nargs="+", default=[100, 200, 300, 400, 500, 600, 700])
    sp = sub.add_parser("loso", help="leave-one-series-out within each participant (the stricter protocol)")
    _add_common(sp)
    sp.add_argument("--model", default="cnn_attention", choices=ALL_MODELS)
    sp.add_argument("--test-series", type=int, nargs="+", default=None,
                    help="series to leave out, one at a time (default: each series loaded)")
    sp = sub.add_parser("ablation", help="the CNN-attention network without each block")
    _add_common(sp)
    sp.add_argument("--model", default="cnn_attention", choices=("cnn_attention", "paper"))
    sp.add_argument("--variants", nargs="+", default=list(ABLATIONS), choices=list(ABLATIONS))
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    out_dir = Path(a.out or f"runs/{a.command}-{time.strftime('%Y%m%d-%H%M%S')}")
    out_dir.mkdir(parents=True, exist_ok=True)
    progress = not a.no_progress
    if a.command == "evaluate":
        return _cmd_evaluate(a, out_dir)
    if a.command == "cross":
        wanted = sorted(set(a.train_participants) | set(a.test_participants))
    else:
        wanted = sorted(set(a.participants))
    records, data_desc = _records(a, wanted)
    save = not a.no_checkpoints
    rate = records[0].eeg_rate_hz
    extra = {"command": " ".join(sys.argv), "data": data_desc}
    if a.command == "train":
        rows = run_within(records, a.participants, [(a.model, _config_from_args(a, rate))], out_dir, data_desc=data_desc,
                          save_checkpoints=save, progress=progress, baselines=not a.no_baselines)
        _finish(rows, out_dir, f"within-participant, {a.model}{' + EMG' if a.emg else ''} (test lifts)",
                extra_json=extra)
    elif a.command == "cross":
        rows = run_cross(records, a.train_participants, a.test_participants, _config_from_args(a, rate), out_dir,
                         data_desc=data_desc, save_checkpoints=save, progress=progress, baselines=not a.no_baselines)
        _finish(rows, out_dir, f"cross-participant, {a.model}", columns=("train_participants",) + _COLUMNS,
                extra_json=extra)
    elif a.command == "compare":
        variants = [(m, _config_from_args(a, rate, model=m)) for m in a.models]
        rows = run_within(records, a.participants, variants, out_dir, data_desc=data_desc, save_checkpoints=save,
                          progress=progress, baselines=not a.no_baselines)
        _finish(rows, out_dir, "model comparison, within-participant (test lifts)",
                columns=_COLUMNS + ("n_params", "train_windows_per_s", "epochs"), extra_json=extra)
        ok = [r for r in rows if "error" not in r and "pcc_mean" in r]
        if ok:
            plot_bars([f"P{r['participant']} {r['model']}" for r in ok], [r["pcc_mean"] for r in ok],
                      out_dir / "comparison.png", title="model comparison (test lifts, 95 % intervals over lifts)",
                      ylabel="midpoint PCC (mean of x, y, z)", baseline=0.0,
                      errors=[(r.get("pcc_mean_lo", r["pcc_mean"]), r.get("pcc_mean_hi", r["pcc_mean"])) for r in ok])
    elif a.command == "window-sweep":
        # every window size scored on one common set of targets: those the longest window reaches
        variants = [(f"window{w}", _config_from_args(a, rate, window=w, score_min_window=max(a.windows)))
                    for w in a.windows]
        rows = run_within(records, a.participants, variants, out_dir, data_desc=data_desc, save_checkpoints=save,
                          progress=progress, extra_label=lambda lab, cfg: {"window": cfg.window}, baselines=False)
        _finish(rows, out_dir, f"window sweep, {a.model}", columns=("window",) + _COLUMNS, extra_json=extra)
        _sweep_plot(rows, "window", out_dir / "window_sweep.png", "window (samples at 500 Hz)", a.participants)
    elif a.command == "delay-sweep":
        variants = [(f"delay{int(d)}ms", _config_from_args(a, rate, delay_samples=_delay_samples(d, rate)))
                    for d in a.delays_ms]
        rows = run_within(records, a.participants, variants, out_dir, data_desc=data_desc, save_checkpoints=save,
                          progress=progress, extra_label=lambda lab, cfg: {"delay_ms": cfg.delay_samples * 1e3 / rate},
                          baselines=False)
        _finish(rows, out_dir, f"delay sweep, {a.model}", columns=("delay_ms",) + _COLUMNS, extra_json=extra)
        _sweep_plot(rows, "delay_ms", out_dir / "delay_sweep.png", "delay after the window's last sample (ms)",
                    a.participants)
    elif a.command == "loso":
        rows = run_leave_one_series_out(records, a.participants, _config_from_args(a, rate), out_dir,
                                        data_desc=data_desc, test_series=a.test_series, save_checkpoints=save,
                                        progress=progress, baselines=not a.no_baselines)
        _finish(rows, out_dir, f"leave-one-series-out, {a.model}{' + EMG' if a.emg else ''} (test series)",
                columns=("test_series",) + _COLUMNS, extra_json=extra)
    elif a.command == "ablation":
        variants = [(v, _config_from_args(a, rate, model=a.model, model_overrides=dict(ABLATIONS[v]))) for v in a.variants]
        rows = run_within(records, a.participants, variants, out_dir, data_desc=data_desc, save_checkpoints=save,
                          progress=progress, baselines=not a.no_baselines)
        _finish(rows, out_dir, f"ablation of {a.model}", columns=_COLUMNS + ("n_params",), extra_json=extra)
        ok = [r for r in rows if "error" not in r and "pcc_mean" in r]
        if ok:
            plot_bars([f"P{r['participant']} {r['model']}" for r in ok], [r["pcc_mean"] for r in ok],
                      out_dir / "ablation.png", title=f"ablation of {a.model} (test lifts)",
                      ylabel="midpoint PCC (mean of x, y, z)")
    return 0


def _sweep_plot(rows, key, path, xlabel, participants) -> None:
    series = {}
    xs = sorted({r[key] for r in rows if "error" not in r and key in r})
    for p in participants:
        by_x = {r[key]: r["pcc_mean"] for r in rows if r["participant"] == p and "error" not in r and key in r}
        series[f"P{p}"] = [by_x.get(x, float("nan")) for x in xs]
    if xs:
        plot_sweep(xs, series, path, xlabel=xlabel, ylabel="midpoint PCC (mean of x, y, z)",
                   title="test midpoint PCC")


def _cmd_evaluate(a, out_dir: Path) -> int:
    from .checkpoint import load_decoder

    decoder = load_decoder(a.checkpoint)
    tr = decoder.meta["training"]
    root = a.data or tr.get("data", {}).get("root") or ""
    if not root:
        from bci_data.standin import default_dataset

        root = str(default_dataset())
    if a.participants:
        participants, which = a.participants, "all lifts"
    else:
        split = decoder_split(decoder)
        participants, which = sorted({k[0] for k in split.test}), "the checkpoint's test lifts"
        if not participants:
            raise SystemExit(f"{a.checkpoint} has no test lifts in its split; pass --participants")
    recs = load_lifts(root, participants, series=a.series, use_emg=decoder.uses_emg, progress=not a.no_progress)
    if not a.participants:
        test = set(decoder_split(decoder).test)
        recs = [r for r in recs if r.key in test]
    if a.max_lifts:
        recs = recs[:a.max_lifts]
    rows = []
    for p in participants:
        rp = [r for r in recs if r.participant == p]
        m, pred, true, idx = evaluate_records(decoder, rp, return_predictions=True)
        rows.append(metrics_row({"participant": p, "model": decoder.model_id}, m, {"per_output": m["per_output"]}))
        rows.append(floor_row({"participant": p, "model": "training mean"}, m))
        plot_trajectories(pred, true, idx.lift_of, [lift_key(k) for k in idx.lift_keys],
                          out_dir / f"trajectories_P{p}.png", step_s=decoder.step / decoder.eeg_rate_hz,
                          title=f"{decoder.model_id} on P{p} ({which}): PCC x/y/z {m['pcc_x']:.2f}/{m['pcc_y']:.2f}/"
                                f"{m['pcc_z']:.2f}, RMSE {m['rmse_cm_overall']:.2f} cm")
    _finish(rows, out_dir, f"evaluation of {a.checkpoint} on {which}",
            extra_json={"checkpoint": str(a.checkpoint), "data": str(root)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
