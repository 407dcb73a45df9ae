"""The default decoders: the default model trained on the embedded stand-in, on first use, then reused.

:func:`ensure_default_decoder` returns the checkpoint of the EEG-only or the EEG+EMG default model
under ``$BCI_CACHE_DIR/models/`` (default ``~/.cache/bci_copilot/models/``). When it is missing, or
when the recipe or the stand-in changed, it trains it on participant 1 of
:func:`bci_data.standin.default_dataset` under leave-one-series-out (``bci_data.split.leave_one_series_out``:
every lift of series 3 is a test lift; of series 1 and 2, a seeded 30 validate and the rest train), within
a fixed time budget (a few minutes on 2 CPU cores), and stores the test figures in the checkpoint's
metadata. The demo (config/pipeline.yaml) replays test lifts of this split. The cache key covers the recipe, the network's
architecture, the filter settings and the stand-in's generator stamp, so a change to any of them retrains. A file lock makes concurrent first uses (two
nodes starting at once) train it once.

CLI::

    python -m bci_learning.default_models [--emg] [--force]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

from bci_data.files import ensure_cached

__all__ = ["DEFAULT_RECIPE", "SHUFFLED_N_TEST", "cache_dir", "default_checkpoint_path", "ensure_default_decoder"]

#: How the default decoders are trained (part of the cache key: a change retrains them).
DEFAULT_RECIPE = {
    "version": 3,  # 2: lifts are their owned samples of the continuously filtered series; 3: leave-one-series-out
    "split": "leave-one-series-out",
    "test_series": 3,
    "model": "cnn_attention",
    "participants": [1],
    "window": 250,
    "delay_samples": 100,
    "step": 50,
    "n_val": 30,
    "split_seed": 0,
    "seed": 0,
    "max_epochs": 8,
    "patience": 3,
    "batch_size": 64,
    "lr": 2e-3,
    "weight_decay": 1e-4,
    "max_time_s": 180.0,
    "threads": 2,
}


#: Test lifts per participant of the shuffled split (``bci_data.split.split_lifts``), which benchmarks report
#: beside the default's leave-one-series-out (not part of the default recipe: it changes no default model).
SHUFFLED_N_TEST = 30


def cache_dir() -> Path:
    """``$BCI_CACHE_DIR`` or ``~/.cache/bci_copilot``."""
    return Path(os.environ.get("BCI_CACHE_DIR") or Path.home() / ".cache" / "bci_copilot")


def _dataset_stamp(root: Path) -> str:
    """Fingerprint of the stand-in folder (its generator stamp when present, else file sizes)."""
    stamps = [p for p in sorted(root.iterdir()) if "stamp" in p.name.lower()] if root.is_dir() else []
    if stamps:
        return hashlib.sha256(b"".join(p.read_bytes() for p in stamps if p.is_file())).hexdigest()[:16]
    files = sorted(p for p in root.rglob("*.mat"))
    return hashlib.sha256("".join(f"{p.relative_to(root)}:{p.stat().st_size};" for p in files).encode()).hexdigest()[:16]


def default_checkpoint_path(use_emg: bool, dataset_root: Path | None = None) -> Path:
    """Where the default checkpoint for this recipe and stand-in lives (it may not exist yet)."""
    if dataset_root is None:
        from bci_data.standin import default_dataset

        dataset_root = Path(default_dataset())
    from .models import model_config

    architecture = model_config(DEFAULT_RECIPE["model"], n_samples=DEFAULT_RECIPE["window"],
                                n_emg_channels=5 if use_emg else 0)
    from bci_data.preprocessing import FilterSettings

    key = hashlib.sha256(json.dumps({"recipe": DEFAULT_RECIPE, "use_emg": bool(use_emg), "model": architecture,
                                     "filters": FilterSettings().to_dict(),
                                     "data": _dataset_stamp(Path(dataset_root))}, sort_keys=True).encode()
                         ).hexdigest()[:10]
    return cache_dir() / "models" / f"default_{DEFAULT_RECIPE['model']}_{'eeg_emg' if use_emg else 'eeg'}_{key}.pt"


def ensure_default_decoder(use_emg: bool = False, *, force: bool = False, progress: bool = True) -> Path:
    """The checkpoint of the default decoder, training it first if needed.

    Parameters
    ----------
    use_emg : bool
        The EEG+EMG model (True) or the EEG-only one (False).
    force : bool
        Retrain even when a checkpoint exists.
    progress : bool
        Show progress bars while training.

    Returns
    -------
    Path of the ``.pt`` checkpoint (its ``.json`` metadata beside it).
    """
    if not isinstance(use_emg, bool):
        raise TypeError(f"use_emg must be True or False, got {use_emg!r}")
    from bci_data.standin import default_dataset

    root = Path(default_dataset())
    path = default_checkpoint_path(use_emg, root)
    # a concurrent first use waits for the lock, then finds the checkpoint
    return ensure_cached(path, lambda: _train_default(root, path, use_emg, progress), usable=_usable, force=force)


def _usable(path: Path) -> bool:
    """The checkpoint exists and loads (a cache written by an older code version may not)."""
    if not (path.is_file() and path.with_suffix(".json").is_file()):
        return False
    from .checkpoint import CheckpointError, load_checkpoint

    try:
        load_checkpoint(path)
    except CheckpointError:
        return False
    return True


def _train_default(root: Path, path: Path, use_emg: bool, progress: bool) -> None:
    import torch

    from bci_data.series import load_lifts
    from bci_data.split import leave_one_series_out
    from .training import TrainConfig, train_decoder

    r = DEFAULT_RECIPE
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(int(r["threads"]))
    t0 = time.perf_counter()
    try:
        print(f"[decoder_node] training the default {'EEG+EMG' if use_emg else 'EEG'} decoder on the stand-in "
              f"({root}); this happens once", file=sys.stderr, flush=True)
        records = load_lifts(root, r["participants"], use_emg=use_emg, progress=progress)
        cfg = TrainConfig(model=r["model"], use_emg=use_emg, window=r["window"], delay_samples=r["delay_samples"],
                          step=r["step"], n_val=r["n_val"], split_seed=r["split_seed"],
                          seed=r["seed"], max_epochs=r["max_epochs"], patience=r["patience"],
                          batch_size=r["batch_size"], lr=r["lr"], weight_decay=r["weight_decay"],
                          max_time_s=r["max_time_s"])
        split = leave_one_series_out(records, r["test_series"], n_val=r["n_val"], seed=r["split_seed"])
        decoder, _ = train_decoder(records, cfg, split=split, progress=progress,
                                   data_description={"dataset": "embedded stand-in", "root": str(root),
                                                     "participants": r["participants"], "series": "all",
                                                     "recipe": r},
                                   desc=f"default {'EEG+EMG' if use_emg else 'EEG'}")
        decoder.save(path)
    finally:
        torch.set_num_threads(prev_threads)
    from .metrics import format_headline

    test = decoder.meta["metrics"].get("test", {})
    print(f"[decoder_node] default decoder saved to {path} in {time.perf_counter() - t0:.0f} s; on its test lifts, "
          f"index-thumb midpoint: {format_headline(test['headline']) if 'headline' in test else '(not scored)'}",
          file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bci_learning.default_models",
                                 description="Train (if needed) the default decoders and print their paths.")
    ap.add_argument("--emg", action="store_true", help="the EEG+EMG model (default: EEG only)")
    ap.add_argument("--both", action="store_true", help="both the EEG-only and the EEG+EMG models")
    ap.add_argument("--force", action="store_true", help="retrain even if cached")
    a = ap.parse_args(argv)
    for use_emg in ([False, True] if a.both else [a.emg]):
        print(ensure_default_decoder(use_emg, force=a.force))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
