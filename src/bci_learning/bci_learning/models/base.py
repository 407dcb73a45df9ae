"""The base class of the decoder networks: the constructor arguments every architecture shares."""
from __future__ import annotations

import torch
from torch import nn

from .blocks import check_inputs

__all__ = ["DecoderNet"]


class DecoderNet(nn.Module):
    """A network ``forward(eeg (B, C, T), emg (B, C_emg, T) or None) -> (B, n_outputs)``.

    Parameters
    ----------
    n_eeg_channels : int
        EEG electrodes (C).
    n_samples : int
        Window length T, samples.
    n_outputs : int
        Outputs (6: index then thumb x, y, z).
    n_emg_channels : int
        EMG channels fused with the EEG (0: EEG alone).
    model_name : str
        The architecture's registry name, used in messages.
    """

    def __init__(self, n_eeg_channels: int, n_samples: int, n_outputs: int, n_emg_channels: int, model_name: str):
        super().__init__()
        self.model_name = model_name
        self.n_eeg_channels = n_eeg_channels
        self.n_emg_channels = n_emg_channels
        self.n_samples = n_samples
        self.n_outputs = n_outputs

    @property
    def n_electrodes(self) -> int:
        """EEG and EMG channels together (EMG as extra electrodes in the architectures that fuse that way)."""
        return self.n_eeg_channels + self.n_emg_channels

    def check_inputs(self, eeg: torch.Tensor, emg: torch.Tensor | None) -> None:
        """Raise ValueError naming the model when the inputs' shapes do not fit it."""
        check_inputs(self.model_name, eeg, emg, self.n_eeg_channels, self.n_emg_channels, self.n_samples)
