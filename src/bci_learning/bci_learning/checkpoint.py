"""Decoder checkpoints: a torch ``state_dict`` (``.pt``) plus JSON metadata (``.json``) beside it, written and
read by the project's one checkpoint writer and reader (:mod:`bci_data.checkpoint_files`).

The metadata holds everything needed to use the model on a stream without the training code:
architecture config (``build_model(**meta['model'])`` rebuilds it), channel names, sampling rates,
window, delay, step, filters, normalisation, the data it was trained on and its metrics. Weights are
loaded with ``torch.load(weights_only=True)``: a checkpoint can never execute code.

:func:`check_stream_fits` compares a checkpoint with a stream and raises :class:`CheckpointMismatch`
saying what differs (channels, sampling rate, window).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from bci_common.graph import DATASET_FRAME
from bci_data.checkpoint_files import meta_path, read_metadata, read_weights, write_checkpoint
from bci_data.ingest import stream_mismatches

from .training_data import Normalisation

__all__ = ["FORMAT_VERSION", "CheckpointError", "CheckpointMismatch", "make_meta", "save_checkpoint",
           "load_checkpoint", "load_decoder", "check_stream_fits", "build_net", "Decoder", "meta_path",
           "read_metadata", "read_decoder_meta", "read_decoder_id"]

FORMAT_VERSION = 1
_REQUIRED = ("format_version", "model", "eeg_channels", "eeg_rate_hz", "window", "delay_samples", "step",
             "normalisation", "uses_emg")


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable or inconsistent."""


class CheckpointMismatch(ValueError):
    """A checkpoint does not fit the stream it is asked to decode; the message says what differs."""


def make_meta(*, model_config: dict, eeg_names: Sequence[str], emg_names: Sequence[str], eeg_rate_hz: float,
              emg_rate_hz: float | None, window: int, delay_samples: int, step: int, filters: dict,
              normalisation: dict, training: dict, metrics: dict | None = None) -> dict:
    """Assemble checkpoint metadata (JSON-able)."""
    emg_names = tuple(emg_names or ())
    return {
        "format_version": FORMAT_VERSION,
        "model": dict(model_config),
        "uses_emg": bool(emg_names),
        "eeg_channels": list(eeg_names),
        "emg_channels": list(emg_names),
        "eeg_rate_hz": float(eeg_rate_hz),
        "emg_rate_hz": float(emg_rate_hz) if emg_names and emg_rate_hz else None,
        "window": int(window),
        "window_s": int(window) / float(eeg_rate_hz),
        "delay_samples": int(delay_samples),
        "delay_s": int(delay_samples) / float(eeg_rate_hz),
        "step": int(step),
        "targets": ["Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3"],
        "target_unit": "m",
        "frame_id": DATASET_FRAME,
        "filters": filters,
        "normalisation": normalisation,
        "training": training,
        "metrics": metrics or {},
    }


def save_checkpoint(path, model: torch.nn.Module, meta: dict) -> Path:
    """Write ``path`` (state_dict) and ``path.with_suffix('.json')`` (metadata).

    Parameters
    ----------
    path : path ending in ``.pt``
    model : torch.nn.Module
    meta : dict
        Metadata (see :func:`make_meta`); a ``model_id`` (hash of the weights) is added.

    Returns
    -------
    Path of the ``.pt`` file.
    """
    path = Path(path)
    if path.suffix != ".pt":
        raise ValueError(f"checkpoint path must end in .pt, got {path}")
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise CheckpointError(f"metadata for {path} lacks {missing}")
    prefix = meta["model"].get("name", "model")
    write_checkpoint(path, model.state_dict(), meta, id_key="model_id", id_prefix=prefix)
    return path


def build_net(model_config: dict) -> torch.nn.Module:
    """Rebuild the network a checkpoint describes (``meta['model']``)."""
    cfg = dict(model_config)
    name = cfg.get("name")
    if name == "ridge":
        from .ridge import RidgeDecoder

        return RidgeDecoder.from_config(cfg)
    from .models import build_model

    return build_model(**cfg)


def read_decoder_meta(path) -> dict:
    """The metadata of decoder checkpoint `path`, checked as :func:`load_checkpoint` checks it (the weights
    are neither read nor required: the metadata alone says which decoder it is).

    Raises CheckpointError naming the file and what is wrong (missing, not JSON, fields, format).
    """
    _, meta = read_metadata(path, required=_REQUIRED + ("model_id",), format_version=FORMAT_VERSION,
                            error=CheckpointError, label="decoder checkpoint", meta_label="decoder metadata",
                            weights_required=False)
    return meta


def read_decoder_id(path) -> str:
    """The ``model_id`` of decoder checkpoint `path` (what a copilot of that decoder is bound to)."""
    return str(read_decoder_meta(path)["model_id"])


def load_checkpoint(path) -> tuple[torch.nn.Module, dict]:
    """Load a checkpoint: (model in eval mode on CPU, metadata dict).

    Raises
    ------
    CheckpointError
        When the weights or the metadata file is missing or malformed, or the weights do not fit
        the architecture the metadata describes.
    """
    path = Path(path)
    mp, meta = read_metadata(path, required=_REQUIRED, format_version=FORMAT_VERSION, error=CheckpointError)
    try:
        net = build_net(meta["model"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint metadata {mp}: cannot build model {meta['model'].get('name')!r}: {e}") from e
    state = read_weights(path, error=CheckpointError)
    try:
        net.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"checkpoint {path}: weights do not fit the architecture in {mp.name}: {e}") from e
    net.eval()
    return net, meta


def check_stream_fits(meta: dict, channel_names: Sequence[str], fs_hz: float, window: int | None = None, *,
                      stream: str = "EEG") -> None:
    """Raise :class:`CheckpointMismatch` when a stream does not fit a checkpoint.

    Parameters
    ----------
    meta : dict
        Checkpoint metadata.
    channel_names : sequence of str
        The stream's channel names, in order.
    fs_hz : float
        The stream's sampling rate, Hz.
    window : int, optional
        The window (samples) the caller will cut; must equal the checkpoint's.
    stream : {'EEG', 'EMG'}
        Which of the checkpoint's streams to compare with.
    """
    if stream not in ("EEG", "EMG"):
        raise ValueError(f"stream must be 'EEG' or 'EMG', got {stream!r}")
    model_id = meta.get("model_id", "checkpoint")
    if stream == "EEG":
        want_names, want_fs = list(meta["eeg_channels"]), float(meta["eeg_rate_hz"])
    else:
        if not meta.get("uses_emg"):
            raise CheckpointMismatch(f"{model_id} is EEG-only: it takes no EMG stream")
        want_names, want_fs = list(meta["emg_channels"]), float(meta["emg_rate_hz"])
    problems = stream_mismatches(stream, channel_names, want_names, fs_hz, want_fs, expected_by="checkpoint")
    if window is not None and int(window) != int(meta["window"]):
        problems.append(f"window: {window} samples requested, checkpoint was trained on {meta['window']}")
    if problems:
        raise CheckpointMismatch(f"{model_id} does not fit the {stream} stream: " + "; ".join(problems))


class Decoder:
    """A trained network with its normalisation and metadata: preprocessed windows in, metres out.

    Parameters
    ----------
    net : torch.nn.Module
        ``forward(eeg (B, C, T), emg or None) -> (B, 6)`` in normalised target units.
    meta : dict
        Checkpoint metadata.
    """

    def __init__(self, net: torch.nn.Module, meta: dict):
        self.net = net.eval()
        self.meta = meta
        self._traced = None  # prepare_inference(): the traced network predict_m runs
        self.normalisation = Normalisation.from_dict(meta["normalisation"])
        if meta["uses_emg"] and self.normalisation.emg_scale is None:
            raise CheckpointError("checkpoint uses EMG but its normalisation has no EMG scale")

    window = property(lambda self: int(self.meta["window"]))
    delay_samples = property(lambda self: int(self.meta["delay_samples"]))
    step = property(lambda self: int(self.meta["step"]))
    uses_emg = property(lambda self: bool(self.meta["uses_emg"]))
    eeg_rate_hz = property(lambda self: float(self.meta["eeg_rate_hz"]))
    model_id = property(lambda self: str(self.meta.get("model_id", self.meta["model"].get("name", "model"))))

    @torch.no_grad()
    def predict_m(self, eeg_windows: np.ndarray, emg_windows: np.ndarray | None = None,
                  batch_size: int = 512) -> np.ndarray:
        """Predict index and thumb positions (N, 6) in metres from preprocessed windows.

        Parameters
        ----------
        eeg_windows : ndarray (N, C, window), preprocessed EEG (uV)
        emg_windows : ndarray (N, C_emg, window) or None, preprocessed EMG
        """
        eeg_windows = np.asarray(eeg_windows, dtype=np.float32)
        if eeg_windows.ndim != 3 or eeg_windows.shape[2] != self.window:
            raise ValueError(f"eeg_windows must be (N, C, {self.window}), got {eeg_windows.shape}")
        if self.uses_emg and emg_windows is None:
            raise ValueError("this decoder fuses EMG: emg_windows are required")
        x = self.normalisation.eeg_in(eeg_windows)
        xe = self.normalisation.emg_in(np.asarray(emg_windows, dtype=np.float32)) if self.uses_emg else None
        device = next(self.net.parameters()).device
        outs = []
        for a in range(0, x.shape[0], batch_size):
            xt = torch.from_numpy(x[a:a + batch_size]).to(device)
            et = None if xe is None else torch.from_numpy(xe[a:a + batch_size]).to(device)
            outs.append((self._traced or self.net)(xt, et).cpu().numpy())
        y = np.concatenate(outs) if outs else np.zeros((0, 6), np.float32)
        return self.normalisation.y_m(y)

    def save(self, path) -> Path:
        p = save_checkpoint(path, self.net, self.meta)
        self.meta = json.loads(meta_path(p).read_text())
        return p

    def prepare_inference(self, log=None) -> "Decoder":
        """Run :meth:`predict_m` on the network traced and frozen with TorchScript (the same outputs to
        float precision, in about 60 % of the time per window; see :mod:`bci_learning.traced`): for a
        node, which decodes a window at a time. ``log`` is told why, when the eager network stays."""
        from .traced import traced_eeg_emg

        n_emg = len(self.meta["emg_channels"]) if self.uses_emg else 0
        self._traced = traced_eeg_emg(self.net, len(self.meta["eeg_channels"]), n_emg, self.window, log=log)
        return self

    @property
    def traced(self) -> bool:
        """Whether :meth:`predict_m` runs the traced network (:meth:`prepare_inference`)."""
        return self._traced is not None

    def to(self, device) -> "Decoder":
        self.net.to(device)
        self._traced = None  # traced on the old device: prepare_inference again
        return self


def load_decoder(path) -> Decoder:
    """Load a checkpoint as a :class:`Decoder`."""
    net, meta = load_checkpoint(path)
    try:
        return Decoder(net, meta)
    except ValueError as e:
        raise CheckpointError(f"checkpoint {path}: {e}") from e
