"""Ridge regression on the preprocessed window: the linear decoder of the earlier literature.

Features are the window's samples averaged in consecutive bins of ``bin_samples`` (default 10
samples = 20 ms at 500 Hz; the bins end at the window's last sample), i.e. the lagged low-frequency
EEG (and EMG) amplitudes of Bradberry et al. (2010) and Agashe et al. (2015), standardised with the
training windows' statistics. The ridge penalty is chosen on the validation lifts (lowest MSE of
the normalised targets) from a logarithmic grid; the fit is closed form (eigendecomposition of the Gram matrix).

The fitted decoder is a ``torch.nn.Module`` with the same ``forward(eeg, emg)`` as the networks,
so it is saved, loaded, evaluated and streamed by the same code. With ``use_eeg=False`` it reads the
EMG alone (the "EMG alone" baseline beside EEG alone and EEG+EMG); it still takes the EEG window, as
every decoder does, and ignores it.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch import nn

from .metrics import mean_axis_pcc, midpoint

__all__ = ["RidgeDecoder", "fit_ridge", "DEFAULT_ALPHAS"]

#: Ridge penalties tried (in units of the standardised features' sum of squares).
DEFAULT_ALPHAS = tuple(float(a) for a in np.logspace(-1, 6, 15))


class RidgeDecoder(nn.Module):
    """Linear map from binned, standardised window samples to the six normalised targets.

    Parameters
    ----------
    n_eeg_channels, n_emg_channels : int
    n_samples : int
        Window length, samples.
    bin_samples : int
        Samples averaged per feature bin.
    n_outputs : int
    alpha : float
        The ridge penalty it was fitted with (kept for the record).
    use_eeg : bool
        Features from the EEG (default); False: from the EMG alone (needs ``n_emg_channels > 0``).
    emg_feature : {'mean', 'rms'}
        EMG feature per bin: its mean (of an already rectified envelope, ``FilterSettings(emg_rectify=True)``)
        or its root mean square (the amplitude envelope of the band-passed EMG, the usual EMG feature).
    """

    def __init__(self, *, n_eeg_channels: int = 32, n_emg_channels: int = 0, n_samples: int = 250,
                 bin_samples: int = 10, n_outputs: int = 6, alpha: float = 1.0, use_eeg: bool = True,
                 emg_feature: str = "mean"):
        super().__init__()
        if bin_samples < 1 or bin_samples > n_samples:
            raise ValueError(f"bin_samples must be in 1..n_samples={n_samples}, got {bin_samples}")
        if not isinstance(use_eeg, bool):
            raise ValueError(f"use_eeg must be True or False, got {use_eeg!r}")
        if not use_eeg and n_emg_channels < 1:
            raise ValueError("a ridge decoder without EEG features (use_eeg=False) needs EMG channels "
                             f"(n_emg_channels >= 1), got {n_emg_channels}")
        if emg_feature not in ("mean", "rms"):
            raise ValueError(f"emg_feature must be 'mean' or 'rms', got {emg_feature!r}")
        self.use_eeg = use_eeg
        self.emg_feature = emg_feature
        self.n_eeg_channels = int(n_eeg_channels)
        self.n_emg_channels = int(n_emg_channels)
        self.n_samples = int(n_samples)
        self.bin_samples = int(bin_samples)
        self.n_bins = self.n_samples // self.bin_samples
        self.n_outputs = int(n_outputs)
        self.alpha = float(alpha)
        n_feat = ((self.n_eeg_channels if use_eeg else 0) + self.n_emg_channels) * self.n_bins
        self.register_buffer("feature_mean", torch.zeros(n_feat))
        self.register_buffer("feature_std", torch.ones(n_feat))
        self.linear = nn.Linear(n_feat, self.n_outputs)

    def config(self) -> dict:
        return {"name": "ridge", "n_eeg_channels": self.n_eeg_channels, "n_emg_channels": self.n_emg_channels,
                "n_samples": self.n_samples, "bin_samples": self.bin_samples, "n_outputs": self.n_outputs,
                "alpha": self.alpha, "use_eeg": self.use_eeg, "emg_feature": self.emg_feature}

    @classmethod
    def from_config(cls, cfg: dict) -> "RidgeDecoder":
        cfg = {k: v for k, v in cfg.items() if k != "name"}
        return cls(**cfg)

    def _bin(self, x: torch.Tensor, rms: bool = False) -> torch.Tensor:
        # (B, C, T) -> (B, C * n_bins): mean (or root mean square) of the bins that end at the last sample
        b, c, t = x.shape
        used = self.n_bins * self.bin_samples
        x = x[:, :, t - used:].reshape(b, c, self.n_bins, self.bin_samples)
        x = (x * x).mean(-1).sqrt() if rms else x.mean(-1)
        return x.reshape(b, c * self.n_bins)

    def features(self, eeg: torch.Tensor, emg: torch.Tensor | None = None) -> torch.Tensor:
        """Raw (unstandardised) features (B, n_features)."""
        if eeg.ndim != 3 or eeg.shape[1] != self.n_eeg_channels or eeg.shape[2] != self.n_samples:
            raise ValueError(f"eeg must be (B, {self.n_eeg_channels}, {self.n_samples}), got {tuple(eeg.shape)}")
        f = [self._bin(eeg)] if self.use_eeg else []
        if self.n_emg_channels:
            if emg is None:
                raise ValueError("this ridge decoder uses EMG: emg is required")
            f.append(self._bin(emg, rms=self.emg_feature == "rms"))
        return f[0] if len(f) == 1 else torch.cat(f, dim=1)

    def forward(self, eeg: torch.Tensor, emg: torch.Tensor | None = None) -> torch.Tensor:
        f = (self.features(eeg, emg) - self.feature_mean) / self.feature_std
        return self.linear(f)


def _features(model: RidgeDecoder, index, batch: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    n = len(index)
    feats, ys = [], []
    with torch.no_grad():
        for a in range(0, n, batch):
            x, xe, y = index.batch(np.arange(a, min(n, a + batch)))
            f = model.features(torch.from_numpy(x), None if xe is None else torch.from_numpy(xe))
            feats.append(f.double().numpy())
            ys.append(y.astype(np.float64))
    return np.concatenate(feats), np.concatenate(ys)


def fit_ridge(train_index, val_index, *, window: int, use_emg: bool, n_eeg_channels: int, n_emg_channels: int,
              bin_samples: int = 10, alphas: Sequence[float] = DEFAULT_ALPHAS,
              use_eeg: bool = True, emg_feature: str = "mean") -> tuple[RidgeDecoder, dict]:
    """Fit ridge regression on training windows, choosing the penalty on validation windows.

    Parameters
    ----------
    train_index, val_index : bci_learning.training_data.WindowIndex
    window : int
    use_emg : bool
    n_eeg_channels, n_emg_channels : int
    bin_samples : int
    alphas : sequence of float
        Penalties to try.
    use_eeg : bool
        False: features from the EMG alone (``use_emg`` must be True).
    emg_feature : {'mean', 'rms'}
        EMG feature per bin (see :class:`RidgeDecoder`).

    Returns
    -------
    model : RidgeDecoder
    info : dict with ``alpha`` (chosen), ``best_val_pcc_mean`` (its validation midpoint PCC, mean
        over axes), ``val_mse``, ``val_by_alpha`` (``val_mse`` and ``val_pcc_mean`` per penalty),
        ``n_features``, ``bin_samples``
    """
    if not alphas:
        raise ValueError("alphas must hold at least one penalty")
    model = RidgeDecoder(n_eeg_channels=n_eeg_channels, n_emg_channels=n_emg_channels if use_emg else 0,
                         n_samples=window, bin_samples=bin_samples, n_outputs=train_index.y.shape[1],
                         use_eeg=use_eeg, emg_feature=emg_feature)
    X, Y = _features(model, train_index)
    Xv, Yv = _features(model, val_index)
    mu = X.mean(axis=0)
    sd = X.std(axis=0)
    sd[sd < 1e-12] = 1.0
    Z = (X - mu) / sd
    Zv = (Xv - mu) / sd
    ym = Y.mean(axis=0)
    G = Z.T @ Z
    evals, evecs = np.linalg.eigh(G)
    evals = np.clip(evals, 0, None)
    ZtY = evecs.T @ (Z.T @ (Y - ym))
    scores = {}
    best = (-np.inf, None, None)
    for a in alphas:
        W = evecs @ (ZtY / (evals + a)[:, None])
        pv = Zv @ W + ym
        val_mse = float(np.mean((pv - Yv) ** 2))
        scores[f"{a:.4g}"] = {"val_mse": val_mse, "val_pcc_mean": mean_axis_pcc(midpoint(pv), midpoint(Yv))}
        if -val_mse > best[0]:
            best = (-val_mse, a, W)
    _, a, W = best
    s = scores[f"{a:.4g}"]["val_pcc_mean"]
    model.alpha = float(a)
    with torch.no_grad():
        model.feature_mean.copy_(torch.from_numpy(mu).float())
        model.feature_std.copy_(torch.from_numpy(sd).float())
        model.linear.weight.copy_(torch.from_numpy(W.T).float())
        model.linear.bias.copy_(torch.from_numpy(ym).float())
    model.eval()
    return model, {"alpha": float(a), "best_val_pcc_mean": float(s), "val_mse": scores[f"{a:.4g}"]["val_mse"],
                   "val_by_alpha": scores,
                   "n_features": int(Z.shape[1]), "bin_samples": int(bin_samples)}
