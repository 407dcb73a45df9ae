"""The CNN-attention network's eval-mode forward pass as an export records it: the same function (to float
rounding), laid out for a CPU inference runtime.

PyTorch runs the multi-convolution block as convolutions over ``(batch, filters, electrodes, time)``. For
the default sizes those are small convolutions (one input channel, then 8 -> 16 filters of 9 samples)
whose cost on ONNX Runtime is mostly its convolution machinery: repacking, layout changes and kernels
made for wide layers. Written out here as matrix products over ``(batch, electrodes, time, filters)``
(channels last), they are a few large GEMMs:

- The long convolution, its BatchNorm and the parallel convolutions are linear, so together they are one
  convolution of ``k_t + k_p - 1`` samples from the pooled input to the branches' filters, written as one
  product of each electrode's window with a banded matrix. Where the parallel convolutions reach into the
  long one's zero padding (the first and last ``(k_p - 1) / 2`` samples) its columns hold their own
  kernels (the two steps with the padding's zeros written in), so the edges are exact too.
- The BatchNorms fold into the products; the ELU's ``- 1`` before the fusion into the fusion's bias.
- The squeeze-and-excitation and the token embedding (a convolution over every electrode and filter)
  are a mean, two small layers and one product over ``electrodes x filters``.

The weights are computed from the parameters once per export, in float64, and recorded as constants.
Only :func:`channels_last_eeg_front`, :func:`channels_last_se` and :func:`embedded_tokens` are called, by
``CNNAttention.forward`` while ``torch.onnx.is_in_onnx_export()``; training and the checkpoints use the
eager network.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn


def _constant(a: np.ndarray) -> torch.Tensor:
    """A float32 tensor the exporter records as a constant (made from plain numbers, not traced ops)."""
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))


def _affine(bn: nn.BatchNorm2d) -> tuple[np.ndarray, np.ndarray]:
    """An eval-mode BatchNorm as ``a * x + b`` per channel (float64)."""
    var = bn.running_var.detach().double().numpy()
    mean = bn.running_mean.detach().double().numpy()
    w = bn.weight.detach().double().numpy() if bn.affine else np.ones_like(var)
    b = bn.bias.detach().double().numpy() if bn.affine else np.zeros_like(var)
    a = w / np.sqrt(var + bn.eps)
    return a, b - mean * a


def front_matrices(block, n_time: int) -> dict:
    """The matrices of :func:`channels_last_eeg_front` for a pooled-input ``MultiConvBlock`` and a window of
    ``n_time`` pooled samples (float64).

    Returns a dict: ``banded`` ``(n_time, n_time * F_out)``, column ``t * F_out + o`` the combined kernel of
    output sample t and filter o over the input samples (zero beyond its reach), ``bias`` ``(n_time,
    F_out)``, ``fusion`` ``(F_out, F_fusion)`` and ``fusion_bias`` ``(F_fusion,)``.
    """
    conv = block.conv_time.weight.detach().double().numpy()[:, 0, 0, :]  # (F_time, k_t)
    a_t, b_t = _affine(block.bn_time)
    par = np.concatenate([np.pad(br.weight.detach().double().numpy()[:, :, 0, :], ((0, 0), (0, 0), pad))
                          for br, pad in zip(block.branches, block.branch_kernel_padding)])  # (F_out, F_time, k_p)
    a_b, b_b = _affine(block.bn_branches)
    (n_out, _, k_p), k_t = par.shape, conv.shape[1]
    h_p, k = (k_p - 1) // 2, k_t + k_p - 1
    pad = (k - 1) // 2
    scaled = par * a_t[None, :, None]  # (F_out, F_time, k_p)
    kernels: dict = {}

    def kernel(keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The kernel (k, F_out) and bias of an output sample over the input samples t - pad ... t + pad,
        the intermediate's samples t + i - h_p (i < k_p) counted only where `keep` (inside the window:
        the parallel convolutions' zero padding)."""
        key = keep.tobytes()
        if key not in kernels:
            w = np.zeros((k, n_out))
            for i in np.flatnonzero(keep):
                w[i:i + k_t] += (scaled[:, :, i] @ conv).T  # (k_t, F_out)
            bias = (par[:, :, keep].sum(axis=2) * b_t[None, :]).sum(axis=1)  # (F_out,)
            kernels[key] = (w * a_b[None, :], bias * a_b + b_b)
        return kernels[key]

    banded = np.zeros((n_time, n_time, n_out))  # (input sample, output sample, filter)
    bias = np.zeros((n_time, n_out))
    for t in range(n_time):
        inside = t + np.arange(k_p) - h_p
        kt, bias[t] = kernel((inside >= 0) & (inside < n_time))
        lo, hi = max(0, t - pad), min(n_time, t - pad + k)
        banded[lo:hi, t] = kt[lo - (t - pad):hi - (t - pad)]
    fusion = block.conv_fusion.weight.detach().double().numpy()[:, :, 0, 0]  # (F_fusion, F_out)
    a_f, b_f = _affine(block.bn_fusion)
    return dict(banded=banded.reshape(n_time, n_time * n_out), bias=bias, fusion=(fusion * a_f[:, None]).T,
                fusion_bias=-fusion.sum(axis=1) * a_f + b_f)


def exportable_front(block, n_samples: int) -> bool:
    """Whether :func:`channels_last_eeg_front` computes ``block``, and for less: in eval mode, the pooled
    input (not the strided one), joint branches, odd kernels, the ELU, a window longer than both edges,
    and a banded matrix that costs no more multiplications than the two convolutions (``T1 x F_out`` per
    input sample against ``F_time x k_t + F_out x F_time x k_p``; the paper's sizes at 500 Hz keep the
    convolutions)."""
    from .blocks import ELU

    k_t, k_p = int(block.conv_time.kernel_size[1]), block.longest_kernel
    n_time = n_samples // block.input_pool_length
    f_time, f_out = int(block.conv_time.out_channels), int(block.bn_branches.num_features)
    cheaper = n_time * f_out <= f_time * k_t + f_out * f_time * k_p
    return (not block.training and not block.strided and not block.separable and isinstance(block.activation, ELU)
            and k_t % 2 == 1 and k_p % 2 == 1 and n_time >= k_p - 1 and n_time >= block.pool_length and cheaper)


def _elu_plus_one(x: torch.Tensor) -> torch.Tensor:
    return torch.relu(x) + torch.exp(torch.clamp(x, max=0.0))


def channels_last_eeg_front(block, x: torch.Tensor) -> torch.Tensor:
    """``block(x)`` (a pooled-input ``MultiConvBlock`` in eval mode, see :func:`exportable_front`) for x
    ``(B, 1, E, T)``, returned channels last: ``(B, E, L, F_fusion)``."""
    from .blocks import mean_pool_time

    x = mean_pool_time(x, block.input_pool_length)[:, 0]  # (B, E, T1)
    n_el, n_time = int(x.shape[1]), int(x.shape[2])
    w = front_matrices(block, n_time)
    # the long, the parallel convolutions and their BatchNorms: one product with a banded matrix
    y = torch.matmul(x, _constant(w["banded"]))  # (B, E, T1 * F_out)
    y = y.reshape(-1, n_el, n_time, w["bias"].shape[1]) + _constant(w["bias"])  # (B, E, T1, F_out)
    y = torch.matmul(_elu_plus_one(y), _constant(w["fusion"])) + _constant(w["fusion_bias"])  # (B, E, T1, F)
    y = _elu_plus_one(y) - 1.0
    p = block.pool_length
    if p > 1:  # (B, E, T1, F) read as (N, C, H, W): the pooling over H
        y = nn.functional.avg_pool2d(y, (p, 1))  # (B, E, L, F)
    return y


def channels_last_se(se, x: torch.Tensor) -> torch.Tensor:
    """``ElectrodeSqueezeExcitation`` on channels-last ``(B, E, L, F)``."""
    return x * se.gains(x.mean(dim=(2, 3)))[:, :, None, None]


def embedded_tokens(embedding: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """The token embedding (a convolution over every electrode and filter) of channels-last ``(B, E, L, F)``:
    ``(B, L, D)``."""
    n_el, n_tok, n_f = int(x.shape[1]), int(x.shape[2]), int(x.shape[3])
    wt = embedding.weight.detach().double().numpy()[:, :, :, 0]  # (D, F, E)
    matrix = wt.transpose(2, 1, 0).reshape(n_el * n_f, -1)  # (E * F, D), electrode-major as the rows below
    bias = embedding.bias.detach().double().numpy() if embedding.bias is not None else np.zeros(matrix.shape[1])
    rows = x.transpose(1, 2).reshape(-1, n_tok, n_el * n_f)  # (B, L, E * F)
    return torch.matmul(rows, _constant(matrix)) + _constant(bias)  # (B, L, D)
