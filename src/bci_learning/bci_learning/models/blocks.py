"""Building blocks shared by the decoder's networks.

Every block works on EEG laid out as ``(batch, filters, electrodes, time)`` (the braindecode convention
for 2-D temporal/spatial convolutions) or on tokens ``(batch, tokens, features)``.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import torch
from torch import nn


def pooled_length(n_samples: int, pool_length: int, *, ceil_mode: bool = False) -> int:
    """Length of a time axis after a non-overlapping pooling of ``pool_length`` samples.

    Parameters
    ----------
    n_samples : int
        Length of the time axis before pooling, in samples.
    pool_length : int
        Pooling kernel (and stride), in samples.
    ceil_mode : bool
        True when a partial last window is kept (``torch.nn.AvgPool2d(ceil_mode=True)``).

    Returns
    -------
    int
        Length after pooling (0 when the input is shorter than one pooling window and ceil_mode is False).
    """
    if ceil_mode:
        return -(-n_samples // pool_length) if n_samples > 0 else 0
    return n_samples // pool_length


def conv_length(n_samples: int, kernel_length: int, *, stride: int = 1, padding: int = 0, dilation: int = 1) -> int:
    """Length of a time axis after a 1-D convolution, as PyTorch computes it (0 when nothing is left)."""
    out = (n_samples + 2 * padding - dilation * (kernel_length - 1) - 1) // stride + 1
    return max(out, 0)


def min_valid_n_samples(is_valid: Callable[[int], bool], *, upper: int = 100_000) -> int:
    """Smallest window length (samples) that an architecture accepts, found by bisection.

    ``is_valid`` must be monotonic: once a length is accepted, every longer one is.
    """
    if not is_valid(upper):
        raise ValueError(f"no window length up to {upper} samples fits this architecture")
    lo, hi = 1, upper
    while lo < hi:
        mid = (lo + hi) // 2
        if is_valid(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo


def check_window_fits(model_name: str, n_samples: int, is_valid: Callable[[int], bool], why: str) -> None:
    """Raise a ValueError naming the model, the window and the shortest window it accepts."""
    if not is_valid(n_samples):
        shortest = min_valid_n_samples(is_valid)
        raise ValueError(
            f"n_samples={n_samples} is too short for model '{model_name}': it needs at least {shortest} "
            f"samples ({why})"
        )


def check_inputs(
    model_name: str,
    eeg: torch.Tensor,
    emg: torch.Tensor | None,
    n_eeg_channels: int,
    n_emg_channels: int,
    n_samples: int,
) -> None:
    """Validate the shapes of a forward call; the error says what was expected and what came.

    Parameters
    ----------
    model_name : str
        Name used in the message.
    eeg : torch.Tensor
        Expected shape ``(batch, n_eeg_channels, n_samples)``.
    emg : torch.Tensor or None
        Expected shape ``(batch, n_emg_channels, n_samples)``, or None when ``n_emg_channels == 0``.
    """
    if (not isinstance(eeg, torch.Tensor) or eeg.dim() != 3 or eeg.shape[1] != n_eeg_channels
            or eeg.shape[2] != n_samples):
        shape = tuple(eeg.shape) if isinstance(eeg, torch.Tensor) else type(eeg).__name__
        raise ValueError(
            f"{model_name}: eeg must have shape (batch, {n_eeg_channels}, {n_samples}) "
            f"(batch, EEG channels, samples); got {shape}"
        )
    if n_emg_channels == 0:
        if emg is not None:
            raise ValueError(
                f"{model_name}: this model was built without EMG (n_emg_channels=0) but an emg tensor of "
                f"shape {tuple(emg.shape)} was given; build it with n_emg_channels>0 or pass emg=None"
            )
        return
    if emg is None:
        raise ValueError(
            f"{model_name}: this model was built for EEG+EMG (n_emg_channels={n_emg_channels}); "
            f"emg of shape (batch, {n_emg_channels}, {n_samples}) is required, got None"
        )
    if emg.dim() != 3 or emg.shape[0] != eeg.shape[0] or emg.shape[1] != n_emg_channels or emg.shape[2] != n_samples:
        raise ValueError(
            f"{model_name}: emg must have shape ({eeg.shape[0]}, {n_emg_channels}, {n_samples}) "
            f"(batch, EMG channels at the EEG rate, samples); got {tuple(emg.shape)}"
        )


def elu(x: torch.Tensor) -> torch.Tensor:
    """ELU (alpha 1). Exported to ONNX as ``relu(x) + (exp(min(x, 0)) - 1)``: the same values to float
    rounding (x itself above 0), which ONNX Runtime computes with its vectorised exponential, several
    times faster than its ``Elu`` kernel on the multi-convolution block's feature maps."""
    if torch.onnx.is_in_onnx_export():
        return torch.relu(x) + (torch.exp(torch.clamp(x, max=0.0)) - 1.0)
    return nn.functional.elu(x)


class ELU(nn.Module):
    """:func:`elu` as a module (no parameters: a checkpoint of ``nn.ELU`` loads into it)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return elu(x)


def mean_pool_time(x: torch.Tensor, pool_length: int) -> torch.Tensor:
    """Average over non-overlapping runs of ``pool_length`` samples along the last axis (a partial last run
    dropped): ``nn.AvgPool2d((1, p), stride=(1, p))`` on ``(B, F, E, T)``, as a sum of ``p`` strided views.

    The same sums (to float rounding; exactly for p = 2 and 4) in a tenth of the time on a CPU for the
    blocks' shapes: ``avg_pool2d`` over a (1, 2) kernel runs a generic kernel per output element (the
    default decoder's pooling after the fusion, 16 x 32 x 62 samples: 158 -> 19 us). Exported to ONNX
    (``bci_learning.runtime``) it is the pooling itself, which ONNX Runtime runs faster than the slices.
    """
    p = int(pool_length)
    if p == 1:
        return x
    end = (int(x.shape[-1]) // p) * p  # an int: a constant of a trace (a network's window length is fixed)
    if torch.onnx.is_in_onnx_export():  # one AveragePool node instead of p strided slices and their sums
        return nn.functional.avg_pool2d(x, (1, p))  # (which drops a partial last run itself)
    acc = x[..., 0:end:p]
    for i in range(1, p):
        acc = acc + x[..., i:end:p]
    return acc * (1.0 / p)


class SameTemporalConv2d(nn.Conv2d):
    """Convolution along time (kernel ``(1, kernel_length)``) whose output keeps the input's length.

    Zero-pads ``(kernel_length - 1) // 2`` samples before and the rest after. Odd lengths use the
    convolution's own symmetric padding; even ones (EEGNet's 64) an explicit pad, which avoids the
    warning and implicit copy of ``padding='same'``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_length: int, *, groups: int = 1, bias: bool = True):
        symmetric = kernel_length % 2 == 1
        super().__init__(
            in_channels, out_channels, (1, kernel_length), groups=groups, bias=bias,
            padding=(0, kernel_length // 2) if symmetric else 0,
        )
        self.pad_before = 0 if symmetric else (kernel_length - 1) // 2
        self.pad_after = 0 if symmetric else kernel_length - 1 - self.pad_before

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, C_in, E, T)
        if self.pad_before or self.pad_after:
            x = nn.functional.pad(x, (self.pad_before, self.pad_after))  # (B, C_in, E, T + k - 1)
        return super().forward(x)  # (B, C_out, E, T)


class Conv2dWithMaxNorm(nn.Conv2d):
    """2-D convolution whose kernels are renormalised to an L2 norm of at most ``max_norm``.

    The constraint of Lawhern et al. (2018) on EEGNet's depthwise spatial filters, applied at each
    forward pass as braindecode does.
    """

    def __init__(self, *args, max_norm: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        self.max_norm = float(max_norm)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            with torch.no_grad():
                self.weight.data = torch.renorm(self.weight.data, p=2, dim=0, maxnorm=self.max_norm)
        return super().forward(x)


class ElectrodeSqueezeExcitation(nn.Module):
    """Squeeze-and-excitation over electrodes (Hu et al. 2018, applied to the electrode axis).

    Each electrode's feature maps are averaged over filters and time (squeeze), a two-layer bottleneck
    turns the per-electrode summaries into per-electrode gains in (0, 1) (excitation), and every feature
    map of that electrode is scaled by its gain.

    Parameters
    ----------
    n_electrodes : int
        Number of electrodes (the axis the gains act on).
    reduction : int
        Bottleneck reduction ratio; the hidden layer has ``max(1, n_electrodes // reduction)`` units.
    """

    def __init__(self, n_electrodes: int, reduction: int):
        super().__init__()
        n_hidden = max(1, n_electrodes // reduction)
        self.fc_squeeze = nn.Linear(n_electrodes, n_hidden)
        self.fc_excite = nn.Linear(n_hidden, n_electrodes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, F, E, L)
        return x * self.gains(x.mean(dim=(1, 3)))[:, None, :, None]  # (B, F, E, L)

    def gains(self, summary: torch.Tensor) -> torch.Tensor:
        """Per-electrode gains in (0, 1) ``(B, E)`` from the electrodes' mean feature maps ``(B, E)``."""
        return torch.sigmoid(self.fc_excite(torch.relu(self.fc_squeeze(summary))))


class MultiConvBlock(nn.Module):
    """Multi-convolution block: a long temporal convolution, parallel temporal convolutions, fusion, pooling.

    Every convolution acts along time only and is shared by all electrodes, so the electrode axis is kept
    for the squeeze-and-excitation block and the spatial embedding that follow.

    With ``input_pool_length`` p > 1 the block first brings the signal to 1/p of its rate, in one of two
    ways that give the same number of time steps, aligned sample for sample:

    - ``downsampling='pool'`` (EEG): average pooling over p samples, then the long convolution of
      ``kernel_length_time`` samples at the lower rate. Cheap, and lossless for EEG low-passed well
      below the new Nyquist frequency (40 Hz against 62.5 Hz for 500 Hz / 4).
    - ``downsampling='stride'`` (EMG): the long convolution itself, ``kernel_length_time * p`` input
      samples long, strided by p. It is a learned filter at the full rate, so EMG power above the new
      Nyquist frequency is not averaged away before the nonlinearity can turn it into an envelope.

    The parallel convolutions run as one convolution whose kernel holds every branch's kernel centred
    in the longest one (zeros around): the same function and the same parameters per branch as
    separate convolutions, in one call.

    Parameters
    ----------
    n_filters_time : int
        Filters of the long temporal convolution.
    kernel_length_time : int
        Its length, in samples after the input pooling.
    input_pool_length : int
        Rate reduction p before the parallel convolutions (1 keeps the input rate).
    downsampling : {'pool', 'stride'}
        How the rate is reduced (see above); irrelevant when ``input_pool_length == 1``.
    branch_kernels : sequence of int
        Kernel lengths of the parallel temporal convolutions, in samples after the input pooling.
    n_filters_branch : int
        Filters of each parallel convolution (their outputs are concatenated).
    n_filters_fusion : int
        Output filters of the 1x1 convolution that fuses the concatenated branches.
    pool_length : int
        Average-pooling length (and stride) after the fusion, in samples after the input pooling.
    separable : bool
        Branches as depthwise-separable convolutions (a depthwise temporal kernel, then a 1x1 mixing).
    drop_prob : float
        Dropout after the pooling.
    activation : {'elu', 'none'}
        Nonlinearity after the concatenated branches and after the fusion ('none': the block is a
        linear filter bank, BatchNorm aside).
    """

    def __init__(
        self,
        n_filters_time: int,
        kernel_length_time: int,
        input_pool_length: int,
        downsampling: str,
        branch_kernels: Sequence[int],
        n_filters_branch: int,
        n_filters_fusion: int,
        pool_length: int,
        separable: bool,
        drop_prob: float,
        activation: str = "elu",
    ):
        super().__init__()
        if downsampling not in ("pool", "stride"):
            raise ValueError(f"downsampling must be 'pool' or 'stride', got {downsampling!r}")
        if activation not in ("elu", "none"):
            raise ValueError(f"activation must be 'elu' or 'none', got {activation!r}")
        self.activation = ELU() if activation == "elu" else nn.Identity()
        self.input_pool_length = input_pool_length
        self.strided = downsampling == "stride" and input_pool_length > 1
        self.pool_length = pool_length
        self.separable = separable
        self.branch_kernels = tuple(branch_kernels)
        if self.strided:
            p = input_pool_length
            self.conv_time = nn.Conv2d(
                1, n_filters_time, (1, kernel_length_time * p), stride=(1, p), bias=False
            )
            # pad so that output step t spans the input samples of pooled steps t - (k-1)//2 ...
            steps_before = (kernel_length_time - 1) // 2
            self.time_padding = (p * steps_before, p * (kernel_length_time - 1 - steps_before))
        else:
            self.conv_time = SameTemporalConv2d(1, n_filters_time, kernel_length_time, bias=False)
            self.time_padding = (0, 0)
        self.bn_time = nn.BatchNorm2d(n_filters_time)
        branches = []
        for k in branch_kernels:
            if separable:
                branch = nn.Sequential(
                    SameTemporalConv2d(n_filters_time, n_filters_time, k, groups=n_filters_time, bias=False),
                    nn.Conv2d(n_filters_time, n_filters_branch, 1, bias=False),
                )
            else:
                branch = SameTemporalConv2d(n_filters_time, n_filters_branch, k, bias=False)
            branches.append(branch)
        self.branches = nn.ModuleList(branches)
        self.longest_kernel = max(self.branch_kernels)
        # the combined kernel of the parallel convolutions (see _parallel_convolutions): each branch's
        # kernel centred in the longest one, and the input padded so that its output keeps the length
        before_longest = (self.longest_kernel - 1) // 2
        self.branch_kernel_padding = tuple(
            (before_longest - (k - 1) // 2, self.longest_kernel - k - (before_longest - (k - 1) // 2))
            for k in self.branch_kernels)
        self.input_padding = (before_longest, self.longest_kernel - 1 - before_longest)
        n_concat = n_filters_branch * len(branch_kernels)
        self.bn_branches = nn.BatchNorm2d(n_concat)
        self.conv_fusion = nn.Conv2d(n_concat, n_filters_fusion, 1, bias=False)
        self.bn_fusion = nn.BatchNorm2d(n_filters_fusion)
        self.drop = nn.Dropout(drop_prob)

    def output_length(self, n_samples: int) -> int:
        """Number of time steps (tokens) left from a window of ``n_samples``."""
        return pooled_length(pooled_length(n_samples, self.input_pool_length), self.pool_length)

    def _parallel_convolutions(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, F_time, E, T1) -> (B, n_branches * F_branch, E, T1)
        if self.separable:
            return torch.cat([branch(x) for branch in self.branches], dim=1)
        kernels = []
        for branch, (before, after) in zip(self.branches, self.branch_kernel_padding):
            w = branch.weight  # (F_branch, F_time, 1, k)
            # zeros of static shapes around it (not a pad whose sizes an exporter cannot see)
            kernels.append(torch.cat([w.new_zeros(w.shape[:3] + (before,)), w,
                                      w.new_zeros(w.shape[:3] + (after,))], dim=3))
        weight = torch.cat(kernels, dim=0)  # (n_branches * F_branch, F_time, 1, longest)
        before, after = self.input_padding
        if before == after:  # an odd longest kernel: the convolution's own zero padding
            return nn.functional.conv2d(x, weight, padding=(0, before))  # (B, n_branches * F_branch, E, T1)
        x = nn.functional.pad(x, self.input_padding)  # (B, F_time, E, T1 + longest - 1)
        return nn.functional.conv2d(x, weight)  # (B, n_branches * F_branch, E, T1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, 1, E, T)
        if self.strided:
            x = self.conv_time(nn.functional.pad(x, self.time_padding))  # (B, F_time, E, T1), T1 = T // p
        else:
            x = mean_pool_time(x, self.input_pool_length)  # (B, 1, E, T1), T1 = T // p (p = 1: x itself)
            x = self.conv_time(x)  # (B, F_time, E, T1)
        x = self.bn_time(x)  # (B, F_time, E, T1)
        x = self._parallel_convolutions(x)  # (B, n_branches * F_branch, E, T1)
        x = self.activation(self.bn_branches(x))  # (B, n_branches * F_branch, E, T1)
        x = self.activation(self.bn_fusion(self.conv_fusion(x)))  # (B, F_fusion, E, T1)
        x = self.drop(mean_pool_time(x, self.pool_length))  # (B, F_fusion, E, L), L = T1 // pool_length
        return x


class SinusoidalPositionalEncoding(nn.Module):
    """Adds the fixed sine/cosine position code of Vaswani et al. (2017) to tokens ``(B, L, D)``.

    Has no parameters, so it fits any number of tokens; computed once per length and cached.
    """

    def __init__(self, embed_dim: int):
        super().__init__()
        self.embed_dim = embed_dim
        self._cache: dict[tuple[int, torch.device, torch.dtype], torch.Tensor] = {}

    def _code(self, n_tokens: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
        key = (n_tokens, device, dtype)
        if key not in self._cache:
            position = torch.arange(n_tokens, dtype=torch.float64)[:, None]  # (L, 1)
            n_pairs = (self.embed_dim + 1) // 2
            freq = torch.exp(torch.arange(n_pairs, dtype=torch.float64) * (-2.0 * math.log(10000.0) / self.embed_dim))
            code = torch.zeros(n_tokens, 2 * n_pairs, dtype=torch.float64)
            code[:, 0::2] = torch.sin(position * freq)
            code[:, 1::2] = torch.cos(position * freq)
            self._cache[key] = code[:, : self.embed_dim].to(device=device, dtype=dtype)
        return self._cache[key]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, L, D); int(): a trace (bci_learning.traced) then holds the cached code as a constant
        # for its fixed token count instead of computing it again on every call
        return x + self._code(int(x.shape[1]), x.device, x.dtype)  # (B, L, D)


class SelfAttentionBlock(nn.Module):
    """Multi-head self-attention with a residual connection and LayerNorm (post-norm).

    Parameters
    ----------
    embed_dim : int
        Token size D.
    n_heads : int
        Attention heads; must divide ``embed_dim``.
    drop_prob : float
        Dropout on the attention weights and on the attention output.
    """

    def __init__(self, embed_dim: int, n_heads: int, drop_prob: float):
        super().__init__()
        self.attention = nn.MultiheadAttention(embed_dim, n_heads, dropout=drop_prob, batch_first=True)
        self.drop = nn.Dropout(drop_prob)
        self.norm = nn.LayerNorm(embed_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, L, D)
        if torch.onnx.is_in_onnx_export():
            attended = self._exported_attention(x)  # (B, L, D)
        else:
            attended, _ = self.attention(x, x, x, need_weights=False)  # (B, L, D)
        return self.norm(x + self.drop(attended))  # (B, L, D)

    def _exported_attention(self, x: torch.Tensor) -> torch.Tensor:
        """``self.attention(x, x, x)`` in eval mode written out with the module's own weights, its shapes
        fixed but for the batch: what an ONNX export records (``nn.MultiheadAttention`` exports as
        about seventy nodes, most of them computing shapes at run time, which cost more than the
        attention's arithmetic for 31 tokens)."""
        mha = self.attention
        n_tokens, d = int(x.shape[1]), mha.embed_dim
        heads, head_dim = mha.num_heads, mha.embed_dim // mha.num_heads
        qkv = nn.functional.linear(x, mha.in_proj_weight, mha.in_proj_bias)  # (B, L, 3 D)
        qkv = qkv.reshape(-1, n_tokens, 3, heads, head_dim).permute(2, 0, 3, 1, 4)  # (3, B, H, L, D / H)
        q, k, v = qkv[0], qkv[1], qkv[2]
        w = torch.softmax(torch.matmul(q, k.transpose(2, 3)) * (1.0 / math.sqrt(head_dim)), dim=-1)  # (B, H, L, L)
        o = torch.matmul(w, v).transpose(1, 2).reshape(-1, n_tokens, d)  # (B, L, D)
        return mha.out_proj(o)  # (B, L, D)
