"""Cost of every decoder network on this machine: parameters, batch-1 inference latency, training throughput.

For each model (the default CNN-attention network, EEG and EEG+EMG; the ``paper`` configuration; each
baseline; ridge regression when ``bci_learning.ridge`` is present) it measures

- parameters (trainable),
- inference latency of one window (batch 1, eval mode, ``torch.inference_mode``): p50 and p99, ms,
- training throughput: windows per second of a full step (forward, MSE, backward, Adam) on a batch
  of 64 (ridge: windows per second of its closed-form fit).

The machine may be shared, so the models are measured in interleaved rounds (every model once per
round) and the medians over all rounds are reported, with the default's speed-up over ``paper``.

Usage::

    python benchmarks/decoder_models_benchmark.py [--threads 2] [--rounds 5] [--out results.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from bci_learning.models import build_model, count_parameters

N_EEG_CHANNELS = 32
N_EMG_CHANNELS = 5
N_OUTPUTS = 6

#: (label, model name, build overrides)
MODELS = (
    ("cnn_attention", "cnn_attention", {}),
    ("cnn_attention+emg", "cnn_attention", {"n_emg_channels": N_EMG_CHANNELS}),
    ("paper", "paper", {}),
    ("eegnet", "eegnet", {}),
    ("deepconvnet", "deepconvnet", {}),
    ("eegtcnet", "eegtcnet", {}),
    ("transformer", "transformer", {}),
)


def _percentile_ms(samples_s: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(samples_s) * 1e3, q))


class _Bench:
    """One model under measurement: its inputs, optimiser and the timings collected so far."""

    def __init__(self, label: str, model: torch.nn.Module, n_samples: int, batch_size: int, n_emg: int, seed: int):
        g = torch.Generator().manual_seed(seed)
        self.label = label
        self.model = model
        self.x1 = (torch.randn(1, N_EEG_CHANNELS, n_samples, generator=g),
                   torch.randn(1, n_emg, n_samples, generator=g) if n_emg else None)
        self.xb = (torch.randn(batch_size, N_EEG_CHANNELS, n_samples, generator=g),
                   torch.randn(batch_size, n_emg, n_samples, generator=g) if n_emg else None)
        self.yb = torch.randn(batch_size, N_OUTPUTS, generator=g)
        self.batch_size = batch_size
        self.optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
        self.latency_s: list[float] = []
        self.step_s: list[float] = []

    def warm_up(self) -> None:
        self.infer(3, record=False)
        self.train(1, record=False)

    def infer(self, n_calls: int, record: bool = True) -> None:
        self.model.eval()
        with torch.inference_mode():
            for _ in range(n_calls):
                t0 = time.perf_counter()
                self.model(*self.x1)
                dt = time.perf_counter() - t0
                if record:
                    self.latency_s.append(dt)

    def train(self, n_steps: int, record: bool = True) -> None:
        self.model.train()
        for _ in range(n_steps):
            t0 = time.perf_counter()
            self.optimiser.zero_grad(set_to_none=True)
            loss = torch.nn.functional.mse_loss(self.model(*self.xb), self.yb)
            loss.backward()
            self.optimiser.step()
            dt = time.perf_counter() - t0
            if record:
                self.step_s.append(dt)

    def result(self) -> dict:
        step = statistics.median(self.step_s)
        return {
            "model": self.label,
            "name": self.model.config["name"],
            "n_emg_channels": self.model.config["n_emg_channels"],
            "parameters": count_parameters(self.model),
            "latency_p50_ms": _percentile_ms(self.latency_s, 50),
            "latency_p99_ms": _percentile_ms(self.latency_s, 99),
            "n_latency_samples": len(self.latency_s),
            "train_step_median_s": step,
            "train_windows_per_s": self.batch_size / step,
            "n_train_steps": len(self.step_s),
        }


class _WindowIndex:
    """Random windows in the interface ``bci_learning.ridge.fit_ridge`` reads (``y``, ``batch``, ``len``)."""

    def __init__(self, n_windows: int, n_samples: int, seed: int):
        rng = np.random.default_rng(seed)
        self.eeg = rng.standard_normal((n_windows, N_EEG_CHANNELS, n_samples)).astype(np.float32)
        self.y = rng.standard_normal((n_windows, N_OUTPUTS)).astype(np.float32)

    def __len__(self) -> int:
        return len(self.y)

    def batch(self, idx):
        return self.eeg[idx], None, self.y[idx]


def _ridge_result(n_samples: int, n_latency: int, n_fit_windows: int) -> dict | None:
    """Ridge regression's figures, or None (with a note on stderr) when bci_learning.ridge is absent."""
    try:
        from bci_learning.ridge import fit_ridge
    except ImportError as e:
        print(f"ridge: skipped ({e})", file=sys.stderr)
        return None
    train = _WindowIndex(n_fit_windows, n_samples, seed=1)
    val = _WindowIndex(max(64, n_fit_windows // 8), n_samples, seed=2)
    t0 = time.perf_counter()
    model, _ = fit_ridge(train, val, window=n_samples, use_emg=False, n_eeg_channels=N_EEG_CHANNELS,
                         n_emg_channels=0)
    fit_s = time.perf_counter() - t0
    x1 = torch.from_numpy(train.eeg[:1])
    model.eval()
    latency = []
    with torch.inference_mode():
        for i in range(n_latency + 3):
            t0 = time.perf_counter()
            model(x1)
            if i >= 3:
                latency.append(time.perf_counter() - t0)
    return {
        "model": "ridge", "name": "ridge", "n_emg_channels": 0,
        "parameters": sum(p.numel() for p in model.parameters()),
        "latency_p50_ms": _percentile_ms(latency, 50), "latency_p99_ms": _percentile_ms(latency, 99),
        "n_latency_samples": len(latency),
        "train_step_median_s": fit_s, "train_windows_per_s": n_fit_windows / fit_s,
        "n_train_steps": 1, "note": f"closed-form fit of {n_fit_windows} windows (penalty chosen on validation)",
    }


def _table(rows: list[dict]) -> str:
    head = f"{'model':<20} {'params':>10} {'p50 ms':>8} {'p99 ms':>8} {'train win/s':>12}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['model']:<20} {r['parameters']:>10,d} {r['latency_p50_ms']:>8.2f} {r['latency_p99_ms']:>8.2f} "
            f"{r['train_windows_per_s']:>12.1f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument("--n-samples", type=int, default=250, help="window length, samples (default 250)")
    ap.add_argument("--batch-size", type=int, default=64, help="training batch (default 64)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved measurement rounds (default 5)")
    ap.add_argument("--latency-calls", type=int, default=40, help="batch-1 calls per model per round (default 40)")
    ap.add_argument("--train-budget-s", type=float, default=1.0,
                    help="training time per model per round, s; at least one step (default 1.0)")
    ap.add_argument("--models", nargs="+", default=[m[0] for m in MODELS] + ["ridge"],
                    choices=[m[0] for m in MODELS] + ["ridge"], help="which models (default all)")
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    args = ap.parse_args(argv)
    for name in ("threads", "n_samples", "batch_size", "rounds", "latency_calls"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load_before = os.getloadavg()
    benches = []
    for i, (label, name, overrides) in enumerate(MODELS):
        if label not in args.models:
            continue
        model = build_model(name, n_eeg_channels=N_EEG_CHANNELS, n_samples=args.n_samples, n_outputs=N_OUTPUTS,
                            **overrides)
        bench = _Bench(label, model, args.n_samples, args.batch_size, model.config["n_emg_channels"], seed=i)
        bench.warm_up()
        benches.append(bench)

    for _ in tqdm(range(args.rounds), desc="rounds", unit="round", file=sys.stderr):
        for bench in benches:
            bench.infer(args.latency_calls)
            t_end = time.perf_counter() + args.train_budget_s
            bench.train(1)
            while time.perf_counter() < t_end:
                bench.train(1)

    rows = [b.result() for b in benches]
    if "ridge" in args.models:
        ridge = _ridge_result(args.n_samples, args.rounds * args.latency_calls, n_fit_windows=2048)
        if ridge is not None:
            rows.append(ridge)
    by_label = {r["model"]: r for r in rows}
    speedup = None
    if "cnn_attention" in by_label and "paper" in by_label:
        d, p = by_label["cnn_attention"], by_label["paper"]
        speedup = {
            "train_throughput_x": d["train_windows_per_s"] / p["train_windows_per_s"],
            "latency_p50_x": p["latency_p50_ms"] / d["latency_p50_ms"],
            "parameters_x": p["parameters"] / d["parameters"],
        }
    result = {
        "machine": {
            "platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "torch": torch.__version__, "threads": args.threads,
            "load_average_before": load_before, "load_average_after": os.getloadavg(),
        },
        "settings": {"n_samples": args.n_samples, "batch_size": args.batch_size, "rounds": args.rounds,
                     "latency_calls_per_round": args.latency_calls, "train_budget_s_per_round": args.train_budget_s,
                     "n_eeg_channels": N_EEG_CHANNELS, "n_emg_channels_when_used": N_EMG_CHANNELS},
        "models": rows,
        "cnn_attention_vs_paper": speedup,
    }
    print(json.dumps(result, indent=2))
    print()
    print(f"window {args.n_samples} samples x {N_EEG_CHANNELS} EEG (+{N_EMG_CHANNELS} EMG where noted), "
          f"{args.threads} thread{'s' if args.threads > 1 else ''}, batch {args.batch_size} for training, "
          f"medians over {args.rounds} rounds")
    print(_table(rows))
    if speedup:
        print(f"cnn_attention vs paper: {speedup['train_throughput_x']:.1f}x training throughput, "
              f"{speedup['latency_p50_x']:.1f}x lower p50 latency, {speedup['parameters_x']:.0f}x fewer parameters")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
