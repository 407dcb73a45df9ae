"""EEGNet (Lawhern et al. 2018), adapted to regression."""
from __future__ import annotations

import torch
from torch import nn

from .base import DecoderNet
from .blocks import Conv2dWithMaxNorm, SameTemporalConv2d, check_window_fits, pooled_length


class EEGNet(DecoderNet):
    """EEGNet-4,2 of Lawhern et al. (2018) with a linear regression head.

    A temporal convolution (F1 filters of ``kernel_length`` samples), a depthwise spatial convolution
    (D filters per temporal filter, max-norm 1), average pooling by ``pool1_length``, a separable
    convolution (depthwise ``separable_kernel_length`` then pointwise to F2), average pooling by
    ``pool2_length``; BatchNorm, ELU and dropout as in the paper; sizes default to braindecode's EEGNetv4.
    The classifier is replaced by a linear layer to ``n_outputs`` on the flattened features.

    Adaptations: pooling keeps a partial last window (``ceil_mode``), so any window from 1 sample up works
    (50 samples give 13 then 2 time steps); EMG (resampled to the EEG rate) is concatenated to the EEG
    as extra electrodes, so the spatial filters mix both (standardise each channel on training data
    so both scales are comparable).

    Parameters
    ----------
    n_eeg_channels, n_samples, n_outputs, n_emg_channels : int
        Electrodes, window length (samples), outputs, EMG channels (0 for EEG only).
    F1 : int
        Temporal filters.
    D : int
        Spatial filters per temporal filter (depth multiplier).
    F2 : int
        Pointwise filters of the separable convolution.
    kernel_length : int
        Temporal kernel length, in samples.
    separable_kernel_length : int
        Depthwise kernel of the separable convolution, in samples after the first pooling.
    pool1_length, pool2_length : int
        Average-pooling lengths.
    drop_prob : float
        Dropout probability.
    max_norm_spatial : float
        Max L2 norm of each depthwise spatial filter.

    References
    ----------
    .. [1] Lawhern, V. J., Solon, A. J., Waytowich, N. R., Gordon, S. M., Hung, C. P., & Lance, B. J.
       (2018). EEGNet: a compact convolutional neural network for EEG-based brain-computer interfaces.
       Journal of Neural Engineering, 15(5), 056013.
    """

    def __init__(
        self,
        n_eeg_channels: int = 32,
        n_samples: int = 250,
        n_outputs: int = 6,
        n_emg_channels: int = 0,
        *,
        F1: int = 8,
        D: int = 2,
        F2: int = 16,
        kernel_length: int = 64,
        separable_kernel_length: int = 16,
        pool1_length: int = 4,
        pool2_length: int = 8,
        drop_prob: float = 0.25,
        max_norm_spatial: float = 1.0,
        model_name: str = "eegnet",
    ):
        super().__init__(n_eeg_channels, n_samples, n_outputs, n_emg_channels, model_name)
        n_electrodes = self.n_electrodes

        def final_length(t: int) -> int:
            return pooled_length(pooled_length(t, pool1_length, ceil_mode=True), pool2_length, ceil_mode=True)

        check_window_fits(model_name, n_samples, lambda t: final_length(t) >= 1, "at least one time step")
        self.n_final_samples = final_length(n_samples)
        self.conv_temporal = SameTemporalConv2d(1, F1, kernel_length, bias=False)
        self.bn_temporal = nn.BatchNorm2d(F1)
        self.conv_spatial = Conv2dWithMaxNorm(
            F1, F1 * D, (n_electrodes, 1), groups=F1, bias=False, max_norm=max_norm_spatial
        )
        self.bn_spatial = nn.BatchNorm2d(F1 * D)
        self.pool1 = nn.AvgPool2d((1, pool1_length), ceil_mode=True)
        self.drop1 = nn.Dropout(drop_prob)
        self.conv_separable_depth = SameTemporalConv2d(
            F1 * D, F1 * D, separable_kernel_length, groups=F1 * D, bias=False
        )
        self.conv_separable_point = nn.Conv2d(F1 * D, F2, 1, bias=False)
        self.bn_separable = nn.BatchNorm2d(F2)
        self.pool2 = nn.AvgPool2d((1, pool2_length), ceil_mode=True)
        self.drop2 = nn.Dropout(drop_prob)
        self.fc_out = nn.Linear(F2 * self.n_final_samples, n_outputs)

    def forward(self, eeg: torch.Tensor, emg: torch.Tensor | None = None) -> torch.Tensor:
        """``eeg`` (B, C, T) and ``emg`` (B, C_emg, T) or None -> (B, n_outputs)."""
        self.check_inputs(eeg, emg)
        x = eeg if emg is None else torch.cat([eeg, emg], dim=1)  # (B, E, T), EMG as extra electrodes
        x = self.bn_temporal(self.conv_temporal(x.unsqueeze(1)))  # (B, F1, E, T)
        x = nn.functional.elu(self.bn_spatial(self.conv_spatial(x)))  # (B, F1*D, 1, T)
        x = self.drop1(self.pool1(x))  # (B, F1*D, 1, T/pool1)
        x = self.conv_separable_point(self.conv_separable_depth(x))  # (B, F2, 1, T/pool1)
        x = nn.functional.elu(self.bn_separable(x))  # (B, F2, 1, T/pool1)
        x = self.drop2(self.pool2(x))  # (B, F2, 1, T/(pool1*pool2))
        return self.fc_out(x.flatten(1))  # (B, n_outputs)
