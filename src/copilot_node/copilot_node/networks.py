"""The copilot's networks: the label model (the decoder's architecture, 5 outputs) and the critic.

* The label model is ``bci_learning.models.build_model`` with the decoder's configuration and
  ``n_outputs=5``: logits over SEARCHING..RETURNING for the window's last sample, from the same
  inputs as the decoder (EEG, and EMG when the decoder fuses it). A ridge decoder's copilot uses the
  default network on the same inputs.
* The critic (:class:`CriticNet`) scores how far a decoded point can be trusted from three inputs:
  the window (EEG, with the EMG channels appended when the decoder uses EMG), the decoder's output
  for it (normalised as the decoder's targets) and the state machine's state (one-hot). The window
  passes through a shallow filter bank: spatial filters (a 1 x 1 convolution over the channels, as in
  common spatial patterns), a temporal filter per spatial filter (a depthwise convolution), squaring,
  average pooling and a logarithm: the log band power of each filtered component in a few time
  slices, the features of Ang et al. (2008, filter-bank CSP) and of Schirrmeister et al. (2017,
  Shallow ConvNet), here with the spatial step first, which is about fifteen times cheaper. Its
  features join the decoder output and the state in a two-layer perceptron with one logit. The
  logit's sigmoid is the confidence that the point's midpoint error is under the critic's tolerance
  (see ``copilot_node.training``).
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from .states import N_STATES

__all__ = ["CriticNet", "critic_config", "build_critic", "label_model_config", "build_label_model"]

_CRITIC_DEFAULTS: dict[str, Any] = dict(n_channels=32, n_samples=250, n_decoder_outputs=6, n_states=N_STATES,
                                        n_filters=8, kernel_length=25, pool_length=75, pool_stride=25,
                                        hidden=32, dropout=0.25)


class CriticNet(nn.Module):
    """Confidence logit for one decoded point.

    Parameters
    ----------
    n_channels, n_samples : int
        Window shape (channels: EEG electrodes, then EMG channels if any; samples).
    n_decoder_outputs : int
        Decoder outputs per point (6: index then thumb, normalised).
    n_states : int
        States in the one-hot state input (5).
    n_filters : int
        Spatial filters (each with its own temporal filter) of the filter bank.
    kernel_length : int
        Temporal kernel, samples (25 = 50 ms at 500 Hz).
    pool_length, pool_stride : int
        Average pooling of the squared filter outputs, samples.
    hidden : int
        Width of the perceptron's hidden layer.
    dropout : float
    """

    def __init__(self, *, n_channels: int = 32, n_samples: int = 250, n_decoder_outputs: int = 6,
                 n_states: int = N_STATES, n_filters: int = 8, kernel_length: int = 25, pool_length: int = 75,
                 pool_stride: int = 25, hidden: int = 32, dropout: float = 0.25):
        super().__init__()
        for name, v in (("n_channels", n_channels), ("n_samples", n_samples), ("n_filters", n_filters),
                        ("kernel_length", kernel_length), ("pool_length", pool_length),
                        ("pool_stride", pool_stride), ("hidden", hidden), ("n_states", n_states)):
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"CriticNet: {name} must be an integer >= 1, got {v!r}")
        if n_samples < kernel_length + pool_length - 1:
            raise ValueError(f"CriticNet: n_samples ({n_samples}) must be >= kernel_length + pool_length - 1 "
                             f"({kernel_length + pool_length - 1})")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"CriticNet: dropout must be in [0, 1), got {dropout!r}")
        self.n_channels, self.n_samples = n_channels, n_samples
        self.n_decoder_outputs, self.n_states = n_decoder_outputs, n_states
        self.spatial = nn.Conv1d(n_channels, n_filters, 1, bias=False)
        self.bn = nn.BatchNorm1d(n_filters)
        self.temporal = nn.Conv1d(n_filters, n_filters, kernel_length, groups=n_filters, bias=False)
        self.pool = nn.AvgPool1d(pool_length, stride=pool_stride)
        n_t = (n_samples - kernel_length + 1 - pool_length) // pool_stride + 1
        self.n_eeg_features = n_filters * n_t
        self.eeg_proj = nn.Linear(self.n_eeg_features, hidden)
        self.head = nn.Sequential(
            nn.Linear(hidden + n_decoder_outputs + n_states, hidden), nn.ELU(), nn.Dropout(dropout),
            nn.Linear(hidden, 1))
        self.drop = nn.Dropout(dropout)

    def forward(self, window: torch.Tensor, decoder_out: torch.Tensor, state_onehot: torch.Tensor) -> torch.Tensor:
        """window (B, C, T) normalised; decoder_out (B, 6) normalised; state_onehot (B, 5) -> logits (B,)."""
        return self.score(self.embed(window), decoder_out, state_onehot)

    def embed(self, window: torch.Tensor) -> torch.Tensor:
        """The window's part, (B, C, T) -> (B, hidden): it depends on neither the decoder's output nor the
        state, so a streaming copilot computes it as soon as the window's samples are in."""
        x = self.bn(self.spatial(window))          # (B, F, T) spatially filtered components
        x = self.temporal(x)                       # (B, F, T - k + 1) each band-passed by its own kernel
        x = self.pool(x * x)                       # (B, F, n_t) power per time slice
        x = torch.log(torch.clamp(x, min=1e-6))
        x = self.drop(x.flatten(1))                # (B, F * n_t)
        return torch.nn.functional.elu(self.eeg_proj(x))  # (B, hidden)

    def score(self, embedding: torch.Tensor, decoder_out: torch.Tensor, state_onehot: torch.Tensor) -> torch.Tensor:
        """The rest: the window's embedding (B, hidden), decoder_out (B, 6), state_onehot (B, 5) -> logits (B,)."""
        z = torch.cat([embedding, decoder_out, state_onehot], dim=1)
        return self.head(z).squeeze(1)             # (B,)


def critic_config(**overrides: Any) -> dict:
    """The critic's full configuration (JSON-able); ``build_critic(**config)`` rebuilds it."""
    unknown = set(overrides) - set(_CRITIC_DEFAULTS) - {"name"}
    if unknown:
        raise ValueError(f"unknown critic settings {sorted(unknown)}; allowed: {sorted(_CRITIC_DEFAULTS)}")
    cfg = dict(_CRITIC_DEFAULTS)
    cfg.update({k: v for k, v in overrides.items() if k != "name"})
    cfg["name"] = "critic_shallow"
    return cfg


def build_critic(**config: Any) -> CriticNet:
    """A :class:`CriticNet` from its configuration (see :func:`critic_config`)."""
    cfg = critic_config(**config)
    cfg.pop("name")
    return CriticNet(**cfg)


def label_model_config(decoder_model_config: dict, **overrides: Any) -> dict:
    """Configuration of the label model: the decoder's architecture and inputs, 5 outputs.

    Parameters
    ----------
    decoder_model_config : dict
        The decoder checkpoint's ``meta['model']`` (its inputs, EEG and EMG channels, are kept).
    **overrides
        Architecture overrides (e.g. smaller sizes for tests).
    """
    from bci_learning.models import MODEL_NAMES, DEFAULT_MODEL, model_config

    if not isinstance(decoder_model_config, dict) or "name" not in decoder_model_config:
        raise ValueError(f"decoder_model_config must be a checkpoint's meta['model'] dict with a 'name', "
                         f"got {decoder_model_config!r}")
    name = decoder_model_config["name"]
    if name in MODEL_NAMES:
        base = {k: v for k, v in decoder_model_config.items() if k != "name"}
    else:  # e.g. ridge: no network to copy, use the default architecture on the same inputs
        name, base = DEFAULT_MODEL, {k: decoder_model_config[k] for k in ("n_eeg_channels", "n_samples",
                                                                          "n_emg_channels")
                                     if k in decoder_model_config}
    base.update(overrides)
    base["n_outputs"] = N_STATES
    return model_config(name, **base)


def build_label_model(config: dict) -> nn.Module:
    """The label model from its configuration (:func:`label_model_config`)."""
    from bci_learning.models import build_model

    return build_model(**config)
