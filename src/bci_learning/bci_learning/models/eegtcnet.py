"""EEG-TCNet (Ingolfsson et al. 2020), adapted to regression."""
from __future__ import annotations

import torch
from torch import nn

from .base import DecoderNet
from .blocks import Conv2dWithMaxNorm, SameTemporalConv2d, check_window_fits, pooled_length


class _CausalConv1d(nn.Conv1d):
    """Dilated 1-D convolution padded on the left only, so output step t sees inputs up to t."""

    def __init__(self, n_in: int, n_out: int, kernel_size: int, dilation: int):
        super().__init__(n_in, n_out, kernel_size, dilation=dilation, bias=False)
        self.left_padding = (kernel_size - 1) * dilation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, C_in, L)
        return super().forward(nn.functional.pad(x, (self.left_padding, 0)))  # (B, C_out, L)


class _TemporalBlock(nn.Module):
    """Residual block of the TCN: two dilated causal convolutions, each with BatchNorm, ELU and dropout."""

    def __init__(self, n_in: int, n_filters: int, kernel_size: int, dilation: int, drop_prob: float):
        super().__init__()
        self.conv_1 = _CausalConv1d(n_in, n_filters, kernel_size, dilation)
        self.bn_1 = nn.BatchNorm1d(n_filters)
        self.conv_2 = _CausalConv1d(n_filters, n_filters, kernel_size, dilation)
        self.bn_2 = nn.BatchNorm1d(n_filters)
        self.drop = nn.Dropout(drop_prob)
        self.residual = nn.Conv1d(n_in, n_filters, 1) if n_in != n_filters else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, C_in, L)
        out = self.drop(nn.functional.elu(self.bn_1(self.conv_1(x))))  # (B, FT, L)
        out = self.drop(nn.functional.elu(self.bn_2(self.conv_2(out))))  # (B, FT, L)
        res = x if self.residual is None else self.residual(x)  # (B, FT, L)
        return nn.functional.elu(out + res)  # (B, FT, L)


class EEGTCNet(DecoderNet):
    """EEG-TCNet of Ingolfsson et al. (2020) with a linear regression head.

    An EEGNet front (temporal convolution of F1 filters of ``kernel_length`` samples (KE), depthwise
    spatial convolution with depth multiplier D, average pooling by ``pool1_length``, separable
    convolution to F2 = F1 * D, average pooling by ``pool2_length``, dropout ``drop_prob`` (pe)) feeds a
    temporal convolutional network of ``tcn_depth`` (L) residual blocks of dilated causal convolutions
    (``tcn_filters`` (FT) filters of ``tcn_kernel_size`` (KT), dilations 1, 2, 4, ..., dropout
    ``tcn_drop_prob`` (pt)). The last time step of the TCN goes to a linear layer to ``n_outputs``
    (the paper's softmax classifier replaced for regression; no max-norm on it).

    Adaptations: ``kernel_length`` defaults to 64 samples, the paper's 32 at 250 Hz in time (128 ms) at
    the dataset's 500 Hz; pooling keeps a partial last window (``ceil_mode``) so any window from 1 sample
    up works; EMG (resampled to the EEG rate) is concatenated to the EEG as extra electrodes
    (standardise each channel on training data).

    Parameters
    ----------
    n_eeg_channels, n_samples, n_outputs, n_emg_channels : int
        Electrodes, window length (samples), outputs, EMG channels (0 for EEG only).
    F1, D : int
        Temporal filters and depth multiplier of the EEGNet front.
    kernel_length : int
        KE, temporal kernel of the front, in samples.
    separable_kernel_length : int
        Depthwise kernel of the separable convolution.
    pool1_length, pool2_length : int
        Average-pooling lengths of the front.
    drop_prob : float
        pe, dropout of the front.
    tcn_depth : int
        L, residual blocks.
    tcn_kernel_size : int
        KT, kernel of the dilated convolutions.
    tcn_filters : int
        FT, filters of the dilated convolutions.
    tcn_drop_prob : float
        pt, dropout of the TCN.

    References
    ----------
    .. [1] Ingolfsson, T. M., Hersche, M., Wang, X., Kobayashi, N., Cavigelli, L., & Benini, L. (2020).
       EEG-TCNet: An accurate temporal convolutional network for embedded motor-imagery brain-machine
       interfaces. IEEE SMC 2020, 2958-2965. arXiv:2006.00622.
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
        kernel_length: int = 64,
        separable_kernel_length: int = 16,
        pool1_length: int = 8,
        pool2_length: int = 8,
        drop_prob: float = 0.2,
        tcn_depth: int = 2,
        tcn_kernel_size: int = 4,
        tcn_filters: int = 12,
        tcn_drop_prob: float = 0.3,
        model_name: str = "eegtcnet",
    ):
        super().__init__(n_eeg_channels, n_samples, n_outputs, n_emg_channels, model_name)
        n_electrodes = self.n_electrodes
        F2 = F1 * D

        def final_length(t: int) -> int:
            return pooled_length(pooled_length(t, pool1_length, ceil_mode=True), pool2_length, ceil_mode=True)

        check_window_fits(model_name, n_samples, lambda t: final_length(t) >= 1, "at least one time step")
        self.n_tcn_steps = final_length(n_samples)
        # EEGNet front
        self.conv_temporal = SameTemporalConv2d(1, F1, kernel_length, bias=False)
        self.bn_temporal = nn.BatchNorm2d(F1)
        self.conv_spatial = Conv2dWithMaxNorm(F1, F2, (n_electrodes, 1), groups=F1, bias=False, max_norm=1.0)
        self.bn_spatial = nn.BatchNorm2d(F2)
        self.pool1 = nn.AvgPool2d((1, pool1_length), ceil_mode=True)
        self.conv_separable_depth = SameTemporalConv2d(F2, F2, separable_kernel_length, groups=F2, bias=False)
        self.conv_separable_point = nn.Conv2d(F2, F2, 1, bias=False)
        self.bn_separable = nn.BatchNorm2d(F2)
        self.pool2 = nn.AvgPool2d((1, pool2_length), ceil_mode=True)
        self.drop = nn.Dropout(drop_prob)
        # TCN
        blocks = []
        n_in = F2
        for i in range(tcn_depth):
            blocks.append(_TemporalBlock(n_in, tcn_filters, tcn_kernel_size, 2 ** i, tcn_drop_prob))
            n_in = tcn_filters
        self.tcn = nn.Sequential(*blocks)
        self.fc_out = nn.Linear(n_in, n_outputs)

    def forward(self, eeg: torch.Tensor, emg: torch.Tensor | None = None) -> torch.Tensor:
        """``eeg`` (B, C, T) and ``emg`` (B, C_emg, T) or None -> (B, n_outputs)."""
        self.check_inputs(eeg, emg)
        x = eeg if emg is None else torch.cat([eeg, emg], dim=1)  # (B, E, T), EMG as extra electrodes
        x = self.bn_temporal(self.conv_temporal(x.unsqueeze(1)))  # (B, F1, E, T)
        x = nn.functional.elu(self.bn_spatial(self.conv_spatial(x)))  # (B, F2, 1, T)
        x = self.drop(self.pool1(x))  # (B, F2, 1, T/pool1)
        x = self.conv_separable_point(self.conv_separable_depth(x))  # (B, F2, 1, T/pool1)
        x = nn.functional.elu(self.bn_separable(x))  # (B, F2, 1, T/pool1)
        x = self.drop(self.pool2(x)).squeeze(2)  # (B, F2, L), L = T/(pool1*pool2)
        x = self.tcn(x)  # (B, FT, L)
        return self.fc_out(x[:, :, -1])  # (B, n_outputs), from the last (newest) step
