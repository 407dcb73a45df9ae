"""Dose-response on the stand-in: do the decoders' and the copilot's figures follow the signal put in?

A stand-in proves a method only where its gain grows with the movement information the generator puts
into the EEG and vanishes without it. For each condition the stand-in is generated anew
(``bci_data.standin.standin_variant``: participant 1, series 1-3) and, leaving one series out (test
series ``--test-series``, default 3; validation lifts from the others), ridge on EEG and the default
CNN-attention network on EEG are trained and scored on the test lifts beside the timing baselines;
the EEG-only copilot is trained for the network (``--copilot``) and its gain over the state-matched
random drop at the same kept fraction is scored with a paired interval over the test lifts.

Conditions (``--conditions``):

``dose``
    The movement component scaled by each of ``--doses`` (default 0, 0.5, 1, 2, 4); dose 0 holds none.
``lead``
    Dose 1 with the movement component's lead over the hand set to each of ``--leads`` s (default 0.0
    and 0.5), away from the decoder's 200 ms.
``nonlinear``
    Dose 1, the movement sources a non-linear function of the kinematics and their scalp mixing drifting
    between series (``--drift``, default 0.3).
``ceiling``
    The generator's own ceiling: ridge on its noiseless movement sources (dose 1), what a decoder could
    reach if the scalp added nothing.

Reported per condition: the residual PCC (prediction minus the cue-locked template against truth minus
it, mean of x, y, z) with its 95 % interval over test lifts, the PCC mean beside the template's, and the
copilot's gain. Prints a table, writes JSON (``--json``) and a PNG of residual PCC and copilot gain
against the dose.

    python benchmarks/dose_response_benchmark.py [--quick] [--json benchmarks/results/dose_response.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from bci_data.files import json_safe

REPO = Path(__file__).resolve().parents[1]
CONDITIONS = ("dose", "lead", "nonlinear", "ceiling")


def _log(msg: str) -> None:
    print(f"[dose_response] {msg}", file=sys.stderr, flush=True)


def _conditions(a) -> list[tuple[str, dict]]:
    out = []
    if "dose" in a.conditions:
        out += [(f"dose {d:g}", {"movement_dose": float(d)}) for d in a.doses]
    if "lead" in a.conditions:
        out += [(f"dose 1, lead {x:g} s", {"movement_dose": 1.0, "movement_lead_s": float(x)}) for x in a.leads]
    if "nonlinear" in a.conditions:
        out.append((f"dose 1, non-linear tuning, mixing drift {a.drift:g}",
                    {"movement_dose": 1.0, "tuning": "nonlinear", "mixing_drift": float(a.drift)}))
    return out


def _base_config(a):
    from bci_learning.default_models import DEFAULT_RECIPE as d, SHUFFLED_N_TEST
    from bci_learning.training import TrainConfig

    budget = a.quick_time_s if a.quick else d["max_time_s"]
    return TrainConfig(model=d["model"], window=d["window"], delay_samples=d["delay_samples"], step=d["step"],
                       n_val=d["n_val"], n_test=SHUFFLED_N_TEST, seed=d["seed"], max_epochs=2 if a.quick else d["max_epochs"],
                       patience=d["patience"], batch_size=d["batch_size"], lr=d["lr"], weight_decay=d["weight_decay"],
                       max_time_s=budget, use_emg=False)


def _figures(row: dict) -> dict:
    h = row.get("headline") or {}
    keep = ("pcc_mean", "pcc_mean_lo", "pcc_mean_hi", "rmse_cm", "residual_pcc_mean", "residual_pcc_mean_lo",
            "residual_pcc_mean_hi", "residual_pcc_x", "residual_pcc_y", "residual_pcc_z", "rmse_ratio_template",
            "rmse_ratio_template_lo", "rmse_ratio_template_hi", "cue_template_pcc_mean", "cue_template_rmse_cm",
            "minus_cue_pcc_mean_diff", "minus_cue_pcc_mean_diff_lo", "minus_cue_pcc_mean_diff_hi", "n_lifts")
    return {k: h.get(k, row.get(k)) for k in keep}


def run_condition(label: str, knobs: dict, a, out: Path) -> dict:
    from bci_data.series import load_lifts
    from bci_data.split import leave_one_series_out
    from bci_data.standin import standin_variant
    from bci_learning.experiments import baseline_variants, run_within

    t0 = time.perf_counter()
    root = standin_variant(participants=(1,), series=tuple(a.series), **knobs)
    recs = load_lifts(root, [1], use_emg=False, progress=False)
    base = _base_config(a)
    variants = [("cnn_attention", base)] + [(n, c) for n, c in baseline_variants(base, with_emg=False) if c is not None]
    split_of = lambda rr: leave_one_series_out(rr, a.test_series, n_val=base.n_val, seed=0)  # noqa: E731
    tag = label.replace(" ", "_").replace(",", "")
    rows = run_within(recs, [1], variants, out / tag, data_desc={"root": str(root), **knobs},
                      save_checkpoints=True, progress=False, baselines=False, plots=False, split_of=split_of)
    res = {"condition": label, "knobs": knobs, "data": str(root)}
    for r in rows:
        res[r["model"]] = _figures(r) if "error" not in r else {"error": r["error"]}
    if a.copilot:
        net = next(r for r in rows if r["model"] == "cnn_attention")
        res["copilot"] = copilot_gain(net.get("checkpoint"), Path(root), a, out / tag)
    res["seconds"] = time.perf_counter() - t0
    return res


def copilot_gain(checkpoint: str | None, root: Path, a, out: Path) -> dict:
    """The EEG-only copilot trained for `checkpoint` (its decoder's training and validation lifts), its gain
    over the state-matched random drop at the same kept fraction on the decoder's test lifts, with a
    paired interval over them (accepted subset and executed trajectory)."""
    from bci_data.preprocessing import FilterSettings
    from bci_data.split import Split
    from copilot_node.copilot_lifts import load_copilot_lifts
    from copilot_node.default_models import recipe_config
    from copilot_node.evaluate import evaluate_copilot
    from copilot_node.training import train_copilot
    from bci_learning.checkpoint import load_decoder

    decoder = load_decoder(checkpoint)
    split = Split.from_dict(decoder.meta["training"]["split"])
    settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
    lifts = load_copilot_lifts(root, [1], use_emg=False, settings=settings, progress=False)
    by_key = {l.key: l for l in lifts}
    cfg = recipe_config(label_max_time_s=a.quick_label_time_s if a.quick else None,
                        critic_max_time_s=a.quick_critic_time_s if a.quick else None)
    copilot, _ = train_copilot([by_key[k] for k in split.train + split.val], decoder, cfg, split=split,
                               progress=False, data_description={"root": str(root), "decoder_checkpoint": checkpoint})
    res = evaluate_copilot(copilot, decoder, [by_key[k] for k in split.test], progress=False, out_dir=out / "copilot")
    m = res["label_model"]
    b = m["baselines"]
    pa = b["paired"]["accepted_minus_state_matched_random"]
    pe = b["paired"].get("executed_minus_state_matched_random") or {}
    return {"sensor_mode": res["sensor_mode"], "kept": m["retained_fraction"], "gain": pa["pcc_mean_diff"],
            "gain_lo": pa["pcc_mean_diff_lo"], "gain_hi": pa["pcc_mean_diff_hi"],
            "executed_gain": pe.get("pcc_mean_diff"), "executed_gain_lo": pe.get("pcc_mean_diff_lo"),
            "executed_gain_hi": pe.get("pcc_mean_diff_hi"), "accepted_pcc_mean": b["gated"]["pcc_mean"],
            "ungated_pcc_mean": b["ungated"]["pcc_mean"]}


def movement_source_records(root: Path, participants, series) -> list:
    """The stand-in's lifts with their EEG replaced by the generator's noiseless movement sources (the
    rows of each lift's owned samples), for the generator's own ceiling."""
    from dataclasses import replace as dc_replace

    from bci_data.series import load_lifts
    from bci_data.standin import SOURCE_NAMES, read_movement_sources

    recs = load_lifts(root, list(participants), series=list(series), use_emg=False, progress=False)
    cache: dict = {}
    out = []
    for r in recs:
        key = (r.participant, r.series)
        if key not in cache:
            cache[key] = np.asarray(read_movement_sources(root, *key), np.float32)
        src = cache[key][r.series_start:r.series_start + r.n_samples]
        out.append(dc_replace(r, eeg=src, eeg_names=tuple(SOURCE_NAMES)))
    return out


def ceiling(a, out: Path) -> dict:
    """Ridge on the generator's noiseless movement sources (dose 1): the stand-in's own ceiling."""
    from bci_data.split import leave_one_series_out
    from bci_data.standin import standin_variant
    from bci_learning.experiments import baseline_variants, run_within

    base = _base_config(a)
    root = standin_variant(participants=(1,), series=tuple(a.series), movement_dose=1.0, write_sources=True)
    recs = movement_source_records(root, (1,), a.series)
    ridge = [(n, c) for n, c in baseline_variants(base, with_emg=False) if c is not None][:1]
    split_of = lambda rr: leave_one_series_out(rr, a.test_series, n_val=base.n_val, seed=0)  # noqa: E731
    rows = run_within(recs, [1], ridge, out / "ceiling", data_desc={"sources": "noiseless movement sources"},
                      save_checkpoints=False, progress=False, baselines=False, plots=False, split_of=split_of)
    return {"condition": "ceiling: ridge on the noiseless movement sources", "ridge": _figures(rows[0])}


def plot(results: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    doses = [r for r in results if list(r.get("knobs", {})) == ["movement_dose"]]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for model, colour in (("ridge", "tab:blue"), ("cnn_attention", "tab:orange")):
        pts = [(r["knobs"]["movement_dose"], r[model]) for r in doses if r.get(model) and "error" not in r[model]]
        if not pts:
            continue
        x = np.array([p[0] for p in pts])
        y = np.array([p[1]["residual_pcc_mean"] for p in pts])
        lo = np.array([p[1]["residual_pcc_mean_lo"] for p in pts])
        hi = np.array([p[1]["residual_pcc_mean_hi"] for p in pts])
        axes[0].errorbar(x, y, yerr=[y - lo, hi - y], marker="o", capsize=3, label=model, color=colour)
    axes[0].axhline(0, color="k", lw=0.8)
    axes[0].set(xlabel="movement component dose", ylabel="residual PCC (mean of x, y, z)",
                title="beyond timing, test lifts (95 % over lifts)")
    axes[0].legend()
    pts = [(r["knobs"]["movement_dose"], r["copilot"]) for r in doses if r.get("copilot")]
    if pts:
        x = np.array([p[0] for p in pts])
        y = np.array([p[1]["gain"] for p in pts])
        lo = np.array([p[1]["gain_lo"] for p in pts])
        hi = np.array([p[1]["gain_hi"] for p in pts])
        axes[1].errorbar(x, y, yerr=[y - lo, hi - y], marker="o", capsize=3, color="tab:green")
    axes[1].axhline(0, color="k", lw=0.8)
    axes[1].set(xlabel="movement component dose", ylabel="PCC mean gain over state-matched random drop",
                title="EEG-only copilot (paired 95 % over lifts)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    ap.add_argument("--doses", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0, 4.0])
    ap.add_argument("--leads", type=float, nargs="+", default=[0.0, 0.5])
    ap.add_argument("--drift", type=float, default=0.3)
    ap.add_argument("--series", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--test-series", type=int, default=3)
    ap.add_argument("--no-copilot", dest="copilot", action="store_false", help="leave out the copilot's gain")
    ap.add_argument("--quick", action="store_true", help="short training budgets (--quick-time-s per network)")
    ap.add_argument("--quick-time-s", type=float, default=60.0)
    ap.add_argument("--quick-label-time-s", type=float, default=25.0)
    ap.add_argument("--quick-critic-time-s", type=float, default=15.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "dose_response")
    ap.add_argument("--json", type=Path, default=None, help="also write the JSON here")
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = []
    conds = _conditions(a)
    for i, (label, knobs) in enumerate(conds):
        _log(f"condition {i + 1}/{len(conds)}: {label} (elapsed {time.perf_counter() - t0:.0f} s)")
        results.append(run_condition(label, knobs, a, a.out))
    if "ceiling" in a.conditions:
        results.append(ceiling(a, a.out))
    doc = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__},
           "participant": 1, "series": a.series, "test_series": a.test_series, "quick": bool(a.quick),
           "max_time_s": a.quick_time_s if a.quick else None, "seconds": time.perf_counter() - t0, "results": results}
    from readme_tables import render_dose  # benchmarks/: the README's dose-response table, printed here too

    print("\n".join(render_dose(doc)))
    png = plot(results, a.out / "dose_response.png")
    (a.out / "dose_response.json").write_text(json.dumps(json_safe(doc), indent=1))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(json_safe(doc), indent=1))
        import shutil

        shutil.copy(png, a.json.with_suffix(".png"))
    _log(f"done in {time.perf_counter() - t0:.0f} s: {a.out / 'dose_response.json'}, {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
