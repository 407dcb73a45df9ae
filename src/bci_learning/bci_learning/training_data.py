"""The decoder's training data: normalisation fitted on training lifts, the window index, batches.

The lifts come from the shared data layer (``bci_data.series``: each lift's owned samples of the
continuously filtered series; ``bci_data.split``: the split by lift). Normalisation statistics
(per-channel input scale, target mean and standard deviation) are fitted on the training lifts only.
Windows are cut inside each lift's samples, on the series' sample index, so a split by lift is a
split by sample.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np

from bci_data.kinematics import midpoint
from bci_data.series import LiftRecord
from bci_data.split import lift_key
from bci_data.windows import WindowSet, window_last_samples

__all__ = ["Normalisation", "WindowIndex", "build_window_index", "BatchLoader"]


def _finite_rows_all(arrs) -> np.ndarray:
    return np.concatenate([a[np.isfinite(a).all(axis=1)] for a in arrs])


@dataclass
class Normalisation:
    """Input scales and target statistics, fitted on training lifts only, stored in checkpoints.

    ``eeg_scale_uv`` (C,) and ``emg_scale`` (C_emg,): per-channel standard deviation of the
    preprocessed training signals; inputs are divided by them. ``target_mean_m`` / ``target_std_m``
    (6,): the network predicts ``(y - mean) / std``; ``midpoint_mean_m`` / ``midpoint_std_m`` (3,):
    the same for the index-thumb midpoint (for RMSE in normalised units).
    """

    eeg_scale_uv: np.ndarray
    emg_scale: np.ndarray | None
    target_mean_m: np.ndarray
    target_std_m: np.ndarray
    midpoint_mean_m: np.ndarray
    midpoint_std_m: np.ndarray

    @classmethod
    def fit(cls, records: Sequence[LiftRecord], *, use_emg: bool) -> "Normalisation":
        """Fit on the rows of the given (training) lifts."""
        if not records:
            raise ValueError("cannot fit normalisation on no lifts")
        eeg = _finite_rows_all([r.eeg for r in records])
        eeg_scale = eeg.astype(np.float64).std(axis=0)
        emg_scale = None
        if use_emg:
            if any(r.emg is None for r in records):
                raise ValueError("use_emg=True but some lifts were loaded without EMG")
            emg = _finite_rows_all([r.emg for r in records])
            emg_scale = emg.astype(np.float64).std(axis=0)
        y = _finite_rows_all([r.targets_m for r in records])
        mid = midpoint(y)
        floor = 1e-9
        return cls(np.maximum(eeg_scale, floor), None if emg_scale is None else np.maximum(emg_scale, floor),
                   y.mean(axis=0), np.maximum(y.std(axis=0), floor), mid.mean(axis=0), np.maximum(mid.std(axis=0), floor))

    def to_dict(self) -> dict:
        f = lambda a: None if a is None else [float(v) for v in np.asarray(a)]  # noqa: E731
        return {"eeg_scale_uv": f(self.eeg_scale_uv), "emg_scale": f(self.emg_scale),
                "target_mean_m": f(self.target_mean_m), "target_std_m": f(self.target_std_m),
                "midpoint_mean_m": f(self.midpoint_mean_m), "midpoint_std_m": f(self.midpoint_std_m)}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalisation":
        try:
            g = lambda k: None if d.get(k) is None else np.asarray(d[k], dtype=np.float64)  # noqa: E731
            n = cls(g("eeg_scale_uv"), g("emg_scale"), g("target_mean_m"), g("target_std_m"),
                    g("midpoint_mean_m"), g("midpoint_std_m"))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"normalisation metadata is malformed: {e}") from e
        for k in ("eeg_scale_uv", "target_mean_m", "target_std_m"):
            if getattr(n, k) is None:
                raise ValueError(f"normalisation metadata lacks {k!r}")
        return n

    # --- application ---
    def eeg_in(self, eeg_windows: np.ndarray) -> np.ndarray:
        """(N, C, T) preprocessed uV -> network input."""
        return (eeg_windows / self.eeg_scale_uv[None, :, None].astype(np.float32)).astype(np.float32)

    def emg_in(self, emg_windows: np.ndarray | None) -> np.ndarray | None:
        if emg_windows is None:
            return None
        if self.emg_scale is None:
            raise ValueError("this normalisation has no EMG scale (model trained EEG-only)")
        return (emg_windows / self.emg_scale[None, :, None].astype(np.float32)).astype(np.float32)

    def y_out(self, y_m: np.ndarray) -> np.ndarray:
        return ((y_m - self.target_mean_m) / self.target_std_m).astype(np.float32)

    def y_m(self, y_norm: np.ndarray) -> np.ndarray:
        """Network output -> metres."""
        return np.asarray(y_norm, dtype=np.float64) * self.target_std_m + self.target_mean_m


@dataclass
class WindowIndex:
    """Windows of many lifts, cut lazily from their concatenated continuous arrays.

    Attributes
    ----------
    eeg : float32 (total_rows, C) normalised network input, all lifts end to end
    emg : float32 (total_rows, C_emg) or None
    y : float32 (N, 6) normalised targets;  y_m : float64 (N, 6) targets in metres
    start : int64 (N,) row (in the concatenated arrays) of each window's first sample
    window : int
    lift_keys : list of (p, s, l); lift_of : int64 (N,) position in lift_keys
    last_sample : int64 (N,) row within its lift of the window's last sample
    """

    eeg: np.ndarray
    emg: np.ndarray | None
    y: np.ndarray
    y_m: np.ndarray
    start: np.ndarray
    window: int
    lift_keys: list
    lift_of: np.ndarray
    last_sample: np.ndarray

    def __len__(self) -> int:
        return int(self.start.shape[0])

    def batch(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """Windows ``idx`` as (eeg (B, C, T), emg (B, C_emg, T) or None, y (B, 6))."""
        rows = self.start[idx][:, None] + np.arange(self.window)[None, :]
        x = np.ascontiguousarray(self.eeg[rows].transpose(0, 2, 1))
        xe = None if self.emg is None else np.ascontiguousarray(self.emg[rows].transpose(0, 2, 1))
        return x, xe, self.y[idx]

    def materialise(self) -> WindowSet:
        """All windows as a :class:`WindowSet` (normalised inputs; y in metres)."""
        x, xe, _ = self.batch(np.arange(len(self)))
        return WindowSet(x, xe, self.y_m, self.last_sample, self.last_sample, self.lift_of)


def build_window_index(records: Sequence[LiftRecord], norm: Normalisation, *, window: int, delay_samples: int,
                       step: int, use_emg: bool, min_last_sample: int = 0) -> WindowIndex:
    """Index the scheduled windows (see :mod:`bci_data.windows`) of `records`, with their targets.

    Each window lies inside one record (one lift's owned samples), on the series' sample index
    (``record.series_start``); windows holding a non-finite input or target are left out.
    """
    if not records:
        raise ValueError("no lifts to cut windows from")
    eegs, emgs, ys, ym, starts, lift_of, lasts = [], [], [], [], [], [], []
    offset = 0
    for i, r in enumerate(records):
        last = window_last_samples(r.n_samples, window=window, step=step, first_sample=int(r.series_start),
                                   limit=r.n_samples - delay_samples)
        xin = r.eeg / norm.eeg_scale_uv[None, :].astype(np.float32)
        ein = None
        if use_emg:
            if r.emg is None:
                raise ValueError(f"lift {lift_key(r.key)} was loaded without EMG")
            ein = r.emg / norm.emg_scale[None, :].astype(np.float32)
        last = last[last >= int(min_last_sample)]
        if last.size:
            bad_rows = ~np.isfinite(xin).all(axis=1)
            if ein is not None:
                bad_rows |= ~np.isfinite(ein).all(axis=1)
            cum = np.r_[0, np.cumsum(bad_rows)]
            ok = (cum[last + 1] - cum[last + 1 - window]) == 0
            tgt = r.targets_m[last + delay_samples]
            ok &= np.isfinite(tgt).all(axis=1)
            last = last[ok]
            tgt = tgt[ok]
            starts.append(offset + last - window + 1)
            lasts.append(last)
            ym.append(tgt)
            lift_of.append(np.full(last.size, i, np.int64))
        eegs.append(xin.astype(np.float32))
        if ein is not None:
            emgs.append(ein.astype(np.float32))
        offset += r.n_samples
    y_m = np.concatenate(ym) if ym else np.zeros((0, 6))
    return WindowIndex(np.concatenate(eegs), np.concatenate(emgs) if use_emg else None, norm.y_out(y_m), y_m,
                       np.concatenate(starts) if starts else np.zeros(0, np.int64), int(window),
                       [r.key for r in records], np.concatenate(lift_of) if lift_of else np.zeros(0, np.int64),
                       np.concatenate(lasts) if lasts else np.zeros(0, np.int64))


class BatchLoader:
    """Re-iterable batches of a :class:`WindowIndex`, as torch tensors ``((eeg, emg), y)``.

    Parameters
    ----------
    index : WindowIndex
    batch_size : int
    shuffle : bool
        Reshuffle every epoch with a generator seeded by `seed` (reproducible).
    seed : int
    """

    def __init__(self, index: WindowIndex, batch_size: int = 64, shuffle: bool = False, seed: int = 0):
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size!r}")
        if len(index) == 0:
            raise ValueError("no windows to batch (lifts shorter than window + delay?)")
        self.index = index
        self.batch_size = int(batch_size)
        self.shuffle = bool(shuffle)
        self._rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return -(-len(self.index) // self.batch_size)

    def __iter__(self) -> Iterator:
        import torch

        n = len(self.index)
        order = self._rng.permutation(n) if self.shuffle else np.arange(n)
        for a in range(0, n, self.batch_size):
            x, xe, y = self.index.batch(order[a:a + self.batch_size])
            inputs = (torch.from_numpy(x), None if xe is None else torch.from_numpy(xe))
            yield inputs, torch.from_numpy(y)
