"""Causal EEG and EMG preprocessing: one code path for training, evaluation and streaming.

EEG: band-pass 0.1-40 Hz (4th-order Butterworth designed with MNE, second-order sections, run
forward only with :func:`scipy.signal.sosfilt`, state carried between chunks), then a common average
reference per sample.

EMG: band-pass 20-450 Hz (4th-order Butterworth, SOS, forward), then an anti-aliasing low-pass
(8th-order Chebyshev type I, 0.05 dB ripple, cut-off at 80 % of the output Nyquist frequency, as
:func:`scipy.signal.decimate` uses, designed with MNE too) and decimation by an integer factor
(4 kHz -> 500 Hz: 8). Decimated sample ``i`` is the filtered EMG sample ``factor * i``, the one
recorded at the same instant as EEG sample ``i`` (EMG sample 0 and EEG sample 0 are simultaneous in
WAY-EEG-GAL: ``emg_t[0] == eeg_t[0]`` and ``len(emg) == 8 * len(eeg)``). By default the band-passed
EMG is full-wave rectified before the anti-aliasing filter, which makes the decimated signal the
muscle activation envelope below 200 Hz (what hand kinematics follow; the band-limited EMG itself
averages to zero over a window), ``rectify=False`` keeps the band-limited EMG.

Every filter starts from its steady state for the first sample it sees (``sosfilt_zi`` scaled by
that sample), so the first seconds of a recording are usable, and processing a recording in chunks
of any size gives the same output as processing it at once (``tests/bci_data/test_preprocessing``).

Non-finite samples (a NaN or inf in any channel of a row) do not enter the filters: the filter
state is held across them, their output rows are NaN, and a window holding one is skipped
downstream. Computation is in float64; outputs are float32.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

__all__ = [
    "EEG_BAND_HZ", "EMG_BAND_HZ", "design_eeg_sos", "design_emg_sos", "design_antialias_sos",
    "SOSStream", "EEGPreprocessor", "EMGPreprocessor", "preprocess_lift", "preprocess_arrays",
    "filter_description",
]

#: EEG pass band, Hz.
EEG_BAND_HZ = (0.1, 40.0)
#: EMG pass band, Hz.
EMG_BAND_HZ = (20.0, 450.0)
#: Butterworth order given to MNE (a band-pass of order 4 has 4 second-order sections).
FILTER_ORDER = 4
#: Anti-aliasing low-pass before decimation: Chebyshev I order and pass-band ripple (dB).
ANTIALIAS_ORDER = 8
ANTIALIAS_RIPPLE_DB = 0.05


def _check_rate(name: str, value: float) -> float:
    if not isinstance(value, (int, float, np.floating, np.integer)) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number of Hz, got {value!r}")
    return float(value)


def _mne_sos(fs_hz: float, l_freq_hz: float | None, h_freq_hz: float | None, iir_params: dict) -> np.ndarray:
    import mne

    filt = mne.filter.create_filter(None, fs_hz, l_freq_hz, h_freq_hz, method="iir",
                                    iir_params=dict(iir_params), phase="forward", verbose=False)
    return np.asarray(filt["sos"], dtype=np.float64)


def design_eeg_sos(fs_hz: float = 500.0, l_freq_hz: float = EEG_BAND_HZ[0], h_freq_hz: float = EEG_BAND_HZ[1],
                   order: int = FILTER_ORDER) -> np.ndarray:
    """Design the causal EEG band-pass with MNE.

    Parameters
    ----------
    fs_hz : float
        Sampling rate, Hz.
    l_freq_hz, h_freq_hz : float
        Pass band edges, Hz (0 < l_freq_hz < h_freq_hz < fs_hz / 2).
    order : int
        Butterworth order given to :func:`mne.filter.create_filter`.

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
        Second-order sections for :func:`scipy.signal.sosfilt`.
    """
    fs_hz = _check_rate("fs_hz", fs_hz)
    if not (0 < l_freq_hz < h_freq_hz < fs_hz / 2):
        raise ValueError(f"EEG band ({l_freq_hz}, {h_freq_hz}) Hz must satisfy 0 < low < high < fs/2 = {fs_hz / 2} Hz")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order!r}")
    return _mne_sos(fs_hz, l_freq_hz, h_freq_hz, dict(order=int(order), ftype="butter", output="sos"))


def design_emg_sos(fs_hz: float = 4000.0, l_freq_hz: float = EMG_BAND_HZ[0], h_freq_hz: float = EMG_BAND_HZ[1],
                   order: int = FILTER_ORDER) -> np.ndarray:
    """Design the causal EMG band-pass with MNE (same form as :func:`design_eeg_sos`).

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
    """
    fs_hz = _check_rate("fs_hz", fs_hz)
    if not (0 < l_freq_hz < h_freq_hz < fs_hz / 2):
        raise ValueError(f"EMG band ({l_freq_hz}, {h_freq_hz}) Hz must satisfy 0 < low < high < fs/2 = {fs_hz / 2} Hz")
    return _mne_sos(fs_hz, l_freq_hz, h_freq_hz, dict(order=int(order), ftype="butter", output="sos"))


def design_antialias_sos(fs_in_hz: float = 4000.0, fs_out_hz: float = 500.0) -> np.ndarray:
    """Design the anti-aliasing low-pass applied before decimating `fs_in_hz` to `fs_out_hz`.

    An 8th-order Chebyshev type I low-pass, 0.05 dB ripple, cut-off 0.8 x the output Nyquist
    frequency (200 Hz for 500 Hz output), designed with MNE, forward phase.

    Returns
    -------
    sos : ndarray, shape (4, 6)
    """
    fs_in_hz = _check_rate("fs_in_hz", fs_in_hz)
    fs_out_hz = _check_rate("fs_out_hz", fs_out_hz)
    cutoff_hz = 0.8 * fs_out_hz / 2.0
    return _mne_sos(fs_in_hz, None, cutoff_hz,
                    dict(order=ANTIALIAS_ORDER, ftype="cheby1", rp=ANTIALIAS_RIPPLE_DB, output="sos"))


def _finite_rows(x: np.ndarray) -> np.ndarray:
    return np.isfinite(x).all(axis=1)


class SOSStream:
    """A multichannel causal SOS filter that carries its state between calls.

    The state is initialised on the first finite sample seen after construction or :meth:`reset`
    to the filter's steady state for a constant input equal to that sample. Rows holding a
    non-finite value are not filtered: their output is NaN and the state is held.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
    n_channels : int
    """

    def __init__(self, sos: np.ndarray, n_channels: int):
        sos = np.asarray(sos, dtype=np.float64)
        if sos.ndim != 2 or sos.shape[1] != 6:
            raise ValueError(f"sos must have shape (n_sections, 6), got {sos.shape}")
        if int(n_channels) < 1:
            raise ValueError(f"n_channels must be >= 1, got {n_channels!r}")
        self.sos = sos
        self.n_channels = int(n_channels)
        self._zi_unit = signal.sosfilt_zi(sos)  # (n_sections, 2), steady state for a unit step
        self._zi: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the state; the next finite sample re-initialises it."""
        self._zi = None

    @property
    def initialised(self) -> bool:
        return self._zi is not None

    def process(self, x: np.ndarray) -> np.ndarray:
        """Filter a chunk (n_samples, n_channels) -> float64 (n_samples, n_channels)."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_channels:
            raise ValueError(f"chunk has shape {x.shape}, expected (n_samples, {self.n_channels})")
        n = x.shape[0]
        out = np.full((n, self.n_channels), np.nan)
        if n == 0:
            return out
        ok = _finite_rows(x)
        if ok.all():
            out[:] = self._run(x)
            return out
        # filter each run of finite rows, holding the state across non-finite rows
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            return out
        breaks = np.flatnonzero(np.diff(idx) > 1)
        starts = np.r_[idx[0], idx[breaks + 1]]
        ends = np.r_[idx[breaks], idx[-1]] + 1
        for a, b in zip(starts, ends):
            out[a:b] = self._run(x[a:b])
        return out

    def _run(self, x: np.ndarray) -> np.ndarray:
        if self._zi is None:
            # (n_sections, 2, n_channels): steady state for a constant input equal to the first sample
            self._zi = self._zi_unit[:, :, None] * x[0][None, None, :]
        y, self._zi = signal.sosfilt(self.sos, x, axis=0, zi=self._zi)
        return y


class EEGPreprocessor:
    """Stateful causal EEG preprocessing: MNE-designed band-pass, then common average reference.

    Parameters
    ----------
    n_channels : int
        Number of EEG channels (32 for WAY-EEG-GAL).
    fs_hz : float
        EEG sampling rate, Hz.
    l_freq_hz, h_freq_hz : float
        Pass band, Hz (default 0.1-40 Hz).
    car : bool
        Subtract the mean over channels from each sample after filtering (default True).
    """

    def __init__(self, n_channels: int = 32, fs_hz: float = 500.0, l_freq_hz: float = EEG_BAND_HZ[0],
                 h_freq_hz: float = EEG_BAND_HZ[1], car: bool = True):
        if int(n_channels) < 1:
            raise ValueError(f"n_channels must be >= 1, got {n_channels!r}")
        self.n_channels = int(n_channels)
        self.fs_hz = _check_rate("fs_hz", fs_hz)
        self.band_hz = (float(l_freq_hz), float(h_freq_hz))
        self.car = bool(car)
        self.sos = design_eeg_sos(self.fs_hz, l_freq_hz, h_freq_hz)
        self._filter = SOSStream(self.sos, self.n_channels)

    def reset(self) -> None:
        """Forget the filter state (after a gap in the stream)."""
        self._filter.reset()

    def process(self, chunk_uv: np.ndarray) -> np.ndarray:
        """Process the next chunk.

        Parameters
        ----------
        chunk_uv : ndarray, shape (n_samples, n_channels)
            Raw EEG in microvolts, the samples that follow the previous chunk.

        Returns
        -------
        ndarray, float32, shape (n_samples, n_channels)
            Band-passed, re-referenced EEG (uV); NaN rows where the input row was not finite.
        """
        chunk = np.asarray(chunk_uv)
        if chunk.ndim != 2 or chunk.shape[1] != self.n_channels:
            raise ValueError(f"EEG chunk has shape {chunk.shape}, expected (n_samples, {self.n_channels})")
        y = self._filter.process(chunk)
        if self.car:
            y = y - y.mean(axis=1, keepdims=True)
        return y.astype(np.float32)

    def describe(self) -> dict:
        return {"type": "butterworth_bandpass_sos", "design": "mne.filter.create_filter(method='iir', phase='forward')",
                "order": FILTER_ORDER, "l_freq_hz": self.band_hz[0], "h_freq_hz": self.band_hz[1],
                "fs_hz": self.fs_hz, "car": self.car, "initial_state": "steady state of the first sample"}


class EMGPreprocessor:
    """Stateful causal EMG preprocessing: band-pass, optional rectification, anti-aliased decimation.

    Output sample ``i`` is the filtered input sample ``factor * i`` (input indices counted from the
    stream's start, or from the ``first_sample`` given to :meth:`process_indexed`), i.e. the EMG value
    at the instant of EEG sample ``i``. Each call returns the output samples whose input sample has
    arrived; the decimation phase is carried between calls.

    Parameters
    ----------
    n_channels : int
        Number of EMG channels (5).
    fs_in_hz, fs_out_hz : float
        Input rate (4000 Hz) and output rate (500 Hz, the EEG rate); their ratio must be an integer.
    l_freq_hz, h_freq_hz : float
        Band-pass edges, Hz (default 20-450 Hz).
    rectify : bool
        Full-wave rectify the band-passed EMG before the anti-aliasing low-pass, so that the output
        is the activation envelope (default True; False gives the band-limited EMG itself, whose
        mean over any window is about zero).
    """

    def __init__(self, n_channels: int = 5, fs_in_hz: float = 4000.0, fs_out_hz: float = 500.0,
                 l_freq_hz: float = EMG_BAND_HZ[0], h_freq_hz: float = EMG_BAND_HZ[1], rectify: bool = True):
        if int(n_channels) < 1:
            raise ValueError(f"n_channels must be >= 1, got {n_channels!r}")
        self.n_channels = int(n_channels)
        self.fs_in_hz = _check_rate("fs_in_hz", fs_in_hz)
        self.fs_out_hz = _check_rate("fs_out_hz", fs_out_hz)
        ratio = self.fs_in_hz / self.fs_out_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"fs_in_hz / fs_out_hz must be a positive integer, got {self.fs_in_hz} / "
                             f"{self.fs_out_hz} = {ratio}")
        self.factor = int(round(ratio))
        self.band_hz = (float(l_freq_hz), float(h_freq_hz))
        self.rectify = bool(rectify)
        self.sos_band = design_emg_sos(self.fs_in_hz, l_freq_hz, h_freq_hz)
        self._band = SOSStream(self.sos_band, self.n_channels)
        if self.factor > 1:
            self.sos_antialias = design_antialias_sos(self.fs_in_hz, self.fs_out_hz)
            self._aa = SOSStream(self.sos_antialias, self.n_channels)
        else:
            self.sos_antialias = None
            self._aa = None
        self.reset()

    def reset(self) -> None:
        """Forget filter states and the decimation phase (after a gap in the stream)."""
        self._band.reset()
        if self._aa is not None:
            self._aa.reset()
        self._next_input: int | None = None  # absolute index of the next expected input sample
        self._bad_since_output = False

    def process(self, chunk: np.ndarray) -> np.ndarray:
        """Process the next chunk of raw EMG (m, n_channels) -> (k, n_channels) float32 at the output rate.

        Input indices are counted from 0 at the first chunk after construction or :meth:`reset`.
        """
        if self._next_input is None:
            self._next_input = 0
        return self.process_indexed(chunk, self._next_input)[1]

    def process_indexed(self, chunk: np.ndarray, first_sample: int) -> tuple[int, np.ndarray]:
        """Process a chunk whose first row is input sample `first_sample` (at the input rate).

        Parameters
        ----------
        chunk : ndarray, shape (m, n_channels)
        first_sample : int
            Absolute index of the chunk's first row; must follow the previous chunk's last row
            (call :meth:`reset` first after a gap).

        Returns
        -------
        first_output : int
            Output index (at the output rate) of the first returned row.
        out : ndarray, float32, shape (k, n_channels)
            Output rows ``first_output .. first_output + k - 1``; row ``i`` is input ``factor * i``.
            A row is NaN when that input row, or any non-finite input since the previous output, was not finite.
        """
        chunk = np.asarray(chunk)
        if chunk.ndim != 2 or chunk.shape[1] != self.n_channels:
            raise ValueError(f"EMG chunk has shape {chunk.shape}, expected (n_samples, {self.n_channels})")
        first_sample = int(first_sample)
        if first_sample < 0:
            raise ValueError(f"first_sample must be >= 0, got {first_sample}")
        if self._next_input is not None and first_sample != self._next_input:
            raise ValueError(f"EMG chunk starts at input sample {first_sample}, expected {self._next_input} "
                             "(reset the preprocessor after a gap)")
        m = chunk.shape[0]
        f = self.factor
        first_output = -(-first_sample // f)  # ceil
        self._next_input = first_sample + m
        if m == 0:
            return first_output, np.zeros((0, self.n_channels), np.float32)
        y = self._band.process(chunk)
        if self.rectify:
            y = np.abs(y)
        if self._aa is not None:
            y = self._aa.process(y)
        # positions (within the chunk) of the inputs that become outputs
        pos = np.arange(first_output * f - first_sample, m, f)
        out = y[pos]
        bad = ~_finite_rows(chunk)
        if bad.any() or self._bad_since_output:
            # output j is NaN when any input of its block (previous output's input, own input] was not finite
            cum = np.r_[0, np.cumsum(bad)]  # cum[k] = number of bad rows before position k
            if pos.size:
                block_start = np.r_[0, pos[:-1] + 1]
                bad_in_block = (cum[pos + 1] - cum[block_start]) > 0
                bad_in_block[0] |= self._bad_since_output
                out[bad_in_block] = np.nan
                self._bad_since_output = bool(bad[pos[-1] + 1:].any())
            else:
                self._bad_since_output = self._bad_since_output or bool(bad.any())
        return first_output, out.astype(np.float32)

    def describe(self) -> dict:
        return {"type": "butterworth_bandpass_sos_then_decimate",
                "design": "mne.filter.create_filter(method='iir', phase='forward')", "order": FILTER_ORDER,
                "l_freq_hz": self.band_hz[0], "h_freq_hz": self.band_hz[1], "fs_in_hz": self.fs_in_hz,
                "fs_out_hz": self.fs_out_hz, "factor": self.factor, "rectify": self.rectify,
                "antialias": {"ftype": "cheby1", "order": ANTIALIAS_ORDER, "rp_db": ANTIALIAS_RIPPLE_DB,
                              "h_freq_hz": 0.8 * self.fs_out_hz / 2.0},
                "alignment": "output i = input factor*i (same instant as EEG sample i)",
                "initial_state": "steady state of the first sample"}


@dataclass(frozen=True)
class FilterSettings:
    """What :func:`preprocess_arrays` applies; stored in checkpoints as ``meta['filters']``."""

    eeg_l_freq_hz: float = EEG_BAND_HZ[0]
    eeg_h_freq_hz: float = EEG_BAND_HZ[1]
    car: bool = True
    emg_l_freq_hz: float = EMG_BAND_HZ[0]
    emg_h_freq_hz: float = EMG_BAND_HZ[1]
    emg_rectify: bool = True

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: dict | None) -> "FilterSettings":
        d = dict(d or {})
        known = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
        return cls(**known)


def make_eeg_preprocessor(n_channels: int, fs_hz: float, settings: FilterSettings | None = None) -> EEGPreprocessor:
    s = settings or FilterSettings()
    return EEGPreprocessor(n_channels, fs_hz, s.eeg_l_freq_hz, s.eeg_h_freq_hz, car=s.car)


def make_emg_preprocessor(n_channels: int, fs_in_hz: float, fs_out_hz: float,
                          settings: FilterSettings | None = None) -> EMGPreprocessor:
    s = settings or FilterSettings()
    return EMGPreprocessor(n_channels, fs_in_hz, fs_out_hz, s.emg_l_freq_hz, s.emg_h_freq_hz, rectify=s.emg_rectify)


def preprocess_arrays(eeg_uv: np.ndarray, eeg_rate_hz: float = 500.0, emg: np.ndarray | None = None,
                      emg_rate_hz: float = 4000.0, settings: FilterSettings | None = None
                      ) -> tuple[np.ndarray, np.ndarray | None]:
    """Preprocess one continuous recording at once (the same code path as streaming).

    Parameters
    ----------
    eeg_uv : ndarray, shape (n, n_eeg)
        Raw EEG, uV.
    eeg_rate_hz : float
    emg : ndarray, shape (m, n_emg), optional
        Raw EMG as recorded, starting at the same instant as the EEG.
    emg_rate_hz : float
    settings : FilterSettings, optional

    Returns
    -------
    eeg : ndarray float32 (n, n_eeg)
    emg : ndarray float32 (n, n_emg) or None
        Decimated EMG, row ``i`` aligned with EEG row ``i``; trailing rows the EMG does not reach are NaN.
    """
    eeg_uv = np.asarray(eeg_uv)
    if eeg_uv.ndim != 2:
        raise ValueError(f"eeg_uv must be (n_samples, n_channels), got shape {eeg_uv.shape}")
    eeg = make_eeg_preprocessor(eeg_uv.shape[1], eeg_rate_hz, settings).process(eeg_uv)
    if emg is None:
        return eeg, None
    emg = np.asarray(emg)
    if emg.ndim != 2:
        raise ValueError(f"emg must be (n_samples, n_channels), got shape {emg.shape}")
    proc = make_emg_preprocessor(emg.shape[1], emg_rate_hz, eeg_rate_hz, settings)
    _, emg_out = proc.process_indexed(emg, 0)
    n = eeg.shape[0]
    aligned = np.full((n, emg.shape[1]), np.nan, np.float32)
    k = min(n, emg_out.shape[0])
    aligned[:k] = emg_out[:k]
    return eeg, aligned


def preprocess_lift(lift: Any, use_emg: bool = False, settings: FilterSettings | None = None
                    ) -> tuple[np.ndarray, np.ndarray | None]:
    """Preprocess one :class:`bci_data.dataset.Lift` (whole lift, causal, from its first sample).

    Returns
    -------
    eeg : ndarray float32 (n, 32), band-passed and re-referenced, uV
    emg : ndarray float32 (n, 5) decimated to the EEG rate, or None when ``use_emg`` is False
    """
    for attr in ("eeg_uv", "eeg_rate_hz"):
        if not hasattr(lift, attr):
            raise TypeError(f"lift must be an bci_data.dataset.Lift (missing {attr!r}), got {type(lift).__name__}")
    return preprocess_arrays(lift.eeg_uv, lift.eeg_rate_hz, lift.emg if use_emg else None,
                             getattr(lift, "emg_rate_hz", 4000.0), settings)


def filter_description(settings: FilterSettings, eeg_rate_hz: float, emg_rate_hz: float | None) -> dict:
    """A JSON-able description of the filters, for checkpoint metadata."""
    d = {"settings": settings.to_dict(),
         "eeg": make_eeg_preprocessor(1, eeg_rate_hz, settings).describe()}
    if emg_rate_hz:
        d["emg"] = make_emg_preprocessor(1, emg_rate_hz, eeg_rate_hz, settings).describe()
    return d
