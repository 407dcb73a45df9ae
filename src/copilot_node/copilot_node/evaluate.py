"""Evaluation of a copilot on the test lifts of its decoder's split (scored once), against its baselines.

For the test lifts, per machine mode, the headline figures of DESIGN.md (midpoint PCC per axis,
their mean, RMSE in cm, with 95 % bootstrap intervals over test lifts; the paper's concatenated PCC
only under that name) before and after gating, and the baselines a gain must beat:

* **random drop**: the same number of points dropped uniformly at random (mean, standard deviation
  and 2.5-97.5 % range over ``n_draws`` draws);
* **state-matched random drop**: the same number of points dropped at random *within each machine
  state group* (and UNRELY) as the copilot dropped there: what the state thresholds alone give, so
  the gap to it is what the critic's ranking of points adds;
* **whole-state drop**: every point of one machine state dropped, for each of the five states.

The modes are labelled for what they use: ``label_model`` is **EEG only (classifier + critic)**, no
recorded sensor, the BCI headline; ``sensors`` is **external sensors (recorded grasp)**: the state
machine driven by the recorded grip and load forces and object height, the paper's "external sensor
information", i.e. the participant's own grasp, not the EEG. A verdict per mode says which gains
survive the baselines.

Also: the retained fraction overall and per state (the machine's state, UNRELY apart), the label
model's confusion matrix and per-state accuracy, the state machine's agreement with the labels and
its refused transitions. Writes ``copilot_eval.json``, ``copilot_eval.csv`` (one row per mode and
gating or baseline), ``per_state.csv``, ``curve.png`` (validation curve with the same thresholds on
the test lifts), ``confusion.png`` and ``trajectories.png`` (decoded points before and after gating
for a few lifts) into ``--out``.

Command line (no argument: the default copilot of the default decoder on the embedded stand-in)::

    python -m copilot_node.evaluate [--copilot C.pt] [--decoder D.pt] [--root DIR] [--target 0.8]
                                    [--out DIR] [--plot-lifts 4] [--emg]
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from bci_data.files import json_safe, write_json

from .copilot import MODES, Copilot
from .copilot_checkpoint import load_copilot
from .copilot_lifts import CopilotLift
from .offline_gating import GatedLift, gate_lift
from .gating import GROUP_NAMES, Thresholds, gate, calibration_pcc, retained_by_state
from .state_machine import MODE_LABEL_MODEL, MODE_SENSORS
from .states import N_STATES, STATE_NAMES, UNRELY
from .training import balanced_accuracy, confusion_matrix

__all__ = ["evaluate_copilot", "summarise", "gating_baselines", "MODE_LABELS", "REPORT_MODES", "format_table",
           "baseline_rows", "main"]

#: What each machine mode uses, as tables name it.
MODE_LABELS = {MODE_LABEL_MODEL: "EEG only (classifier + critic)",
               MODE_SENSORS: "external sensors (recorded grasp)"}
#: Modes in report order: the EEG-only BCI headline first.
REPORT_MODES = (MODE_LABEL_MODEL, MODE_SENSORS)
_DIST_KEYS = ("pcc_x", "pcc_y", "pcc_z", "pcc_mean", "rmse_cm", "pcc_concat_paper")

_STATE_COLOURS = ("#cfe2f3", "#fce5cd", "#d9ead3", "#ead1dc", "#eeeeee")


def _cat(gated: Sequence[GatedLift], name: str) -> np.ndarray:
    return np.concatenate([getattr(g, name) for g in gated])


def _dist(figs: dict) -> dict:
    """Mean, standard deviation and 2.5-97.5 % range of each figure over draws."""
    out = {}
    for k in _DIST_KEYS:
        v = np.asarray(figs[k], np.float64)
        v = v[np.isfinite(v)]
        out[k] = float(v.mean()) if v.size else float("nan")
        out[f"{k}_sd"] = float(v.std(ddof=1)) if v.size > 1 else float("nan")
        lo, hi = np.percentile(v, [2.5, 97.5]) if v.size else (float("nan"),) * 2
        out[f"{k}_lo"], out[f"{k}_hi"] = float(lo), float(hi)
    return out


def gating_baselines(pred_mid_m: np.ndarray, true_mid_m: np.ndarray, accepted: np.ndarray, state: np.ndarray,
                     unrely: np.ndarray, lift_of: np.ndarray, *, n_draws: int = 200, n_boot: int = 1000,
                     seed: int = 0) -> dict:
    """The copilot's gating beside the baselines its gain must beat (see the module docstring).

    Parameters
    ----------
    pred_mid_m, true_mid_m : (N, 3) decoded and recorded midpoints, m
    accepted : (N,) bool, the copilot's decisions
    state : (N,) int, the machine's state per point;  unrely : (N,) bool
    lift_of : (N,) int, the test lift of each point (for the paired bootstrap over lifts)
    n_draws : int, random draws of each random baseline
    n_boot : int, bootstrap resamples of the lifts for the gain's interval
    seed : int

    Returns
    -------
    dict with ``ungated`` and ``gated`` (headline figures), ``gain`` (gated minus ungated, with its
    paired bootstrap interval over lifts), ``random`` and ``state_matched_random`` (distributions
    over draws), ``whole_state`` (one entry per state: retained fraction and figures), ``verdict``.
    """
    from decoder_node.metrics import (bootstrap_lift_counts, figures_from_statistics, point_statistics,
                                      subset_figures)

    acc = np.asarray(accepted, bool).reshape(-1)
    st = np.asarray(state, np.int64).reshape(-1)
    un = np.asarray(unrely, bool).reshape(-1)
    lift_of = np.asarray(lift_of).reshape(-1)
    n = acc.size
    if not (st.size == un.size == lift_of.size == n == len(pred_mid_m) == len(true_mid_m)):
        raise ValueError("gating_baselines needs one accepted/state/unrely/lift_of entry per point")
    if n < 3:
        raise ValueError(f"gating_baselines needs at least 3 points, got {n}")
    stats = point_statistics(pred_mid_m, true_mid_m)
    k = int(acc.sum())
    one = lambda m: {key: float(v[0]) for key, v in subset_figures(stats, m[None]).items()}  # noqa: E731
    out: dict = {"n_points": n, "n_accepted": k, "retained_fraction": k / n, "n_draws": int(n_draws),
                 "ungated": one(np.ones(n, bool)), "gated": one(acc)}
    rng = np.random.default_rng(seed)
    # random drop of the same number of points
    order = rng.random((int(n_draws), n)).argsort(axis=1)[:, :k]
    masks = np.zeros((int(n_draws), n), bool)
    masks[np.arange(int(n_draws))[:, None], order] = True
    out["random"] = _dist(subset_figures(stats, masks))
    # the same number dropped at random within each state group (UNRELY apart) as the copilot did
    groups = np.where(un, UNRELY, st)
    masks = np.zeros((int(n_draws), n), bool)
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        kg = int(acc[idx].sum())
        if kg:
            pick = rng.random((int(n_draws), idx.size)).argsort(axis=1)[:, :kg]
            masks[np.arange(int(n_draws))[:, None], idx[pick]] = True
    out["state_matched_random"] = _dist(subset_figures(stats, masks))
    # every point of one state dropped
    ws = {}
    for s_id, name in enumerate(STATE_NAMES):
        keep = st != s_id
        if keep.all() or keep.sum() < 3:
            continue
        ws[name] = {"retained_fraction": float(keep.mean()), **one(keep)}
    out["whole_state"] = ws
    # gain over ungated, paired bootstrap over lifts
    lifts, inv = np.unique(lift_of, return_inverse=True)
    per_lift_all = np.zeros((lifts.size, 3, 6))
    per_lift_acc = np.zeros((lifts.size, 3, 6))
    np.add.at(per_lift_all, inv, stats)
    np.add.at(per_lift_acc, inv[acc], stats[acc])
    gain = {key: out["gated"][key] - out["ungated"][key] for key in _DIST_KEYS}
    if n_boot and lifts.size >= 2:
        counts = bootstrap_lift_counts(lifts.size, int(n_boot), seed + 1)
        fa = figures_from_statistics(np.tensordot(counts, per_lift_all, axes=1))
        fg = figures_from_statistics(np.tensordot(counts, per_lift_acc, axes=1))
        for key in _DIST_KEYS:
            d = fg[key] - fa[key]
            gain[f"{key}_lo"], gain[f"{key}_hi"] = (float(v) for v in np.nanpercentile(d, [2.5, 97.5]))
            out["gated"][f"{key}_lo"], out["gated"][f"{key}_hi"] = (float(v) for v in
                                                                     np.nanpercentile(fg[key], [2.5, 97.5]))
            out["ungated"][f"{key}_lo"], out["ungated"][f"{key}_hi"] = (float(v) for v in
                                                                         np.nanpercentile(fa[key], [2.5, 97.5]))
    out["gain"] = gain
    out["verdict"] = _verdict(out)
    return out


#: Differences below this are ties (the same points summed in another order).
_TIE = 1e-9


def _verdict(b: dict) -> dict:
    """Which of the gating's gains survive its baselines (headline PCC, the mean of the axes)."""
    g, u = b["gated"]["pcc_mean"], b["ungated"]["pcc_mean"]
    r, sm = b["random"], b["state_matched_random"]
    best = max(b["whole_state"].items(), key=lambda kv: kv[1]["pcc_mean"]) if b["whole_state"] else None
    v = {"gain_pcc_mean": g - u,
         "gain_significant": bool(b["gain"].get("pcc_mean_lo", float("nan")) > 0),
         "beats_random": bool(g > r["pcc_mean_hi"] + _TIE),
         "gain_over_random": g - r["pcc_mean"],
         "beats_state_matched_random": bool(g > sm["pcc_mean_hi"] + _TIE),
         "gain_over_state_matched_random": g - sm["pcc_mean"],
         "best_whole_state_drop": best[0] if best else None,
         "best_whole_state_pcc_mean": best[1]["pcc_mean"] if best else float("nan"),
         "best_whole_state_retained": best[1]["retained_fraction"] if best else float("nan"),
         "beats_every_whole_state_drop": bool(best is None or g > best[1]["pcc_mean"] + _TIE)}
    lines = [f"gating keeps {b['retained_fraction']:.0%}: PCC (mean of x,y,z) {u:.3f} -> {g:.3f} "
             f"({g - u:+.3f}, 95 % interval over lifts [{b['gain'].get('pcc_mean_lo', float('nan')):+.3f}, "
             f"{b['gain'].get('pcc_mean_hi', float('nan')):+.3f}])"]
    lines.append(f"random drop of the same fraction: {r['pcc_mean']:.3f} +- {r['pcc_mean_sd']:.3f}: "
                 + ("the gain survives it" if v["beats_random"] else "the gain does NOT survive it"))
    lines.append(f"random drop within the same states (the state thresholds alone): {sm['pcc_mean']:.3f} +- "
                 f"{sm['pcc_mean_sd']:.3f}: " + ("the critic's choice of points adds to it"
                                                   if v["beats_state_matched_random"]
                                                   else "the critic adds nothing over it"))
    if best:
        lines.append(f"best whole-state drop ({best[0]}, keeps {best[1]['retained_fraction']:.0%}): "
                     f"{best[1]['pcc_mean']:.3f}: " + ("gating beats every whole-state drop"
                                                       if v["beats_every_whole_state_drop"]
                                                       else f"gating does NOT beat dropping {best[0]}"))
    v["summary"] = lines
    return v


def summarise(gated: Sequence[GatedLift], copilot: Copilot, mode: str, *, n_draws: int = 200,
              n_boot: int = 1000, seed: int = 0) -> dict:
    """Figures of one set of gated lifts (see the module docstring)."""
    from decoder_node.metrics import headline_metrics, midpoint, regression_metrics

    pred, true = _cat(gated, "pred_m"), _cat(gated, "true_m")
    acc = _cat(gated, "accepted")
    st, un = _cat(gated, "state"), _cat(gated, "unrely")
    ts, cls = _cat(gated, "true_state"), _cat(gated, "classifier_state")
    lift_of = np.concatenate([np.full(len(g), i) for i, g in enumerate(gated)])
    sd = dict(target_std_m=copilot.target_std_m)
    before = regression_metrics(pred, true, **sd)
    after = regression_metrics(pred[acc], true[acc], **sd) if acc.sum() >= 2 else {}
    keys = ("pcc_x", "pcc_y", "pcc_z", "pcc_mean_axis", "pcc_concat_paper", "pcc_overall", "rmse_cm_x",
            "rmse_cm_y", "rmse_cm_z", "rmse_cm_overall")
    cm = confusion_matrix(ts, cls)
    n_true = cm.sum(axis=1)
    per_state_acc = {STATE_NAMES[k]: (float(cm[k, k] / n_true[k]) if n_true[k] else float("nan"))
                     for k in range(N_STATES)}
    lab = ts >= 0
    by_true = {}
    for k in range(N_STATES):
        m = ts == k
        by_true[STATE_NAMES[k]] = {"points": int(m.sum()),
                                   "retained_fraction": float(acc[m].mean()) if m.any() else float("nan")}
    headline = {"ungated": headline_metrics([g.true_m for g in gated], [g.pred_m for g in gated],
                                            copilot.target_mean_m, n_boot=n_boot, seed=seed)}
    if acc.sum() >= 2:
        headline["gated"] = headline_metrics([g.true_m[g.accepted] for g in gated],
                                             [g.pred_m[g.accepted] for g in gated], copilot.target_mean_m,
                                             n_boot=n_boot, seed=seed)
    baselines = gating_baselines(midpoint(pred), midpoint(true), acc, st, un, lift_of, n_draws=n_draws,
                                 n_boot=n_boot, seed=seed)
    return {
        "mode": mode,
        "mode_label": MODE_LABELS.get(mode, mode),
        "n_lifts": len(gated), "n_points": int(acc.size), "n_accepted": int(acc.sum()),
        "retained_fraction": float(acc.mean()) if acc.size else float("nan"),
        "target_retained_fraction": copilot.target_retained_fraction,
        "thresholds": copilot.thresholds[mode].to_dict(),
        "before": {k: before[k] for k in keys},
        "after": {k: after.get(k, float("nan")) for k in keys},
        "headline": headline,
        "baselines": baselines,
        "verdict": baselines["verdict"],
        "retained_by_machine_state": retained_by_state(acc, st, un),
        "retained_by_true_state": by_true,
        "unrely_fraction": float(un.mean()) if un.size else float("nan"),
        "label_model": {"confusion": cm.tolist(), "per_state_accuracy": per_state_acc,
                        "accuracy": float(np.mean(cls[lab] == ts[lab])) if lab.any() else float("nan"),
                        "balanced_accuracy": balanced_accuracy(ts, cls)},
        "machine_agreement_with_labels": float(np.mean(st[lab] == ts[lab])) if lab.any() else float("nan"),
        "refused_transitions": int(sum(g.machine_counters.get("refused_transitions", 0) for g in gated)),
        "lifts": [f"P{g.key[0]}-S{g.key[1]}-L{g.key[2]}" for g in gated],
    }


def baseline_rows(s: dict) -> list[dict]:
    """Table rows of one mode's summary: ungated, the copilot's gating and each baseline."""
    b = s["baselines"]
    rows = [{"gating": "none (all points)", "retained": 1.0, **b["ungated"]},
            {"gating": "copilot (critic + state thresholds)", "retained": b["retained_fraction"], **b["gated"]},
            {"gating": "random drop, same fraction", "retained": b["retained_fraction"], **b["random"]},
            {"gating": "random drop within the same states", "retained": b["retained_fraction"],
             **b["state_matched_random"]}]
    for name, w in b["whole_state"].items():
        rows.append({"gating": f"drop every {name} point", "retained": w["retained_fraction"], **w})
    return rows


def _test_curve(gated: Sequence[GatedLift], copilot: Copilot, mode: str) -> list[tuple[float, float]]:
    conf, st, un = _cat(gated, "confidence"), _cat(gated, "state"), _cat(gated, "unrely")
    pm = np.concatenate([g.pred_mid_m for g in gated])
    tm = np.concatenate([g.true_mid_m for g in gated])
    pts = []
    for tv in copilot.curves[mode].thresholds:
        m = gate(conf, st, un, Thresholds.from_vector(tv))
        if m.sum() >= 3:
            pts.append((float(m.mean()), calibration_pcc(pm[m], tm[m])))
    return pts


def _plot_trajectories(gated: Sequence[GatedLift], path: Path, n_lifts: int, delay_samples: int = 100) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    sel = list(gated)[:max(1, n_lifts)]
    fig, axes = plt.subplots(3, len(sel), figsize=(4.2 * len(sel), 7.5), squeeze=False, sharex="col")
    for j, g in enumerate(sel):
        t = (g.last_sample + delay_samples) / 500.0  # the time each point refers to
        pm, tm = g.pred_mid_m * 100, g.true_mid_m * 100
        for a, axis in enumerate("xyz"):
            ax = axes[a, j]
            # machine state as background bands
            for i in range(len(t)):
                t0 = t[i] - (t[1] - t[0] if len(t) > 1 else 0.1) / 2
                ax.axvspan(t0, t0 + (t[1] - t[0] if len(t) > 1 else 0.1), color=_STATE_COLOURS[int(g.state[i])],
                           lw=0)
            ax.plot(t, tm[:, a], color="k", lw=1.5, label="recorded")
            ax.plot(t, pm[:, a], color="#999999", lw=0.8, label="decoded (all)")
            ax.plot(t[g.accepted], pm[g.accepted, a], "o", ms=3, color="#1a4d8f", label="accepted")
            ax.plot(t[~g.accepted], pm[~g.accepted, a], "x", ms=4, color="#c0392b", label="rejected")
            if j == 0:
                ax.set_ylabel(f"midpoint {axis} (cm)")
            if a == 0:
                ax.set_title(f"P{g.key[0]}-S{g.key[1]}-L{g.key[2]}: kept {g.accepted.mean():.0%}", fontsize=9)
            if a == 2:
                ax.set_xlabel("time the point refers to (s in the lift)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles += [Patch(color=c, label=s) for c, s in zip(_STATE_COLOURS, STATE_NAMES)]
    fig.legend(handles=handles, loc="lower center", ncol=9, fontsize=8)
    fig.suptitle("Decoded midpoint before and after gating (background: the state machine's state when the "
                 "point was judged)")
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _plot_confusion(cm: np.ndarray, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cm = np.asarray(cm, float)
    frac = cm / np.maximum(cm.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(5.5, 4.8))
    ax.imshow(frac, cmap="Blues", vmin=0, vmax=1)
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            ax.text(j, i, f"{int(cm[i, j])}\n{frac[i, j]:.0%}", ha="center", va="center", fontsize=8,
                    color="white" if frac[i, j] > 0.6 else "black")
    ax.set_xticks(range(N_STATES), STATE_NAMES, rotation=30, fontsize=8)
    ax.set_yticks(range(N_STATES), STATE_NAMES, fontsize=8)
    ax.set_xlabel("label model")
    ax.set_ylabel("labelled state (window's last sample)")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def evaluate_copilot(copilot: Copilot, decoder, lifts: Sequence[CopilotLift], *, out_dir: str | Path | None = None,
                     plot_lifts: int = 4, progress: bool = True, n_draws: int = 200, n_boot: int = 1000,
                     seed: int = 0, predictions: dict | None = None) -> dict:
    """Gate the given (test) lifts in both modes and summarise; write tables and figures to ``out_dir``.

    Parameters
    ----------
    copilot : Copilot
    decoder : decoder_node.checkpoint.Decoder (the copilot's)
    lifts : sequence of CopilotLift (the test lifts)
    out_dir : path, optional
    plot_lifts : int
        Lifts drawn in trajectories.png.
    progress : bool
    n_draws, n_boot, seed : int
        Draws of the random baselines, bootstrap resamples of the lifts, their seed.
    predictions : dict, optional
        Cache of each lift's windows and decoder outputs (lift key -> (windows, pred_m)), filled here
        and reused by both modes (and by a later call for the same decoder and lifts); the label
        model's probabilities are cached under ``(key, 'labels', label model id)``.

    Returns
    -------
    dict with 'label_model' (EEG only) and 'sensors' (external sensors) summaries (see :func:`summarise`).
    """
    from tqdm.auto import tqdm

    if not lifts:
        raise ValueError("no lifts to evaluate")
    copilot.check_decoder(decoder.model_id)
    out: dict = {"copilot_id": copilot.copilot_id, "decoder_id": copilot.decoder_id}
    gated_by_mode = {}
    from .offline_gating import lift_windows

    cache = predictions if predictions is not None else {}
    for l in lifts:  # the decoder's windows and outputs, once per lift for both modes
        if l.key not in cache:
            ws = lift_windows(l, copilot.window, copilot.delay_samples, copilot.step)
            cache[l.key] = (ws, decoder.predict_m(ws.eeg, ws.emg))
    label_id = id(copilot.label_net)
    for l in lifts:
        if (l.key, "labels", label_id) not in cache:
            ws = cache[l.key][0]
            cache[(l.key, "labels", label_id)] = copilot.label_probabilities(
                ws.eeg, ws.emg if copilot.uses_emg else None)
    for mode in REPORT_MODES:
        gated = [gate_lift(copilot, l, pred_m=cache[l.key][1], windows=cache[l.key][0],
                           probabilities=cache[(l.key, "labels", label_id)], use_sensors=(mode == MODE_SENSORS))
                 for l in tqdm(lifts, desc=f"gating ({MODE_LABELS[mode]})", unit="lift", disable=not progress,
                               dynamic_ncols=True)]
        gated_by_mode[mode] = gated
        out[mode] = summarise(gated, copilot, mode, n_draws=n_draws, n_boot=n_boot, seed=seed)
        out[mode]["test_curve"] = _test_curve(gated, copilot, mode)
    if out_dir is not None:
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        write_json(d / "copilot_eval.json", out)
        with open(d / "copilot_eval.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            cols = ("pcc_x", "pcc_y", "pcc_z", "pcc_mean", "pcc_mean_lo", "pcc_mean_hi", "pcc_mean_sd", "rmse_cm",
                    "rmse_cm_lo", "rmse_cm_hi", "pcc_concat_paper")
            w.writerow(["mode", "gating", "retained_fraction", *cols])
            for mode in REPORT_MODES:
                for row in baseline_rows(out[mode]):
                    w.writerow([MODE_LABELS[mode], row["gating"], f"{row['retained']:.4f}",
                                *(f"{row[c]:.4f}" if c in row else "" for c in cols)])
        with open(d / "per_state.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["mode", "group", "points", "accepted", "retained_fraction", "threshold",
                        "label_model_accuracy"])
            for mode in REPORT_MODES:
                s = out[mode]
                for g in GROUP_NAMES:
                    r = s["retained_by_machine_state"][g]
                    acc = s["label_model"]["per_state_accuracy"].get(g, float("nan"))
                    w.writerow([MODE_LABELS[mode], g, r["points"], r["accepted"], f"{r['retained_fraction']:.4f}",
                                f"{s['thresholds'][g]:.4f}", f"{acc:.4f}"])
        mode = MODE_SENSORS
        thr, r_val, p_val = copilot.curves[mode].select(copilot.target_retained_fraction, copilot.retained_margin,
                                                         copilot.retained_z)
        copilot.curves[mode].plot(d / "curve.png", test_points=out[mode]["test_curve"], selected=(r_val, p_val),
                                  target=copilot.target_retained_fraction,
                                  title="Copilot: PCC against retained fraction (external sensors, recorded grasp)")
        copilot.curves[MODE_LABEL_MODEL].plot(d / "curve_label_model.png",
                                              test_points=out[MODE_LABEL_MODEL]["test_curve"],
                                              target=copilot.target_retained_fraction,
                                              title="Copilot: PCC against retained fraction (EEG only)")
        _plot_confusion(out[mode]["label_model"]["confusion"], d / "confusion.png",
                        f"Label model on test lifts (balanced accuracy "
                        f"{out[mode]['label_model']['balanced_accuracy']:.2f})")
        _plot_trajectories(gated_by_mode[mode], d / "trajectories.png", plot_lifts, copilot.delay_samples)
        out["files"] = sorted(str(p) for p in d.iterdir())
    return out


def _ci(row: dict, key: str, fmt: str = "{:.3f}") -> str:
    v = row.get(key, float("nan"))
    if f"{key}_sd" in row:
        return f"{fmt.format(v)} +- {fmt.format(row[key + '_sd'])}"
    if f"{key}_lo" in row:
        return f"{fmt.format(v)} [{fmt.format(row[key + '_lo'])}, {fmt.format(row[key + '_hi'])}]"
    return fmt.format(v)


def format_table(result: dict) -> str:
    """A readable table of an evaluation: per mode (EEG only first), gating beside its baselines."""
    lines = []
    for mode in REPORT_MODES:
        s = result[mode]
        lines.append(f"{MODE_LABELS[mode]}: {s['n_lifts']} test lifts, {s['n_points']} points; retained "
                     f"{s['retained_fraction']:.3f} (target {s['target_retained_fraction']:.2f}); UNRELY "
                     f"{s['unrely_fraction']:.2f}; label model balanced accuracy "
                     f"{s['label_model']['balanced_accuracy']:.3f}; machine agrees with labels "
                     f"{s['machine_agreement_with_labels']:.3f}; refused transitions {s['refused_transitions']}")
        lines.append(f"  {'gating':38} {'kept':>5} {'PCC x':>6} {'PCC y':>6} {'PCC z':>6} "
                     f"{'PCC mean of x,y,z (95 % / +-sd)':>32} {'RMSE cm':>20} {'concat. (paper)':>15}")
        for row in baseline_rows(s):
            lines.append(f"  {row['gating']:38} {row['retained']:5.2f} {row['pcc_x']:6.3f} {row['pcc_y']:6.3f} "
                         f"{row['pcc_z']:6.3f} {_ci(row, 'pcc_mean'):>32} {_ci(row, 'rmse_cm', '{:.2f}'):>20} "
                         f"{row['pcc_concat_paper']:15.3f}")
        for text in s["verdict"]["summary"]:
            lines.append(f"  * {text}")
        lines.append(f"  {'group':10} {'points':>6} {'kept':>6} {'thresh':>7} {'label acc':>9}")
        for g in GROUP_NAMES:
            r = s["retained_by_machine_state"][g]
            acc = s["label_model"]["per_state_accuracy"].get(g, float("nan"))
            lines.append(f"  {g:10} {r['points']:6d} {r['retained_fraction']:6.2f} {s['thresholds'][g]:7.3f} "
                         f"{acc:9.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m copilot_node.evaluate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--copilot", type=Path, default=None, help="copilot checkpoint (default: the default copilot)")
    ap.add_argument("--decoder", type=Path, default=None,
                    help="its decoder checkpoint (default: the one named in the copilot's metadata, else the "
                         "default decoder)")
    ap.add_argument("--root", type=Path, default=None, help="dataset folder (default: the one it was trained on)")
    ap.add_argument("--emg", action="store_true", help="with no --copilot: the EEG+EMG default")
    ap.add_argument("--target", type=float, default=None, help="target retained fraction (re-selects thresholds)")
    ap.add_argument("--out", type=Path, default=Path("copilot_eval"), help="output folder")
    ap.add_argument("--plot-lifts", type=int, default=4, help="lifts drawn in trajectories.png")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    import torch

    from decoder_node.checkpoint import load_decoder
    from bci_data.split import Split
    from bci_data.preprocessing import FilterSettings

    from .copilot_lifts import load_copilot_lifts

    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    if args.copilot is None:
        from .default_models import ensure_default_copilot

        args.copilot = ensure_default_copilot(args.emg, progress=not args.quiet)
    copilot = load_copilot(args.copilot)
    data = copilot.meta.get("training", {}).get("data", {})
    dec_path = args.decoder or (Path(data["decoder_checkpoint"]) if data.get("decoder_checkpoint") else None)
    if dec_path is None:
        from decoder_node.default_models import ensure_default_decoder

        dec_path = ensure_default_decoder(bool(copilot.meta.get("decoder_uses_emg")))
    decoder = load_decoder(dec_path)
    copilot.check_decoder(decoder.model_id)
    if args.target is not None:
        copilot.set_target_retained_fraction(args.target)
    root = args.root or (Path(data["root"]) if data.get("root") else None)
    if root is None:
        from bci_data.standin import default_dataset

        root = Path(default_dataset())
    split = Split.from_dict(decoder.meta["training"]["split"])
    if not split.test:
        print(f"decoder {decoder.model_id} has no test lifts in its split", file=sys.stderr)
        return 2
    settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
    lifts = load_copilot_lifts(root, sorted({k[0] for k in split.test}), keys=split.test, use_emg=decoder.uses_emg,
                               settings=settings, progress=not args.quiet)
    res = evaluate_copilot(copilot, decoder, lifts, out_dir=args.out, plot_lifts=args.plot_lifts,
                           progress=not args.quiet)
    print(format_table(res))
    print(json.dumps(json_safe({MODE_LABELS[m]: {"retained_fraction": res[m]["retained_fraction"],
                                              "ungated": res[m]["baselines"]["ungated"],
                                              "gated": res[m]["baselines"]["gated"],
                                              "verdict": res[m]["verdict"]} for m in REPORT_MODES}), indent=1))
    print(f"wrote {args.out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
