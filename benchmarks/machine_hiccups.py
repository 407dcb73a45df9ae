"""The machine's own latency floor: how often a running thread loses its CPU, and for how long.

    python benchmarks/machine_hiccups.py [--seconds 20] [--threshold-ms 0.5] [--out benchmarks/results]

A spinning process reads the monotonic clock in a tight loop; any gap between two reads longer than
--threshold-ms is time the process did not run (the kernel gave the CPU to something else, or the
hypervisor took the virtual CPU away). Measured one process on each CPU alone, then one on every CPU at
once (what a busy moment of the graph is: the decoder's inference and the copilot's prescoring side by
side). A gap of g ms that comes r times a second puts up to g ms on about r x (a window's path in s) of
the windows: on a 2-CPU VM whose CPUs are preempted while both run, that is the floor under the graph's
p99, whatever the graph does. Prints a JSON object and a table; writes machine_hiccups.json into --out.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BINS_MS = (1.0, 2.0, 3.0, 5.0, 10.0)


def _spin(cpu: int | None, seconds: float, threshold_ns: int, out) -> None:
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    clock = time.perf_counter_ns
    end = clock() + int(seconds * 1e9)
    prev = clock()
    gaps = []
    while prev < end:
        now = clock()
        if now - prev > threshold_ns:
            gaps.append((now - prev) / 1e6)
        prev = now
    out.put((cpu, gaps))


def measure(cpus: list[int | None], seconds: float, threshold_ms: float) -> list[dict]:
    """One spinning process per entry of ``cpus`` (None: not pinned), all at once; a summary per process."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_spin, args=(c, seconds, int(threshold_ms * 1e6), q)) for c in cpus]
    for p in procs:
        p.start()
    got = [q.get() for _ in procs]
    for p in procs:
        p.join()
    rows = []
    for cpu, gaps in sorted(got, key=lambda g: -1 if g[0] is None else g[0]):
        row = dict(cpu=cpu, seconds=seconds, gaps=len(gaps), max_ms=max(gaps, default=0.0),
                   lost_fraction=sum(gaps) / 1e3 / seconds)
        for b in BINS_MS:
            row[f"per_s_over_{b:g}ms"] = sum(1 for g in gaps if g > b) / seconds
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--threshold-ms", type=float, default=0.5)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args(argv)
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
    runs = []
    for c in cpus:
        print(f"[hiccups] CPU {c} alone, {args.seconds:g} s", flush=True)
        runs.append(dict(kind="alone", rows=measure([c], args.seconds, args.threshold_ms)))
    print(f"[hiccups] every CPU at once ({len(cpus)}), {args.seconds:g} s", flush=True)
    runs.append(dict(kind="all at once", rows=measure(list(cpus), args.seconds, args.threshold_ms)))
    result = dict(meta=dict(machine=platform.node(), cpus=len(cpus), date=time.strftime("%Y-%m-%d %H:%M"),
                            threshold_ms=args.threshold_ms, seconds=args.seconds), runs=runs)
    print(json.dumps(result, indent=1))
    print(f"\n{'spinning':<12} {'CPU':>3} " + " ".join(f"{'>' + format(b, 'g') + ' ms/s':>9}" for b in BINS_MS)
          + f" {'max ms':>7} {'CPU lost':>8}")
    for run in runs:
        for r in run["rows"]:
            print(f"{run['kind']:<12} {r['cpu']:>3} " + " ".join(f"{r[f'per_s_over_{b:g}ms']:>9.2f}" for b in BINS_MS)
                  + f" {r['max_ms']:>7.2f} {100 * r['lost_fraction']:>7.2f}%")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "machine_hiccups.json").write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
