"""Windows cut on sample indices, and their targets `delay` samples after the window's last sample.

The schedule is the one the decoder node uses on a stream: a window ends at every sample index
``last_sample`` with ``(first_sample + last_sample + 1) % step == 0`` (the stream's absolute index,
``first_sample`` being the absolute index of row 0) whose ``window`` samples all lie in the array.
For a lift starting at stream index 0 with window 250 and step 50 the windows end at rows 249, 299,
349, ...; the target of each is the row ``last_sample + delay_samples``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WindowSet", "window_last_samples", "first_scheduled_last_sample", "scheduled_window_count",
           "make_windows", "delay_to_samples", "concat_windowsets"]


@dataclass
class WindowSet:
    """Windows of one or several lifts.

    Attributes
    ----------
    eeg : ndarray float32 (N, C, window)
    emg : ndarray float32 (N, C_emg, window) or None
    y : ndarray float64 (N, n_targets)
        Target values at ``target_sample`` (m for positions).
    last_sample : ndarray int64 (N,)
        Row index (within its lift) of each window's last sample.
    target_sample : ndarray int64 (N,)
        ``last_sample + delay_samples``.
    lift_index : ndarray int64 (N,)
        Which lift (position in the list given to :func:`concat_windowsets`; 0 for one lift).
    """

    eeg: np.ndarray
    emg: np.ndarray | None
    y: np.ndarray
    last_sample: np.ndarray
    target_sample: np.ndarray
    lift_index: np.ndarray

    def __len__(self) -> int:
        return int(self.eeg.shape[0])

    def subset(self, mask_or_idx) -> "WindowSet":
        return WindowSet(self.eeg[mask_or_idx], None if self.emg is None else self.emg[mask_or_idx],
                         self.y[mask_or_idx], self.last_sample[mask_or_idx], self.target_sample[mask_or_idx],
                         self.lift_index[mask_or_idx])


def _check_pos_int(name: str, v, minimum: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")
    return int(v)


def delay_to_samples(delay_s: float, fs_hz: float) -> int:
    """Delay in seconds -> whole samples at `fs_hz` (must be a whole number of samples, to 1e-6)."""
    if not np.isfinite(delay_s) or delay_s < 0:
        raise ValueError(f"delay_s must be >= 0 s, got {delay_s!r}")
    n = delay_s * fs_hz
    if abs(n - round(n)) > 1e-6:
        raise ValueError(f"delay {delay_s} s is not a whole number of samples at {fs_hz} Hz")
    return int(round(n))


def window_last_samples(n_samples: int, *, window: int = 250, step: int = 50, first_sample: int = 0,
                        segment_start: int = 0, limit: int | None = None) -> np.ndarray:
    """Row indices of the last samples of the scheduled windows of an array of `n_samples` rows.

    Parameters
    ----------
    n_samples : int
        Rows available.
    window, step : int
        Window length and hop, samples.
    first_sample : int
        Absolute stream index of row 0 (the schedule is on absolute indices).
    segment_start : int
        First row a window may use (rows before it belong to another segment).
    limit : int, optional
        Only windows whose last row is < limit (e.g. ``n_samples - delay`` so the target exists).

    Returns
    -------
    ndarray int64
    """
    window = _check_pos_int("window", window)
    step = _check_pos_int("step", step)
    end = n_samples if limit is None else min(n_samples, limit)
    lo = segment_start + window - 1
    if end <= lo:
        return np.zeros(0, np.int64)
    first = first_scheduled_last_sample(first_sample + lo, step) - first_sample
    return np.arange(first, end, step, dtype=np.int64)


def first_scheduled_last_sample(lo: int, step: int) -> int:
    """The smallest absolute sample index ``>= lo`` that ends a scheduled window (``(index + 1) % step == 0``).

    The one schedule of the project: offline windows (:func:`window_last_samples`), the online decoder
    and the runner's count of expected windows all use it.
    """
    step = _check_pos_int("step", step)
    r = (int(lo) + 1) % step
    return int(lo) if r == 0 else int(lo) + (step - r)


def scheduled_window_count(n_samples: int, *, window: int, step: int, first_sample: int = 0) -> int:
    """How many scheduled windows a contiguous stream of `n_samples` samples from `first_sample` holds."""
    return int(window_last_samples(int(n_samples), window=window, step=step, first_sample=first_sample).size)


def make_windows(eeg: np.ndarray, targets: np.ndarray | None, *, window: int = 250, delay_samples: int = 100,
                 step: int = 50, emg: np.ndarray | None = None, first_sample: int = 0,
                 require_target: bool = True) -> WindowSet:
    """Cut windows of one lift.

    Parameters
    ----------
    eeg : ndarray (n, C)
        Preprocessed EEG, one row per sample.
    targets : ndarray (n, n_targets) or None
        Target per sample (index then thumb positions, m); None for no targets (y is empty).
    window : int
        Window length, samples (default 250 = 0.5 s at 500 Hz).
    delay_samples : int
        Target row = window's last row + delay_samples (default 100 = 200 ms at 500 Hz).
    step : int
        Hop between windows, samples (default 50).
    emg : ndarray (n, C_emg), optional
        Preprocessed EMG aligned row for row with `eeg`.
    first_sample : int
        Absolute stream index of row 0, for the schedule (0 for a lift).
    require_target : bool
        Keep only windows whose target row exists (default True; needs `targets`).

    Returns
    -------
    WindowSet
        Windows with a non-finite value (EEG, EMG or target) are left out.
    """
    eeg = np.asarray(eeg)
    if eeg.ndim != 2:
        raise ValueError(f"eeg must be (n_samples, n_channels), got shape {eeg.shape}")
    n = eeg.shape[0]
    window = _check_pos_int("window", window)
    step = _check_pos_int("step", step)
    delay_samples = _check_pos_int("delay_samples", delay_samples, minimum=0)
    if targets is not None:
        targets = np.asarray(targets)
        if targets.ndim != 2 or targets.shape[0] != n:
            raise ValueError(f"targets must be (n_samples={n}, n_targets), got shape {targets.shape}")
    elif require_target:
        raise ValueError("require_target=True needs targets")
    if emg is not None:
        emg = np.asarray(emg)
        if emg.ndim != 2 or emg.shape[0] != n:
            raise ValueError(f"emg must be (n_samples={n}, n_channels) aligned with eeg, got shape {emg.shape}")
    limit = n - delay_samples if require_target else None
    last = window_last_samples(n, window=window, step=step, first_sample=first_sample, limit=limit)
    idx = last[:, None] - window + 1 + np.arange(window)[None, :]  # (N, window)
    x = eeg[idx].transpose(0, 2, 1).astype(np.float32)  # (N, C, window)
    ok = np.isfinite(x).all(axis=(1, 2))
    xe = None
    if emg is not None:
        xe = emg[idx].transpose(0, 2, 1).astype(np.float32)
        ok &= np.isfinite(xe).all(axis=(1, 2))
    tgt = last + delay_samples
    if targets is not None and require_target:
        y = targets[tgt].astype(np.float64)
        ok &= np.isfinite(y).all(axis=1)
    else:
        y = np.zeros((len(last), 0 if targets is None else targets.shape[1]))
    ws = WindowSet(x, xe, y, last, tgt, np.zeros(len(last), np.int64))
    return ws if ok.all() else ws.subset(ok)


def concat_windowsets(sets: list[WindowSet]) -> WindowSet:
    """Concatenate per-lift window sets; ``lift_index`` becomes the position in `sets`."""
    if not sets:
        raise ValueError("no window sets to concatenate")
    has_emg = {s.emg is not None for s in sets}
    if len(has_emg) != 1:
        raise ValueError("window sets mix EEG-only and EEG+EMG windows")
    return WindowSet(
        np.concatenate([s.eeg for s in sets]),
        np.concatenate([s.emg for s in sets]) if sets[0].emg is not None else None,
        np.concatenate([s.y for s in sets]),
        np.concatenate([s.last_sample for s in sets]),
        np.concatenate([s.target_sample for s in sets]),
        np.concatenate([np.full(len(s), i, np.int64) for i, s in enumerate(sets)]),
    )
