"""What the executor costs: bci_common's LeanExecutor against rclpy's SingleThreadedExecutor.

    python benchmarks/executor_benchmark.py [--seconds 8] [--rounds 2] [--graph-rounds 3] [--lifts 1-6]
        [--fast-lifts 1-12] [--graph-speeds 1,50] [--out benchmarks/results]

Micro: a node shaped like the graph's (five subscriptions, three publishers, a 100 Hz and a 1 Hz timer,
rclpy's parameter services) takes 32-channel frames from a publisher in another process at --rate Hz; its
process CPU over --seconds, per callback and per wake-up, under each executor, the two alternating
--rounds times (a shared VM's speed drifts; alternating keeps the comparison fair).
Graph (--graph-rounds > 0): run_pipeline.py with every node at each of --graph-speeds (--lifts at 1x,
--fast-lifts above it), under
BCI_EXECUTOR=rclpy and BCI_EXECUTOR=lean alternately: CPU of the four nodes and of the monitor, latency
from a window's last sample to the joint command (p50/p99), and points unmatched.
Prints a JSON object and a table; writes executor_benchmark.json and .png into --out.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
KINDS = ("rclpy", "lean")


def _publisher(rate_hz: float, seconds: float, domain: str) -> None:
    os.environ["ROS_DOMAIN_ID"] = domain
    import rclpy
    from std_msgs.msg import Float32MultiArray

    rclpy.init()
    node = rclpy.create_node("executor_benchmark_source")
    pub = node.create_publisher(Float32MultiArray, "frames", 50)
    msg = Float32MultiArray()
    msg.data = [0.0] * (32 * 10)  # one 20 ms EEG chunk
    t0, k = time.monotonic(), 0
    while time.monotonic() - t0 < seconds:
        k += 1
        pub.publish(msg)
        time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))
    node.destroy_node()
    rclpy.shutdown()


def micro(kind: str, rate_hz: float, seconds: float) -> dict:
    """One measurement: the receiving node under ``kind``, the publisher in a child process."""
    import rclpy
    from std_msgs.msg import Float32MultiArray, String

    from bci_common.node import make_executor

    domain = str(os.environ.get("ROS_DOMAIN_ID", "93"))
    child = mp.get_context("spawn").Process(target=_publisher, args=(rate_hz, seconds + 4.0, domain))
    child.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("executor_benchmark_node", context=ctx)
    taken, ticks = [0], [0]
    node.create_subscription(Float32MultiArray, "frames", lambda m: taken.__setitem__(0, taken[0] + 1), 50)
    for topic in ("a", "b", "c", "d"):
        node.create_subscription(String, topic, lambda m: None, 10)
    for topic in ("p", "q", "r"):
        node.create_publisher(String, topic, 10)
    node.create_timer(0.01, lambda: ticks.__setitem__(0, ticks[0] + 1))
    node.create_timer(1.0, lambda: None)
    ex = make_executor(kind, context=ctx)
    ex.add_node(node)
    warm = time.monotonic() + 2.0
    while time.monotonic() < warm:
        ex.spin_once(0.1)
    c0, n0, k0, w0 = time.process_time(), taken[0], ticks[0], getattr(ex, "wakeups", 0)
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        ex.spin_once(0.1)
    cpu_s = time.process_time() - c0
    wall_s = time.monotonic() - t0
    n, k = taken[0] - n0, ticks[0] - k0
    wakeups = getattr(ex, "wakeups", 0) - w0 if kind == "lean" else None
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    child.join(15)
    return dict(kind=kind, seconds=wall_s, messages=n, timer_ticks=k, cpu_pct=100 * cpu_s / wall_s,
                cpu_ms_per_callback=1e3 * cpu_s / max(1, n + k), wakeups=wakeups)


def graph(kind: str, speed: float, lifts: str, out: Path) -> dict:
    from pipeline_benchmark import figures, run_graph

    os.environ["BCI_EXECUTOR"] = kind
    try:
        rep = run_graph(["--lifts", lifts, "--speed", f"{speed:g}"], out, 3600)
    finally:
        os.environ.pop("BCI_EXECUTOR", None)
    f = figures(rep, speed)
    cpu = f["cpu_mean_pct"]
    return dict(kind=kind, speed=speed, lifts=lifts, nodes_cpu_pct=sum(cpu.get(n, 0.0) for n in ("source", "decoder", "copilot",
                                                                                                 "sim")),
                monitor_cpu_pct=cpu.get("monitor"), cpu_mean_pct=cpu, command_p50_ms=f["command_p50_ms"],
                command_p99_ms=f["command_p99_ms"], copilot_unmatched=f["copilot_unmatched"],
                windows=f"{f['windows_decoded']}/{f['windows_expected']}", lossless=f["lossless"])


def _median(rows, key):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--rate", type=float, default=200.0, help="Hz, frames sent to the micro node")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--graph-rounds", type=int, default=0)
    ap.add_argument("--graph-speeds", default="1,50")
    ap.add_argument("--lifts", default="1-6", help="lifts replayed at 1x and below")
    ap.add_argument("--fast-lifts", default="1-12", help="lifts replayed above 1x")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args(argv)
    from pipeline_benchmark import machine_reference_ms

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "93")
    ref_before = machine_reference_ms()
    micro_rows = []
    for r in range(args.rounds):
        for kind in KINDS:
            print(f"[micro {r + 1}/{args.rounds}] {kind} ...", flush=True)
            micro_rows.append(micro(kind, args.rate, args.seconds))
    graph_rows = []
    speeds = [float(s) for s in args.graph_speeds.split(",")] if args.graph_rounds else []
    for sp in speeds:
        for r in range(args.graph_rounds):
            for kind in KINDS:
                print(f"[graph {sp:g}x {r + 1}/{args.graph_rounds}] {kind} ...", flush=True)
                lifts = args.lifts if sp <= 1 else args.fast_lifts
                graph_rows.append(graph(kind, sp, lifts, args.out / "executor_benchmark_runs" / f"{kind}_{sp:g}_{r}"))
    ref_after = machine_reference_ms()
    summary = {kind: dict(cpu_ms_per_callback=_median([m for m in micro_rows if m["kind"] == kind], "cpu_ms_per_callback"),
                          cpu_pct=_median([m for m in micro_rows if m["kind"] == kind], "cpu_pct")) for kind in KINDS}
    for sp in speeds:
        for kind in KINDS:
            rows = [g for g in graph_rows if g["kind"] == kind and g["speed"] == sp]
            summary[kind][f"graph_{sp:g}x"] = {k: _median(rows, k) for k in
                                               ("nodes_cpu_pct", "monitor_cpu_pct", "command_p50_ms", "command_p99_ms",
                                                "copilot_unmatched")}
    out = dict(meta=dict(machine=platform.processor() or platform.machine(), cpus=os.cpu_count(),
                         python=platform.python_version(), when=time.strftime("%Y-%m-%d %H:%M"),
                         machine_reference_ms=dict(before=ref_before, after=ref_after), rate_hz=args.rate,
                         seconds=args.seconds, lifts=args.lifts, fast_lifts=args.fast_lifts),
               micro=micro_rows, graph=graph_rows, summary=summary)
    print(json.dumps(out, indent=1))
    print(f"\nmicro: a node with 5 subscriptions, 3 publishers, 2 timers; {args.rate:g} frames/s and a 100 Hz timer")
    print(f"{'executor':<10}{'CPU %':>8}{'ms CPU / callback':>19}{'wake-ups':>10}")
    for m in micro_rows:
        wakeups = m['wakeups'] if m['wakeups'] is not None else '-'
        print(f"{m['kind']:<10}{m['cpu_pct']:>8.1f}{m['cpu_ms_per_callback']:>19.3f}{wakeups:>10}")
    if graph_rows:
        print(f"\ngraph (lifts {args.lifts} at 1x, {args.fast_lifts} above): CPU % of one core, latency from a window's "
              "last sample to the joint command")
        print(f"{'speed':>6} {'executor':<9}{'nodes CPU':>10}{'monitor':>9}{'command p50/p99 ms':>20}"
              f"{'unmatched':>10}{'windows':>12}")
        for g in graph_rows:
            print(f"{g['speed']:>6g} {g['kind']:<9}{g['nodes_cpu_pct']:>10.1f}{g['monitor_cpu_pct'] or 0:>9.1f}"
                  f"{g['command_p50_ms']:>11.1f}/{g['command_p99_ms']:<8.1f}{g['copilot_unmatched']!s:>10}{g['windows']:>12}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "executor_benchmark.json").write_text(json.dumps(out, indent=1))
    plot(out, args.out / "executor_benchmark.png")
    print(f"\nwrote {args.out / 'executor_benchmark.json'} and .png")
    return 0


def plot(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    graph_rows = out["graph"]
    speeds = sorted({g["speed"] for g in graph_rows})
    fig, axes = plt.subplots(1, 1 + 2 * bool(speeds), figsize=(4 + 7 * bool(speeds), 3.6))
    axes = list(axes) if speeds else [axes]
    a = axes[0]
    for i, kind in enumerate(KINDS):
        vals = [m["cpu_ms_per_callback"] for m in out["micro"] if m["kind"] == kind]
        a.bar([i], [statistics.median(vals)], color=f"C{i}")
        a.plot([i] * len(vals), vals, "k.")
    a.set_xticks(range(len(KINDS)), KINDS)
    a.set_ylabel("ms of CPU per callback")
    a.set_title("micro (one node)", fontsize=9)
    if speeds:
        for ax, key, label in ((axes[1], "nodes_cpu_pct", "CPU of the four nodes, % of a core"),
                               (axes[2], "command_p99_ms", "-> joint command p99, ms")):
            for i, kind in enumerate(KINDS):
                xs, ys = [], []
                for j, sp in enumerate(speeds):
                    for g in graph_rows:
                        if g["kind"] == kind and g["speed"] == sp:
                            xs.append(j + (i - 0.5) * 0.3)
                            ys.append(g[key])
                ax.plot(xs, ys, "o", color=f"C{i}", label=kind)
            ax.set_xticks(range(len(speeds)), [f"{s:g}x" for s in speeds])
            ax.set_yscale("log" if key.endswith("ms") else "linear")
            ax.set_title(label, fontsize=9)
            ax.legend(fontsize=8)
    ref = out["meta"]["machine_reference_ms"]
    fig.suptitle(f"executor: rclpy's against LeanExecutor ({out['meta']['cpus']} CPUs, machine reference "
                 f"{ref['before']} -> {ref['after']} ms, {out['meta']['when']})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
