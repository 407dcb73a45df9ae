"""Stand-in generation and dataset reading: time per series, file sizes, the stand-in's figures next to
the real participant's (P1: docs/way-eeg-gal.md), a PNG of one lift, and how far the EMG alone gives
the hand's position away.

    python benchmarks/standin_benchmark.py [--out DIR] [--participants 1] [--series 1 2 3]
                                           [--png standin_lift.png] [--emg-ridge] [--ridge-root DIR]

``--emg-ridge`` fits a quadratic ridge regression from the five EMG envelopes alone (no EEG) to the
index-thumb midpoint, on the lifts of the generated folder (or of ``--ridge-root``, e.g. a folder
written by an earlier generator), and reports its PCC per axis on held-out lifts beside the
training-mean predictor's (PCC 0 by construction, RMSE shown). A generator whose EMG is a formula of
the hand's kinematics scores near 1: the generator, not a decoder, did the work.

Prints a JSON object and a readable table.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from bci_data import standin
from bci_data.dataset import EEG_CHANNELS, WayEegGal

# P1 figures from the dataset description: mean (SD)
P1 = {"tHandStart": (2.34, 0.10), "tGripAparture_Max": (2.88, 0.11), "tFirstDigitTouch": (3.07, 0.12),
      "tBothDigitTouch": (3.09, 0.11), "tBothStartLoadPhase": (3.14, 0.12), "tLiftOff": (3.35, 0.18),
      "LEDOff": (5.61, 0.21), "tReplace": (6.38, 0.25), "tBothReleased": (6.60, 0.29),
      "tHandStop": (7.12, 0.30), "Dur_Reach": (0.73, 0.08), "Dur_Preload": (0.04, 0.03),
      "Dur_LoadPhase": (0.22, 0.12), "Dur_Release": (0.22, 0.08),
      "tPeakVelHandReach": (73.5, 7.2), "tPeakVelHandRetract": (70.8, 6.9),
      "GripAparture_Max": (12.8, 0.3), "GF_Max": (7.5, 2.7), "LF_Max": (4.2, 1.8),
      "GF_Hold": (5.6, 2.2), "LF_Hold": (3.6, 1.7), "dGF_Max": (37.0, 13.0), "dLF_Max": (17.0, 4.0)}
# P1's conventions figures (medians)
P1_CONVENTIONS = {
    "spacing_weight_s": "6.8 (5.7-8.6)", "spacing_friction_mixed_s": "about 15 (12.9-19.7)",
    "window_weight_s": "8.5-8.7", "window_friction_mixed_s": "8.5-8.7", "overlapping_weight": "1.0 (every pair)",
    "overlap_weight_s": "1.7",
    "overlapping_friction_mixed": "0", "rest_between_windows_friction_mixed_s": "6-11",
    "gf_lf_hold_surface_1": 2.53, "gf_lf_hold_surface_2": 2.32, "gf_lf_hold_surface_3": 1.29,
    "lf_hold_weight_1": 1.72, "lf_hold_weight_2": 3.43, "lf_hold_weight_4": 6.73,
    "gf_hold_weight_1": 3.3, "gf_hold_weight_2": 6.5, "gf_hold_weight_4": 6.3,
}


def plot_lift(lift, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = lift.eeg_t_s
    ev = lift.events
    fig, ax = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    for j, axis in enumerate("xyz"):
        ax[0].plot(t, 100 * lift.midpoint_m[:, j], label=f"midpoint {axis}")
    ax[0].plot(t, 100 * lift.object_height_m, "k--", label="object z (Pz1)")
    ax[0].set_ylabel("position (cm)")
    ax[0].legend(loc="upper right", fontsize=7)
    ax[1].plot(t, 100 * np.linalg.norm(lift.index_m - lift.thumb_m, axis=1), label="grip aperture")
    ax[1].set_ylabel("aperture (cm)")
    ax[2].plot(t, lift.grip_force_n, label="GF (compression)")
    ax[2].plot(t, lift.load_force_n, label="LF")
    ax[2].set_ylabel("force (N)")
    ax[2].legend(loc="upper right", fontsize=7)
    for name, off in (("Fp1", 150), ("C3", 50), ("Cz", 0), ("O1", -60)):
        x = lift.eeg_uv[:, EEG_CHANNELS.index(name)]
        ax[3].plot(t, x - x.mean() + off, lw=0.5, label=name)
    ax[3].set_ylabel("EEG (uV, offset)")
    ax[3].legend(loc="upper right", fontsize=7)
    te = lift.emg_t_s
    for j, name in enumerate(lift.emg_names):
        ax[4].plot(te, lift.emg[:, j] - 300 * j, lw=0.3, label=name)
    ax[4].set_ylabel("EMG (uV, offset)")
    ax[4].legend(loc="upper right", fontsize=6)
    ax[4].set_xlabel("window time (s)")
    for a in ax:
        for name, x in (("LED on", ev.led_on_s), ("hand start", ev.hand_start_s),
                        ("lift-off", ev.lift_off_s), ("LED off", ev.led_off_s),
                        ("replace", ev.replace_s), ("hand stop", ev.hand_stop_s)):
            a.axvline(x, color="grey", lw=0.6, ls=":")
    for name, x in (("LED on", ev.led_on_s), ("start", ev.hand_start_s), ("lift-off", ev.lift_off_s),
                    ("LED off", ev.led_off_s), ("replace", ev.replace_s), ("stop", ev.hand_stop_s)):
        ax[0].text(x, ax[0].get_ylim()[1], name, fontsize=7, rotation=90, va="top")
    fig.suptitle(f"stand-in P{lift.participant} S{lift.series} lift {lift.lift} "
                 f"(weight {lift.weight_kg * 1000:.0f} g, surface {lift.surface_id})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_series_layout(ds: WayEegGal, participant: int, series: int, path: Path,
                       span_s: float = 60.0) -> None:
    """The first ``span_s`` seconds of one continuous (HS) series: grip force and hand height, with
    each WS window's span on the series clock (overlapping windows stacked)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hs = ds.load_hs(participant, series)
    lifts = ds.load_series(participant, series).lifts
    n = min(hs.n_samples, int(span_s * hs.eeg_rate_hz))
    t = np.arange(n) / hs.eeg_rate_hz
    fig, ax = plt.subplots(2, 1, figsize=(11, 5), sharex=True)
    ax[0].plot(t, hs.grip_force_n[:n], label="grip force (compression)")
    ax[0].plot(t, hs.load_force_n[:n], label="load force")
    ax[0].set_ylabel("force (N)")
    ax[0].legend(loc="upper right", fontsize=7)
    ax[1].plot(t, 100 * hs.midpoint_m[:n, 1], label="midpoint y (cm)")
    for k, lf in enumerate(lifts):
        a, b = lf.window_start_sample / 500.0, lf.window_stop_sample / 500.0
        if a > span_s:
            break
        y0 = 0.0 if k % 2 == 0 else 5.0
        ax[1].broken_barh([(a, b - a)], (y0, 4.0), alpha=0.35, color="C1" if k % 2 else "C2")
        ax[1].text(a + 0.1, y0 + 1.0, f"lift {lf.lift}", fontsize=7)
        ax[0].axvline(lf.led_on_series_s, color="grey", lw=0.6, ls=":")
    ax[1].set_ylabel("windows / y (cm)")
    ax[1].set_xlabel("series time (s); dotted: LED-on (trial_start_time)")
    fig.suptitle(f"stand-in HS_P{participant}_S{series}: WS windows on the series clock")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def conventions(ds: WayEegGal, participant: int, series: list[int]) -> dict:
    """Spacing, window length and overlap by block type; GF/LF and forces by surface and weight."""
    al = ds.all_lifts(participant)
    out: dict = {}
    by_block: dict[str, dict[str, list]] = {"weight": {}, "friction_mixed": {}}
    for s in series:
        lifts = ds.load_series(participant, s).lifts
        rows = al.rows_for_series(participant, s)
        block = "weight" if rows[1]["BlockType"] == 1 else "friction_mixed"
        d = by_block[block]
        start = np.array([lf.led_on_series_s for lf in lifts])
        w0 = np.array([lf.window_start_sample for lf in lifts])
        w1 = np.array([lf.window_stop_sample for lf in lifts])
        d.setdefault("spacing", []).extend(np.diff(start).tolist())
        d.setdefault("window", []).extend([lf.duration_s for lf in lifts])
        d.setdefault("overlap", []).extend(((w1[:-1] - w0[1:]) / 500.0).tolist())
    for block, d in by_block.items():
        if not d:
            continue
        sp, win, ov = (np.array(d[k]) for k in ("spacing", "window", "overlap"))
        out[f"spacing_{block}_s"] = f"{np.median(sp):.2f} ({sp.min():.2f}-{sp.max():.2f})"
        out[f"window_{block}_s"] = round(float(np.median(win)), 2)
        out[f"overlapping_{block}"] = round(float(np.mean(ov > 0)), 2)
        if np.any(ov > 0):
            out[f"overlap_{block}_s"] = round(float(np.median(ov[ov > 0])), 2)
        if np.any(ov < 0):
            out[f"rest_between_windows_{block}_s"] = f"{np.percentile(-ov[ov < 0], 5):.1f}-" \
                                                     f"{np.percentile(-ov[ov < 0], 95):.1f}"
    gf, lf = al.column("GF_Hold"), al.column("LF_Hold")
    surf, weight = al.column("CurS"), al.column("CurW")
    for s in (1, 2, 3):
        if np.any(surf == s):
            out[f"gf_lf_hold_surface_{s}"] = round(float(np.median(gf[surf == s] / lf[surf == s])), 2)
    for w in (1, 2, 4):
        if np.any(weight == w):
            out[f"lf_hold_weight_{w}"] = round(float(np.median(lf[weight == w])), 2)
            out[f"gf_hold_weight_{w}"] = round(float(np.median(gf[weight == w])), 2)
    return out


def _emg_envelopes(emg: np.ndarray, n: int) -> np.ndarray:
    """Causal 100 ms RMS envelope of each EMG channel at the 500 Hz rate, shape (n, 5)."""
    p = (emg[: 8 * n].astype(np.float64) ** 2).reshape(n, 8, -1).mean(axis=1)
    c = np.cumsum(np.vstack([np.zeros((1, p.shape[1])), p]), axis=0)
    k = 50
    idx = np.arange(1, n + 1)
    lo = np.maximum(idx - k, 0)
    return np.sqrt((c[idx] - c[lo]) / (idx - lo)[:, None])


def _quadratic(x: np.ndarray) -> np.ndarray:
    iu = np.triu_indices(x.shape[1])
    return np.hstack([x, (x[:, :, None] * x[:, None, :])[:, iu[0], iu[1]]])


def emg_ridge(ds: WayEegGal, participant: int, series: list[int]) -> dict:
    """Quadratic ridge from the 5 EMG envelopes (log, standardised on training lifts) to the midpoint.

    Lifts of each series are split in order: the first 60 % train, the next 20 % choose the penalty
    (validation MSE), the last 20 % test. Each lift contributes its samples from 0.5 s before LED-on
    to 0.5 s after hand stop (no sample in two lifts), every 10th sample (50 Hz).
    """
    parts = {"train": ([], []), "val": ([], []), "test": ([], [])}
    for s in series:
        lifts = ds.load_series(participant, s).lifts
        n_l = len(lifts)
        for k, lift in enumerate(lifts):
            part = "train" if k < 0.6 * n_l else ("val" if k < 0.8 * n_l else "test")
            env = np.log(_emg_envelopes(lift.emg, lift.n_samples) + 1e-3)
            t = lift.eeg_t_s
            ev = lift.events
            sel = np.flatnonzero((t >= ev.led_on_s - 0.5) & (t <= ev.hand_stop_s + 0.5))[::10]
            parts[part][0].append(env[sel])
            parts[part][1].append(lift.midpoint_m[sel])
    x = {k: np.vstack(v[0]) for k, v in parts.items()}
    y = {k: np.vstack(v[1]) for k, v in parts.items()}
    mu, sd = x["train"].mean(axis=0), x["train"].std(axis=0) + 1e-9
    f = {k: _quadratic((v - mu) / sd) for k, v in x.items()}
    fm, fs = f["train"].mean(axis=0), f["train"].std(axis=0) + 1e-9
    f = {k: (v - fm) / fs for k, v in f.items()}
    ym = y["train"].mean(axis=0)
    gram = f["train"].T @ f["train"]
    rhs = f["train"].T @ (y["train"] - ym)
    best = None
    for alpha in np.logspace(-2, 5, 15):
        w = np.linalg.solve(gram + alpha * np.eye(gram.shape[0]), rhs)
        mse = float(np.mean((f["val"] @ w + ym - y["val"]) ** 2))
        if best is None or mse < best[0]:
            best = (mse, alpha, w)
    _, alpha, w = best
    pred = f["test"] @ w + ym
    pcc = [float(np.corrcoef(pred[:, j], y["test"][:, j])[0, 1]) for j in range(3)]
    rmse = float(np.sqrt(np.mean(np.sum((pred - y["test"]) ** 2, axis=1))) * 100)
    rmse_mean = float(np.sqrt(np.mean(np.sum((ym - y["test"]) ** 2, axis=1))) * 100)
    return {"pcc_xyz": [round(v, 3) for v in pcc], "rmse_cm": round(rmse, 2),
            "training_mean_rmse_cm": round(rmse_mean, 2), "training_mean_pcc": 0.0,
            "alpha": float(alpha), "n_test_samples": int(len(pred)), "series": series,
            "participant": participant}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="dataset folder (default: a temporary folder)")
    ap.add_argument("--participants", type=int, nargs="+", default=[1])
    ap.add_argument("--series", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--png", default="standin_lift.png", help="PNG of one lift")
    ap.add_argument("--layout-png", default="standin_series_layout.png",
                    help="PNG of the first minute of the first series with its windows")
    ap.add_argument("--emg-ridge", action="store_true", help="EMG-only quadratic ridge to the midpoint")
    ap.add_argument("--ridge-root", default=None,
                    help="folder to run the EMG ridge on instead of the generated one")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        gen_s = {}
        for p in args.participants:
            for s in args.series:
                t0 = time.perf_counter()
                standin.generate_dataset(root, [p], [s], seed=0, progress=False)
                gen_s[f"P{p}_S{s}"] = round(time.perf_counter() - t0, 2)
        ds = WayEegGal(root)
        read_s, sizes = {}, {}
        lifts = []
        for p in args.participants:
            for s in args.series:
                t0 = time.perf_counter()
                ser = ds.load_series(p, s)
                read_s[f"P{p}_S{s}"] = round(time.perf_counter() - t0, 3)
                lifts += ser.lifts
                for kind in ("WS", "HS"):
                    f = ds.ws_path(p, s).parent / f"{kind}_P{p}_S{s}.mat"
                    sizes[f"{kind}_P{p}_S{s}_MB"] = round(f.stat().st_size / 1e6, 1)
        al = ds.all_lifts(args.participants[0])
        figures = {name: {"standin_mean": round(float(np.nanmean(al.column(name))), 3),
                          "standin_sd": round(float(np.nanstd(al.column(name))), 3),
                          "p1_mean": m, "p1_sd": sd} for name, (m, sd) in P1.items()}
        conv = conventions(ds, args.participants[0], args.series)
        eeg_std = float(np.median([np.median(x.eeg_uv.std(axis=0)) for x in lifts]))
        plot_lift(lifts[0], Path(args.png))
        if ds.has_hs(args.participants[0], args.series[0]):
            plot_series_layout(ds, args.participants[0], args.series[0], Path(args.layout_png))
        ridge = None
        if args.emg_ridge:
            rds = WayEegGal(args.ridge_root) if args.ridge_root else ds
            rser = rds.series(args.participants[0])
            ridge = emg_ridge(rds, args.participants[0], rser)
            ridge["root"] = str(args.ridge_root or "generated")
    result = {"generate_s": gen_s, "read_s": read_s, "file_sizes": sizes,
              "eeg_median_channel_sd_uv": round(eeg_std, 1), "figures": figures,
              "conventions": conv, "p1_conventions": P1_CONVENTIONS, "emg_ridge": ridge,
              "png": args.png, "layout_png": args.layout_png}
    print(json.dumps(result, indent=1))
    print(f"\n{'series':<10}{'generate s':>12}{'read s':>10}")
    for k in gen_s:
        print(f"{k:<10}{gen_s[k]:>12}{read_s[k]:>10}")
    print(f"\n{'figure':<22}{'stand-in':>16}{'real P1':>16}")
    for name, v in figures.items():
        print(f"{name:<22}{v['standin_mean']:>9.2f} ({v['standin_sd']:.2f}){v['p1_mean']:>9.2f} ({v['p1_sd']:.2f})")
    print(f"\n{'convention':<40}{'stand-in':>22}{'real P1':>22}")
    for name, v in conv.items():
        print(f"{name:<40}{str(v):>22}{str(P1_CONVENTIONS.get(name, '')):>22}")
    if ridge:
        print(f"\nEMG-only quadratic ridge -> midpoint ({ridge['root']}): PCC x/y/z "
              f"{'/'.join(f'{v:.2f}' for v in ridge['pcc_xyz'])}, RMSE {ridge['rmse_cm']:.2f} cm "
              f"(training mean: PCC 0, RMSE {ridge['training_mean_rmse_cm']:.2f} cm)")


if __name__ == "__main__":
    main()
