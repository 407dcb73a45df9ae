"""Copilot checkpoints: ``name.pt`` (a dict of two state_dicts, loaded with ``torch.load(weights_only=True)``)
plus ``name.json`` (everything else). ROS-free.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import torch

from .copilot import _REQUIRED, COPILOT_FORMAT_VERSION, Copilot, CopilotError
from .networks import build_critic, build_label_model

__all__ = ["save_copilot", "load_copilot", "copilot_meta_path"]


def copilot_meta_path(path) -> Path:
    """The JSON metadata file of copilot checkpoint ``path`` (as every checkpoint's: same name, ``.json``)."""
    from decoder_node.checkpoint import meta_path

    return meta_path(path)


# ---------------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------------
def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, Path):
        return str(o)
    return o


def save_copilot(path, copilot: Copilot) -> Path:
    """Write ``path`` (.pt: {'label_model': state_dict, 'critic': state_dict}) and ``path.json`` (metadata).

    A ``copilot_id`` (hash of the weights and thresholds) is added to the metadata.
    """
    path = Path(path)
    if path.suffix != ".pt":
        raise ValueError(f"copilot checkpoint path must end in .pt, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {"label_model": {k: v.detach().cpu().contiguous() for k, v in copilot.label_net.state_dict().items()},
             "critic": {k: v.detach().cpu().contiguous() for k, v in copilot.critic_net.state_dict().items()}}
    tmp = path.with_suffix(".pt.tmp")
    torch.save(state, tmp)
    h = hashlib.sha256(tmp.read_bytes())
    h.update(json.dumps(_jsonable(copilot.meta["curves"]), sort_keys=True).encode())
    meta = dict(copilot.meta)
    meta["format_version"] = COPILOT_FORMAT_VERSION
    meta["copilot_id"] = f"copilot-{h.hexdigest()[:12]}"
    meta["weights_file"] = path.name
    mtmp = copilot_meta_path(path).with_suffix(".json.tmp")
    mtmp.write_text(json.dumps(_jsonable(meta), indent=1, allow_nan=False))
    tmp.replace(path)
    mtmp.replace(copilot_meta_path(path))
    copilot.meta = meta
    return path


def load_copilot(path) -> Copilot:
    """Load a copilot checkpoint (weights with ``weights_only=True``).

    Raises
    ------
    CopilotError
        When a file is missing or malformed, or the weights do not fit the architectures described.
    """
    from decoder_node.checkpoint import read_metadata

    path = Path(path)
    mp, meta = read_metadata(path, required=_REQUIRED, format_version=COPILOT_FORMAT_VERSION, error=CopilotError,
                             label="copilot checkpoint", meta_label="copilot metadata",
                             missing_hint=" (is it a decoder checkpoint?)")
    try:
        label_net = build_label_model(meta["label_model"])
        critic = build_critic(**meta["critic"])
    except (TypeError, ValueError) as e:
        raise CopilotError(f"copilot metadata {mp}: cannot build its networks: {e}") from e
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        label_net.load_state_dict(state["label_model"])
        critic.load_state_dict(state["critic"])
    except Exception as e:  # noqa: BLE001 - torch raises several types for a bad file
        raise CopilotError(f"copilot checkpoint {path}: weights cannot be loaded into the networks in {mp.name}: "
                           f"{e}") from e
    try:
        return Copilot(label_net, critic, meta)
    except (KeyError, ValueError) as e:
        raise CopilotError(f"copilot metadata {mp}: {e}") from e
