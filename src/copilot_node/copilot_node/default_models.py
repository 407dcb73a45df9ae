"""The default copilots: trained for the default decoders on the embedded stand-in on first use, then reused.

:func:`ensure_default_copilot` returns the checkpoint of the copilot of
``bci_learning.default_models.ensure_default_decoder(use_emg)`` for one sensor mode
(``copilot_node.sensor_modes``: ``none``, the default, EEG only; ``recorded``; ``robot``) under
``$BCI_CACHE_DIR/models/`` (default ``~/.cache/bci_copilot/models/``), one checkpoint per mode, its
metadata naming the mode. When it is missing, or when the decoder, the recipe or the knowledge graph
changed, it is trained on the decoder's own split of the stand-in (training and validation lifts
only) within a fixed time budget (about a minute on 2 CPU cores, after the default decoder's own first
training), its critic on the machine states of that mode and its thresholds calibrated for it. The
``robot`` copilot is the ``recorded`` one under its own name and mode: the robot's touch is not
recorded offline, so the recorded grasp is what its critic and thresholds learn from (its metadata's
``sensor_training_source`` says so). A file lock makes concurrent first uses train it once.

CLI::

    python -m copilot_node.default_models [--emg] [--sensors none|recorded|robot] [--force]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

from bci_data.files import ensure_cached

from .copilot import COPILOT_FORMAT_VERSION
from .copilot_checkpoint import copilot_meta_path
from .sensor_modes import SENSOR_MODES, SENSOR_NONE, SENSOR_RECORDED, SENSOR_ROBOT, check_sensor_mode

__all__ = ["DEFAULT_COPILOT_RECIPE", "default_copilot_path", "ensure_default_copilot", "recipe_config"]

#: How the default copilots are trained (part of the cache key: a change retrains them).
#: The critic learns from the default decoder's own predictions on half of the validation lifts
#: (``critic_data='validation'``): fold decoders of the default recipe would each need the decoder's
#: full training budget to make errors like it, several minutes on 2 cores.
DEFAULT_COPILOT_RECIPE = {
    "version": 5,  # 5: one copilot per sensor mode
    "critic_data": "validation",
    "label_max_epochs": 10,
    "label_patience": 3,
    "label_max_time_s": 60.0,
    "critic_max_epochs": 60,
    "critic_patience": 8,
    "critic_max_time_s": 30.0,
    "target_retained_fraction": 0.8,
    "min_state_retained": 0.25,
    "retained_margin": 0.0,
    "retained_z": 3.0,
    "seed": 0,
    "threads": 2,
}


def recipe_config(sensor_mode: str = SENSOR_NONE, *, label_max_time_s: float | None = None,
                  critic_max_time_s: float | None = None):
    """The default copilot's training configuration (:data:`DEFAULT_COPILOT_RECIPE`) for `sensor_mode`,
    with shorter training budgets where given (s)."""
    from .training import CopilotTrainConfig

    r = DEFAULT_COPILOT_RECIPE
    return CopilotTrainConfig(
        sensor_mode=sensor_mode, critic_data=r["critic_data"], label_max_epochs=r["label_max_epochs"],
        label_patience=r["label_patience"], label_max_time_s=label_max_time_s or r["label_max_time_s"],
        critic_max_epochs=r["critic_max_epochs"], critic_patience=r["critic_patience"],
        critic_max_time_s=critic_max_time_s or r["critic_max_time_s"],
        target_retained_fraction=r["target_retained_fraction"], retained_margin=r["retained_margin"],
        retained_z=r["retained_z"], min_state_retained=r["min_state_retained"], seed=r["seed"])


def _graph_stamp() -> str:
    from .knowledge_graph import DEFAULT_GRAPH_PATH

    return hashlib.sha256(DEFAULT_GRAPH_PATH.read_bytes()).hexdigest()[:12]


def default_copilot_path(decoder_checkpoint: str | Path, sensor_mode: str = SENSOR_NONE) -> Path:
    """Where the default copilot of a decoder checkpoint and a sensor mode lives (it may not exist yet)."""
    from bci_learning.checkpoint import read_decoder_meta
    from bci_learning.default_models import cache_dir

    check_sensor_mode(sensor_mode)
    dmeta = read_decoder_meta(decoder_checkpoint)
    key = hashlib.sha256(json.dumps({"recipe": DEFAULT_COPILOT_RECIPE, "decoder": dmeta["model_id"],
                                     "graph": _graph_stamp(), "format": COPILOT_FORMAT_VERSION,
                                     "sensor_mode": sensor_mode}, sort_keys=True).encode()).hexdigest()[:10]
    return (cache_dir() / "models" /
            f"default_copilot_{'eeg_emg' if dmeta.get('uses_emg') else 'eeg'}_sensors_{sensor_mode}_{key}.pt")


def ensure_default_copilot(use_emg: bool = False, sensor_mode: str = SENSOR_NONE, *, force: bool = False,
                           progress: bool = True) -> Path:
    """The checkpoint of the default copilot (for the default decoder) of one sensor mode, training it
    first if needed.

    Parameters
    ----------
    use_emg : bool
        For the EEG+EMG default decoder (True) or the EEG-only one (False).
    sensor_mode : {'none', 'recorded', 'robot'}
        The copilot's sensor source (default 'none': EEG only).
    force : bool
        Retrain even when a checkpoint exists.
    progress : bool
        Show progress while training.

    Returns
    -------
    Path of the ``.pt`` checkpoint (its ``.json`` metadata beside it).
    """
    if not isinstance(use_emg, bool):
        raise TypeError(f"use_emg must be True or False, got {use_emg!r}")
    check_sensor_mode(sensor_mode)
    from bci_learning.default_models import ensure_default_decoder

    dec_path = ensure_default_decoder(use_emg, progress=progress)
    path = default_copilot_path(dec_path, sensor_mode)
    usable = lambda p: p.is_file() and copilot_meta_path(p).is_file()  # noqa: E731
    if sensor_mode == SENSOR_ROBOT:
        recorded = ensure_default_copilot(use_emg, SENSOR_RECORDED, force=force, progress=progress)
        return ensure_cached(path, lambda: _robot_from_recorded(recorded, path), usable=usable, force=force)
    # a concurrent first use waits for the lock, then finds the checkpoint
    return ensure_cached(path, lambda: _train_default(dec_path, path, sensor_mode, progress), usable=usable,
                         force=force)


def _robot_from_recorded(recorded: Path, path: Path) -> None:
    """The robot-touch default: the recorded-grasp default's networks and thresholds, under mode 'robot'."""
    from .copilot import Copilot
    from .copilot_checkpoint import load_copilot, save_copilot
    from .sensor_modes import SENSOR_MODE_LABELS

    src = load_copilot(recorded)
    meta = {k: v for k, v in src.meta.items() if k != "copilot_id"}
    meta.update(sensor_mode=SENSOR_ROBOT, sensor_mode_label=SENSOR_MODE_LABELS[SENSOR_ROBOT],
                sensor_training_source=f"the recorded grasp (sensors/grasp of the lifts): the robot's touch is not "
                                       f"recorded offline; the networks and thresholds of the recorded-grasp "
                                       f"default copilot {src.copilot_id}")
    save_copilot(path, Copilot(src.label_net, src.critic_net, meta))
    print(f"[copilot_node] default robot-touch copilot saved to {path} (the recorded-grasp copilot "
          f"{src.copilot_id} under mode 'robot')", file=sys.stderr, flush=True)


def _train_default(dec_path: Path, path: Path, sensor_mode: str, progress: bool) -> None:
    import torch

    from bci_learning.checkpoint import load_decoder
    from bci_data.split import Split
    from bci_data.preprocessing import FilterSettings
    from bci_data.standin import default_dataset

    from .copilot_checkpoint import save_copilot
    from .copilot_lifts import load_copilot_lifts
    from .training import train_copilot

    r = DEFAULT_COPILOT_RECIPE
    prev = torch.get_num_threads()
    torch.set_num_threads(int(r["threads"]))
    t0 = time.perf_counter()
    try:
        decoder = load_decoder(dec_path)
        split = Split.from_dict(decoder.meta["training"]["split"])
        root = Path(default_dataset())
        keys = list(split.train) + list(split.val)
        print(f"[copilot_node] training the default copilot (sensor mode {sensor_mode}) for decoder "
              f"{decoder.model_id} on the stand-in ({root}); this happens once", file=sys.stderr, flush=True)
        settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
        lifts = load_copilot_lifts(root, sorted({k[0] for k in keys}), keys=keys, use_emg=decoder.uses_emg,
                                   settings=settings, progress=progress)
        cfg = recipe_config(sensor_mode)
        copilot, report = train_copilot(lifts, decoder, cfg, split=split, progress=progress,
                                        data_description={"dataset": "embedded stand-in", "root": str(root),
                                                          "recipe": r, "decoder_checkpoint": str(dec_path)})
        save_copilot(path, copilot)
    finally:
        torch.set_num_threads(prev)
    from .training import describe_calibration

    lines = "; ".join(describe_calibration(report["calibration"][m], m, sensor_mode) for m in report["calibration"])
    print(f"[copilot_node] default copilot saved to {path} in {time.perf_counter() - t0:.0f} s; {lines}; test "
          "figures beside their baselines: python -m copilot_node.evaluate", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m copilot_node.default_models",
                                 description="Train (if needed) the default copilots and print their paths.")
    ap.add_argument("--emg", action="store_true", help="the copilot of the EEG+EMG default decoder")
    ap.add_argument("--sensors", choices=SENSOR_MODES, default=SENSOR_NONE,
                    help="the copilot's sensor mode (default none: EEG only)")
    ap.add_argument("--force", action="store_true", help="retrain even when cached")
    args = ap.parse_args(argv)
    print(ensure_default_copilot(args.emg, args.sensors, force=args.force))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
