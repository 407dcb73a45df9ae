"""The whole graph against the replay speed, and over an hour: what is lost, how late, at what cost.

    python benchmarks/pipeline_benchmark.py [--speeds 1,5,10,20,50,100] [--lifts 1-12] [--repeat 5 [--repeat-speeds 1]]
                                            [--whole | --whole-speeds 5,10,20]
    python benchmarks/pipeline_benchmark.py --soak-minutes 60

Sweep: one run of run_pipeline.py per speed factor on the embedded stand-in, every node running (source,
decoder, copilot, simulator, and the monitor), each reported by the run itself (report.json): windows
expected and decoded, points judged and unmatched, samples lost, latency from the source's publication
of a window's last sample to the decoded point, the verdict and the joint command (p50/p99), the
per-hop breakdown, and mean CPU (% of one core) of every node. With --repeat N each speed runs N times and
its row is the run with the median p99 to the joint command, every run's latencies beside it (a shared
VM's p99 swings from run to run). The lossless maximum is the highest speed
at which every window was decoded and every point judged with its window. With --whole the whole
stand-in (every series and lift of the participant) then goes through the graph at that speed; with
--whole-speeds at each of those speeds, which finds the sustained lossless maximum (the twelve lifts fit
in the nodes' buffers at any speed; the whole stand-in, 20 minutes of recording, does not). Each row also
gives the arm's clock, its real-time factor over the run, the share of simulated time with physics, and
the targets' lead (due time minus the arm's time when planned, p50: positive = on time).

Soak: the replay looping (source.repeat 0) at 1x for the given minutes; the RSS of every node over its
first and last ten minutes (mean), their ratio, and the simulator's bounded state (its diagnostics).

Both record the machine's speed before and after (the default decoder network's forward pass on one
window, one thread: a shared VM's speed drifts, and rows measured at different reference speeds do not
compare), and the CPUs' steal time over each run (/proc/stat: the share of the time the hypervisor gave the
virtual CPUs to others, which the VM's own load does not show; the soak also every 10 s, plotted beside
the latency to the verdict over the hour from the run's hops.csv). Prints a JSON object and a table; writes
pipeline_benchmark.json (or pipeline_soak.json) and a PNG into --out. Timings depend on the machine and its
load: the JSON records both.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODES = ("source", "decoder", "copilot", "sim")
CPU_COLUMNS = NODES + ("monitor",)  # the runner's own process (the monitor node and the supervision) as well


def cpu_times(stat_text: str | None = None) -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs from /proc/stat's first line (or the given text); None where the
    kernel does not say (not Linux, or no steal column)."""
    try:
        text = stat_text if stat_text is not None else Path("/proc/stat").read_text()
    except OSError:
        return None
    fields = text.splitlines()[0].split() if text else []
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    vals = [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal (guest is in user)
    return vals[7], sum(vals)


def steal_pct(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """The share of the CPUs' time the hypervisor gave to others between two cpu_times() readings, in %:
    what a VM's own load figures do not show, and what makes the same code's latency swing from hour to hour."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return 100.0 * (after[0] - before[0]) / (after[1] - before[1])


class StealSampler:
    """Samples the CPUs' steal time every period_s in a thread while a run goes on: its timeline
    ([minutes, %] per period) and the mean over the run."""

    def __init__(self, period_s: float = 10.0):
        import threading

        self.period_s, self.timeline = period_s, []
        self._stop = threading.Event()
        self._t0, self._first = time.monotonic(), cpu_times()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last = self._first
        while not self._stop.wait(self.period_s):
            now = cpu_times()
            pct = steal_pct(last, now)
            if pct is not None:
                self.timeline.append([round((time.monotonic() - self._t0) / 60, 3), round(pct, 2)])
            last = now

    def stop(self) -> float | None:
        self._stop.set()
        self._thread.join(timeout=5)
        return steal_pct(self._first, cpu_times())


def run_graph(args: list[str], out: Path, timeout_s: float) -> dict:
    """One run of run_pipeline.py; its report (with the command's exit code and wall time, and the CPUs'
    steal time over the run)."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, str(ROOT / "run_pipeline.py"), *args, "--out", str(out)]
    t0 = time.monotonic()
    steal = StealSampler()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                           env=dict(os.environ, PYTHONUNBUFFERED="1"))
    finally:
        steal_mean = steal.stop()
    (out / "stdout.txt").write_text(r.stdout + r.stderr)
    rp = out / "report.json"
    if not rp.exists():
        raise SystemExit(f"{' '.join(cmd)} wrote no report (exit {r.returncode}):\n{(r.stdout + r.stderr)[-3000:]}")
    rep = json.loads(rp.read_text())
    rep["_command_exit"], rep["_command_wall_s"] = r.returncode, time.monotonic() - t0
    rep["_steal_pct"], rep["_steal_timeline"] = steal_mean, steal.timeline
    return rep


def figures(rep: dict, speed: float) -> dict:
    c, lat, lo = rep["counts"], rep["latency"], rep["losses"]
    br = lat.get("breakdown") or {}
    res = rep.get("resources") or {}
    exp, dec = c["windows_expected"], c["windows_decoded"]
    unmatched = lo.get("copilot_unmatched")
    unmatched = int(float(unmatched)) if unmatched not in (None, "n/a") else None
    lossless = bool(exp) and dec == exp and c["verdicts"] == dec and unmatched == 0 and not lo["eeg_samples_lost"]
    return dict(
        speed=speed, exit_code=rep["_command_exit"], wall_s=rep["_command_wall_s"], run_wall_s=rep["wall_time_s"],
        cpu_steal_pct=rep.get("_steal_pct"),
        eeg_samples=c["eeg_samples"], windows_expected=exp, windows_decoded=dec,
        windows_lost=(exp - dec) if exp is not None else None, verdicts=c["verdicts"], copilot_unmatched=unmatched,
        eeg_samples_lost=lo["eeg_samples_lost"], lossless=lossless,
        decoded_p50_ms=lat["source_to_decoder"]["p50_ms"], decoded_p99_ms=lat["source_to_decoder"]["p99_ms"],
        verdict_p50_ms=lat["source_to_copilot"]["p50_ms"], verdict_p99_ms=lat["source_to_copilot"]["p99_ms"],
        command_p50_ms=lat["source_to_joint_command"]["p50_ms"], command_p99_ms=lat["source_to_joint_command"]["p99_ms"],
        breakdown={k: dict(p50_ms=v.get("p50_ms"), p99_ms=v.get("p99_ms")) for k, v in br.items() if isinstance(v, dict)},
        max_batch=dict(decoder=br.get("decoder_max_batch"), copilot=br.get("copilot_max_batch")),
        cpu_mean_pct={n: res[n]["cpu_mean_pct"] for n in CPU_COLUMNS if n in res},
        real_time_factor=rep["arm"].get("real_time_factor"), arm_clock=rep["arm"].get("clock"),
        physics_fraction=rep["arm"].get("physics_fraction"),
        tracking_error_end_cm=rep["arm"].get("tracking_error_cm"),
        target_lead_p50_s=rep["arm"].get("target_lead_p50_s"),
        scheduling=(rep.get("scheduling") or {}).get("nodes"))


#: The latencies whose every run a repeated sweep keeps beside the median run's.
REPEATED = ("decoded_p50_ms", "decoded_p99_ms", "verdict_p50_ms", "verdict_p99_ms", "command_p50_ms", "command_p99_ms")


def median_run(runs: list[dict]) -> dict:
    """The figures of several runs at one speed as one row: the run whose p99 to the joint command is the
    median (the lower one of an even count), every run's latencies beside it (``runs``, each key's list),
    and lossless only where every run was."""
    if len(runs) == 1:
        return runs[0]
    keyed = sorted(runs, key=lambda r: (r["command_p99_ms"] is None, r["command_p99_ms"] or 0.0))
    row = dict(keyed[(len(keyed) - 1) // 2])
    row["repeats"] = len(runs)
    row["runs"] = {k: [r[k] for r in runs] for k in REPEATED + ("copilot_unmatched", "lossless", "cpu_steal_pct")}
    row["lossless"] = all(r["lossless"] for r in runs)
    return row


def _fmt(v, spec="{:.1f}") -> str:
    try:
        return spec.format(float(v)) if v is not None and v == v else "n/a"
    except (TypeError, ValueError):
        return "n/a"


def print_sweep(rows: list[dict]) -> None:
    print(f"\n{'speed':>6}{'windows':>13}{'unmatched':>10}{'lost smp':>9}{'decoded p50/p99 ms':>21}"
          f"{'verdict p50/p99':>18}{'command p50/p99':>18}  CPU % src/dec/cop/sim/mon  steal %   arm: RTF, physics %, lead p50 s")
    for r in rows:
        cpu = "/".join(_fmt(r["cpu_mean_pct"].get(n), "{:.0f}") for n in CPU_COLUMNS)
        print(f"{_fmt(r['speed'], '{:g}'):>6}{r['windows_decoded']:>6}/{r['windows_expected'] or 0:<6}"
              f"{_fmt(r['copilot_unmatched'], '{:.0f}'):>10}{r['eeg_samples_lost']:>9}"
              f"{_fmt(r['decoded_p50_ms']):>11}/{_fmt(r['decoded_p99_ms']):<9}"
              f"{_fmt(r['verdict_p50_ms']):>9}/{_fmt(r['verdict_p99_ms']):<8}"
              f"{_fmt(r['command_p50_ms']):>9}/{_fmt(r['command_p99_ms']):<8}  {cpu:<19}"
              f"{_fmt(r.get('cpu_steal_pct')):>9}"
              f"   {_fmt(r.get('real_time_factor'), '{:.1f}')}, "
              f"{_fmt(100 * r['physics_fraction'] if r.get('physics_fraction') is not None else None, '{:.0f}')}, "
              f"{_fmt(r.get('target_lead_p50_s'), '{:.2f}')}"
              + ("" if r["lossless"] else "   (losses)"))


def plot_sweep(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sp = [max(r["speed"], 0.5) for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for key, label in (("decoded_p99_ms", "-> decoded p99"), ("verdict_p99_ms", "-> verdict p99"),
                       ("command_p99_ms", "-> joint command p99")):
        a.plot(sp, [r[key] for r in rows], "o-", label=label)
    a.set_xscale("log")
    a.set_yscale("log")
    a.set(xlabel="replay speed", ylabel="ms", title="latency from a window's last sample")
    a.legend(fontsize=8)
    b.plot(sp, [r["windows_lost"] or 0 for r in rows], "o-", label="windows lost")
    b.plot(sp, [r["copilot_unmatched"] or 0 for r in rows], "s-", label="points unmatched")
    b.plot(sp, [(r["windows_decoded"] or 0) - (r["verdicts"] or 0) for r in rows], "^-",
           label="decoded points without a verdict")
    b.set_xscale("log")
    b.set(xlabel="replay speed", title="losses")
    b.legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


_REFERENCE = """
import time, numpy as np, torch
torch.set_num_threads(1)
from bci_learning.models import DEFAULT_MODEL, build_model, model_config
m = build_model(**model_config(DEFAULT_MODEL, n_eeg_channels=32, n_samples=250, n_emg_channels=0)).eval()
x = torch.randn(1, 32, 250)
with torch.no_grad():
    for _ in range(30):
        m(x, None)
    t = []
    for _ in range(300):
        a = time.perf_counter(); m(x, None); t.append(time.perf_counter() - a)
print(float(np.percentile(t, 50)) * 1e3)
"""


def machine_reference_ms() -> float | None:
    """The machine's speed just now: the default decoder network's forward pass on one window, one thread,
    nothing else running (ms, median of 300). A shared VM's speed drifts (the same forward took 1.26 and
    2.04 ms on this one an hour apart): rows measured at different reference speeds do not compare."""
    r = subprocess.run([sys.executable, "-c", _REFERENCE], capture_output=True, text=True, timeout=300)
    try:
        return round(float(r.stdout.strip().splitlines()[-1]), 3)
    except (ValueError, IndexError):
        return None


def sweep(args) -> int:
    speeds = [float(s) for s in args.speeds.split(",")]
    reference_before = machine_reference_ms()
    print(f"machine reference (the decoder network on one window, one thread): {_fmt(reference_before, '{:.2f}')} ms",
          flush=True)
    work = args.out / "pipeline_benchmark_runs"
    rows = []
    repeated = set(speeds if args.repeat_speeds is None else [float(s) for s in args.repeat_speeds.split(",")])
    for i, sp in enumerate(speeds, 1):
        runs = []
        n_runs = args.repeat if sp in repeated else 1
        for k in range(1, n_runs + 1):
            print(f"[{i}/{len(speeds)}] speed {sp:g}, lifts {args.lifts}"
                  + (f", run {k}/{n_runs}" if n_runs > 1 else "") + " ...", flush=True)
            name = f"speed_{sp:g}" + (f"_run{k}" if n_runs > 1 else "")
            runs.append(figures(run_graph(["--lifts", args.lifts, "--speed", f"{sp:g}", *args.extra], work / name, 3600), sp))
            r = runs[-1]
            print(f"    {r['windows_decoded']}/{r['windows_expected']} windows, {r['copilot_unmatched']} unmatched, "
                  f"command p99 {_fmt(r['command_p99_ms'])} ms, run {r['run_wall_s']:.0f} s", flush=True)
        rows.append(median_run(runs))
    ok = [r["speed"] for r in rows if r["lossless"] and r["speed"] > 0]
    lossless_max = max(ok) if ok else None
    whole = None
    whole_rows = []
    whole_speeds = ([float(x) for x in args.whole_speeds.split(",")] if args.whole_speeds
                    else [lossless_max] if args.whole and lossless_max else [])
    for sp in whole_speeds:
        print(f"the whole stand-in (series {args.whole_series}, every lift) at {sp:g}x ...", flush=True)
        rep = run_graph(["--series", args.whole_series, "--lifts", "all", "--speed", f"{sp:g}", *args.extra],
                        work / f"whole_{sp:g}", 7200)
        whole_rows.append(figures(rep, sp))
        r = whole_rows[-1]
        print(f"    {r['windows_decoded']}/{r['windows_expected']} windows, {r['copilot_unmatched']} unmatched, "
              f"{r['windows_decoded'] - r['verdicts']} without verdict, run {r['run_wall_s']:.0f} s", flush=True)
    if whole_rows:
        whole = whole_rows[-1] if not args.whole_speeds else max(
            (r for r in whole_rows if r["lossless"]), key=lambda r: r["speed"], default=whole_rows[0])
    meta = dict(machine=platform.node(), cpus=os.cpu_count(), load_1min_after=os.getloadavg()[0],
                lifts=args.lifts, extra_args=args.extra, date=time.strftime("%Y-%m-%d %H:%M"),
                command=" ".join(["python", "benchmarks/pipeline_benchmark.py", *sys.argv[1:]]),
                reference_forward_ms_before=reference_before, reference_forward_ms_after=machine_reference_ms())
    whole_ok = [r["speed"] for r in whole_rows if r["lossless"]]
    out = dict(meta=meta, sweep=rows, lossless_max_speed=lossless_max, whole_standin=whole,
               whole_standin_runs=whole_rows, whole_standin_lossless_max_speed=max(whole_ok) if whole_ok else None)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "pipeline_benchmark.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    print_sweep(rows + whole_rows)
    print(f"machine reference before / after: {_fmt(reference_before, '{:.2f}')} / "
          f"{_fmt(meta['reference_forward_ms_after'], '{:.2f}')} ms (the decoder network on one window, one thread)")
    print(f"\nlossless maximum: {_fmt(lossless_max, '{:g}')}x (every window decoded, every point judged with its "
          f"window, no sample lost) on lifts {args.lifts}" + (
              f"; the whole stand-in at {whole['speed']:g}x: {whole['windows_decoded']}/{whole['windows_expected']} "
              f"windows, {whole['copilot_unmatched']} unmatched" if whole else ""))
    if args.whole_speeds:
        tried = ", ".join(_fmt(r["speed"], "{:g}") + "x" for r in whole_rows)
        print(f"the whole stand-in: lossless up to {_fmt(out['whole_standin_lossless_max_speed'], '{:g}')}x "
              f"(tried {tried})")
    for r in rows:
        if r.get("repeats"):
            print(f"{r['speed']:g}x over {r['repeats']} runs: p99 to the joint command "
                  + ", ".join(_fmt(v) for v in r["runs"]["command_p99_ms"])
                  + f" ms (median {_fmt(r['command_p99_ms'])})")
    first = rows[0]
    if first["breakdown"]:
        print(f"\nper hop at {first['speed']:g}x (p50 / p99 ms):")
        for k, v in first["breakdown"].items():
            print(f"  {k:<32}{_fmt(v['p50_ms'], '{:.2f}'):>9} /{_fmt(v['p99_ms'], '{:.2f}'):>9}")
    try:
        plot_sweep(rows, args.out / "pipeline_benchmark.png",
                   f"{meta['cpus']} CPUs, lifts {args.lifts}, every node; lossless up to {_fmt(lossless_max, '{:g}')}x")
    except Exception as e:
        print(f"no plot: {e}", file=sys.stderr)
    return 0


def latency_over_time(hops_csv: Path, bin_s: float = 120.0) -> list[list[float]]:
    """[minute, p50 ms, p99 ms] of last sample -> verdict per bin_s of the run, from a run's hops.csv
    (the source's publication and the copilot's, per verdict); [] where there is none."""
    import csv

    import numpy as np

    try:
        with open(hops_csv, newline="") as f:
            rows = [(int(r["source_publish_ns"]), int(r["copilot_publish_ns"])) for r in csv.DictReader(f)]
    except (OSError, KeyError, ValueError):
        return []
    a = np.array([r for r in rows if r[0] > 0 and r[1] > 0], dtype=np.int64).reshape(-1, 2)
    if not len(a):
        return []
    t = (a[:, 0] - a[0, 0]) / 1e9
    lat = (a[:, 1] - a[:, 0]) / 1e6
    out = []
    for b in range(int(t[-1] // bin_s) + 1):
        sel = lat[(t >= b * bin_s) & (t < (b + 1) * bin_s)]
        if len(sel):
            out.append([round((b + 0.5) * bin_s / 60, 2), round(float(np.percentile(sel, 50)), 2),
                        round(float(np.percentile(sel, 99)), 2)])
    return out


def soak_figures(rep: dict, minutes: float, hops_csv: Path, reference_before: float | None,
                 reference_after: float | None) -> dict:
    """The soak's JSON from its run's report: every process's RSS (the nodes' and the runner's own, the
    monitor) as the means over the first and the last ten minutes (a third of a shorter run), their
    growth, the simulator's bounded state, the steal time and the verdict's latency over the run."""
    window_s = min(600.0, minutes * 60 / 3)
    nodes = {}
    for name, r in (rep.get("resources") or {}).items():
        tl = r.get("rss_timeline_mib") or []
        if not tl or name not in CPU_COLUMNS:
            continue
        end = tl[-1][0]
        first = [m for t, m in tl if t <= tl[0][0] + window_s]
        last = [m for t, m in tl if t >= end - window_s]
        f, la = sum(first) / len(first), sum(last) / len(last)
        nodes[name] = dict(rss_first_mib=f, rss_last_mib=la, growth_pct=100 * (la - f) / f,
                           within_5pct=abs(la - f) <= 0.05 * f, rss_max_mib=r["rss_max_mib"], cpu_mean_pct=r["cpu_mean_pct"])
    sim = (rep.get("diagnostics") or {}).get("mujoco_sim_node", {})
    return dict(meta=dict(machine=platform.node(), cpus=os.cpu_count(), minutes=minutes, window_s=window_s,
                          date=time.strftime("%Y-%m-%d %H:%M"), reference_forward_ms_before=reference_before,
                          reference_forward_ms_after=reference_after),
                nodes=nodes, run=figures(rep, 1.0), sim_diagnostics=sim,
                cpu_steal_timeline=rep.get("_steal_timeline") or [],
                verdict_latency_by_minute=latency_over_time(hops_csv))


def soak(args) -> int:
    minutes = float(args.soak_minutes)
    reference_before = machine_reference_ms()
    print(f"soak: the replay looping at 1x for {minutes:g} min (every node; machine reference "
          f"{_fmt(reference_before, '{:.2f}')} ms) ...", flush=True)
    rep = run_graph(["--lifts", args.lifts, "--speed", "1", "--set", "source.repeat=0",
                     "--duration", f"{minutes * 60:g}", *args.extra], args.out / "pipeline_soak_run",
                    minutes * 60 + 900)
    out = soak_figures(rep, minutes, args.out / "pipeline_soak_run" / "hops.csv", reference_before,
                       machine_reference_ms())
    nodes = out["nodes"]
    window_s = out["meta"]["window_s"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "pipeline_soak.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    print(f"\n{'node':<10}{'RSS first MiB':>15}{'RSS last MiB':>14}{'growth %':>10}{'CPU %':>8}  "
          f"(means over the first and last {window_s / 60:g} min)")
    for n, v in nodes.items():
        print(f"{n:<10}{v['rss_first_mib']:>15.1f}{v['rss_last_mib']:>14.1f}{v['growth_pct']:>10.2f}"
              f"{v['cpu_mean_pct']:>8.1f}" + ("" if v["within_5pct"] else "   (over 5%)"))
    print(f"CPU steal time over the run: {_fmt(out['run'].get('cpu_steal_pct'))} %")
    try:
        plot_soak(rep, out, args.out / "pipeline_soak.png")
    except Exception as e:
        print(f"no plot: {e}", file=sys.stderr)
    return 0


def plot_soak(rep: dict, out: dict, path: Path) -> None:
    """Every node's RSS over the soak; below it, last sample -> verdict p50/p99 per two minutes and the
    CPUs' steal time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, lx) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for name, r in (rep.get("resources") or {}).items():
        tl = r.get("rss_timeline_mib") or []
        ax.plot([t / 60 for t, _ in tl], [m for _, m in tl], label=name)
    ax.set_ylabel("RSS MiB")
    ax.legend(fontsize=8)
    ax.set_title(f"soak at 1x, replay looping ({out['meta']['minutes']:g} min, {out['meta']['cpus']} CPUs, "
                 f"{out['meta']['date']})")
    bins = out.get("verdict_latency_by_minute") or []
    if bins:
        lx.plot([b[0] for b in bins], [b[1] for b in bins], label="last sample -> verdict p50")
        lx.plot([b[0] for b in bins], [b[2] for b in bins], label="p99")
        lx.set_ylabel("ms (per 2 min)")
    steal_tl = out.get("cpu_steal_timeline") or []
    if steal_tl:
        sx = lx.twinx()
        sx.plot([t for t, _ in steal_tl], [v for _, v in steal_tl], color="0.6", lw=0.8, label="CPU steal %")
        sx.set_ylabel("CPU steal %", color="0.4")
        sx.legend(fontsize=8, loc="upper right")
    lx.legend(fontsize=8, loc="upper left")
    lx.set_xlabel("minutes")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speeds", default="1,5,10,20,50,100", help="speed factors to sweep, comma-separated")
    ap.add_argument("--lifts", default="1-12",
                    help="lifts of the configured series (the default models' test series 3) for each run")
    ap.add_argument("--whole", action="store_true", help="then the whole stand-in at the lossless maximum")
    ap.add_argument("--whole-series", default="1,2,3", help="series of the whole stand-in")
    ap.add_argument("--whole-speeds", help="the whole stand-in at each of these speeds (comma-separated) instead "
                                           "of at the lossless maximum only: its sustained lossless maximum")
    ap.add_argument("--repeat", type=int, default=1,
                    help="runs per speed of the sweep; a row is the run with the median p99 to the joint command, "
                         "every run's latencies beside it")
    ap.add_argument("--repeat-speeds", help="the speeds (comma-separated) that --repeat applies to (default: every one)")
    ap.add_argument("--soak-minutes", type=float, help="run the soak instead of the sweep")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("extra", nargs="*", help="more run_pipeline.py arguments (after --)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {args.repeat}")
    return soak(args) if args.soak_minutes else sweep(args)


if __name__ == "__main__":
    sys.exit(main())
