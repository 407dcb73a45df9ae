"""A decoder checkpoint's metadata, read without torch (for a process that never runs a network, such as
the pipeline's runner). :mod:`bci_learning.checkpoint` re-exports all of it."""
from __future__ import annotations

from bci_data.checkpoint_files import read_metadata

__all__ = ["FORMAT_VERSION", "CheckpointError", "read_decoder_meta", "read_decoder_id"]

FORMAT_VERSION = 1
_REQUIRED = ("format_version", "model", "eeg_channels", "eeg_rate_hz", "window", "delay_samples", "step",
             "normalisation", "uses_emg")


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or inconsistent."""


def read_decoder_meta(path) -> dict:
    """The metadata of decoder checkpoint `path`, checked as :func:`bci_learning.checkpoint.load_checkpoint`
    checks it (the weights are neither read nor required: the metadata alone says which decoder it is).

    Raises CheckpointError naming the file and what is wrong (missing, not JSON, fields, format).
    """
    _, meta = read_metadata(path, required=_REQUIRED + ("model_id",), format_version=FORMAT_VERSION,
                            error=CheckpointError, label="decoder checkpoint", meta_label="decoder metadata",
                            weights_required=False)
    return meta


def read_decoder_id(path) -> str:
    """The ``model_id`` of decoder checkpoint `path` (what a copilot of that decoder is bound to)."""
    return str(read_decoder_meta(path)["model_id"])
