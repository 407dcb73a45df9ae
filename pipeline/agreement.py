"""Checkpoints that disagree with the run, refused before anything is prepared or trained.

A decoder checkpoint that fuses EMG under ``--eeg-only`` (or is EEG-only under ``--emg``), a copilot
checkpoint of another decoder, or either for another channel set or rate than the source delivers would
otherwise be found out only once the default models were trained (minutes) and the nodes started. Only
the checkpoints' metadata (their .json) is read: well under a second.
"""
from __future__ import annotations

import json
from pathlib import Path

__all__ = ["CheckpointDisagreement", "check_agreement"]


class CheckpointDisagreement(ValueError):
    """A checkpoint that does not fit the run; the message names both sides and what to do."""


def _emg_words(uses_emg: bool) -> str:
    return "fuses EEG and EMG" if uses_emg else "is EEG-only"


def _source_streams(cfg: dict) -> tuple[list, float] | None:
    """(EEG channel names, rate) the configured source delivers, where known before it starts (None: a
    lab's file, whose channels the recording check reads)."""
    kind = cfg["source"]["kind"]
    if kind == "replay":
        from bci_data.dataset import EEG_CHANNELS, EEG_RATE_HZ

        return list(EEG_CHANNELS), float(EEG_RATE_HZ)
    if kind == "lsl":  # the LSL source's defaults are the dataset's (eeg_source_node.lsl_source_node)
        from bci_data.dataset import EEG_CHANNELS, EEG_RATE_HZ

        ros = (cfg["source"].get("ros_params") or {})
        return list(ros.get("eeg_channels", EEG_CHANNELS)), float(ros.get("eeg_rate_hz", EEG_RATE_HZ))
    return None


def _read_meta(path) -> dict | None:
    """A checkpoint's metadata (the .json beside it), or None when unreadable (the nodes name why)."""
    from bci_data.checkpoint_files import meta_path

    try:
        meta = json.loads(Path(meta_path(path)).read_text())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def _streams_fit(what: str, path, meta: dict, streams) -> None:
    if streams is None:
        return
    names, rate = streams
    have, have_rate = list(meta.get("eeg_channels") or []), float(meta.get("eeg_rate_hz") or 0.0)
    if have_rate != rate:
        raise CheckpointDisagreement(f"{what} {path} was trained on EEG at {have_rate:g} Hz, but the source "
                                     f"delivers {rate:g} Hz; use a checkpoint for {rate:g} Hz")
    if have != names:
        diff = [f"#{i} {a!r} vs {b!r}" for i, (a, b) in enumerate(zip(have, names)) if a != b]
        raise CheckpointDisagreement(
            f"{what} {path} was trained on {len(have)} EEG channels, the source delivers {len(names)}"
            + (f" (differing: {', '.join(diff[:5])}{' ...' if len(diff) > 5 else ''})" if diff else "")
            + "; use a checkpoint for the source's channels (or map them: --channel-map)")


def check_agreement(cfg: dict, nodes) -> None:
    """Raise CheckpointDisagreement when a given checkpoint disagrees with ``--emg``/``--eeg-only``, with
    the other checkpoint, or with the source's EEG channels and rate (see the module docstring)."""
    nodes = set(nodes)
    use_emg = bool(cfg["decoder"]["use_emg"])
    flag = "--emg" if use_emg else "--eeg-only (the default)"
    streams = _source_streams(cfg) if "source" in nodes or cfg["source"]["kind"] == "replay" else None
    dec_path, dec_meta = cfg["decoder"]["checkpoint"], None
    if dec_path and {"decoder", "copilot"} & nodes:
        dec_meta = _read_meta(dec_path)
        if dec_meta is None or "uses_emg" not in dec_meta:
            return  # a missing or malformed file: prepare() and the decoder name it
        if bool(dec_meta["uses_emg"]) != use_emg:
            raise CheckpointDisagreement(
                f"decoder.checkpoint {dec_path} {_emg_words(bool(dec_meta['uses_emg']))}, but the run asks for "
                f"{flag}: pass {'--emg' if dec_meta['uses_emg'] else '--eeg-only'} or a decoder checkpoint that "
                f"{_emg_words(use_emg)}")
        _streams_fit("decoder.checkpoint", dec_path, dec_meta, streams)
    cop_path = cfg["copilot"]["checkpoint"]
    if not (cfg["copilot"]["enabled"] and cop_path and "copilot" in nodes):
        return
    from copilot_node.copilot_checkpoint import copilot_meta_path

    try:
        cop = json.loads(Path(copilot_meta_path(cop_path)).read_text())
    except (OSError, ValueError):
        return  # the copilot node names what is wrong with the file
    if dec_meta is not None and dec_meta.get("model_id") and cop.get("decoder_id") != dec_meta["model_id"]:
        raise CheckpointDisagreement(
            f"copilot.checkpoint {cop_path} belongs to decoder {cop.get('decoder_id')}, but decoder.checkpoint "
            f"{dec_path} is decoder {dec_meta['model_id']}: use the copilot trained for that decoder")
    cop_emg = bool(cop.get("decoder_uses_emg", cop.get("uses_emg")))
    if cop_emg != use_emg:
        raise CheckpointDisagreement(
            f"copilot.checkpoint {cop_path} is the copilot of a decoder that {_emg_words(cop_emg)}, but the run asks "
            f"for {flag}: use a copilot of a decoder that {_emg_words(use_emg)}")
    _streams_fit("copilot.checkpoint", cop_path, cop, streams)
