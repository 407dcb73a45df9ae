"""One host against two: end-to-end latency, and what a 2 s cut of the link costs.

    sudo python benchmarks/hosts_benchmark.py [--lifts 1] [--speed 1] [--out benchmarks/results]

Three runs of run_pipeline.py on the embedded stand-in (without the simulator), each at the given speed:

1. one host: the whole graph on this machine (the default, loopback only);
2. two hosts: the source in one network namespace, decoder and copilot with the monitor in another,
   joined by a veth pair (addresses of 198.18.0.0/24), with --network;
3. as 2, with the link cut for 2 s a few seconds into the stream (link down, then up).

From each run's report: latency p50/p99 from the source's publication of a window's last sample to the
decoded point and to the verdict, windows expected/decoded, samples lost, and for the cut the longest
pause of /eeg/raw at the monitor and how long after the link came back the stream resumed. Needs root
(ip netns); prints a JSON object and a table and writes hosts_benchmark.json and hosts_benchmark.png.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "multihost"))

from netns_hosts import TwoHosts, why_not_available  # noqa: E402


def _run(args, env, host=None, on_line=None, timeout_s=600.0):
    argv = [sys.executable, str(ROOT / "run_pipeline.py"), *args]
    if host is not None:
        argv = host.argv(argv)
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
    lines = []

    def read():
        for line in proc.stdout:
            lines.append(line)
            if on_line is not None:
                on_line(line)

    t = threading.Thread(target=read, daemon=True)
    t.start()
    return proc, lines, t


def _figures(report_path: Path) -> dict:
    rep = json.loads(report_path.read_text())
    c, lat, lo = rep["counts"], rep["latency"], rep["losses"]
    return dict(windows_expected=c["windows_expected"], windows_decoded=c["windows_decoded"], verdicts=c["verdicts"],
                decoded_p50_ms=lat["source_to_decoder"]["p50_ms"], decoded_p99_ms=lat["source_to_decoder"]["p99_ms"],
                verdict_p50_ms=lat["source_to_copilot"]["p50_ms"], verdict_p99_ms=lat["source_to_copilot"]["p99_ms"],
                samples_lost=lo["eeg_samples_lost"], gaps=lo["gaps_seen_by_monitor"],
                longest_pause_s=rep["stream"]["longest_silence_s"],
                pause_ended_wall_s=rep["stream"]["longest_silence_ended_wall_s"], exit_code=rep["exit_code"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lifts", default="1")
    ap.add_argument("--speed", default="1")
    ap.add_argument("--cut-s", type=float, default=2.0)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args(argv)
    why = why_not_available()
    if why:
        print(f"hosts_benchmark: {why}", file=sys.stderr)
        return 2
    work = args.out / "hosts_benchmark_runs"
    work.mkdir(parents=True, exist_ok=True)
    common = ["--lifts", args.lifts, "--speed", args.speed, "--no-sim"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    results = {}

    # 1. one host
    domain = str(random.Random(time.time_ns()).randint(1, 101))
    proc, lines, t = _run([*common, "--domain-id", domain, "--out", str(work / "one")], env)
    proc.wait(timeout=900)
    t.join(5)
    results["one_host"] = _figures(work / "one" / "report.json")

    # 2. and 3. two hosts, without and with a cut
    for label, cut in (("two_hosts", False), ("two_hosts_cut", True)):
        domain = str(random.Random(time.time_ns()).randint(1, 101))
        net = ["--domain-id", domain, "--network"]
        started = threading.Event()
        with TwoHosts() as hosts:
            src, _, ts = _run([*common, *net, "--nodes", "source", "--no-monitor", "--out", str(work / f"{label}_a")],
                              env, hosts.a)
            rest, rest_lines, tr = _run([*common, *net, "--nodes", "decoder,copilot", "--out",
                                         str(work / f"{label}_b")], env, hosts.b,
                                        on_line=lambda ln: "/eeg_source/start: started" in ln and started.set())
            cut_at = restored_at = None
            if cut:
                if not started.wait(600):
                    raise SystemExit("the two-host graph did not start:\n" + "".join(rest_lines[-40:]))
                time.sleep(3.0)
                hosts.set_link(False)
                cut_at = time.time()
                time.sleep(args.cut_s)
                hosts.set_link(True)
                restored_at = time.time()
            rest.wait(timeout=900)
            src.wait(timeout=120)
            tr.join(5)
            ts.join(5)
        fig = _figures(work / f"{label}_b" / "report.json")
        if cut:
            fig["cut_s"] = restored_at - cut_at
            fig["resumed_after_restore_s"] = fig["pause_ended_wall_s"] - restored_at
        results[label] = fig

    meta = dict(machine=platform.node(), cpus=os.cpu_count(), load_1min=os.getloadavg()[0], lifts=args.lifts,
                speed=args.speed)
    out = dict(meta=meta, results=results)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "hosts_benchmark.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    print(f"\n{'run':<16}{'windows':>10}{'decoded p50':>13}{'p99 ms':>9}{'verdict p50':>13}{'p99 ms':>9}"
          f"{'lost':>7}{'pause s':>9}{'resume s':>10}")
    for k, r in results.items():
        print(f"{k:<16}{r['windows_decoded']:>5}/{r['windows_expected']:<4}{r['decoded_p50_ms']:>13.1f}"
              f"{r['decoded_p99_ms']:>9.1f}{r['verdict_p50_ms']:>13.1f}{r['verdict_p99_ms']:>9.1f}"
              f"{r['samples_lost']:>7}{r['longest_pause_s']:>9.2f}"
              f"{r.get('resumed_after_restore_s', float('nan')):>10.2f}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.5))
        names = list(results)
        x = range(len(names))
        ax.bar([i - 0.2 for i in x], [results[n]["decoded_p50_ms"] for n in names], 0.4, label="p50")
        ax.bar([i + 0.2 for i in x], [results[n]["decoded_p99_ms"] for n in names], 0.4, label="p99")
        ax.set_xticks(list(x), names)
        ax.set_ylabel("window's last sample -> decoded (ms)")
        ax.set_title(f"latency, one host vs two (load {meta['load_1min']:.1f} on {meta['cpus']} CPUs)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / "hosts_benchmark.png", dpi=110)
    except Exception as e:
        print(f"no plot: {e}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
