"""CPU per window of the nodes' networks on each inference runtime: ONNX Runtime (the nodes' default),
TorchScript (the runtime before it) and eager PyTorch, interleaved in one process.

    python benchmarks/inference_benchmark.py [--batches 1,2,4,8,16,32] [--rounds 30] [--out benchmarks/results]

The networks, at the default sizes (32 EEG channels, 5 EMG, windows of 250 samples): the decoder
(EEG alone and EEG+EMG), the copilot's label model and the critic's window part, prepared as the nodes
prepare them (``bci_learning.runtime``, one thread). For each batch size (1, and the batches a fast
replay sends), the runtimes take turns call by call, in an order that rotates every round, so a
shared VM's drift hits them alike; each call's process CPU time (``time.process_time``) divided by its
batch is one sample of the CPU per window. Prints a JSON object and a table (median and p90 per window,
and how many times less CPU ONNX Runtime takes than TorchScript and eager); writes inference.json
into --out.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
RUNTIMES = ("onnx", "torchscript", "eager")


def networks() -> dict:
    """name -> (module, fn, input shapes for a batch of 2): the four networks the nodes run per window."""
    import torch

    from copilot_node.networks import build_critic, build_label_model, label_model_config
    from bci_learning.models import build_model, model_config

    torch.manual_seed(0)
    out = {}
    for label, n_emg in (("decoder (EEG)", 0), ("decoder (EEG+EMG)", 5)):
        net = build_model(**model_config("cnn_attention", n_emg_channels=n_emg)).eval()
        shapes = [(2, 32, 250)] + ([(2, n_emg, 250)] if n_emg else [])
        out[label] = (net, net if n_emg else (lambda eeg, _n=net: _n(eeg, None)), shapes)
    label_net = build_label_model(label_model_config(model_config("cnn_attention"))).eval()
    out["copilot label model (EEG)"] = (label_net, lambda eeg: label_net(eeg, None), [(2, 32, 250)])
    critic = build_critic(n_channels=32).eval()
    out["critic window part (EEG)"] = (critic, critic.embed, [(2, 32, 250)])
    return out


def prepared(nets: dict) -> dict:
    """(network, runtime) -> the callable the node would run, and which runtime it really is."""
    from bci_learning.runtime import prepare_for_inference

    out = {}
    for name, (owner, fn, shapes) in nets.items():
        for rt in RUNTIMES:
            call, used = prepare_for_inference(owner, fn, shapes, rt, log=lambda m: print(f"  {m}", flush=True))
            out[name, rt] = (call, used, shapes)
    return out


def measure(calls: dict, batches: list[int], rounds: int, per_round: int) -> dict:
    """(network, runtime, batch) -> per-window CPU samples (ms), the runtimes interleaved call by call."""
    import torch

    gen = torch.Generator().manual_seed(1)
    samples: dict = {}
    names = sorted({n for n, _ in calls})
    with torch.no_grad():
        for b in batches:
            for name in names:
                shapes = calls[name, RUNTIMES[0]][2]
                inputs = [tuple(torch.randn(b, *s[1:], generator=gen) for s in shapes) for _ in range(4)]
                for rt in RUNTIMES:  # warm-up: first calls allocate and optimise
                    for x in inputs * 3:
                        calls[name, rt][0](*x)
                for r in range(rounds):
                    order = RUNTIMES[r % 3:] + RUNTIMES[:r % 3]
                    for k in range(per_round):
                        x = inputs[k % len(inputs)]
                        for rt in order:
                            t0 = time.process_time()
                            calls[name, rt][0](*x)
                            samples.setdefault((name, rt, b), []).append((time.process_time() - t0) * 1e3 / b)
    return samples


def summarise(samples: dict, calls: dict) -> list[dict]:
    """One row per (network, batch): median and p90 per window on each runtime, and the ratios."""
    rows = []
    for name, b in sorted({(n, b) for n, _, b in samples}, key=lambda k: (k[0], k[1])):
        row = dict(network=name, batch=b)
        for rt in RUNTIMES:
            s = np.asarray(samples[name, rt, b])
            row[rt] = dict(ran_on=calls[name, rt][1], median_ms=round(float(np.median(s)), 4),
                           p90_ms=round(float(np.percentile(s, 90)), 4), n=int(s.size))
        for rt in ("torchscript", "eager"):
            row[f"{rt}_over_onnx"] = round(row[rt]["median_ms"] / row["onnx"]["median_ms"], 2)
        rows.append(row)
    return rows


def per_window_of_graph(rows: list[dict]) -> list[dict]:
    """What the graph's networks cost per window together (the decoder, the label model and the critic,
    EEG), per batch and runtime: the sum of their medians."""
    parts = ("decoder (EEG)", "copilot label model (EEG)", "critic window part (EEG)")
    out = []
    for b in sorted({r["batch"] for r in rows}):
        by = {r["network"]: r for r in rows if r["batch"] == b}
        if all(p in by for p in parts):
            tot = {rt: round(sum(by[p][rt]["median_ms"] for p in parts), 4) for rt in RUNTIMES}
            out.append(dict(batch=b, **{f"{rt}_ms": v for rt, v in tot.items()},
                            torchscript_over_onnx=round(tot["torchscript"] / tot["onnx"], 2)))
    return out


def print_table(out: dict) -> None:
    meta = out["meta"]
    print(f"\nCPU per window (ms, median / p90 of {meta['rounds']} x {meta['per_round']} calls per cell, one thread; "
          f"{meta['machine']}, {meta['cpus']} CPUs, {meta['when']}; machine reference "
          f"{meta['machine_reference_ms']['before']} / {meta['machine_reference_ms']['after']} ms)")
    print(f"{'network':<28}{'batch':>6}{'ONNX Runtime':>16}{'TorchScript':>16}{'eager':>16}{'TS/ONNX':>9}{'eager/ONNX':>11}")
    for r in out["rows"]:
        cells = "".join(f"{r[rt]['median_ms']:>8.3f} /{r[rt]['p90_ms']:>6.3f}" + ("*" if r[rt]["ran_on"] != rt else " ")
                        for rt in RUNTIMES)
        print(f"{r['network']:<28}{r['batch']:>6}{cells}{r['torchscript_over_onnx']:>8.2f}x{r['eager_over_onnx']:>10.2f}x")
    print("(* the runtime fell back: see ran_on)")
    print("\nthe graph's three networks per window (decoder, label model, critic; EEG), medians summed:")
    print(f"{'batch':>6}{'ONNX Runtime':>14}{'TorchScript':>13}{'eager':>9}{'TS/ONNX':>9}")
    for g in out["graph_per_window"]:
        print(f"{g['batch']:>6}{g['onnx_ms']:>14.3f}{g['torchscript_ms']:>13.3f}{g['eager_ms']:>9.3f}"
              f"{g['torchscript_over_onnx']:>8.2f}x")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", default="1,2,4,8,16,32", help="batch sizes (comma-separated)")
    ap.add_argument("--rounds", type=int, default=30, help="rounds per cell (the runtimes' order rotates)")
    ap.add_argument("--per-round", type=int, default=10, help="calls per runtime per round")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args(argv)
    import onnxruntime
    import torch

    from pipeline_benchmark import machine_reference_ms

    torch.set_num_threads(1)
    ref_before = machine_reference_ms()
    calls = prepared(networks())
    batches = [int(b) for b in args.batches.split(",")]
    t0 = time.time()
    samples = measure(calls, batches, args.rounds, args.per_round)
    rows = summarise(samples, calls)
    out = dict(meta=dict(machine=platform.processor() or platform.machine(), cpus=os.cpu_count(),
                         python=platform.python_version(), torch=torch.__version__,
                         onnxruntime=onnxruntime.__version__, when=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                         load_average=[round(x, 2) for x in os.getloadavg()],
                         machine_reference_ms=dict(before=ref_before, after=machine_reference_ms()),
                         rounds=args.rounds, per_round=args.per_round, batches=batches,
                         measure_wall_s=round(time.time() - t0, 1)),
               rows=rows, graph_per_window=per_window_of_graph(rows))
    print(json.dumps(out, indent=1))
    print_table(out)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "inference.json").write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
