"""A transformer encoder on EEG patches, without a convolutional front."""
from __future__ import annotations

import torch
from torch import nn

from .base import DecoderNet
from .blocks import SinusoidalPositionalEncoding, check_window_fits


class EEGTransformer(DecoderNet):
    """Transformer encoder regressing hand positions from linearly embedded EEG patches.

    The window is cut into non-overlapping patches of ``patch_length`` samples across all electrodes
    (``patch_length=1`` embeds single time steps); each patch is flattened and linearly projected to
    ``d_model`` (as the patch embedding of Dosovitskiy et al. 2021), the fixed sinusoidal positional
    encoding of Vaswani et al. (2017) is added, ``n_layers`` pre-norm encoder layers follow, then the
    mean over tokens, LayerNorm and a linear layer to ``n_outputs``. No convolution anywhere: it is the
    attention-only baseline of the CNN-attention network.

    Adaptations: a window whose length is not a multiple of ``patch_length`` is zero-padded at its
    start (the oldest end), so the newest sample always closes the last patch and any window from 1
    sample up works; EMG (resampled to the EEG rate) is concatenated to the EEG as extra channels of each
    patch (standardise each channel on training data).

    Parameters
    ----------
    n_eeg_channels, n_samples, n_outputs, n_emg_channels : int
        Electrodes, window length (samples), outputs, EMG channels (0 for EEG only).
    patch_length : int
        Samples per token.
    d_model : int
        Token size.
    n_heads : int
        Attention heads (must divide ``d_model``).
    n_layers : int
        Encoder layers.
    dim_feedforward : int
        Hidden units of each encoder layer's feed-forward network.
    drop_prob : float
        Dropout in the encoder layers.

    References
    ----------
    .. [1] Vaswani, A., Shazeer, N., Parmar, N., Uszkoreit, J., Jones, L., Gomez, A. N., Kaiser, L., &
       Polosukhin, I. (2017). Attention is all you need. NeurIPS 30.
    .. [2] Dosovitskiy, A. et al. (2021). An image is worth 16x16 words: Transformers for image
       recognition at scale. ICLR.
    """

    def __init__(
        self,
        n_eeg_channels: int = 32,
        n_samples: int = 250,
        n_outputs: int = 6,
        n_emg_channels: int = 0,
        *,
        patch_length: int = 10,
        d_model: int = 64,
        n_heads: int = 4,
        n_layers: int = 2,
        dim_feedforward: int = 128,
        drop_prob: float = 0.1,
        model_name: str = "transformer",
    ):
        super().__init__(n_eeg_channels, n_samples, n_outputs, n_emg_channels, model_name)
        if d_model % n_heads != 0:
            raise ValueError(f"{model_name}: n_heads={n_heads} must divide d_model={d_model}")
        self.patch_length = patch_length
        check_window_fits(model_name, n_samples, lambda t: t >= 1, "at least one sample")
        self.n_tokens = -(-n_samples // patch_length)
        self.left_padding = self.n_tokens * patch_length - n_samples
        n_electrodes = self.n_electrodes
        self.patch_embedding = nn.Linear(n_electrodes * patch_length, d_model)
        self.positional_encoding = SinusoidalPositionalEncoding(d_model)
        layer = nn.TransformerEncoderLayer(
            d_model, n_heads, dim_feedforward=dim_feedforward, dropout=drop_prob, activation="gelu",
            batch_first=True, norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(layer, n_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d_model)
        self.fc_out = nn.Linear(d_model, n_outputs)

    def forward(self, eeg: torch.Tensor, emg: torch.Tensor | None = None) -> torch.Tensor:
        """``eeg`` (B, C, T) and ``emg`` (B, C_emg, T) or None -> (B, n_outputs)."""
        self.check_inputs(eeg, emg)
        x = eeg if emg is None else torch.cat([eeg, emg], dim=1)  # (B, E, T), EMG as extra channels
        if self.left_padding:
            x = nn.functional.pad(x, (self.left_padding, 0))  # (B, E, L * P)
        b, e, _ = x.shape
        x = x.reshape(b, e, self.n_tokens, self.patch_length).permute(0, 2, 1, 3)  # (B, L, E, P)
        x = self.patch_embedding(x.reshape(b, self.n_tokens, e * self.patch_length))  # (B, L, d_model)
        x = self.encoder(self.positional_encoding(x))  # (B, L, d_model)
        x = self.norm(x.mean(dim=1))  # (B, d_model)
        return self.fc_out(x)  # (B, n_outputs)
