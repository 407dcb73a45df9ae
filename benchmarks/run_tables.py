"""The README's result tables in one command: decoder benchmark -> copilot benchmark -> JSON -> README.

1. ``benchmarks/decoder_benchmark.py --parts table``: leaving each series out in turn (the headline) and
   for each split seed of the shuffled split, the default CNN-attention decoder on EEG alone and on
   EEG+EMG beside the training mean, the cue-locked and event-warped timing templates, ridge on EEG, on
   EMG alone and on EEG+EMG -> ``benchmarks/results/decoder_tables.json``;
2. ``benchmarks/copilot_benchmark.py --parts table``: copilots of each held-out series' EEG decoder
   against random, state-matched random and whole-state drops -> ``benchmarks/results/copilot_tables.json``;
3. ``python -m mujoco_sim_node.task_eval --lifts test``: the task outcome (reached, grasped, lifted,
   replaced, dropped) of every target source on the default decoder's test lifts, in the simulation with
   physics -> ``benchmarks/results/task_eval.json`` and ``.png``;
4. ``benchmarks/dose_response_benchmark.py``: the movement component scaled 0 to 4, its lead set off, a
   non-linear tuning with a drifting mixing, the generator's ceiling ->
   ``benchmarks/results/dose_response.json`` (``--no-dose-response`` leaves it out and keeps the committed one);
5. ``benchmarks/readme_tables.py``: rewrites the marked section of README.md from the JSON files
   (``tests/benchmarks/test_readme_tables.py`` checks that the README holds exactly that).

``--quick`` shortens every training (2 epochs or 60 s per decoder network, 25 s for the label model,
15 s for the critic) so the chain ends in about 15 minutes on 2 otherwise idle cores; without it the
budgets are the default models' recipes. Rerun it after anything that changes the data or the models.

``--parallel`` runs the copilot benchmark of each split seed in its own process, side by side, and
merges their JSON (``copilot_benchmark.py --merge``): faster where more cores are free.

    python benchmarks/run_tables.py [--quick] [--parallel] [--split-seeds 0 1 2] [--work runs/tables]
                                    [--readme-only]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"


#: The task table's target sources (mujoco_sim_node.task_eval).
TASK_SOURCES = ("recorded", "template", "decoder", "decoder+copilot", "decoder+copilot(recorded)",
                "decoder+copilot(robot)", "random")


def _standin() -> Path:
    from bci_data.standin import default_dataset

    return Path(default_dataset())


def _run(cmd: list[str]) -> None:
    print(f"[run_tables] $ {' '.join(cmd)}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=REPO, check=True)
    print(f"[run_tables] done in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short training budgets (about 15 min on 2 idle cores)")
    ap.add_argument("--split-seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "tables", help="checkpoints and per-run outputs")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--readme-only", action="store_true", help="only rewrite the README from the committed JSON")
    ap.add_argument("--parallel", action="store_true", help="one copilot benchmark process per split seed")
    ap.add_argument("--no-dose-response", dest="dose_response", action="store_false",
                    help="leave out the dose-response benchmark (keep its committed JSON)")
    a = ap.parse_args(argv)
    py = sys.executable
    seeds = [str(s) for s in a.split_seeds]
    quick = ["--quick"] if a.quick else []
    t0 = time.perf_counter()
    if not a.readme_only:
        _run([py, "benchmarks/decoder_benchmark.py", "--parts", "table", "--split-seeds", *seeds, *quick,
              "--threads", str(a.threads), "--out", str(a.work / "decoder"),
              "--json", str(RESULTS / "decoder_tables.json")])
        _run([py, "benchmarks/plot_results.py"])
        common = [py, "benchmarks/copilot_benchmark.py", "--parts", "table", *quick, "--threads", str(a.threads),
                  "--decoders", str(a.work / "decoder" / "table"), "--out", str(a.work / "copilot")]
        if not a.parallel:
            _run(common + ["--split-seeds", *seeds, "--json", str(RESULTS / "copilot_tables.json")])
        else:
            parts = [a.work / "copilot_parts" / f"seed{s}.json" for s in seeds]
            procs = [subprocess.Popen(common + ["--split-seeds", s, "--json", str(part)], cwd=REPO)
                     for s, part in zip(seeds, parts)]
            print(f"[run_tables] copilot benchmark of split seeds {' '.join(seeds)} side by side", file=sys.stderr)
            if any(p.wait() != 0 for p in procs):
                raise SystemExit("a copilot benchmark failed (see its output above)")
            _run(common + ["--merge", *map(str, parts), "--json", str(RESULTS / "copilot_tables.json")])
        _run([py, "-m", "mujoco_sim_node.task_eval", "--dataset", str(_standin()), "--lifts", "test", "--sources",
              ",".join(TASK_SOURCES), "--workers", str(a.threads), "--out", str(a.work / "task_eval")])
        (RESULTS / "task_eval.json").write_bytes((a.work / "task_eval" / "task_eval.json").read_bytes())
        (RESULTS / "task_eval.png").write_bytes((a.work / "task_eval" / "task_eval.png").read_bytes())
        emg = [py, "-c", "from bci_learning.default_models import ensure_default_decoder as e; print(e(True))"]
        emg_ckpt = subprocess.run(emg, cwd=REPO, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1]
        _run([py, "-m", "mujoco_sim_node.task_eval", "--dataset", str(_standin()), "--lifts", "test", "--decoder", emg_ckpt,
              "--sources", ",".join(s for s in TASK_SOURCES if s.startswith(("decoder", "random"))),
              "--workers", str(a.threads), "--out", str(a.work / "task_eval_emg")])
        for suffix in ("json", "png"):
            (RESULTS / f"task_eval_emg.{suffix}").write_bytes((a.work / "task_eval_emg" / f"task_eval.{suffix}").read_bytes())
        if a.dose_response:
            _run([py, "benchmarks/dose_response_benchmark.py", *quick, "--threads", str(a.threads),
                  "--out", str(a.work / "dose_response"), "--json", str(RESULTS / "dose_response.json")])
    _run([py, "benchmarks/readme_tables.py"])
    print(f"[run_tables] README.md and docs/results.md rewritten in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
