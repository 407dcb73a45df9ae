"""Copilot checkpoints: ``name.pt`` (a dict of two state_dicts, loaded with ``torch.load(weights_only=True)``)
plus ``name.json`` (everything else). ROS-free.
"""
from __future__ import annotations

from pathlib import Path

from bci_data.checkpoint_files import meta_path, read_metadata, read_weights, write_checkpoint

from .copilot import _REQUIRED, COPILOT_FORMAT_VERSION, Copilot, CopilotError
from .networks import build_critic, build_label_model

__all__ = ["save_copilot", "load_copilot", "copilot_meta_path"]


def copilot_meta_path(path) -> Path:
    """The JSON metadata file of copilot checkpoint ``path`` (as every checkpoint's: same name, ``.json``)."""
    return meta_path(path)


def save_copilot(path, copilot: Copilot) -> Path:
    """Write ``path`` (.pt: {'label_model': state_dict, 'critic': state_dict}) and ``path.json`` (metadata).

    A ``copilot_id`` (hash of the weights and thresholds) is added to the metadata.
    """
    path = Path(path)
    if path.suffix != ".pt":
        raise ValueError(f"copilot checkpoint path must end in .pt, got {path}")
    state = {"label_model": copilot.label_net.state_dict(), "critic": copilot.critic_net.state_dict()}
    meta = dict(copilot.meta)
    meta["format_version"] = COPILOT_FORMAT_VERSION
    # the id covers the calibration too: the same weights with other thresholds are another copilot
    copilot.meta = write_checkpoint(path, state, meta, id_key="copilot_id", id_prefix="copilot",
                                    id_extra=copilot.meta["curves"])
    return path


def load_copilot(path) -> Copilot:
    """Load a copilot checkpoint (weights with ``weights_only=True``).

    Raises
    ------
    CopilotError
        When a file is missing or malformed, or the weights do not fit the architectures described.
    """
    path = Path(path)
    mp, meta = read_metadata(path, required=_REQUIRED, format_version=COPILOT_FORMAT_VERSION, error=CopilotError,
                             label="copilot checkpoint", meta_label="copilot metadata",
                             missing_hint=" (is it a decoder checkpoint?)")
    try:
        label_net = build_label_model(meta["label_model"])
        critic = build_critic(**meta["critic"])
    except (TypeError, ValueError) as e:
        raise CopilotError(f"copilot metadata {mp}: cannot build its networks: {e}") from e
    state = read_weights(path, error=CopilotError, label="copilot checkpoint")
    try:
        label_net.load_state_dict(state["label_model"])
        critic.load_state_dict(state["critic"])
    except Exception as e:
        raise CopilotError(f"copilot checkpoint {path}: weights cannot be loaded into the networks in {mp.name}: "
                           f"{e}") from e
    try:
        return Copilot(label_net, critic, meta)
    except (KeyError, ValueError) as e:
        raise CopilotError(f"copilot metadata {mp}: {e}") from e
