"""Sampling rates and the random-signal helpers every part of the stand-in uses.

Noise is made in the frequency domain with a chosen amplitude spectrum (1/f, narrow-band, low-pass);
all of it is drawn from the generator passed in, so a seed gives the same series.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.fft

from ..dataset import EEG_RATE_HZ, EMG_RATE_HZ

FS = EEG_RATE_HZ
EMG_FACTOR = int(round(EMG_RATE_HZ / EEG_RATE_HZ))


def _spectral_noise(rng: np.random.Generator, n: int, n_ch: int, fs: float, shape,
                    dtype=np.float64) -> np.ndarray:
    """Gaussian noise with the amplitude spectrum ``shape(f)``, each channel unit variance.

    Made in the frequency domain on a fast FFT length and cut to ``n`` samples (float32 inside).
    """
    n_fft = scipy.fft.next_fast_len(n, real=True)
    f = np.fft.rfftfreq(n_fft, 1.0 / fs)
    amp = np.asarray(shape(f), dtype=np.float32)
    amp[0] = 0.0
    spec = np.empty((f.size, n_ch), dtype=np.complex64)
    spec.real = rng.standard_normal((f.size, n_ch), dtype=np.float32)
    spec.imag = rng.standard_normal((f.size, n_ch), dtype=np.float32)
    spec *= amp[:, None]
    x = scipy.fft.irfft(spec, n=n_fft, axis=0, overwrite_x=True)[:n].astype(dtype)
    x /= np.maximum(x[::7].std(axis=0), 1e-12)
    return x


def _pink(rng, n, n_ch, fs, exponent, f_min=0.03, f_knee=None):
    """1/f^exponent (power) noise; with ``f_knee`` its power falls 1/f^4 faster above the knee."""
    if f_knee is None:
        return _spectral_noise(rng, n, n_ch, fs, lambda f: 1.0 / np.maximum(f, f_min) ** (exponent / 2))
    return _spectral_noise(rng, n, n_ch, fs, lambda f: 1.0 / np.maximum(f, f_min) ** (exponent / 2)
                           / np.sqrt(1.0 + (f / f_knee) ** 4))


def _narrowband(rng, n, n_ch, fs, f0, bw):
    return _spectral_noise(rng, n, n_ch, fs, lambda f: np.exp(-0.5 * ((f - f0) / bw) ** 2))


def _lowpass_noise(rng, n, n_ch, fs, fc):
    return _spectral_noise(rng, n, n_ch, fs, lambda f: np.exp(-0.5 * (f / fc) ** 2))


def _lognormal(rng, sd):
    return float(math.exp(rng.normal(0.0, sd)))



def _interp_keypoints(t: np.ndarray, keys: list[tuple[float, float]]) -> np.ndarray:
    keys = sorted(keys)
    return np.interp(t, [k[0] for k in keys], [k[1] for k in keys], left=0.0, right=0.0)


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    kernel = np.ones(width) / width
    return np.convolve(np.pad(x, (width // 2, width - 1 - width // 2), mode="edge"), kernel, "valid")



def _segment(t_series: np.ndarray, t0: float, t1: float) -> slice:
    i0 = int(np.searchsorted(t_series, t0, side="left"))
    i1 = int(np.searchsorted(t_series, t1, side="left"))
    return slice(i0, i1)

