"""Evaluation of a copilot on the test lifts of its decoder's split (scored once), against its baselines.

A copilot belongs to one sensor mode (``copilot_node.sensor_modes``: ``none``, EEG only, the BCI
headline; ``recorded``, the participant's recorded grasp drives the state machine: it is told the
true motion phase; ``robot``, the robot's touch); every table names it. Its points are scored per
machine mode that occurs in it (with sensors: driven by them, and, as if they went silent, the label
model alone). For the test lifts: the headline figures of docs/design.md (midpoint PCC per axis, their
mean, RMSE in cm, with 95 % bootstrap intervals over test lifts; the paper's concatenated PCC only
under that name) before and after gating, on two sets of points:

* the **accepted subset** (the points the copilot lets through), which rewards selection alone;
* the **executed trajectory** (every point, the last accepted midpoint held until the next accepted
  one, as the arm is driven; before a lift's first accepted point, the decoder's training-mean
  midpoint).

And the baselines a gain must beat, at the copilot's kept fraction:

* **random drop**: the same number of points dropped uniformly at random (mean, standard deviation
  and 2.5-97.5 % range over ``n_draws`` draws);
* **state-matched random drop**: the same number of points dropped at random *within each machine
  state group* (and UNRELY) as the copilot dropped there: what the state thresholds alone give, so
  the gap to it is what the critic's ranking of points adds; the copilot minus it, on the accepted
  subset and on the executed trajectory, with a paired bootstrap interval over test lifts
  (``bci_learning.metrics.paired_bootstrap``, the draws averaged);
* **state drops**: for each state, a random share of that state's points dropped so that the kept
  fraction equals the copilot's (**fraction-matched**, mean over draws), or, where the state has fewer
  points than the copilot dropped, every point of it, labelled **unmatched fraction**.

A verdict per machine mode says which gains survive the baselines.

Also: the retained fraction overall and per state (the machine's state, UNRELY apart), the points
UNRELY's threshold alone rejects, the label model's confusion matrix and per-state accuracy, the state
machine's agreement with the labels and its refused transitions. Writes ``copilot_eval.json``,
``copilot_eval.csv`` (one row per machine mode and gating or baseline), ``per_state.csv``, ``curve.png``
(validation curve with the same thresholds on the test lifts; ``curve_label_model.png`` beside it for a
copilot with sensors), ``confusion.png`` and ``trajectories.png`` (decoded points before and after
gating for a few lifts) into ``--out`` (one folder per sensor mode).

Command line (no argument: the default copilots of modes none and recorded for the default decoder on
the embedded stand-in)::

    python -m copilot_node.evaluate [--copilot C.pt] [--sensors none recorded] [--decoder D.pt] [--root DIR]
                                    [--target 0.8] [--out DIR] [--plot-lifts 4] [--emg]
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
from .sensor_modes import SENSOR_MODE_LABELS, SENSOR_NONE, SENSOR_RECORDED, machine_mode_label
from .state_machine import MODE_LABEL_MODEL, MODE_SENSORS
from .states import N_STATES, STATE_NAMES, UNRELY
from .training import balanced_accuracy, confusion_matrix, unrely_only_rejections

__all__ = ["evaluate_copilot", "summarise", "gating_baselines", "executed_midpoints", "MODE_LABELS",
           "REPORT_MODES", "format_table", "baseline_rows", "main"]

#: How tables name the machine modes of a copilot with recorded sensors (``machine_mode_label`` for any).
MODE_LABELS = {MODE_LABEL_MODEL: machine_mode_label(SENSOR_NONE, MODE_LABEL_MODEL),
               MODE_SENSORS: machine_mode_label(SENSOR_RECORDED, MODE_SENSORS)}
#: Sensor modes in report order: the EEG-only BCI headline first.
REPORT_MODES = (SENSOR_NONE, SENSOR_RECORDED)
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


def executed_midpoints(pred_mid_m: np.ndarray, accepted: np.ndarray, lift_of: np.ndarray,
                       start_mid_m: Sequence[float]) -> np.ndarray:
    """The executed trajectory (N, 3) m: at each point, the last accepted midpoint of its lift up to it
    (held until the next accepted one, as the arm is driven); before the lift's first accepted point,
    ``start_mid_m`` (the decoder's training-mean midpoint). Points of a lift are taken in their order."""
    pred = np.asarray(pred_mid_m, np.float64)
    acc = np.asarray(accepted, bool).reshape(-1)
    lift_of = np.asarray(lift_of).reshape(-1)
    if not (pred.shape == (acc.size, 3) and lift_of.size == acc.size):
        raise ValueError(f"executed_midpoints needs (N, 3) midpoints and N accepted flags and lifts, got "
                         f"{pred.shape}, {acc.shape}, {lift_of.shape}")
    return _held(pred, acc[None], lift_of, np.asarray(start_mid_m, np.float64))[0]


def _held(pred: np.ndarray, masks: np.ndarray, lift_of: np.ndarray, start: np.ndarray) -> np.ndarray:
    """(D, N, 3): for each mask (D, N), the last kept midpoint of the lift up to each point (else start)."""
    out = np.empty((masks.shape[0],) + pred.shape)
    for l in np.unique(lift_of):
        idx = np.flatnonzero(lift_of == l)
        ar = np.arange(idx.size)
        last = np.maximum.accumulate(np.where(masks[:, idx], ar[None], -1), axis=1)  # (D, n_l)
        out[:, idx] = np.where((last >= 0)[..., None], pred[idx][np.maximum(last, 0)], start)
    return out


def _lift_sums(stats: np.ndarray, masks: np.ndarray, inv: np.ndarray, n_lifts: int) -> np.ndarray:
    """(D, L, 3, 6): per mask (D, N) and lift, the summed statistics of its kept points."""
    out = np.zeros((masks.shape[0], n_lifts, 3, 6))
    flat = stats.reshape(stats.shape[0], -1)
    m = masks.astype(np.float64)
    for l in range(n_lifts):
        sel = inv == l
        out[:, l] = (m[:, sel] @ flat[sel]).reshape(-1, 3, 6)
    return out


def _executed_sums(pred: np.ndarray, true: np.ndarray, masks: np.ndarray, inv: np.ndarray, n_lifts: int,
                   start: np.ndarray, centre: float) -> np.ndarray:
    """(D, L, 3, 6): per mask, the summed statistics of the executed trajectory (every point) per lift."""
    from bci_learning.metrics import point_statistics

    held = _held(pred, masks, inv, start)
    out = np.zeros((masks.shape[0], n_lifts, 3, 6))
    for d in range(masks.shape[0]):
        st = point_statistics(held[d], true, centre)
        np.add.at(out[d], inv, st)
    return out


def _random_masks(rng, n: int, k: int, n_draws: int, pool: np.ndarray | None = None) -> np.ndarray:
    """(D, N) masks keeping ``k`` points drawn at random (from ``pool``, the indices to draw from, with
    every point outside it kept; default: all points)."""
    if pool is None:
        masks = np.zeros((n_draws, n), bool)
        order = rng.random((n_draws, n)).argsort(axis=1)[:, :k]
        masks[np.arange(n_draws)[:, None], order] = True
        return masks
    masks = np.ones((n_draws, n), bool)
    masks[:, pool] = False
    if k:
        pick = rng.random((n_draws, pool.size)).argsort(axis=1)[:, :k]
        masks[np.arange(n_draws)[:, None], pool[pick]] = True
    return masks


def _state_drops(stats, st: np.ndarray, k: int, rng, n_draws: int, one) -> dict:
    """Per state: a random share of its points dropped so the kept fraction is the copilot's
    (fraction-matched), or, where the state has fewer points than the copilot dropped, all of them
    (unmatched fraction)."""
    from bci_learning.metrics import subset_figures

    n = st.size
    n_drop = n - k
    out = {}
    for s_id, name in enumerate(STATE_NAMES):
        pool = np.flatnonzero(st == s_id)
        if pool.size == 0 or n - pool.size < 3:
            continue
        if n_drop and pool.size >= n_drop:
            masks = _random_masks(rng, n, pool.size - n_drop, n_draws, pool)
            out[name] = {"retained_fraction": k / n, "fraction_matched": True,
                         "dropped_share_of_state": n_drop / pool.size, **_dist(subset_figures(stats, masks))}
        else:
            keep = st != s_id
            out[name] = {"retained_fraction": float(keep.mean()), "fraction_matched": False,
                         "dropped_share_of_state": 1.0, **one(keep)}
    return out


def gating_baselines(pred_mid_m: np.ndarray, true_mid_m: np.ndarray, accepted: np.ndarray, state: np.ndarray,
                     unrely: np.ndarray, lift_of: np.ndarray, *, n_draws: int = 200, n_boot: int = 1000,
                     seed: int = 0, hold_start_mid_m: Sequence[float] | None = None) -> dict:
    """The copilot's gating beside the baselines its gain must beat (see the module docstring).

    Parameters
    ----------
    pred_mid_m, true_mid_m : (N, 3) decoded and recorded midpoints, m (each lift's points in order)
    accepted : (N,) bool, the copilot's decisions
    state : (N,) int, the machine's state per point;  unrely : (N,) bool
    lift_of : (N,) int, the test lift of each point (for the bootstrap over lifts)
    n_draws : int, random draws of each random baseline
    n_boot : int, bootstrap resamples of the lifts for the intervals (0: none)
    seed : int
    hold_start_mid_m : (3,) m, optional
        Where the executed trajectory starts in each lift (the decoder's training-mean midpoint); None:
        the executed trajectory is not scored.

    Returns
    -------
    dict with ``ungated`` and ``gated`` (headline figures of the accepted subset), ``gain`` (gated minus
    ungated, with its paired bootstrap interval over lifts), ``random`` and ``state_matched_random``
    (distributions over draws), ``whole_state`` (per state: fraction-matched or unmatched drop),
    ``executed`` (the executed trajectory: copilot, random and state-matched random), ``paired`` (copilot
    minus the state-matched random drop, paired over lifts, accepted subset and executed), ``verdict``.
    """
    from bci_learning.metrics import figures_from_statistics, paired_bootstrap, point_statistics, subset_figures

    acc = np.asarray(accepted, bool).reshape(-1)
    st = np.asarray(state, np.int64).reshape(-1)
    un = np.asarray(unrely, bool).reshape(-1)
    lift_of = np.asarray(lift_of).reshape(-1)
    pred, true = np.asarray(pred_mid_m, np.float64), np.asarray(true_mid_m, np.float64)
    n = acc.size
    if not (st.size == un.size == lift_of.size == n == len(pred) == len(true)):
        raise ValueError("gating_baselines needs one accepted/state/unrely/lift_of entry per point")
    if n < 3:
        raise ValueError(f"gating_baselines needs at least 3 points, got {n}")
    centre = float(true.mean())
    stats = point_statistics(pred, true, centre)
    k, n_draws = int(acc.sum()), int(n_draws)
    one = lambda m: {key: float(v[0]) for key, v in subset_figures(stats, m[None]).items()}  # noqa: E731
    out: dict = {"n_points": n, "n_accepted": k, "retained_fraction": k / n, "n_draws": n_draws,
                 "ungated": one(np.ones(n, bool)), "gated": one(acc)}
    rng = np.random.default_rng(seed)
    rand = _random_masks(rng, n, k, n_draws)  # the same number of points, at random
    out["random"] = _dist(subset_figures(stats, rand))
    # the same number dropped at random within each state group (UNRELY apart) as the copilot did
    groups = np.where(un, UNRELY, st)
    matched = np.ones((n_draws, n), bool)
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        sub = _random_masks(rng, idx.size, int(acc[idx].sum()), n_draws)
        matched[:, idx] = sub
    out["state_matched_random"] = _dist(subset_figures(stats, matched))
    out["whole_state"] = _state_drops(stats, st, k, rng, n_draws, one)
    lifts, inv = np.unique(lift_of, return_inverse=True)
    L = lifts.size
    ex_a = ex_m = None
    if hold_start_mid_m is not None:
        start = np.asarray(hold_start_mid_m, np.float64).reshape(3)
        ex_a = _executed_sums(pred, true, acc[None], inv, L, start, centre)[0]
        ex_m = _executed_sums(pred, true, matched, inv, L, start, centre)
        ex_r = _executed_sums(pred, true, rand, inv, L, start, centre)
        out["executed"] = {"start": "the decoder's training-mean midpoint", "gated": {
            key: float(v) for key, v in figures_from_statistics(ex_a.sum(0)).items()},
            "random": _dist(figures_from_statistics(ex_r.sum(1))),
            "state_matched_random": _dist(figures_from_statistics(ex_m.sum(1)))}
    per_lift_acc = _lift_sums(stats, acc[None], inv, L)[0]
    out["gain"] = _gain(out, _lift_sums(stats, np.ones((1, n), bool), inv, L)[0], per_lift_acc, n_boot, seed)
    if n_boot and L >= 2:  # the copilot minus the state-matched random drop, paired over lifts
        paired = {"accepted_minus_state_matched_random": paired_bootstrap(
            per_lift_acc, _lift_sums(stats, matched, inv, L), n_boot=int(n_boot), seed=seed + 2)}
        if ex_a is not None:
            paired["executed_minus_state_matched_random"] = paired_bootstrap(ex_a, ex_m, n_boot=int(n_boot),
                                                                             seed=seed + 2)
        out["paired"] = paired
    out["verdict"] = _verdict(out)
    return out


def _gain(out: dict, per_lift_all: np.ndarray, per_lift_acc: np.ndarray, n_boot: int, seed: int) -> dict:
    """Gated minus ungated, with its paired bootstrap interval over lifts (and the two figures' own
    intervals, added to ``out['gated']`` and ``out['ungated']``)."""
    from bci_learning.metrics import bootstrap_lift_counts, figures_from_statistics

    gain = {key: out["gated"][key] - out["ungated"][key] for key in _DIST_KEYS}
    if not n_boot or per_lift_all.shape[0] < 2:
        return gain
    counts = bootstrap_lift_counts(per_lift_all.shape[0], int(n_boot), seed + 1)
    fa = figures_from_statistics(np.tensordot(counts, per_lift_all, axes=1))
    fg = figures_from_statistics(np.tensordot(counts, per_lift_acc, axes=1))
    for key in _DIST_KEYS:
        gain[f"{key}_lo"], gain[f"{key}_hi"] = (float(v) for v in np.nanpercentile(fg[key] - fa[key], [2.5, 97.5]))
        out["gated"][f"{key}_lo"], out["gated"][f"{key}_hi"] = (float(v) for v in
                                                                 np.nanpercentile(fg[key], [2.5, 97.5]))
        out["ungated"][f"{key}_lo"], out["ungated"][f"{key}_hi"] = (float(v) for v in
                                                                     np.nanpercentile(fa[key], [2.5, 97.5]))
    return gain


#: Differences below this are ties (the same points summed in another order).
_TIE = 1e-9


def _paired_line(p: dict, what: str) -> str:
    return (f"{what} minus the state-matched random drop, paired over {p['n_lifts']} lifts: "
            f"{p['pcc_mean_diff']:+.3f} [{p.get('pcc_mean_diff_lo', float('nan')):+.3f}, "
            f"{p.get('pcc_mean_diff_hi', float('nan')):+.3f}] PCC (mean of x,y,z), "
            f"{p['rmse_cm_diff']:+.2f} [{p.get('rmse_cm_diff_lo', float('nan')):+.2f}, "
            f"{p.get('rmse_cm_diff_hi', float('nan')):+.2f}] cm RMSE")


def _verdict(b: dict) -> dict:
    """Which of the gating's gains survive its baselines (headline PCC, the mean of the axes)."""
    g, u = b["gated"]["pcc_mean"], b["ungated"]["pcc_mean"]
    r, sm = b["random"], b["state_matched_random"]
    matched = {k: v for k, v in b["whole_state"].items() if v.get("fraction_matched")}
    best = max(matched.items(), key=lambda kv: kv[1]["pcc_mean"]) if matched else None
    pa = (b.get("paired") or {}).get("accepted_minus_state_matched_random")
    pe = (b.get("paired") or {}).get("executed_minus_state_matched_random")
    v = {"gain_pcc_mean": g - u,
         "gain_significant": bool(b["gain"].get("pcc_mean_lo", float("nan")) > 0),
         "beats_random": bool(g > r["pcc_mean_hi"] + _TIE),
         "gain_over_random": g - r["pcc_mean"],
         "beats_state_matched_random": bool(pa["pcc_mean_diff_lo"] > 0) if pa and "pcc_mean_diff_lo" in pa
         else bool(g > sm["pcc_mean_hi"] + _TIE),
         "gain_over_state_matched_random": g - sm["pcc_mean"],
         "executed_beats_state_matched_random": bool(pe["pcc_mean_diff_lo"] > 0) if pe and "pcc_mean_diff_lo" in pe
         else None,
         "best_whole_state_drop": best[0] if best else None,
         "best_whole_state_pcc_mean": best[1]["pcc_mean"] if best else float("nan"),
         "best_whole_state_retained": best[1]["retained_fraction"] if best else float("nan"),
         "beats_every_whole_state_drop": bool(best is None or g > best[1]["pcc_mean"] + _TIE),
         "unmatched_state_drops": sorted(k for k, w in b["whole_state"].items() if not w.get("fraction_matched"))}
    lines = [f"gating keeps {b['retained_fraction']:.0%}: PCC (mean of x,y,z) of the accepted points {u:.3f} -> "
             f"{g:.3f} ({g - u:+.3f}, 95 % interval over lifts [{b['gain'].get('pcc_mean_lo', float('nan')):+.3f}, "
             f"{b['gain'].get('pcc_mean_hi', float('nan')):+.3f}])"]
    if b.get("executed"):
        e = b["executed"]
        lines.append(f"executed trajectory (last accepted point held): PCC {e['gated']['pcc_mean']:.3f}, RMSE "
                     f"{e['gated']['rmse_cm']:.2f} cm against the decoded {u:.3f}, {b['ungated']['rmse_cm']:.2f} cm; "
                     f"state-matched random drop, held: {e['state_matched_random']['pcc_mean']:.3f}")
    lines.append(f"random drop of the same fraction: {r['pcc_mean']:.3f} +- {r['pcc_mean_sd']:.3f}: "
                 + ("the gain survives it" if v["beats_random"] else "the gain does NOT survive it"))
    lines.append(f"random drop within the same states (the state thresholds alone): {sm['pcc_mean']:.3f} +- "
                 f"{sm['pcc_mean_sd']:.3f}: " + ("the critic's choice of points adds to it"
                                                   if v["beats_state_matched_random"]
                                                   else "the critic adds nothing over it"))
    if pa:
        lines.append(_paired_line(pa, "accepted subset"))
    if pe:
        lines.append(_paired_line(pe, "executed trajectory"))
    if best:
        lines.append(f"best fraction-matched state drop ({best[0]}, keeps {best[1]['retained_fraction']:.0%}): "
                     f"{best[1]['pcc_mean']:.3f}: " + ("gating beats every fraction-matched state drop"
                                                       if v["beats_every_whole_state_drop"]
                                                       else f"gating does NOT beat dropping {best[0]} points"))
    if v["unmatched_state_drops"]:
        lines.append("whole-state drops of " + ", ".join(v["unmatched_state_drops"]) + ": unmatched fraction (the "
                     "state has fewer points than the copilot dropped), not comparable")
    v["summary"] = lines
    return v


def summarise(gated: Sequence[GatedLift], copilot: Copilot, mode: str, *, n_draws: int = 200,
              n_boot: int = 1000, seed: int = 0) -> dict:
    """Figures of one set of gated lifts (see the module docstring)."""
    from bci_learning.metrics import headline_metrics, midpoint, regression_metrics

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
    start = midpoint(np.asarray(copilot.target_mean_m, np.float64)[None])[0]
    baselines = gating_baselines(midpoint(pred), midpoint(true), acc, st, un, lift_of, n_draws=n_draws,
                                 n_boot=n_boot, seed=seed, hold_start_mid_m=start)
    conf = _cat(gated, "confidence")
    return {
        "mode": mode,
        "mode_label": machine_mode_label(copilot.sensor_mode, mode),
        "sensor_mode": copilot.sensor_mode,
        "sensor_mode_label": copilot.sensor_mode_label,
        "executed_start": "the decoder's training-mean midpoint",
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
        "unrely_only_rejected": unrely_only_rejections(conf, st, un, copilot.thresholds[mode]),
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
        label = (f"drop {w['dropped_share_of_state']:.0%} of {name} (fraction-matched)" if w.get("fraction_matched")
                 else f"drop every {name} point (unmatched fraction)")
        rows.append({"gating": label, "retained": w["retained_fraction"], **w})
    e = b.get("executed")
    if e:
        rows += [{"gating": "copilot, executed (held)", "retained": b["retained_fraction"], **e["gated"]},
                 {"gating": "random drop, executed (held)", "retained": b["retained_fraction"], **e["random"]},
                 {"gating": "same-state random drop, executed (held)", "retained": b["retained_fraction"],
                  **e["state_matched_random"]}]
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
    decoder : bci_learning.checkpoint.Decoder (the copilot's)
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
    dict with ``sensor_mode``, ``machine_modes`` and one summary (:func:`summarise`) per machine mode of the
    copilot (``label_model``; with sensors also ``sensors``, first).
    """
    from tqdm.auto import tqdm

    if not lifts:
        raise ValueError("no lifts to evaluate")
    copilot.check_decoder(decoder.model_id)
    out: dict = {"copilot_id": copilot.copilot_id, "decoder_id": copilot.decoder_id,
                 "sensor_mode": copilot.sensor_mode, "sensor_mode_label": copilot.sensor_mode_label,
                 "machine_modes": list(copilot.machine_modes)}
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
    modes = copilot.machine_modes
    for mode in modes:
        gated = [gate_lift(copilot, l, pred_m=cache[l.key][1], windows=cache[l.key][0],
                           probabilities=cache[(l.key, "labels", label_id)], use_sensors=(mode == MODE_SENSORS))
                 for l in tqdm(lifts, desc=f"gating ({machine_mode_label(copilot.sensor_mode, mode)})", unit="lift",
                               disable=not progress, dynamic_ncols=True)]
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
            w.writerow(["sensor_mode", "mode", "gating", "retained_fraction", *cols])
            for mode in modes:
                for row in baseline_rows(out[mode]):
                    w.writerow([copilot.sensor_mode, out[mode]["mode_label"], row["gating"], f"{row['retained']:.4f}",
                                *(f"{row[c]:.4f}" if c in row else "" for c in cols)])
        with open(d / "per_state.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["sensor_mode", "mode", "group", "points", "accepted", "retained_fraction", "threshold",
                        "label_model_accuracy"])
            for mode in modes:
                s = out[mode]
                for g in GROUP_NAMES:
                    r = s["retained_by_machine_state"][g]
                    acc = s["label_model"]["per_state_accuracy"].get(g, float("nan"))
                    w.writerow([copilot.sensor_mode, s["mode_label"], g, r["points"], r["accepted"],
                                f"{r['retained_fraction']:.4f}", f"{s['thresholds'][g]:.4f}", f"{acc:.4f}"])
        mode = modes[0]
        thr, r_val, p_val = copilot.curves[mode].select(copilot.target_retained_fraction, copilot.retained_margin,
                                                         copilot.retained_z)
        copilot.curves[mode].plot(d / "curve.png", test_points=out[mode]["test_curve"], selected=(r_val, p_val),
                                  target=copilot.target_retained_fraction,
                                  title=f"Copilot: PCC against retained fraction ({out[mode]['mode_label']})")
        if mode != MODE_LABEL_MODEL:
            copilot.curves[MODE_LABEL_MODEL].plot(d / "curve_label_model.png",
                                                  test_points=out[MODE_LABEL_MODEL]["test_curve"],
                                                  target=copilot.target_retained_fraction,
                                                  title=f"Copilot: PCC against retained fraction "
                                                        f"({out[MODE_LABEL_MODEL]['mode_label']})")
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
    lines = [f"copilot sensor mode: {result['sensor_mode']} ({result['sensor_mode_label']})"]
    for mode in result["machine_modes"]:
        s = result[mode]
        lines.append(f"{s['mode_label']} [sensor mode {s['sensor_mode']}]: {s['n_lifts']} test lifts, "
                     f"{s['n_points']} points; retained "
                     f"{s['retained_fraction']:.3f} (target {s['target_retained_fraction']:.2f}); UNRELY "
                     f"{s['unrely_fraction']:.2f} (rejected by UNRELY's threshold alone: {s['unrely_only_rejected']} "
                     f"points); label model balanced accuracy "
                     f"{s['label_model']['balanced_accuracy']:.3f}; machine agrees with labels "
                     f"{s['machine_agreement_with_labels']:.3f}; refused transitions {s['refused_transitions']}")
        lines.append(f"  {'gating':48} {'kept':>5} {'PCC x':>6} {'PCC y':>6} {'PCC z':>6} "
                     f"{'PCC mean of x,y,z (95 % / +-sd)':>32} {'RMSE cm':>20} {'concat. (paper)':>15}")
        for row in baseline_rows(s):
            lines.append(f"  {row['gating']:48} {row['retained']:5.2f} {row['pcc_x']:6.3f} {row['pcc_y']:6.3f} "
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
    ap.add_argument("--copilot", type=Path, default=None,
                    help="copilot checkpoint (default: the default copilot of each --sensors mode)")
    ap.add_argument("--sensors", nargs="+", choices=("none", "recorded", "robot"), default=list(REPORT_MODES),
                    help="with no --copilot: the sensor modes whose default copilots are scored (default: none "
                         "recorded)")
    ap.add_argument("--decoder", type=Path, default=None,
                    help="its decoder checkpoint (default: the one named in the copilot's metadata, else the "
                         "default decoder)")
    ap.add_argument("--root", type=Path, default=None, help="dataset folder (default: the one it was trained on)")
    ap.add_argument("--emg", action="store_true", help="with no --copilot: the EEG+EMG default")
    ap.add_argument("--target", type=float, default=None, help="target retained fraction (re-selects thresholds)")
    ap.add_argument("--out", type=Path, default=Path("copilot_eval"),
                    help="output folder (one subfolder sensors_<mode> per copilot)")
    ap.add_argument("--plot-lifts", type=int, default=4, help="lifts drawn in trajectories.png")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    if args.copilot is not None:
        paths = [args.copilot]
    else:
        from .default_models import ensure_default_copilot

        paths = [ensure_default_copilot(args.emg, m, progress=not args.quiet) for m in args.sensors]
    summary, predictions = {}, {}
    for path in paths:
        res = _evaluate_one(load_copilot(path), args, predictions)
        if res is None:
            return 2
        print(format_table(res))
        summary[res["sensor_mode"]] = {res[m]["mode_label"]: {
            "retained_fraction": res[m]["retained_fraction"], "ungated": res[m]["baselines"]["ungated"],
            "gated": res[m]["baselines"]["gated"], "executed": res[m]["baselines"].get("executed", {}).get("gated"),
            "verdict": res[m]["verdict"]} for m in res["machine_modes"]}
    print(json.dumps(json_safe(summary), indent=1))
    print(f"wrote {args.out}/")
    return 0


def _evaluate_one(copilot: Copilot, args, predictions: dict) -> dict | None:
    """One copilot on its decoder's test lifts (the command line's arguments), tables under
    ``args.out/sensors_<mode>``; None when the decoder has no test lifts."""
    from bci_learning.checkpoint import load_decoder
    from bci_data.split import Split
    from bci_data.preprocessing import FilterSettings

    from .copilot_lifts import load_copilot_lifts

    data = copilot.meta.get("training", {}).get("data", {})
    dec_path = args.decoder or (Path(data["decoder_checkpoint"]) if data.get("decoder_checkpoint") else None)
    if dec_path is None:
        from bci_learning.default_models import ensure_default_decoder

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
        return None
    settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
    lifts = load_copilot_lifts(root, sorted({k[0] for k in split.test}), keys=split.test, use_emg=decoder.uses_emg,
                               settings=settings, progress=not args.quiet)
    cache = predictions.setdefault(decoder.model_id, {})
    return evaluate_copilot(copilot, decoder, lifts, out_dir=args.out / f"sensors_{copilot.sensor_mode}",
                            plot_lifts=args.plot_lifts, progress=not args.quiet, predictions=cache)


if __name__ == "__main__":
    raise SystemExit(main())
