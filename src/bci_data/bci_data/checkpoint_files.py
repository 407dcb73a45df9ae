"""The one checkpoint writer and reader of the project (decoder and copilot checkpoints alike). ROS-free.

A checkpoint is two files: ``name.pt``, torch tensors only (a state_dict, or a dict of state_dicts),
and ``name.json`` beside it, the metadata (what the model is, what it expects, how it was trained).
Weights are read with ``torch.load(weights_only=True)``: a checkpoint can never execute code. Both files
are written through temporary files and renamed into place, so a reader never sees half a checkpoint;
the metadata gets an id made of a hash of the weights (and of whatever else the id must cover).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Sequence

from .files import json_safe

__all__ = ["CheckpointFileError", "meta_path", "write_checkpoint", "read_metadata", "read_weights"]


class CheckpointFileError(ValueError):
    """A checkpoint file that is missing, unreadable or inconsistent; the message names the file."""


def meta_path(path) -> Path:
    """The JSON metadata file of checkpoint `path` (same name, ``.json``)."""
    return Path(path).with_suffix(".json")


def write_checkpoint(path, state: dict, meta: dict, *, id_key: str, id_prefix: str,
                     id_extra: object = None) -> dict:
    """Write ``path`` (.pt: `state`, tensors moved to the CPU) and its ``.json`` metadata; return the metadata.

    Parameters
    ----------
    path : path ending in ``.pt``
    state : dict
        A state_dict, or a dict of state_dicts (``{"label_model": ..., "critic": ...}``).
    meta : dict
        Metadata; ``json_safe`` is applied, NaN written as null.
    id_key, id_prefix : str
        The metadata gets ``meta[id_key] = f"{id_prefix}-{hash}"``, hash = the first 12 hex digits of the
        SHA-256 of the weights file (and of `id_extra`'s JSON, when given), and ``weights_file``.

    Returns
    -------
    dict : the metadata as written.
    """
    import torch

    path = Path(path)
    if path.suffix != ".pt":
        raise ValueError(f"checkpoint path must end in .pt, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)

    def cpu(d):
        return {k: cpu(v) if isinstance(v, dict) else v.detach().cpu().contiguous() for k, v in d.items()}

    tmp = path.with_suffix(".pt.tmp")
    torch.save(cpu(state), tmp)
    h = hashlib.sha256(tmp.read_bytes())
    if id_extra is not None:
        h.update(json.dumps(json_safe(id_extra), sort_keys=True).encode())
    meta = json_safe(dict(meta))
    meta[id_key] = f"{id_prefix}-{h.hexdigest()[:12]}"
    meta["weights_file"] = path.name
    mtmp = meta_path(path).with_suffix(".json.tmp")
    mtmp.write_text(json.dumps(meta, indent=1, allow_nan=False))
    tmp.replace(path)
    mtmp.replace(meta_path(path))
    return meta


def read_metadata(path, *, required: Sequence[str], format_version, error: type[Exception] = None,
                  label: str = "checkpoint", meta_label: str = "checkpoint metadata",
                  missing_hint: str = "", weights_required: bool = True) -> tuple[Path, dict]:
    """Check that checkpoint `path` and its JSON metadata exist and read the metadata.

    Both files must exist (the weights file only when `weights_required`: naming a checkpoint's identity
    needs its metadata alone), the JSON must parse, hold the `required` fields and have `format_version`.

    Returns
    -------
    (metadata path, metadata dict)

    Raises
    ------
    `error` (default CheckpointFileError), naming the file and what is wrong.
    """
    error = error or CheckpointFileError
    path = Path(path)
    mp = meta_path(path)
    if weights_required and not path.is_file():
        raise error(f"{label} {path} does not exist")
    if not mp.is_file():
        raise error(f"{label} metadata {mp} does not exist (expected beside {path.name})")
    try:
        meta = json.loads(mp.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise error(f"{meta_label} {mp} is not valid JSON: {e}") from e
    if not isinstance(meta, dict):
        raise error(f"{meta_label} {mp} holds {type(meta).__name__}, expected a JSON object")
    missing = [k for k in required if k not in meta]
    if missing:
        raise error(f"{meta_label} {mp} lacks the fields {missing}{missing_hint}")
    if meta["format_version"] != format_version:
        raise error(f"{meta_label} {mp}: format_version is {meta['format_version']}, expected {format_version}")
    return mp, meta


def read_weights(path, *, error: type[Exception] = None, label: str = "checkpoint") -> dict:
    """The tensors of checkpoint `path`, read with ``torch.load(weights_only=True)`` onto the CPU."""
    import torch

    error = error or CheckpointFileError
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise error(f"{label} {path} cannot be read as a weights-only state_dict: {e}") from e
