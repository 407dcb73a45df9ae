"""Result tables (printed, CSV, JSON) and plots (PNG) of the decoding experiments.

The metrics themselves are in :mod:`bci_learning.metrics`. Tables give the headline figures on the
index-thumb midpoint: PCC per axis, their mean (``pcc_mean``) and RMSE in cm (``rmse_cm``), with 95 %
bootstrap intervals over test lifts (``pcc_mean_ci``, ``rmse_cm_ci``) and the training-mean
predictor's RMSE beside it (``floor_rmse_cm``; its PCC is 0); the paper's concatenated PCC
(``pcc_concat_paper``) only under that name, beside the training mean's (``floor_pcc_concat_paper``),
which the offsets between the axes' means make high.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from bci_data.files import write_json

from .metrics import AXES, HEADLINE, RESIDUAL, midpoint

__all__ = ["TABLE_COLUMNS", "TIMING_COLUMNS", "TEMPLATE_LABELS", "metrics_row", "floor_row", "template_row",
           "format_table", "write_table", "plot_trajectories",
           "plot_sweep"]

#: Columns of the standard result table (headline figures, intervals, floor, the paper's figure).
TABLE_COLUMNS = ("pcc_x", "pcc_y", "pcc_z", "pcc_mean", "pcc_mean_ci", "rmse_cm", "rmse_cm_ci", "floor_rmse_cm",
                 "cue_template_pcc_mean", "residual_pcc_mean", "residual_pcc_mean_ci", "rmse_ratio_template",
                 "pcc_concat_paper", "floor_pcc_concat_paper")
#: The timing baselines' and "beyond timing" columns a row carries when its scores have them.
TIMING_COLUMNS = tuple(f"{name}_template_{k}" for name in ("cue", "warped") for k in ("pcc_mean", "rmse_cm")) + \
    RESIDUAL + ("warped_residual_pcc_mean", "minus_cue_pcc_mean_diff", "minus_cue_rmse_cm_diff")
#: Row labels of the two timing baselines (bci_learning.timing_baselines).
TEMPLATE_LABELS = {"cue": "cue-locked template", "warped": "event-warped template"}


def _ci_text(h: Mapping, key: str, fmt: str) -> str:
    if f"{key}_lo" not in h:
        return ""
    return f"[{fmt.format(h[key + '_lo'])}, {fmt.format(h[key + '_hi'])}]"


def metrics_row(label: Mapping, metrics: Mapping, extra: Mapping | None = None) -> dict:
    """One table row: the label fields, the headline columns from `metrics` (its ``headline`` dict, see
    :func:`bci_learning.metrics.headline_metrics`), then `extra`."""
    h = metrics.get("headline") or metrics
    row = dict(label)
    for k in HEADLINE:
        row[k] = h.get(k, float("nan"))
        for side in ("lo", "hi"):
            if f"{k}_{side}" in h:
                row[f"{k}_{side}"] = h[f"{k}_{side}"]
    row["pcc_mean_ci"] = _ci_text(h, "pcc_mean", "{:.3f}")
    row["rmse_cm_ci"] = _ci_text(h, "rmse_cm", "{:.2f}")
    row["floor_rmse_cm"] = h.get("floor_rmse_cm", float("nan"))
    row["floor_pcc_concat_paper"] = h.get("floor_pcc_concat_paper", float("nan"))
    row["n_lifts"] = h.get("n_lifts", metrics.get("n_lifts", 0))
    row["n_windows"] = metrics.get("n_windows", h.get("n_points", 0))
    for k in TIMING_COLUMNS:
        if k in h:
            row[k] = h[k]
            for side in ("lo", "hi"):
                if f"{k}_{side}" in h:
                    row[f"{k}_{side}"] = h[f"{k}_{side}"]
    if "residual_pcc_mean" in h:
        row["residual_pcc_mean_ci"] = _ci_text(h, "residual_pcc_mean", "{:.3f}")
    for k in ("per_lift_pcc_mean", "per_lift_keys"):
        if k in h:
            row[k] = list(h[k])
    if extra:
        row.update(extra)
    return row


def floor_row(label: Mapping, metrics: Mapping) -> dict:
    """The training-mean predictor's row on the same test points as `metrics` (a model's scores)."""
    h = metrics.get("headline") or metrics
    floor = {k: h.get(f"floor_{k}", float("nan")) for k in HEADLINE}
    for k in HEADLINE:
        for side in ("lo", "hi"):
            if f"floor_{k}_{side}" in h:
                floor[f"{k}_{side}"] = h[f"floor_{k}_{side}"]
    floor.update({"floor_rmse_cm": floor["rmse_cm"], "floor_pcc_concat_paper": floor["pcc_concat_paper"],
                  "n_lifts": h.get("n_lifts", 0), "n_points": h.get("n_points", 0)})
    return metrics_row(label, {"headline": floor, "n_windows": metrics.get("n_windows", h.get("n_points", 0))})


def template_row(label: Mapping, metrics: Mapping, name: str = "cue") -> dict:
    """A timing baseline's row (``name``: ``cue`` or ``warped``) on the same test points as `metrics`
    (a model's scores holding :func:`bci_learning.metrics.timing_headline`'s figures). Its residual PCC
    against the cue-locked template is 0 by construction for the cue-locked template itself."""
    h = metrics.get("headline") or metrics
    pre = f"{name}_template_"
    if pre + "pcc_mean" not in h:
        raise ValueError(f"the scores hold no {TEMPLATE_LABELS.get(name, name)} figures (fit it with the "
                         "training lifts: bci_learning.timing_baselines)")
    head = {k: h[pre + k] for k in HEADLINE}
    for k in HEADLINE:
        for side in ("lo", "hi"):
            if f"{pre}{k}_{side}" in h:
                head[f"{k}_{side}"] = h[f"{pre}{k}_{side}"]
    head.update({"floor_rmse_cm": h.get("floor_rmse_cm", float("nan")),
                 "floor_pcc_concat_paper": h.get("floor_pcc_concat_paper", float("nan")),
                 "n_lifts": h.get("n_lifts", 0), "n_points": h.get("n_points", 0),
                 "cue_template_pcc_mean": h.get("cue_template_pcc_mean", float("nan"))})
    if name == "cue":
        head.update({"residual_pcc_mean": 0.0, "rmse_ratio_template": 1.0})
    else:
        for k in RESIDUAL:
            for side in ("", "_lo", "_hi"):
                if f"{pre}{k}{side}" in h:
                    head[f"{k}{side}"] = h[f"{pre}{k}{side}"]
    if "cue_template_per_lift_pcc_mean" in h and name == "cue":
        head["per_lift_pcc_mean"] = h["cue_template_per_lift_pcc_mean"]
    return metrics_row(label, {"headline": head, "n_windows": metrics.get("n_windows", h.get("n_points", 0))})


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "-"
        a = abs(v)
        if a != 0 and (a >= 1e5 or a < 1e-3):
            return f"{v:.3g}"
        return f"{v:.3f}" if a < 100 else f"{v:.1f}"
    return str(v)


def format_table(rows: Sequence[Mapping], columns: Sequence[str] | None = None, title: str | None = None) -> str:
    """A fixed-width text table of `rows` (dicts); `columns` default to the keys of the first row."""
    if not rows:
        return (title + "\n" if title else "") + "(no rows)"
    columns = list(columns or rows[0].keys())
    cells = [[_fmt(r.get(c, "")) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    line = "  ".join(c.rjust(w) for c, w in zip(columns, widths))
    out = [title] if title else []
    out += [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in cells]
    return "\n".join(out)


def write_table(rows: Sequence[Mapping], out_dir, name: str, *, extra_json: Mapping | None = None) -> tuple[Path, Path]:
    """Write `rows` as ``out_dir/name.csv`` and ``out_dir/name.json`` (with `extra_json` merged in)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out_dir / f"{name}.csv", out_dir / f"{name}.json"
    cols: list = []
    for r in rows:
        cols += [k for k in r.keys() if k not in cols and not isinstance(r[k], (dict, list))]
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in cols})
    payload = {"rows": list(rows), **(extra_json or {})}
    write_json(json_path, payload)
    return csv_path, json_path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectories(pred_m: np.ndarray, true_m: np.ndarray, lift_of: np.ndarray, lift_names: Sequence[str],
                      path, *, step_s: float, max_lifts: int = 6, title: str = "") -> Path:
    """Predicted against recorded midpoint, per axis (cm), for the first `max_lifts` lifts end to end.

    Parameters
    ----------
    pred_m, true_m : (N, 6) index then thumb, m
    lift_of : (N,) lift position of each window
    lift_names : names of the lifts (by position)
    path : PNG file
    step_s : time between windows, s (x axis)
    """
    plt = _plt()
    mp, mt = midpoint(pred_m) * 100, midpoint(true_m) * 100
    lifts = list(dict.fromkeys(lift_of.tolist()))[:max_lifts]
    sel = np.isin(lift_of, lifts)
    mp, mt, lo = mp[sel], mt[sel], lift_of[sel]
    t = np.arange(mp.shape[0]) * step_s
    fig, axes = plt.subplots(3, 1, figsize=(11, 7), sharex=True)
    bounds = np.flatnonzero(np.diff(lo)) + 1
    for j, ax in enumerate(axes):
        ax.plot(t, mt[:, j], color="k", lw=1.4, label="recorded")
        ax.plot(t, mp[:, j], color="tab:red", lw=1.0, label="decoded")
        for b in bounds:
            ax.axvline(t[b], color="0.7", lw=0.6, ls="--")
        ax.set_ylabel(f"midpoint {AXES[j]} (cm)")
        ax.grid(alpha=0.3)
    for k, lf in enumerate(lifts):
        idx = np.flatnonzero(lo == lf)
        if idx.size:
            axes[0].text(t[idx[0]], axes[0].get_ylim()[1], str(lift_names[lf]), fontsize=7, va="top")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time over the concatenated test lifts (s)")
    fig.suptitle(title or "decoded vs recorded index-thumb midpoint (test lifts)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_sweep(x: Sequence[float], series: Mapping[str, Sequence[float]], path, *, xlabel: str,
               ylabel: str = "midpoint PCC (mean of x, y, z)", title: str = "") -> Path:
    """Curves of a sweep (one line per series), as PNG."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, ys in series.items():
        ax.plot(list(x), list(ys), marker="o", label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_bars(labels: Sequence[str], values: Sequence[float], path, *, ylabel: str = "midpoint PCC (mean of x, y, z)",
              title: str = "", baseline: float | None = None, errors: Sequence[tuple[float, float]] | None = None
              ) -> Path:
    """A bar chart (model comparison, ablation), as PNG; `baseline` draws a horizontal reference line."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(5, 0.9 * len(labels) + 2), 4))
    yerr = None
    if errors is not None:
        v = np.asarray(list(values), float)
        e = np.asarray(list(errors), float).reshape(-1, 2)
        yerr = np.abs(np.stack([v - e[:, 0], e[:, 1] - v]))
    ax.bar(range(len(labels)), list(values), color="tab:blue", yerr=yerr, capsize=3)
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels(list(labels), rotation=30, ha="right", fontsize=8)
    if baseline is not None:
        ax.axhline(baseline, color="k", ls="--", lw=0.8, label=f"training-mean predictor ({baseline:.2f})")
        ax.legend(fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
