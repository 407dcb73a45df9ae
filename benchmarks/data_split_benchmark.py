"""Samples shared between the sets of a split by lift: WS windows as lifts (before) against each lift's
owned samples of the continuously filtered series (``bci_data.series``, after); window counts per set;
the time to build the default datasets.

    python benchmarks/data_split_benchmark.py [--data FOLDER] [--participant 1] [--seeds 0 1 2]

Prints JSON and a table; writes ``benchmarks/results/data_split_benchmark.json`` and a PNG.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _sample_sets(records, window, delay, step):
    """(raw, inputs, targets, windows) of a set: series samples of its records, of its windows' inputs and
    targets, and each window's input samples."""
    from bci_data.windows import window_last_samples

    raw, inputs, targets, wins = set(), set(), set(), []
    for r in records:
        p, s, a, n = r.participant, r.series, int(r.series_start), r.n_samples
        raw.update((p, s, a + i) for i in range(n))
        for last in window_last_samples(n, window=window, step=step, first_sample=a, limit=n - delay):
            w = [(p, s, a + i) for i in range(last - window + 1, last + 1)]
            wins.append(w)
            inputs.update(w)
            targets.add((p, s, a + last + delay))
    return raw, inputs, targets, wins


def shared(sets_a, sets_b) -> dict:
    """Fractions of set A's raw, input and target samples, and whole windows, that set B also holds."""
    raw_a, in_a, tg_a, win_a = sets_a
    raw_b = sets_b[0] | sets_b[1] | sets_b[2]
    return {"raw_samples": len(raw_a & raw_b) / max(1, len(raw_a)),
            "input_samples": len(in_a & raw_b) / max(1, len(in_a)),
            "target_samples": len(tg_a & raw_b) / max(1, len(tg_a)),
            "windows_touching": float(np.mean([any(x in raw_b for x in w) for w in win_a])) if win_a else 0.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="", help="WAY-EEG-GAL folder (default: the embedded stand-in)")
    ap.add_argument("--participant", type=int, default=1)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--window", type=int, default=250)
    ap.add_argument("--delay", type=int, default=100)
    ap.add_argument("--step", type=int, default=50)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    a = ap.parse_args(argv)
    from bci_data.dataset import WayEegGal
    from bci_data.series import LiftRecord, load_lifts
    from bci_data.split import leave_one_series_out, split_lifts
    from bci_data.standin import default_dataset

    t0 = time.perf_counter()
    root = Path(a.data) if a.data else default_dataset()
    t_standin = time.perf_counter() - t0
    t0 = time.perf_counter()
    after = load_lifts(root, [a.participant], use_emg=False, progress=False)
    t_eeg = time.perf_counter() - t0
    t0 = time.perf_counter()
    load_lifts(root, [a.participant], use_emg=True, progress=False)
    t_emg = time.perf_counter() - t0
    ds = WayEegGal(root)
    before = [LiftRecord(lift.participant, lift.series, lift.lift, lift.eeg_uv, None, lift.targets_m, (), (), lift.eeg_rate_hz,
                         0.0,
                         series_start=int(lift.window_start_sample)) for lift in ds.lifts(a.participant)]
    w, d, st = a.window, a.delay, a.step
    result = {"data": str(root), "participant": a.participant, "window": w, "delay_samples": d, "step": st,
              "seconds": {"standin_ready": t_standin, "load_filter_eeg": t_eeg, "load_filter_eeg_emg": t_emg},
              "n_lifts": len(after), "splits": {}}
    protocols = [(f"lifts seed {s}", lambda keys, s=s: split_lifts(keys, n_val=30, n_test=30, seed=s)) for s in a.seeds]
    protocols += [(f"leave series {s} out", lambda keys, s=s: leave_one_series_out(keys, s, n_val=30, seed=0))
                  for s in sorted({r.series for r in after})[:1]]
    rows = []
    for name, make in protocols:
        split = make([r.key for r in after])
        out = {}
        for label, recs in (("before", before), ("after", after)):
            by = {r.key: r for r in recs}
            sets = {k: _sample_sets([by[x] for x in keys if x in by], w, d, st) for k, keys in split.sets().items()}
            out[label] = {"test|train": shared(sets["test"], sets["train"]),
                          "val|train": shared(sets["val"], sets["train"]),
                          "windows": {k: len(v[3]) for k, v in sets.items()}}
        result["splits"][name] = out
        for label in ("before", "after"):
            o = out[label]
            rows.append((name, label, o["test|train"]["raw_samples"], o["test|train"]["input_samples"],
                         o["test|train"]["target_samples"], o["test|train"]["windows_touching"],
                         o["val|train"]["raw_samples"], o["windows"]["train"], o["windows"]["val"],
                         o["windows"]["test"]))
    print(json.dumps(result, indent=1))
    head = ("split", "lifts as", "test raw", "test input", "test target", "test windows", "val raw",
            "train win", "val win", "test win")
    print("\nshared with training (fraction of the set's samples that training lifts also hold):")
    print("  ".join(f"{h:>18}" if i == 0 else f"{h:>12}" for i, h in enumerate(head)))
    for r in rows:
        print(f"{r[0]:>18}  {r[1]:>12}  " + "  ".join(f"{v:12.1%}" for v in r[2:7]) + "  "
              + "  ".join(f"{v:12d}" for v in r[7:]))
    print(f"\nbuilding the datasets: stand-in ready {t_standin:.1f} s, load+filter EEG {t_eeg:.1f} s, "
          f"EEG+EMG {t_emg:.1f} s ({len(after)} lifts)")
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "data_split_benchmark.json").write_text(json.dumps(result, indent=1))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 3.5))
        names = list(result["splits"])
        x = np.arange(len(names))
        for i, label in enumerate(("before", "after")):
            shares = [100 * result["splits"][n][label]["test|train"]["input_samples"] for n in names]
            ax.bar(x + (i - 0.5) * 0.38, shares, 0.38,
                   label=f"{label}: WS windows as lifts" if label == "before" else "after: owned samples")
        ax.set_xticks(x, names, fontsize=8)
        ax.set_ylabel("test input samples\nalso in training (%)")
        ax.axhline(0, color="k", lw=0.8)
        ax.legend(fontsize=8)
        ax.set_title(f"P{a.participant}: samples shared between test and training lifts")
        fig.tight_layout()
        fig.savefig(a.out / "data_split_benchmark.png", dpi=120)
        plt.close(fig)
    except ImportError:
        print("matplotlib not available: no plot", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
