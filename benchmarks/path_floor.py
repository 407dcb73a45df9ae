"""The latency floor of a point's path through four processes: what DDS, the wake-ups and the GIL cost
on this machine when the nodes do nothing else.

    python benchmarks/path_floor.py [--seconds 40] [--rate 10] [--work-ms decoder=0.3,copilot=0.3,sim=0.45]
        [--tick-ms 2.0] [--priority 40] [--out benchmarks/results]

Four processes stand in for the graph's data path, source -> decoder -> copilot -> simulator, each an rclpy
node on bci_common's executor, the graph's QoS and loopback Fast DDS profile, and the graph's SCHED_FIFO
priorities (``pipeline.node_specs.PRIORITY_OFFSETS`` above --priority; 0: time-shared). The source
publishes a stamped message --rate times a second (10: a window every 50 samples at 500 Hz), each at a
random point of its period (a window's end has no fixed phase against the simulator's tick); each stage
takes it and passes it on; the simulator's pass-on (its work done) ends the path. Measured in five steps, each adding
one part of what the graph's nodes do:

- ``bare``: each stage republishes from its subscription callback;
- ``handoff``: the decoder and the copilot hand the message to a worker thread that publishes (as the
  nodes do: inference and judging run beside the executor);
- ``hot work``: each stage also computes for --work-ms before passing it on (a busy loop: the time the
  decoder's inference, the copilot's judging and the simulator's IK take on a warm CPU, their floor);
- ``physics tick``: the simulator also steps for --tick-ms every 10 ms in its executor (its physics), and
  a point that comes meanwhile waits for the tick's end;
- ``taken in the tick``: the same tick, looking for a waiting point every 50 us and passing it on from
  inside the tick, as the simulator node does between two physics steps.

The p99 of the last step is the floor under the graph's 1x p99 from a window's last sample to the joint
command, less the window's own cut and the copy of the samples: what is left on this machine with every
node's compute as fast as on a warm CPU. Only less compute, or fewer processes on the path, gets below it.
Prints a JSON object and a table; writes path_floor.json and .png into --out.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import queue
import shlex
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
STAGES = ("source", "decoder", "copilot", "sim")
STEPS = ("bare", "handoff", "hot work", "physics tick", "taken in the tick")
TICKS = STEPS[3:]
WARMUP = 20  # messages dropped at the start (discovery settling, first allocations)


def _busy(ms: float) -> None:
    end = time.perf_counter() + ms / 1e3
    while time.perf_counter() < end:
        pass


def _stage(name: str, index: int, step: str, args: dict, out) -> None:
    """One process of the path: takes ``path/hop<index-1>`` (the source: its own thread), passes it on as
    ``path/hop<index>``; the last stage puts each message's times on ``out``."""
    import threading

    from bci_common import realtime
    from bci_common.node import _SWITCH_INTERVAL_S, make_executor
    from bci_common.qos import RESULT_QOS, RESULT_SUB_QOS

    sys.setswitchinterval(_SWITCH_INTERVAL_S)
    held, how = realtime.apply_priority(args["priorities"][name])
    import rclpy
    from std_msgs.msg import Int64MultiArray

    rclpy.init()
    node = rclpy.create_node(f"path_floor_{name}")
    last = index == len(STAGES) - 1
    pub = None if last else node.create_publisher(Int64MultiArray, f"path/hop{index}", RESULT_QOS)
    work_ms = args["work_ms"].get(name, 0.0) if step in ("hot work", *TICKS) else 0.0
    clock = time.monotonic_ns

    def pass_on(msg) -> None:
        if work_ms:
            _busy(work_ms)
        msg.data.append(clock())
        if last:
            out.put(list(msg.data))
        else:
            pub.publish(msg)

    handoff = step != "bare" and name in ("decoder", "copilot")
    if handoff:
        jobs: queue.SimpleQueue = queue.SimpleQueue()

        def worker() -> None:
            while True:
                msg = jobs.get()
                if msg is None:
                    return
                pass_on(msg)

        threading.Thread(target=worker, name=f"{name}-worker", daemon=True).start()

    def take(msg) -> None:
        msg.data.append(clock())
        if handoff:
            jobs.put(msg)
        else:
            pass_on(msg)

    sub = node.create_subscription(Int64MultiArray, f"path/hop{index - 1}", take, RESULT_SUB_QOS) if index else None
    if name == "sim" and step == "physics tick":
        node.create_timer(0.010, lambda: _busy(args["tick_ms"]))
    if name == "sim" and step == "taken in the tick":
        def tick() -> None:
            end = time.perf_counter() + args["tick_ms"] / 1e3
            while time.perf_counter() < end:
                _busy(0.05)
                info = sub.handle.take_message(sub.msg_type, sub.raw)
                if info is not None:
                    take(info[0])

        node.create_timer(0.010, tick)
    ex = make_executor()
    ex.add_node(node)
    if name == "source":
        total = WARMUP + int(args["seconds"] * args["rate"])

        def publish_all() -> None:
            # each message at a random point of its period: a window's end has no fixed phase against the
            # simulator's 10 ms tick (the replay's chunks, the windows' step and the tick all differ), so
            # the floor counts the points that come while a tick runs as often as the graph meets them
            import random

            rng = random.Random(0)
            period = 1.0 / args["rate"]
            t0 = time.monotonic() + args["settle_s"]
            for k in range(total):
                time.sleep(max(0.0, t0 + (k + rng.random()) * period - time.monotonic()))
                m = Int64MultiArray()
                m.data = [clock()]
                pub.publish(m)
            out.put(None)

        threading.Thread(target=publish_all, name="source-publisher", daemon=True).start()
    out.put(("held", name, held, how)) if index == 0 else None
    try:
        ex.spin()
    except BaseException:  # terminated by the parent
        pass


def measure(step: str, args: dict) -> dict:
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    procs = [ctx.Process(target=_stage, args=(n, i, step, args, out), daemon=True) for i, n in enumerate(STAGES)]
    for p in reversed(procs):  # the downstream stages first, as the runner starts them
        p.start()
    rows, held = [], None
    deadline = time.monotonic() + args["settle_s"] + args["seconds"] + 60
    while time.monotonic() < deadline:
        try:
            item = out.get(timeout=5)
        except queue.Empty:
            continue
        if item is None:
            time.sleep(1.0)  # the last messages on their way
            while not out.empty():
                item = out.get()
                if isinstance(item, list):
                    rows.append(item)
            break
        if isinstance(item, tuple):
            held = item
        else:
            rows.append(item)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(5)
    rows = [r for r in rows if len(r) == 1 + 2 * (len(STAGES) - 1)][WARMUP:]
    return summarise(step, rows, held)


def _pct(values, q) -> float:
    import numpy as np

    return float(np.percentile(values, q)) if len(values) else float("nan")


def summarise(step: str, rows: list[list[int]], held) -> dict:
    """Per message: published t0, then (taken, passed on) at each stage; the path is the last pass-on."""
    import numpy as np

    a = np.asarray(rows, dtype=np.int64).reshape(len(rows), -1) if rows else np.zeros((0, 7), np.int64)
    ms = lambda x: x / 1e6  # noqa: E731
    path = ms(a[:, -1] - a[:, 0])
    hops = {}
    prev = a[:, 0]
    for i, name in enumerate(STAGES[1:]):
        taken, passed = a[:, 1 + 2 * i], a[:, 2 + 2 * i]
        hops[f"-> {name}"] = ms(taken - prev)
        hops[f"{name} work"] = ms(passed - taken)
        prev = passed
    return dict(step=step, messages=len(rows), scheduling=held[3] if held else "unknown",
                path_p50_ms=_pct(path, 50), path_p99_ms=_pct(path, 99), path_max_ms=float(path.max()) if len(path) else None,
                hops={k: dict(p50_ms=_pct(v, 50), p99_ms=_pct(v, 99)) for k, v in hops.items()})


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = result["steps"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    x = range(len(steps))
    ax.bar([i - 0.2 for i in x], [s["path_p50_ms"] for s in steps], 0.4, label="p50")
    ax.bar([i + 0.2 for i in x], [s["path_p99_ms"] for s in steps], 0.4, label="p99")
    ax.axhline(5.0, color="k", lw=0.8, ls="--", label="5 ms")
    ax.set_xticks(list(x), [s["step"].replace(", ", ",\n") for s in steps], fontsize=8)
    ax.set_ylabel("source publish -> simulator, ms")
    ax.set_title(f"Path floor, four processes, {result['meta']['rate_hz']:g} Hz ({result['meta']['machine']})", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_work(text: str) -> dict[str, float]:
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, _, value = item.partition("=")
        if name not in STAGES[1:]:
            raise SystemExit(f"--work-ms: unknown stage {name!r}; expected one of {', '.join(STAGES[1:])}")
        out[name] = float(value)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="measured seconds per step")
    ap.add_argument("--rate", type=float, default=10.0, help="messages a second (a 1x replay's windows)")
    ap.add_argument("--work-ms", default="decoder=0.3,copilot=0.3,sim=0.45",
                    help="each stage's compute in the last two steps, ms")
    ap.add_argument("--tick-ms", type=float, default=2.0, help="the simulator's physics tick every 10 ms, ms")
    ap.add_argument("--priority", type=int, default=40, help="the source's SCHED_FIFO priority (0: time-shared)")
    ap.add_argument("--steps", default=",".join(STEPS), help="which steps, comma-separated")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args(argv)

    from pipeline.network import apply_environment, discovery_environment, loopback_profile_xml
    from pipeline.node_specs import PRIORITY_OFFSETS

    steps = [s.strip() for s in args.steps.split(",") if s.strip()]
    bad = [s for s in steps if s not in STEPS]
    if bad:
        raise SystemExit(f"--steps: unknown {bad}; expected some of {', '.join(STEPS)}")
    tmp = Path(tempfile.mkdtemp(prefix="path_floor_"))
    (tmp / "loopback.xml").write_text(loopback_profile_xml())
    apply_environment(discovery_environment("localhost", [], tmp / "loopback.xml"))
    os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 90))
    prios = {n: (min(99, args.priority + PRIORITY_OFFSETS[n]) if args.priority else 0) for n in STAGES}
    shared = dict(seconds=args.seconds, rate=args.rate, work_ms=parse_work(args.work_ms), tick_ms=args.tick_ms,
                  priorities=prios, settle_s=3.0)
    results = []
    for i, step in enumerate(steps, 1):
        print(f"[{i}/{len(steps)}] {step}: {args.seconds:g} s at {args.rate:g} Hz ...", flush=True)
        r = measure(step, shared)
        print(f"    {r['messages']} messages, p50 {r['path_p50_ms']:.2f} ms, p99 {r['path_p99_ms']:.2f} ms "
              f"({r['scheduling']})", flush=True)
        results.append(r)
    command = " ".join(["python benchmarks/path_floor.py", *map(shlex.quote, sys.argv[1:] if argv is None else argv)])
    result = dict(meta=dict(machine=platform.node(), command=command, cpus=len(os.sched_getaffinity(0)),
                            date=time.strftime("%Y-%m-%d %H:%M"), rate_hz=args.rate, seconds=args.seconds,
                            work_ms=shared["work_ms"], tick_ms=args.tick_ms, priorities=prios),
                  steps=results)
    print(json.dumps(result, indent=1))
    hop_names = list(results[0]["hops"]) if results else []
    print(f"\n{'step':<13} {'msgs':>5} {'path p50':>9} {'p99':>6}  " + "  ".join(f"{h:>14}" for h in hop_names))
    for r in results:
        cells = "  ".join(f"{r['hops'][h]['p50_ms']:>6.2f}/{r['hops'][h]['p99_ms']:<7.2f}" for h in hop_names)
        print(f"{r['step']:<13} {r['messages']:>5} {r['path_p50_ms']:>9.2f} {r['path_p99_ms']:>6.2f}  {cells}")
    print("(hops: p50/p99 ms)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "path_floor.json").write_text(json.dumps(result, indent=1) + "\n")
    if results:
        plot(result, out / "path_floor.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
