"""Deep ConvNet (Schirrmeister et al. 2017), adapted to regression."""
from __future__ import annotations

import torch
from torch import nn

from .base import DecoderNet
from .blocks import SameTemporalConv2d, check_window_fits


class DeepConvNet(DecoderNet):
    """Deep ConvNet of Schirrmeister et al. (2017) with a linear regression head.

    Block 1: a temporal convolution (``n_filters_time`` of ``filter_time_length``) followed by a spatial
    convolution over all electrodes (``n_filters_spat``, the paper's split first layer), BatchNorm, ELU,
    max pooling. Blocks 2-4: a temporal convolution (``n_filters_2/3/4`` of ``filter_length_2/3/4``),
    BatchNorm, ELU, max pooling, each preceded by dropout. Sizes default to braindecode's Deep4Net.
    The dense softmax layer is replaced by a linear layer to ``n_outputs`` on the flattened features.

    Adaptations: the temporal convolutions are zero-padded to keep their length and the poolings keep a
    partial last window (``ceil_mode``), so any window from 1 sample up works (the paper's unpadded
    sizes need 441 samples or more); EMG (resampled to the EEG rate) is concatenated to the EEG as
    extra electrodes (standardise each channel on training data).

    Parameters
    ----------
    n_eeg_channels, n_samples, n_outputs, n_emg_channels : int
        Electrodes, window length (samples), outputs, EMG channels (0 for EEG only).
    n_filters_time, n_filters_spat : int
        Filters of the temporal and of the spatial convolution of block 1.
    filter_time_length : int
        Temporal kernel of block 1, in samples.
    pool_time_length, pool_time_stride : int
        Max-pooling length and stride of every block.
    n_filters_2, n_filters_3, n_filters_4 : int
        Filters of blocks 2-4.
    filter_length_2, filter_length_3, filter_length_4 : int
        Temporal kernels of blocks 2-4.
    drop_prob : float
        Dropout before blocks 2-4.

    References
    ----------
    .. [1] Schirrmeister, R. T., Springenberg, J. T., Fiederer, L. D. J., Glasstetter, M.,
       Eggensperger, K., Tangermann, M., Hutter, F., Burgard, W. & Ball, T. (2017). Deep learning with
       convolutional neural networks for EEG decoding and visualization. Human Brain Mapping, 38(11),
       5391-5420.
    """

    def __init__(
        self,
        n_eeg_channels: int = 32,
        n_samples: int = 250,
        n_outputs: int = 6,
        n_emg_channels: int = 0,
        *,
        n_filters_time: int = 25,
        n_filters_spat: int = 25,
        filter_time_length: int = 10,
        pool_time_length: int = 3,
        pool_time_stride: int = 3,
        n_filters_2: int = 50,
        filter_length_2: int = 10,
        n_filters_3: int = 100,
        filter_length_3: int = 10,
        n_filters_4: int = 200,
        filter_length_4: int = 10,
        drop_prob: float = 0.5,
        model_name: str = "deepconvnet",
    ):
        super().__init__(n_eeg_channels, n_samples, n_outputs, n_emg_channels, model_name)
        if pool_time_stride > pool_time_length:
            raise ValueError(
                f"{model_name}: pool_time_stride={pool_time_stride} must not exceed "
                f"pool_time_length={pool_time_length}"
            )
        n_electrodes = self.n_electrodes

        def pooled(t: int) -> int:
            # MaxPool with ceil_mode: ceil((t - length) / stride) + 1 windows, at least one when t >= 1
            if t < 1:
                return 0
            return max(1, -(-(t - pool_time_length) // pool_time_stride) + 1)

        def final_length(t: int) -> int:
            for _ in range(4):
                t = pooled(t)
            return t

        check_window_fits(model_name, n_samples, lambda t: final_length(t) >= 1, "at least one time step")
        self.n_final_samples = final_length(n_samples)

        def pool() -> nn.Module:
            return nn.MaxPool2d((1, pool_time_length), stride=(1, pool_time_stride), ceil_mode=True)

        self.conv_time = SameTemporalConv2d(1, n_filters_time, filter_time_length)
        self.conv_spat = nn.Conv2d(n_filters_time, n_filters_spat, (n_electrodes, 1), bias=False)
        self.bn_1 = nn.BatchNorm2d(n_filters_spat)
        self.pool_1 = pool()
        blocks = []
        n_in = n_filters_spat
        later_blocks = ((n_filters_2, filter_length_2), (n_filters_3, filter_length_3), (n_filters_4, filter_length_4))
        for n_out, length in later_blocks:
            blocks.append(nn.Sequential(
                nn.Dropout(drop_prob),
                SameTemporalConv2d(n_in, n_out, length, bias=False),
                nn.BatchNorm2d(n_out),
                nn.ELU(),
                pool(),
            ))
            n_in = n_out
        self.blocks = nn.Sequential(*blocks)
        self.fc_out = nn.Linear(n_filters_4 * self.n_final_samples, n_outputs)

    def forward(self, eeg: torch.Tensor, emg: torch.Tensor | None = None) -> torch.Tensor:
        """``eeg`` (B, C, T) and ``emg`` (B, C_emg, T) or None -> (B, n_outputs)."""
        self.check_inputs(eeg, emg)
        x = eeg if emg is None else torch.cat([eeg, emg], dim=1)  # (B, E, T), EMG as extra electrodes
        x = self.conv_time(x.unsqueeze(1))  # (B, n_filters_time, E, T)
        x = nn.functional.elu(self.bn_1(self.conv_spat(x)))  # (B, n_filters_spat, 1, T)
        x = self.pool_1(x)  # (B, n_filters_spat, 1, T1), T1 = ceil((T - pool) / stride) + 1
        x = self.blocks(x)  # (B, n_filters_4, 1, T4)
        return self.fc_out(x.flatten(1))  # (B, n_outputs)
