"""The CNN-attention hand-motion decoder (multi-convolution, squeeze-and-excitation, self-attention)."""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from .base import DecoderNet
from .blocks import (
    ElectrodeSqueezeExcitation,
    MultiConvBlock,
    SelfAttentionBlock,
    SinusoidalPositionalEncoding,
    check_window_fits,
)
from .exported import channels_last_eeg_front, channels_last_se, embedded_tokens, exportable_front


class CNNAttention(DecoderNet):
    """CNN-attention network regressing hand positions from an EEG (and optionally EMG) window.

    Architecture of Li, Wang & Liu, "Copilot-Assisted Second-Thought Framework for Brain-to-Robot Hand
    Motion Decoding": a multi-convolution block (a long temporal convolution, parallel temporal
    convolutions of several kernel lengths, concatenated, a 1x1 fusion, average pooling), a
    squeeze-and-excitation block over electrodes, an embedding of each time step into a token (a
    convolution over all electrodes and fused filters), multi-head self-attention with a residual
    connection and LayerNorm, the mean over tokens, LayerNorm and two fully connected layers.

    EEG+EMG (``n_emg_channels > 0``): the EMG (band-passed and resampled to the EEG rate, the same samples
    as the EEG window) goes through its own multi-convolution and squeeze-and-excitation blocks, and both
    feature maps are concatenated along the electrode axis before the embedding convolution, which fuses
    them into one token per time step.

    The ``paper`` configuration reproduces the authors' sizes (~1.38 M parameters at 32 x 250). The
    default configuration is designed for a CPU: the input is brought from 500 Hz to 125 Hz before the
    convolutions (the EEG is low-passed at 40 Hz), with few filters and a small token size; its long
    temporal kernel spans 120 ms, as the paper's 63 samples at 500 Hz do.

    Parameters
    ----------
    n_eeg_channels : int
        EEG electrodes E.
    n_samples : int
        Window length T, in samples (EEG and EMG at the same rate).
    n_outputs : int
        Regression outputs (6: index then thumb x, y, z).
    n_emg_channels : int
        EMG channels; 0 for EEG only.
    n_filters_time : int
        Filters of the long temporal convolution.
    kernel_length_time : int
        Length of the long temporal convolution, in samples after the input pooling.
    input_pool_length : int
        Rate reduction before the parallel convolutions: the EEG is average-pooled over this many
        samples before its long convolution; the EMG's long convolution (``kernel_length_time *
        input_pool_length`` samples) is strided by it instead, which keeps EMG power above the new
        Nyquist frequency. 1 keeps the input rate (the paper).
    branch_kernels : sequence of int
        Kernel lengths of the parallel temporal convolutions (samples after the input pooling).
    n_filters_branch : int
        Filters per parallel convolution.
    n_filters_fusion : int
        Filters after the 1x1 fusion.
    pool_length : int
        Average pooling after the fusion (samples after the input pooling).
    separable : bool
        Depthwise-separable parallel convolutions.
    multi_conv_activation : {'elu', 'none'}
        Nonlinearity inside the multi-convolution blocks, after the concatenated branches and after
        the fusion.
    se_reduction : int
        Reduction ratio of the squeeze-and-excitation bottleneck.
    embed_dim : int
        Token size of the embedding and the attention.
    n_heads : int
        Attention heads (must divide ``embed_dim``).
    n_attention_layers : int
        Stacked self-attention blocks.
    positional_encoding : {'none', 'sinusoidal'}
        Position code added to the tokens before attention.
    n_hidden : int
        Units of the first fully connected layer.
    drop_prob : float
        Dropout probability (multi-convolution output, attention, hidden layer).
    use_se : bool
        Ablation switch: False removes the squeeze-and-excitation blocks.
    use_attention : bool
        Ablation switch: False removes the self-attention blocks (tokens go straight to the pooling).

    References
    ----------
    .. [1] Li, Wang & Liu, "Copilot-Assisted Second-Thought Framework for Brain-to-Robot Hand Motion
       Decoding".
    .. [2] Hu, Shen & Sun (2018), "Squeeze-and-Excitation Networks", CVPR.
    .. [3] Vaswani et al. (2017), "Attention Is All You Need", NeurIPS.
    """

    def __init__(
        self,
        n_eeg_channels: int = 32,
        n_samples: int = 250,
        n_outputs: int = 6,
        n_emg_channels: int = 0,
        *,
        n_filters_time: int = 8,
        kernel_length_time: int = 15,
        input_pool_length: int = 4,
        branch_kernels: Sequence[int] = (3, 5, 7, 9),
        n_filters_branch: int = 4,
        n_filters_fusion: int = 16,
        pool_length: int = 2,
        separable: bool = False,
        multi_conv_activation: str = "elu",
        se_reduction: int = 4,
        embed_dim: int = 32,
        n_heads: int = 4,
        n_attention_layers: int = 1,
        positional_encoding: str = "sinusoidal",
        n_hidden: int = 32,
        drop_prob: float = 0.25,
        use_se: bool = True,
        use_attention: bool = True,
        model_name: str = "cnn_attention",
    ):
        super().__init__(n_eeg_channels, n_samples, n_outputs, n_emg_channels, model_name)
        if embed_dim % n_heads != 0:
            raise ValueError(f"{model_name}: n_heads={n_heads} must divide embed_dim={embed_dim}")
        if positional_encoding not in ("none", "sinusoidal"):
            raise ValueError(
                f"{model_name}: positional_encoding must be 'none' or 'sinusoidal', got {positional_encoding!r}"
            )
        if multi_conv_activation not in ("elu", "none"):
            raise ValueError(
                f"{model_name}: multi_conv_activation must be 'elu' or 'none', got {multi_conv_activation!r}"
            )
        multi_conv_args = dict(
            n_filters_time=n_filters_time, kernel_length_time=kernel_length_time,
            input_pool_length=input_pool_length,
            branch_kernels=tuple(branch_kernels), n_filters_branch=n_filters_branch,
            n_filters_fusion=n_filters_fusion, pool_length=pool_length, separable=separable, drop_prob=drop_prob,
            activation=multi_conv_activation,
        )
        self.eeg_multi_conv = MultiConvBlock(downsampling="pool", **multi_conv_args)
        check_window_fits(
            model_name, n_samples, lambda t: self.eeg_multi_conv.output_length(t) >= 1,
            f"the input is pooled by {input_pool_length} and the features by {pool_length}; "
            "at least one token must be left",
        )
        self.n_tokens = self.eeg_multi_conv.output_length(n_samples)
        self.eeg_se = ElectrodeSqueezeExcitation(n_eeg_channels, se_reduction) if use_se else None
        if n_emg_channels > 0:
            self.emg_multi_conv = MultiConvBlock(downsampling="stride", **multi_conv_args)
            self.emg_se = ElectrodeSqueezeExcitation(n_emg_channels, se_reduction) if use_se else None
        else:
            self.emg_multi_conv = None
            self.emg_se = None
        n_electrodes = self.n_electrodes
        # one token per time step: a convolution over every electrode and fused filter
        self.embedding = nn.Conv2d(n_filters_fusion, embed_dim, (n_electrodes, 1))
        self.positional_encoding = (
            SinusoidalPositionalEncoding(embed_dim) if positional_encoding == "sinusoidal" else None
        )
        self.attention = (
            nn.Sequential(*[SelfAttentionBlock(embed_dim, n_heads, drop_prob) for _ in range(n_attention_layers)])
            if use_attention and n_attention_layers > 0 else None
        )
        self.norm = nn.LayerNorm(embed_dim)
        self.fc_hidden = nn.Linear(embed_dim, n_hidden)
        self.drop = nn.Dropout(drop_prob)
        self.fc_out = nn.Linear(n_hidden, n_outputs)

    def forward(self, eeg: torch.Tensor, emg: torch.Tensor | None = None) -> torch.Tensor:
        """Map windows to hand positions.

        Parameters
        ----------
        eeg : torch.Tensor
            ``(B, n_eeg_channels, n_samples)`` preprocessed EEG.
        emg : torch.Tensor or None
            ``(B, n_emg_channels, n_samples)`` preprocessed EMG at the EEG rate, or None for EEG only.

        Returns
        -------
        torch.Tensor
            ``(B, n_outputs)``.
        """
        self.check_inputs(eeg, emg)
        if torch.onnx.is_in_onnx_export() and exportable_front(self.eeg_multi_conv, int(eeg.shape[2])):
            x = self._exported_tokens(eeg, emg)  # (B, L, D): the same, as matrix products (models.exported)
        else:
            x = self._tokens(eeg, emg)  # (B, L, D)
        if self.positional_encoding is not None:
            x = self.positional_encoding(x)  # (B, L, D)
        if self.attention is not None:
            x = self.attention(x)  # (B, L, D)
        x = self.norm(x.mean(dim=1))  # (B, D)
        x = self.drop(nn.functional.elu(self.fc_hidden(x)))  # (B, n_hidden)
        return self.fc_out(x)  # (B, n_outputs)

    def _tokens(self, eeg: torch.Tensor, emg: torch.Tensor | None) -> torch.Tensor:
        """The windows as tokens ``(B, L, D)``: multi-convolution, squeeze-and-excitation, embedding."""
        x = self.eeg_multi_conv(eeg.unsqueeze(1))  # (B, F_fusion, E_eeg, L)
        if self.eeg_se is not None:
            x = self.eeg_se(x)  # (B, F_fusion, E_eeg, L)
        if self.emg_multi_conv is not None:
            m = self.emg_multi_conv(emg.unsqueeze(1))  # (B, F_fusion, E_emg, L)
            if self.emg_se is not None:
                m = self.emg_se(m)  # (B, F_fusion, E_emg, L)
            x = torch.cat([x, m], dim=2)  # (B, F_fusion, E_eeg + E_emg, L)
        x = self.embedding(x)[:, :, 0]  # (B, D, L) (an index, not squeeze(): no branch on a shape in an export)
        return x.transpose(1, 2)  # (B, L, D): one token per time step

    def _exported_tokens(self, eeg: torch.Tensor, emg: torch.Tensor | None) -> torch.Tensor:
        """:meth:`_tokens` in eval mode as an export records it: channels last, matrix products
        (:mod:`bci_learning.models.exported`); the EMG block (strided) as it is, then channels last."""
        x = channels_last_eeg_front(self.eeg_multi_conv, eeg.unsqueeze(1))  # (B, E_eeg, L, F_fusion)
        if self.eeg_se is not None:
            x = channels_last_se(self.eeg_se, x)  # (B, E_eeg, L, F_fusion)
        if self.emg_multi_conv is not None:
            m = self.emg_multi_conv(emg.unsqueeze(1))  # (B, F_fusion, E_emg, L)
            if self.emg_se is not None:
                m = self.emg_se(m)  # (B, F_fusion, E_emg, L)
            x = torch.cat([x, m.permute(0, 2, 3, 1)], dim=1)  # (B, E_eeg + E_emg, L, F_fusion)
        return embedded_tokens(self.embedding, x)  # (B, L, D)
