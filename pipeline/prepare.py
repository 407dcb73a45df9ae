"""What a run needs before its graph starts: the dataset checked, the default models prepared, a
lab's recording read, the figures the report stands beside (timing baselines, the split)."""
from __future__ import annotations

from pathlib import Path

from .config import graph_nodes


def check_dataset(folder: Path, participant: int, series: list[int], lifts: list[int]) -> dict:
    """Read what the replay will read and refuse what it could not play, before the graph starts.

    Every MAT file of the selection is read in full (so a truncated or corrupt file is found now),
    and the participant, series and lifts must exist in the folder.

    Returns
    -------
    dict
        series -> number of lifts in it.

    Raises
    ------
    bci_data.dataset.DatasetError (a ValueError)
        Naming the file or the selection, what was found and what was expected.
    """
    from bci_data.dataset import DatasetError, WayEegGal

    ds = WayEegGal(folder)
    present = ds.participants()
    if participant not in present:
        raise DatasetError(folder, f"participant {participant}", f"not in the folder (participants present: "
                           f"{present or 'none'})", f"one of {present}" if present else
                           "a folder holding P1/ .. P12/ with WS_P*_S*.mat files")
    have = ds.series(participant)
    n_lifts = {}
    for s in series:
        if s not in have:
            raise DatasetError(folder, f"participant {participant} series {s}",
                               f"not in the folder (series present: {have})", f"one of series {have}")
        n_lifts[s] = len(ds.load_series(participant, s))
        try:
            hs_path = ds.hs_path(participant, s)
        except DatasetError:
            hs_path = None  # the replay of lifts needs no HS file
        if hs_path is not None:
            ds.load_hs(participant, s)
        missing = [k for k in lifts if not 1 <= k <= n_lifts[s]]
        if missing:
            raise DatasetError(folder, f"participant {participant} series {s} lifts",
                               f"lift(s) {missing} not in the series (it has lifts 1..{n_lifts[s]})",
                               f"lifts within 1-{n_lifts[s]}, e.g. --lifts 1-3")
    if lifts and list(lifts) != list(range(lifts[0], lifts[0] + len(lifts))):
        raise DatasetError(folder, "lifts", f"{lifts}: not consecutive and ascending",
                           "a contiguous span of the series (the replay streams it as recorded, each sample "
                           "once), e.g. --lifts 3-7")
    return n_lifts


def replayed_lifts(participant: int, lifts_in_series: dict, lifts: list[int]) -> list[str]:
    """The lifts a replay plays, as lift keys ('P1-S3-L1'): ``lifts`` of each series (all where empty)."""
    from bci_data.split import lift_key

    return [lift_key((participant, int(s), k)) for s, n in lifts_in_series.items()
            for k in (lifts or range(1, int(n) + 1)) if k <= int(n)]


def _existing_file(path: str, key: str) -> Path:
    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"{key} {p} does not exist; expected a checkpoint file (.pt with its .json)")
    return p


def prepare(cfg: dict, log, nodes: list[str] | None = None) -> dict:
    """Resolve the data folder and the checkpoints the given nodes need (default: the whole graph),
    generating and training the defaults on first use, and check the replay's selection."""
    nodes = graph_nodes(cfg) if nodes is None else nodes
    prepared = {}
    # a given checkpoint that is not there is named before anything is generated or trained
    if {"decoder", "copilot"} & set(nodes) and cfg["decoder"]["checkpoint"]:
        prepared["decoder_checkpoint"] = str(_existing_file(cfg["decoder"]["checkpoint"], "decoder.checkpoint"))
    if cfg["copilot"]["enabled"] and "copilot" in nodes and cfg["copilot"]["checkpoint"]:
        prepared["copilot_checkpoint"] = str(_existing_file(cfg["copilot"]["checkpoint"], "copilot.checkpoint"))
    s = cfg["source"]
    if s["kind"] == "replay" and ({"source", "sim"} & set(nodes)):
        if s["data_folder"]:
            folder = Path(s["data_folder"]).expanduser()
            if not folder.is_dir():
                raise FileNotFoundError(f"source.data_folder {folder} is not a folder (expected one holding "
                                        f"P1..P12 as distributed)")
            prepared["data_folder"] = str(folder)
        else:
            from bci_data.standin import default_dataset

            log("preparing the embedded stand-in dataset")
            prepared["data_folder"] = str(default_dataset())
        if "source" in nodes:
            series = s["series"] if isinstance(s["series"], list) else [s["series"]]
            n_lifts = check_dataset(Path(prepared["data_folder"]), int(s["participant"]), [int(x) for x in series],
                                    [int(x) for x in s["lifts"]])
            prepared["replayed_lifts"] = replayed_lifts(int(s["participant"]), n_lifts, [int(x) for x in s["lifts"]])
    use_emg = bool(cfg["decoder"]["use_emg"])
    if {"decoder", "copilot"} & set(nodes):
        if not cfg["decoder"]["checkpoint"]:
            from bci_learning.default_models import ensure_default_decoder

            log(f"preparing the default {'EEG+EMG' if use_emg else 'EEG-only'} decoder")
            prepared["decoder_checkpoint"] = str(ensure_default_decoder(use_emg=use_emg))
    if s["kind"] == "file" and "source" in nodes:
        check_recording(cfg, prepared, log)
    if cfg["copilot"]["enabled"] and "copilot" in nodes:
        if not cfg["copilot"]["checkpoint"]:
            from copilot_node.default_models import ensure_default_copilot

            mode = cfg["copilot"]["sensors"]
            log(f"preparing the default copilot (sensor mode {mode})")
            prepared["copilot_checkpoint"] = str(ensure_default_copilot(use_emg=use_emg, sensor_mode=mode))
        _check_copilot_mode(prepared["copilot_checkpoint"], cfg["copilot"]["sensors"])
    if "decoder_checkpoint" in prepared and "source" in nodes:  # the report's timing baseline, fitted once
        _timing_baselines(prepared, log)
    return prepared


def _check_copilot_mode(checkpoint: str, sensor_mode: str) -> None:
    """Refuse, before anything starts, a copilot checkpoint of another sensor mode than copilot.sensors."""
    import json

    from copilot_node.copilot_checkpoint import copilot_meta_path
    from copilot_node.sensor_modes import LEGACY_SENSOR_MODE

    try:
        have = json.loads(copilot_meta_path(checkpoint).read_text()).get("sensor_mode", LEGACY_SENSOR_MODE)
    except (OSError, ValueError):
        return  # the copilot node names what is wrong with the file
    if have != sensor_mode:
        raise ValueError(f"copilot.checkpoint {checkpoint} was trained and calibrated for sensor mode {have!r}, but "
                         f"copilot.sensors is {sensor_mode!r}; use a copilot of mode {sensor_mode!r} (an empty "
                         f"copilot.checkpoint gives the default of each mode) or --set copilot.sensors={have}")


def check_recording(cfg: dict, prepared: dict, log) -> None:
    """Read the lab's recording in full as the replay will, with its channel map, and refuse it (a
    ValueError naming what is missing and what was expected) when its channels cannot fill the decoder's
    inputs, its rate is not the checkpoint's, or it is truncated or corrupt: before the graph starts. A
    recording without the copilot's sensors runs the copilot on EEG alone (copilot.sensors none)."""
    from eeg_source_node.recording_file import load_channel_map, read_recording_file

    s, d = cfg["source"], cfg["decoder"]
    if prepared.get("decoder_checkpoint"):
        from bci_learning.checkpoint import read_decoder_meta

        meta = read_decoder_meta(prepared["decoder_checkpoint"])
    else:  # the decoder runs on another host: the graph's contract
        from bci_data.dataset import EEG_CHANNELS, EEG_RATE_HZ, EMG_CHANNELS, EMG_RATE_HZ

        meta = dict(eeg_channels=list(EEG_CHANNELS), eeg_rate_hz=EEG_RATE_HZ, emg_channels=list(EMG_CHANNELS),
                    emg_rate_hz=EMG_RATE_HZ)
    rec = read_recording_file(Path(s["recording"]).expanduser(), load_channel_map(s["channel_map"] or None),
                              eeg_channels=meta["eeg_channels"], eeg_rate_hz=float(meta["eeg_rate_hz"]),
                              emg_channels=meta.get("emg_channels") or (), emg_rate_hz=meta.get("emg_rate_hz"),
                              need_emg=bool(d["use_emg"]))
    names = sorted({e.name for e in rec.events})
    log(f"recording {s['recording']}: {', '.join(rec.sources)}, EEG{' + EMG' if rec.emg is not None else ''}"
        f"{' + sensors' if rec.sensors is not None else ''}, {len(rec.events)} trial events ({', '.join(names)}), "
        f"no kinematics")
    prepared["recording"] = str(Path(s["recording"]).expanduser().resolve())
    if rec.sensors is None and cfg["copilot"]["enabled"] and cfg["copilot"]["sensors"] == "recorded":
        log("the recording has no grip/load force or object height: the copilot runs on EEG alone "
            "(copilot.sensors none)")
        cfg["copilot"]["sensors"] = "none"


def _timing_baselines(prepared: dict, log):
    """The timing baselines of the decoder's own training lifts (fitted once, cached beside its checkpoint),
    or None where its training data cannot be read here (a checkpoint trained elsewhere)."""
    if not prepared.get("decoder_checkpoint"):
        return None
    from bci_learning.checkpoint_meta import read_decoder_meta
    from bci_learning.timing_baselines import timing_baselines_for_decoder

    ckpt = Path(prepared["decoder_checkpoint"])
    try:
        return timing_baselines_for_decoder(read_decoder_meta(ckpt), cache_path=ckpt.with_suffix(".timing.npz"))
    except (OSError, ValueError, KeyError) as e:
        log(f"no cue-locked template beside the decoded points: the decoder's training lifts cannot be read ({e})")
        return None


def _training_mean_midpoint(prepared: dict):
    """The decoder's training-mean midpoint (m), where the executed trajectory starts; None without a decoder."""
    if not prepared.get("decoder_checkpoint"):
        return None
    import numpy as np

    from bci_learning.checkpoint_meta import read_decoder_meta
    from bci_learning.metrics import midpoint

    mean = (read_decoder_meta(prepared["decoder_checkpoint"]).get("normalisation") or {}).get("target_mean_m")
    return None if mean is None else midpoint(np.asarray(mean, float)[None])[0].tolist()


def _split_of_run(cfg: dict, prepared: dict) -> dict | None:
    """Which part of the decoder's (and the copilot's) split each replayed lift is (pipeline.report)."""
    from pipeline.report import split_membership

    if not prepared.get("decoder_checkpoint") or cfg["source"]["kind"] != "replay":
        return None
    import json

    from bci_data.checkpoint_files import meta_path
    from bci_learning.checkpoint_meta import read_decoder_meta

    cop_meta = None
    if cfg["copilot"]["enabled"] and prepared.get("copilot_checkpoint"):
        cop_meta = json.loads(meta_path(prepared["copilot_checkpoint"]).read_text())
    return split_membership(prepared.get("replayed_lifts") or [], read_decoder_meta(prepared["decoder_checkpoint"]),
                            cop_meta, data_folder=prepared.get("data_folder"))
