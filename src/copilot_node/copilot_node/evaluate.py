"""Evaluation of a copilot on the test lifts of its decoder's split (scored once).

For the test lifts: midpoint PCC (x, y, z, overall) and RMSE (cm) of the decoder before and after
gating, the retained fraction overall and per state (the machine's state, UNRELY apart), the label
model's confusion matrix and per-state accuracy, the state machine's agreement with the labels and
its refused transitions; for the state machine driven by the sensors and for the label model alone.
Writes ``copilot_eval.json``, ``copilot_eval.csv`` (one row per mode and gating), ``per_state.csv``,
``curve.png`` (validation curve with the same thresholds on the test lifts), ``confusion.png`` and
``trajectories.png`` (decoded points before and after gating for a few lifts) into ``--out``.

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

from bci_data.files import write_json

from .copilot import MODES, Copilot
from .copilot_checkpoint import load_copilot
from .copilot_lifts import CopilotLift
from .offline_gating import GatedLift, gate_lift
from .gating import GROUP_NAMES, Thresholds, gate, midpoint_pcc, retained_by_state
from .state_machine import MODE_LABEL_MODEL, MODE_SENSORS
from .states import N_STATES, STATE_NAMES
from .training import balanced_accuracy, confusion_matrix

__all__ = ["evaluate_copilot", "summarise", "main"]

_STATE_COLOURS = ("#cfe2f3", "#fce5cd", "#d9ead3", "#ead1dc", "#eeeeee")


def _cat(gated: Sequence[GatedLift], name: str) -> np.ndarray:
    return np.concatenate([getattr(g, name) for g in gated])


def summarise(gated: Sequence[GatedLift], copilot: Copilot, mode: str) -> dict:
    """Figures of one set of gated lifts (see the module docstring)."""
    from decoder_node.metrics import regression_metrics

    pred, true = _cat(gated, "pred_m"), _cat(gated, "true_m")
    acc = _cat(gated, "accepted")
    st, un = _cat(gated, "state"), _cat(gated, "unrely")
    ts, cls = _cat(gated, "true_state"), _cat(gated, "classifier_state")
    sd = dict(target_std_m=copilot.target_std_m)
    before = regression_metrics(pred, true, **sd)
    after = regression_metrics(pred[acc], true[acc], **sd) if acc.sum() >= 2 else {}
    keys = ("pcc_x", "pcc_y", "pcc_z", "pcc_overall", "rmse_cm_x", "rmse_cm_y", "rmse_cm_z", "rmse_cm_overall")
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
    return {
        "mode": mode,
        "n_lifts": len(gated), "n_points": int(acc.size), "n_accepted": int(acc.sum()),
        "retained_fraction": float(acc.mean()) if acc.size else float("nan"),
        "target_retained_fraction": copilot.target_retained_fraction,
        "thresholds": copilot.thresholds[mode].to_dict(),
        "before": {k: before[k] for k in keys},
        "after": {k: after.get(k, float("nan")) for k in keys},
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


def _test_curve(gated: Sequence[GatedLift], copilot: Copilot, mode: str) -> list[tuple[float, float]]:
    conf, st, un = _cat(gated, "confidence"), _cat(gated, "state"), _cat(gated, "unrely")
    pm = np.concatenate([g.pred_mid_m for g in gated])
    tm = np.concatenate([g.true_mid_m for g in gated])
    pts = []
    for tv in copilot.curves[mode].thresholds:
        m = gate(conf, st, un, Thresholds.from_vector(tv))
        if m.sum() >= 3:
            pts.append((float(m.mean()), midpoint_pcc(pm[m], tm[m])))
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
                     plot_lifts: int = 4, progress: bool = True) -> dict:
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

    Returns
    -------
    dict with 'sensors' and 'label_model' summaries (see :func:`summarise`).
    """
    from tqdm.auto import tqdm

    if not lifts:
        raise ValueError("no lifts to evaluate")
    copilot.check_decoder(decoder.model_id)
    out: dict = {"copilot_id": copilot.copilot_id, "decoder_id": copilot.decoder_id}
    gated_by_mode = {}
    for mode in MODES:
        gated = [gate_lift(copilot, l, decoder=decoder, use_sensors=(mode == MODE_SENSORS))
                 for l in tqdm(lifts, desc=f"gating ({mode})", unit="lift", disable=not progress,
                               dynamic_ncols=True)]
        gated_by_mode[mode] = gated
        out[mode] = summarise(gated, copilot, mode)
        out[mode]["test_curve"] = _test_curve(gated, copilot, mode)
    if out_dir is not None:
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        write_json(d / "copilot_eval.json", out)
        with open(d / "copilot_eval.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["mode", "gating", "retained_fraction", "pcc_x", "pcc_y", "pcc_z", "pcc_overall",
                        "rmse_cm_overall", "n_points"])
            for mode in MODES:
                s = out[mode]
                for gating, key, r, n in (("ungated", "before", 1.0, s["n_points"]),
                                          ("gated", "after", s["retained_fraction"], s["n_accepted"])):
                    m = s[key]
                    w.writerow([mode, gating, f"{r:.4f}", *(f"{m[k]:.4f}" for k in
                                                            ("pcc_x", "pcc_y", "pcc_z", "pcc_overall",
                                                             "rmse_cm_overall")), n])
        with open(d / "per_state.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["mode", "group", "points", "accepted", "retained_fraction", "threshold",
                        "label_model_accuracy"])
            for mode in MODES:
                s = out[mode]
                for g in GROUP_NAMES:
                    r = s["retained_by_machine_state"][g]
                    acc = s["label_model"]["per_state_accuracy"].get(g, float("nan"))
                    w.writerow([mode, g, r["points"], r["accepted"], f"{r['retained_fraction']:.4f}",
                                f"{s['thresholds'][g]:.4f}", f"{acc:.4f}"])
        mode = MODE_SENSORS
        thr, r_val, p_val = copilot.curves[mode].select(copilot.target_retained_fraction, copilot.retained_margin,
                                                         copilot.retained_z)
        copilot.curves[mode].plot(d / "curve.png", test_points=out[mode]["test_curve"], selected=(r_val, p_val),
                                  target=copilot.target_retained_fraction,
                                  title="Copilot: midpoint PCC against retained fraction (sensors)")
        copilot.curves[MODE_LABEL_MODEL].plot(d / "curve_label_model.png",
                                              test_points=out[MODE_LABEL_MODEL]["test_curve"],
                                              target=copilot.target_retained_fraction,
                                              title="Copilot: PCC against retained fraction (label model alone)")
        _plot_confusion(out[mode]["label_model"]["confusion"], d / "confusion.png",
                        f"Label model on test lifts (balanced accuracy "
                        f"{out[mode]['label_model']['balanced_accuracy']:.2f})")
        _plot_trajectories(gated_by_mode[mode], d / "trajectories.png", plot_lifts, copilot.delay_samples)
        out["files"] = sorted(str(p) for p in d.iterdir())
    return out


def format_table(result: dict) -> str:
    """A readable table of an evaluation."""
    lines = []
    for mode in MODES:
        s = result[mode]
        lines.append(f"{mode}: {s['n_lifts']} test lifts, {s['n_points']} points; retained "
                     f"{s['retained_fraction']:.3f} (target {s['target_retained_fraction']:.2f}); UNRELY "
                     f"{s['unrely_fraction']:.2f}; label model balanced accuracy "
                     f"{s['label_model']['balanced_accuracy']:.3f}; machine agrees with labels "
                     f"{s['machine_agreement_with_labels']:.3f}; refused transitions {s['refused_transitions']}")
        lines.append(f"  {'':8} {'PCC x':>7} {'PCC y':>7} {'PCC z':>7} {'PCC all':>8} {'RMSE cm':>8}")
        for name, key in (("ungated", "before"), ("gated", "after")):
            m = s[key]
            lines.append(f"  {name:8} {m['pcc_x']:7.3f} {m['pcc_y']:7.3f} {m['pcc_z']:7.3f} {m['pcc_overall']:8.3f} "
                         f"{m['rmse_cm_overall']:8.2f}")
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
    print(json.dumps({m: {"retained_fraction": res[m]["retained_fraction"], "before": res[m]["before"],
                          "after": res[m]["after"]} for m in MODES}, indent=1))
    print(f"wrote {args.out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
