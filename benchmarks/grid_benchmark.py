"""Grid benchmark: one grid's wall time run serially (in this process) and on a local Ray instance,
on the same machine in the same run, from the same warm caches (stand-in and preprocessed lifts).

Each mode writes into its own fresh results folder, so every cell runs in both; the figures of the
two runs are compared cell by cell (the same configuration and data give the same figures; a
network trained with another number of torch threads may differ in the last digits).

Usage::

    python benchmarks/grid_benchmark.py [--grid small] [--out runs/grid-benchmark] [--serial-threads 0]

Prints a readable table and JSON (also written to ``--out/grid_benchmark.json``).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path

from bci_learning import grid, grid_cell


def _metrics(out: Path) -> dict:
    with open(out / "results.csv") as fh:
        return {r["key"]: r for r in csv.DictReader(fh)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", default="small")
    ap.add_argument("--out", default="runs/grid-benchmark")
    ap.add_argument("--serial-threads", type=int, default=0, help="torch threads of the serial run (0: every core)")
    ap.add_argument("--ray-threads", type=int, default=1, help="CPUs and torch threads per cell on Ray")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    out = Path(a.out)
    g = grid.load_grid(a.grid, a.overrides)
    participants = grid.grid_participants(g)
    st = g["standin"]
    t0 = time.perf_counter()
    root = grid_cell.dataset_root(g["data"], participants, standin_series=st.get("series", [1, 2, 3]),
                                  standin_seed=int(st.get("seed", 0)), standin_lifts=int(st.get("lifts", 0)))
    cells = grid.expand_grid(g, lambda p: grid_cell.participant_series(root, p))
    with_emg = any(c["modality"] != "eeg" for c, _ in cells)
    for p in participants:  # warm the preprocessing cache, so both modes start from it
        grid_cell.prepare_participant(root, p, with_emg=with_emg)
    warm_s = time.perf_counter() - t0
    runs = {}
    for mode in ("serial", "ray"):
        d = out / mode
        if d.exists():
            shutil.rmtree(d)
        r = grid.run_grid(g, d, serial=mode == "serial", progress=False,
                          threads=a.serial_threads if mode == "serial" else a.ray_threads)
        runs[mode] = {"wall_s": r.wall_s, "cells": r.n_cells, "ok": r.n_ok, "failed": r.n_failed,
                      "threads_per_cell": (a.serial_threads or os.cpu_count()) if mode == "serial" else a.ray_threads}
    ms, mr = _metrics(out / "serial"), _metrics(out / "ray")
    diffs = [abs(float(ms[k]["pcc_mean_axis"]) - float(mr[k]["pcc_mean_axis"]))
             for k in ms if ms[k]["status"] == "ok" and mr.get(k, {}).get("status") == "ok"]
    res = {"grid": g["name"], "cells": len(cells), "cpus": os.cpu_count(), "machine": platform.machine(),
           "python": platform.python_version(), "load_avg_1min_at_end": os.getloadavg()[0],
           "warm_caches_s": warm_s, "serial": runs["serial"], "ray": runs["ray"],
           "speedup_ray_over_serial": runs["serial"]["wall_s"] / runs["ray"]["wall_s"],
           "max_abs_diff_pcc_mean_axis": max(diffs) if diffs else None, "cells_compared": len(diffs)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "grid_benchmark.json").write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    print(f"\ngrid {g['name']} ({len(cells)} cells, {os.cpu_count()} cores, load {res['load_avg_1min_at_end']:.1f})")
    print(f"{'mode':8} {'threads/cell':>12} {'wall s':>8} {'ok':>4} {'failed':>6}")
    for mode in ("serial", "ray"):
        r = runs[mode]
        print(f"{mode:8} {r['threads_per_cell']:>12} {r['wall_s']:>8.1f} {r['ok']:>4} {r['failed']:>6}")
    print(f"Ray / serial speed-up {res['speedup_ray_over_serial']:.2f}x; largest difference of a cell's mean-axis PCC "
          f"between the modes {res['max_abs_diff_pcc_mean_axis']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
