"""benchmarks/machine_hiccups.py, the machine's latency floor: a row per CPU alone and one per CPU with every
CPU spinning, each with its gaps per second over 1..10 ms, and the JSON written beside the table."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import machine_hiccups  # noqa: E402


def test_hiccup_benchmark_writes_a_row_per_cpu_alone_and_all_at_once(tmp_path, capsys):
    assert machine_hiccups.main(["--seconds", "0.2", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "machine_hiccups.json").read_text())
    ncpu = len(os.sched_getaffinity(0))
    kinds = [r["kind"] for r in res["runs"]]
    assert kinds == ["alone"] * ncpu + ["all at once"]
    assert [len(r["rows"]) for r in res["runs"]] == [1] * ncpu + [ncpu]
    for run in res["runs"]:
        for row in run["rows"]:
            assert 0.0 <= row["lost_fraction"] < 1.0 and row["max_ms"] >= 0.0
            rates = [row[f"per_s_over_{b:g}ms"] for b in machine_hiccups.BINS_MS]
            assert rates == sorted(rates, reverse=True)  # more gaps over 1 ms than over 10 ms
    out = capsys.readouterr().out
    assert "all at once" in out and "CPU lost" in out
