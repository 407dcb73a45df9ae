"""Replay node: throughput as fast as possible, and pacing error at 1x, measured by a subscriber process.

    python benchmarks/replay_benchmark.py [--data-folder DIR] [--afap-lifts 10] [--paced-lifts 3]
                                          [--out benchmarks/results]

Both runs start the replay node and the capturing subscriber (``bci_tools.capture``) as separate
processes over DDS, in a ROS domain of their own, on the stand-in (generated once into the cache, or the
folder given).

- As fast as possible (speed 0): EEG samples (and all samples) per second delivered to the subscriber,
  from its first to its last message, and the speed factor that amounts to (EEG samples/s / 500 Hz).
- 1x: the node's own lateness of each chunk (wake-up minus due time; mean and worst, from its final
  /diagnostics), and, on the subscriber's side, each chunk's arrival minus the wall time its last sample
  was due (its header stamp + its duration): publication lateness plus delivery over DDS.

Prints a JSON object and a table; writes replay_benchmark.json and replay_benchmark.png into --out.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's pipeline package
from pipeline.processes import stop_process  # noqa: E402

EEG_RATE_HZ = 500.0


def machine() -> dict:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model or platform.processor(), "cores": os.cpu_count(), "python": platform.python_version(),
            "system": f"{platform.system()} {platform.release()}",
            "load_average_1min_at_start": os.getloadavg()[0]}


def dataset(folder: str | None) -> Path:
    if folder:
        return Path(folder)
    from bci_data.standin import generate_dataset

    root = Path(os.environ.get("BCI_CACHE_DIR", Path.home() / ".cache" / "bci_copilot")) / "replay_benchmark"
    stamp = root / ".done"
    if not stamp.exists():
        print(f"generating a one-series stand-in into {root} ...", file=sys.stderr, flush=True)
        generate_dataset(root, participants=[1], series=[1], seed=0)
        stamp.write_text("ok")
    return root


def run(data: Path, lifts: list[int], speed: float, out: Path, env: dict) -> tuple[dict, dict]:
    """One replay and one capture; returns (capture npz as dict, final diagnostics values)."""
    from bci_data.dataset import WayEegGal

    sel = WayEegGal(data).lifts(1, 1, lifts)
    n_eeg = sum(lf.n_samples for lf in sel)
    n_emg = sum(lf.emg.shape[0] for lf in sel)
    topics = ["/eeg/raw", "/emg/raw", "/kinematics/true", "/sensors/grasp"]
    cap = [sys.executable, "-m", "bci_tools.capture", "--out", str(out), "--topics", *topics,
           "--until-done", "--until-samples", f"/eeg/raw={n_eeg}", f"/emg/raw={n_emg}",
           "--timeout", str(60 + 2 * n_eeg / EEG_RATE_HZ)]
    node = [sys.executable, "-m", "eeg_source_node.replay_node", "--ros-args", "-p", f"data_folder:={data}",
            "-p", f"lifts:=[{','.join(map(str, lifts))}]", "-p", f"speed:={float(speed)}",
            "-p", "wait_for_topics:=[eeg/raw,emg/raw,kinematics/true,sensors/grasp]", "-p", "wait_timeout_s:=60.0"]
    pc = subprocess.Popen(cap, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pn = subprocess.Popen(node, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        from tqdm import tqdm

        total_s = n_eeg / EEG_RATE_HZ / (speed or 20.0)
        with tqdm(total=round(total_s), desc=f"replay at {speed or 'max'}x", unit="s",
                  bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} s [{elapsed}<{remaining}]") as bar:
            while pc.poll() is None:
                time.sleep(0.5)
                bar.n = min(bar.total, round(bar.format_dict["elapsed"]))
                bar.refresh()
        node_out = pn.communicate(timeout=60)[0]
        cap_out = pc.communicate(timeout=10)[0]
    finally:
        for p in (pc, pn):
            stop_process(p, 10.0)
    if pc.returncode != 0 or pn.returncode != 0:
        raise SystemExit(f"replay failed (capture {pc.returncode}, node {pn.returncode}):\n{cap_out}\n{node_out}")
    z = dict(np.load(out))
    finals = [json.loads(d) for d in z["diagnostics_json"] if json.loads(d)["message"].startswith("done")]
    return z, finals[-1]["values"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-folder", help="WAY-EEG-GAL folder (default: a stand-in in the cache)")
    ap.add_argument("--afap-lifts", type=int, default=10, help="lifts replayed as fast as possible")
    ap.add_argument("--paced-lifts", type=int, default=3, help="lifts replayed at 1x (about 10 s each)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = dataset(args.data_folder)
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.Random(os.getpid()).randint(110, 200)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    result = {"machine": machine(), "dataset": str(data), "ros_domain_id": int(env["ROS_DOMAIN_ID"])}

    with tempfile.TemporaryDirectory() as tmp:
        z, diag = run(data, list(range(1, args.afap_lifts + 1)), 0.0, Path(tmp) / "afap.npz", env)
        recv = z["eeg_raw_recv_wall_ns"] / 1e9
        dur = recv[-1] - recv[0]
        n_eeg = int(z["eeg_raw_n_samples"][1:].sum())
        all_samples = sum(int(z[f"{k}_n_samples"].sum()) for k in ("eeg_raw", "emg_raw", "kinematics_true",
                                                                    "sensors_grasp"))
        result["as_fast_as_possible"] = {
            "lifts": args.afap_lifts, "eeg_samples": int(z["eeg_raw_n_samples"].sum()),
            "recording_s": float(z["eeg_raw_n_samples"].sum() / EEG_RATE_HZ),
            "delivery_s": float(dur), "eeg_samples_per_s": n_eeg / dur,
            "all_samples_per_s": all_samples / dur, "messages_per_s": 4 * len(recv) / dur,
            "speed_factor": n_eeg / dur / EEG_RATE_HZ,
            "slow_acknowledgements": int(diag["slow_acknowledgements"]),
            "complete": bool(int(diag["eeg_samples"]) == int(z["eeg_raw_n_samples"].sum())),
        }

        z, diag = run(data, list(range(1, args.paced_lifts + 1)), 1.0, Path(tmp) / "x1.npz", env)
        recv = z["eeg_raw_recv_wall_ns"] / 1e9
        due = (z["eeg_raw_stamp_ns"] / 1e9) + z["eeg_raw_n_samples"] / EEG_RATE_HZ
        arrival_late_ms = 1e3 * (recv - due)
        src_late_ms = 1e3 * (z["eeg_raw_source_wall_ns"] / 1e9 - due)
        elapsed = recv[-1] - recv[0]
        samples = int(z["eeg_raw_n_samples"][1:].sum())
        t = recv - recv[0]
        slope_ms_per_s = float(np.polyfit(t, arrival_late_ms, 1)[0])
        result["paced_1x"] = {
            "lifts": args.paced_lifts, "chunks": int(len(recv)), "duration_s": float(elapsed),
            "node_lateness_mean_ms": float(diag["lateness_mean_ms"]),
            "node_lateness_worst_ms": float(diag["lateness_worst_ms"]),
            "publication_lateness_mean_ms": float(src_late_ms.mean()),
            "publication_lateness_p99_ms": float(np.percentile(src_late_ms, 99)),
            "publication_lateness_worst_ms": float(src_late_ms.max()),
            "arrival_lateness_median_ms": float(np.median(arrival_late_ms)),
            "arrival_lateness_p99_ms": float(np.percentile(arrival_late_ms, 99)),
            "arrival_lateness_worst_ms": float(arrival_late_ms.max()),
            "drift_ms_per_s": slope_ms_per_s,
            "sample_rate_error_percent": 100.0 * (samples / elapsed / EEG_RATE_HZ - 1.0),
        }

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))
    ax[0].plot(t, arrival_late_ms, lw=0.6, label="arrival at the subscriber")
    ax[0].plot(t, src_late_ms, lw=0.6, label="publication")
    ax[0].set_xlabel("time (s)")
    ax[0].set_ylabel("chunk lateness vs due time (ms)")
    ax[0].set_title("1x: lateness of each 20 ms chunk")
    ax[0].legend(fontsize=8)
    ax[1].hist(arrival_late_ms, bins=60, color="C0", alpha=0.8)
    ax[1].set_xlabel("arrival lateness (ms)")
    ax[1].set_ylabel("chunks")
    ax[1].set_yscale("log")
    a = result["as_fast_as_possible"]
    fig.suptitle(f"replay: as fast as possible {a['speed_factor']:.1f}x real time "
                 f"({a['eeg_samples_per_s']:.0f} EEG samples/s); {result['machine']['cpu']}", fontsize=9)
    fig.tight_layout()
    png = out / "replay_benchmark.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    result["plot"] = str(png)
    (out / "replay_benchmark.json").write_text(json.dumps(result, indent=2))

    print(json.dumps(result, indent=2))
    p = result["paced_1x"]
    rows = [("as fast as possible: EEG samples/s delivered", f"{a['eeg_samples_per_s']:.0f}"),
            ("  all streams, samples/s", f"{a['all_samples_per_s']:.0f}"),
            ("  speed factor (x real time)", f"{a['speed_factor']:.1f}"),
            ("  every sample delivered", str(a["complete"])),
            ("1x: node lateness mean / worst (ms)",
             f"{p['node_lateness_mean_ms']:.3f} / {p['node_lateness_worst_ms']:.2f}"),
            ("  publication lateness mean / p99 / worst (ms)",
             f"{p['publication_lateness_mean_ms']:.3f} / {p['publication_lateness_p99_ms']:.2f} / "
             f"{p['publication_lateness_worst_ms']:.2f}"),
            ("  arrival lateness median / p99 / worst (ms)",
             f"{p['arrival_lateness_median_ms']:.2f} / {p['arrival_lateness_p99_ms']:.2f} / "
             f"{p['arrival_lateness_worst_ms']:.2f}"),
            ("  drift (ms per s)", f"{p['drift_ms_per_s']:.4f}"),
            ("  sample rate error (%)", f"{p['sample_rate_error_percent']:.3f}"),
            ("machine", f"{result['machine']['cpu']}, {result['machine']['cores']} cores, load "
                        f"{result['machine']['load_average_1min_at_start']:.2f}")]
    w = max(len(r[0]) for r in rows)
    print("\n".join(f"{k:<{w}}  {v}" for k, v in rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
