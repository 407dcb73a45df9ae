"""Stand-in generation and dataset reading: time per series, file sizes, and the stand-in's figures
next to the real participant's (P1), plus a PNG of one lift.

    python benchmarks/standin_benchmark.py [--out DIR] [--series 1 2 3] [--png standin_lift.png]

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
    ax[2].plot(t, lift.grip_force_n, label="GF")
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="dataset folder (default: a temporary folder)")
    ap.add_argument("--participants", type=int, nargs="+", default=[1])
    ap.add_argument("--series", type=int, nargs="+", default=[1])
    ap.add_argument("--png", default="standin_lift.png", help="PNG of one lift")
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
        eeg_std = float(np.median([np.median(x.eeg_uv.std(axis=0)) for x in lifts]))
        plot_lift(lifts[0], Path(args.png))
    result = {"generate_s": gen_s, "read_s": read_s, "file_sizes": sizes,
              "eeg_median_channel_sd_uv": round(eeg_std, 1), "figures": figures, "png": args.png}
    print(json.dumps(result, indent=1))
    print(f"\n{'series':<10}{'generate s':>12}{'read s':>10}")
    for k in gen_s:
        print(f"{k:<10}{gen_s[k]:>12}{read_s[k]:>10}")
    print(f"\n{'figure':<22}{'stand-in':>16}{'real P1':>16}")
    for name, v in figures.items():
        print(f"{name:<22}{v['standin_mean']:>9.2f} ({v['standin_sd']:.2f}){v['p1_mean']:>9.2f} ({v['p1_sd']:.2f})")


if __name__ == "__main__":
    main()
