"""PNG figures of the committed benchmark results: the per-lift PCC of every decoder and baseline.

Reads ``benchmarks/results/decoder_tables.json`` (``decoder_benchmark.py --parts table``) and draws, per
protocol, the distribution over test lifts (every fold's lifts together) of each predictor's PCC (mean of
x, y, z): a box per predictor, each lift a dot, the cue-locked template's median as a line.

    python benchmarks/plot_results.py [--results benchmarks/results]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def per_lift(dec: dict, protocol: str) -> dict[str, list[float]]:
    """{label: each test lift's PCC mean} over every fold of `protocol`."""
    out: dict[str, list[float]] = {}
    for r in dec["rows"]:
        if r.get("protocol") != protocol or "per_lift_pcc_mean" not in r:
            continue
        out.setdefault(f"{r['model']} ({r['inputs']})", []).extend(
            v for v in r["per_lift_pcc_mean"] if v is not None and v == v)
    return out


def plot(dec: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    protocols = list(dec["protocols"])
    fig, axes = plt.subplots(1, len(protocols), figsize=(6.5 * len(protocols), 4.8), squeeze=False)
    for ax, protocol in zip(axes[0], protocols):
        data = per_lift(dec, protocol)
        labels = list(data)
        ax.boxplot([data[k] for k in labels], orientation="horizontal", showfliers=False)
        rng = np.random.default_rng(0)
        for i, k in enumerate(labels, start=1):
            ax.scatter(data[k], i + rng.uniform(-0.15, 0.15, len(data[k])), s=6, alpha=0.5)
        cue = next((v for k, v in data.items() if k.startswith("cue-locked template")), None)
        if cue:
            ax.axvline(float(np.median(cue)), color="tab:red", lw=1, ls="--", label="cue-locked template, median")
            ax.legend(loc="lower left", fontsize=8)
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_yticks(range(1, len(labels) + 1), labels, fontsize=8)
        ax.set_xlabel("PCC per test lift (mean of x, y, z)")
        ax.set_title({"loso": "leave one series out", "lifts": "seeded shuffle of lifts"}.get(protocol, protocol))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=REPO / "benchmarks" / "results")
    a = ap.parse_args(argv)
    dec = json.loads((a.results / "decoder_tables.json").read_text())
    print(f"wrote {plot(dec, a.results / 'decoder_per_lift.png')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
