"""Electrode positions (10-20, unit sphere) and smooth scalp patterns of cortical sources."""
from __future__ import annotations

import numpy as np

from ..dataset import EEG_CHANNELS

# 10-20 positions on the unit sphere (x right, y front, z up); FCz is the recording reference
_ELECTRODE_XYZ = {
    "Fp1": (-0.330, 0.941, -0.078), "Fp2": (0.331, 0.940, -0.078), "F7": (-0.848, 0.512, -0.138),
    "F3": (-0.595, 0.629, 0.500), "Fz": (0.004, 0.661, 0.751), "F4": (0.607, 0.636, 0.478),
    "F8": (0.846, 0.515, -0.139), "FC5": (-0.929, 0.224, 0.294), "FC1": (-0.375, 0.287, 0.881),
    "FC2": (0.386, 0.293, 0.875), "FC6": (0.930, 0.233, 0.286), "T7": (-0.977, -0.186, -0.108),
    "C3": (-0.707, -0.126, 0.696), "Cz": (0.004, -0.091, 0.996), "C4": (0.721, -0.117, 0.683),
    "T8": (0.979, -0.173, -0.109), "TP9": (-0.796, -0.432, -0.425), "CP5": (-0.818, -0.479, 0.318),
    "CP1": (-0.326, -0.435, 0.839), "CP2": (0.352, -0.431, 0.831), "CP6": (0.831, -0.460, 0.311),
    "TP10": (0.795, -0.434, -0.423), "P7": (-0.702, -0.712, -0.024), "P3": (-0.481, -0.715, 0.508),
    "Pz": (0.003, -0.701, 0.714), "P4": (0.499, -0.704, 0.507), "P8": (0.707, -0.707, -0.025),
    "PO9": (-0.466, -0.832, -0.301), "O1": (-0.252, -0.965, 0.076), "Oz": (0.001, -0.992, 0.127),
    "O2": (0.256, -0.964, 0.076), "PO10": (0.466, -0.832, -0.301), "FCz": (0.004, 0.295, 0.955),
}
_POS = np.array([_ELECTRODE_XYZ[n] for n in EEG_CHANNELS + ("FCz",)], dtype=np.float64)
_POS /= np.linalg.norm(_POS, axis=1, keepdims=True)
_N_EEG = len(EEG_CHANNELS)
_LEFT_MOTOR = ("C3", "CP5", "CP1", "FC5", "FC1")


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(a @ b, -1.0, 1.0))


def _blob(center: np.ndarray, sigma_rad: float) -> np.ndarray:
    """Gaussian scalp pattern over the 33 positions (32 channels + reference)."""
    d = _angle(_POS, _unit(center))
    return np.exp(-0.5 * (d / sigma_rad) ** 2)


def _jitter_dir(rng: np.random.Generator, center: np.ndarray, sd_rad: float) -> np.ndarray:
    return _unit(_unit(center) + rng.normal(0.0, sd_rad, 3))

