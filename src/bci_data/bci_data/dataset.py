"""Reader for the WAY-EEG-GAL dataset (Luciw, Jarocka & Edin 2014, Scientific Data 1:140047).

Reads the files exactly as distributed (MATLAB 5 MAT-files, read with :func:`scipy.io.loadmat`):

``WS_P{p}_S{s}.mat``
    struct ``ws`` (name, participant, series, names, win); ``ws.win`` is a 1 x n struct array, one
    element per lift (eeg, kin, emg, eeg_t, emg_t, trial_start_time, LEDon, LEDoff, trial_end_time,
    weight, weight_id, surf, surf_id, weight_prev, weight_prev_id, surf_prev, surf_prev_id).
``HS_P{p}_S{s}.mat``
    struct ``hs`` (name, participant, series, emg, eeg, kin, env, misc), each signal a struct with
    sig (samples x channels), names and samplingrate.
``P{p}_AllLifts.mat``
    struct ``P`` with ``AllLifts`` (lifts x 43 double) and ``ColNames`` (43 x 1 cell).

Everything is converted to SI on reading: EEG from the stored 0.1 uV units to microvolts (float32),
positions from cm to m; forces stay in N. The real files' conventions (``docs/way-eeg-gal.md``,
"Where a window sits in the series") are kept:

- ``ws.win(k).trial_start_time`` and AllLifts ``StartTime`` are the LED-on time on the continuous
  (HS) series' clock, in s; window k is the HS samples from ``round(trial_start_time * 500) - 1000``
  (2 s before LED-on): :attr:`Lift.window_start_sample`, :attr:`Lift.led_on_series_s`.
- Each window's length is taken from the file; consecutive windows may overlap in the series.
- Event times (:class:`LiftEvents`, AllLifts LEDOn, tHandStart, ...) are seconds of *window time*
  (the LED cue at 2 s).
- Grip force is (FZ1 + FZ2) / 2, stored negative (compression negative) in the real WS/HS files;
  :attr:`Lift.grip_force_n` and :attr:`HSSeries.grip_force_n` give positive compression whichever
  sign a file uses, and ``grip_force_sign_in_file`` (also stated in ``metadata``) says which it found.
- Surface ids as the forces imply: 1 silk (most slippery), 2 suede, 3 sandpaper (:data:`SURFACE_NAMES`).

The synthetic stand-in (:mod:`bci_data.standin`) writes the same files, and this module reads both
through the same code path.

This module imports no ROS package.
"""
from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import scipy.io

from .kinematics import midpoint

__all__ = [
    "EEG_CHANNELS", "EMG_CHANNELS", "KIN_COLUMNS", "HS_KIN_COLUMNS", "KIN_POSITION_COLUMNS",
    "ALL_LIFTS_COLUMNS", "EEG_RATE_HZ", "EMG_RATE_HZ", "KIN_RATE_HZ", "EEG_UNIT_UV",
    "WEIGHT_KG", "SURFACE_NAMES", "WINDOW_LEAD_S", "TARGET_COLUMNS", "WIN_FIELDS", "DatasetError", "LiftEvents", "Lift", "Series",
    "AllLifts", "HSSeries", "read_ws", "read_hs", "read_all_lifts", "WayEegGal",
    "find_nan_samples", "nan_report", "kin_full_name", "grip_force_sign",
]

# ---------------------------------------------------------------------------------------------
# Constants of the distributed format
# ---------------------------------------------------------------------------------------------
EEG_CHANNELS: tuple[str, ...] = tuple(
    "Fp1 Fp2 F7 F3 Fz F4 F8 FC5 FC1 FC2 FC6 T7 C3 Cz C4 T8 TP9 CP5 CP1 CP2 CP6 TP10 "
    "P7 P3 Pz P4 P8 PO9 O1 Oz O2 PO10".split()
)
EMG_CHANNELS: tuple[str, ...] = (
    "Anterior Deltoid", "Brachoradial", "Flexor Digitorum", "Common Extensor Digitorum",
    "First Dorsal Interosseus",
)
#: the 36 columns of ``hs.kin`` (and the first 36 of ``ws.win(i).kin``), short names
HS_KIN_COLUMNS: tuple[str, ...] = tuple(
    [f"A{a}{k}" for a in "erz" for k in range(1, 5)]
    + ["FX1", "FX2", "FY1", "FY2", "FZ1", "FZ2"]
    + [f"P{a}{k}" for a in "xyz" for k in range(1, 5)]
    + ["TX1", "TX2", "TY1", "TY2", "TZ1", "TZ2"]
)
#: the 45 columns of ``ws.win(i).kin``, short names
KIN_COLUMNS: tuple[str, ...] = HS_KIN_COLUMNS + (
    "IndLF", "ThuLF", "LF", "IndGF", "ThuGF", "GF", "IndRatio", "ThuRatio", "GFLFRatio",
)
#: columns stored in cm in the files and converted to m by the reader
KIN_POSITION_COLUMNS: tuple[str, ...] = tuple(f"P{a}{k}" for a in "xyz" for k in range(1, 5))
TARGET_COLUMNS: tuple[str, ...] = ("Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3")

ALL_LIFTS_COLUMNS: tuple[str, ...] = (
    "Part", "Run", "Lift", "CurW", "CurS", "PrevW", "PrevS", "StartTime", "LEDOn", "LEDOff",
    "BlockType", "tIndTouch", "tThumbTouch", "tFirstDigitTouch", "tBothDigitTouch",
    "tIndStartLoadPhase", "tThuStartLoadPhase", "tBothStartLoadPhase", "tLiftOff", "tReplace",
    "tIndRelease", "tThuRelease", "tBothReleased", "GF_Max", "LF_Max", "dGF_Max", "dLF_Max",
    "tGF_Max", "tLF_Max", "tdGF_Max", "tdLF_Max", "GF_Hold", "LF_Hold", "tHandStart", "tHandStop",
    "tPeakVelHandReach", "tPeakVelHandRetract", "GripAparture_Max", "tGripAparture_Max",
    "Dur_Reach", "Dur_Preload", "Dur_LoadPhase", "Dur_Release",
)

EEG_RATE_HZ = 500.0
EMG_RATE_HZ = 4000.0
KIN_RATE_HZ = 500.0
#: microvolts per stored EEG unit
EEG_UNIT_UV = 0.1
WEIGHT_KG: dict[int, float] = {1: 0.165, 2: 0.330, 4: 0.660}
#: surface by id, as the real grip forces imply (P1's median GF/LF at hold: 2.53, 2.32, 1.29)
SURFACE_NAMES: dict[int, str] = {1: "silk", 2: "suede", 3: "sandpaper"}
#: a window starts this long before its LED-on (LED-on is at 2.0 s of window time)
WINDOW_LEAD_S = 2.0

#: fields of one ``ws.win`` element
WIN_FIELDS: tuple[str, ...] = (
    "eeg", "kin", "emg", "eeg_t", "emg_t", "trial_start_time", "LEDon", "LEDoff", "trial_end_time",
    "weight", "weight_id", "surf", "surf_id", "weight_prev", "weight_prev_id", "surf_prev",
    "surf_prev_id",
)
_WS_FIELDS = ("name", "participant", "series", "names", "win")
_HS_FIELDS = ("name", "participant", "series", "emg", "eeg", "kin", "env", "misc")
_SIG_FIELDS = ("sig", "names", "samplingrate")
_KIN_DESCRIPTIONS = {
    "A": "angle", "F": "force", "P": "position", "T": "torque",
}
_DERIVED_DESCRIPTIONS = {
    "IndLF": "load force index finger", "ThuLF": "load force thumb", "LF": "load force",
    "IndGF": "grip force index finger", "ThuGF": "grip force thumb", "GF": "grip force",
    "IndRatio": "grip force to load force ratio index finger",
    "ThuRatio": "grip force to load force ratio thumb",
    "GFLFRatio": "grip force to load force ratio",
}
# maximum allowed mismatch between EMG rows and 8 x EEG rows (samples at 4 kHz)
_EMG_ROW_SLACK = 16


def kin_full_name(short: str) -> str:
    """Full kinematic column name as written in the files, e.g. ``'Px2 - position x sensor 2'``.

    Parameters
    ----------
    short : str
        Short name, one of :data:`KIN_COLUMNS`.
    """
    if short not in KIN_COLUMNS:
        raise ValueError(f"short: {short!r} is not a kinematic column; expected one of {KIN_COLUMNS}")
    if short in _DERIVED_DESCRIPTIONS:
        return f"{short} - {_DERIVED_DESCRIPTIONS[short]}"
    kind, axis, num = short[0], short[1].lower(), short[2]
    where = "plate" if kind in "FT" else "sensor"
    return f"{short} - {_KIN_DESCRIPTIONS[kind]} {axis} {where} {num}"


# ---------------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------------
class DatasetError(ValueError):
    """A WAY-EEG-GAL file or folder that cannot be read as distributed.

    The message names the file (or folder), the field, what was found and what was expected.
    """

    def __init__(self, path: Any, field_name: str, found: str, expected: str):
        self.path = str(path)
        self.field = field_name
        self.found = found
        self.expected = expected
        super().__init__(f"{self.path}: field '{field_name}': {found}; expected {expected}")


# ---------------------------------------------------------------------------------------------
# Typed objects
# ---------------------------------------------------------------------------------------------
class _KinematicViews:
    """The kinematic views a lift and a continuous series share, from their ``_cols`` and ``kin_column``."""

    @property
    def index_m(self) -> np.ndarray:
        """Index finger sensor (2) position, m, shape (n, 3)."""
        return self._cols(("Px2", "Py2", "Pz2"))

    @property
    def thumb_m(self) -> np.ndarray:
        """Thumb sensor (3) position, m, shape (n, 3)."""
        return self._cols(("Px3", "Py3", "Pz3"))

    @property
    def wrist_m(self) -> np.ndarray:
        """Wrist sensor (4) position, m, shape (n, 3)."""
        return self._cols(("Px4", "Py4", "Pz4"))

    @property
    def object_m(self) -> np.ndarray:
        """Object sensor (1) position, m, shape (n, 3)."""
        return self._cols(("Px1", "Py1", "Pz1"))

    @property
    def targets_m(self) -> np.ndarray:
        """Decoding targets: index then thumb position (:data:`TARGET_COLUMNS`), m, shape (n, 6)."""
        return self._cols(TARGET_COLUMNS)

    @property
    def midpoint_m(self) -> np.ndarray:
        """Midpoint of index and thumb, m, shape (n, 3)."""
        return midpoint(index=self.index_m, thumb=self.thumb_m)

    @property
    def object_height_m(self) -> np.ndarray:
        """Height of the object sensor (Pz1) in the tracker frame, m, shape (n,)."""
        return self.kin_column("Pz1")


@dataclass
class LiftEvents:
    """Event times of one lift, in seconds of window time (LED on = 2.0 s); NaN when unknown.

    ``trial_start_time_s`` and ``trial_end_time_s`` are the window fields as stored, in seconds of
    the continuous series: ``trial_start_time_s`` is the LED-on time on the series clock (the window
    starts 2 s earlier), ``trial_end_time_s`` the window's end.
    """

    led_on_s: float = math.nan
    led_off_s: float = math.nan
    hand_start_s: float = math.nan
    first_digit_touch_s: float = math.nan
    both_digit_touch_s: float = math.nan
    load_phase_start_s: float = math.nan
    lift_off_s: float = math.nan
    replace_s: float = math.nan
    both_released_s: float = math.nan
    hand_stop_s: float = math.nan
    grip_aperture_max_s: float = math.nan
    trial_start_time_s: float = math.nan
    trial_end_time_s: float = math.nan

    def as_dict(self) -> dict[str, float]:
        """All event times as a plain dict (name -> seconds)."""
        return dict(self.__dict__)


_COL = {name: i for i, name in enumerate(KIN_COLUMNS)}


@dataclass
class Lift(_KinematicViews):
    """One grasp-and-lift window: EEG, EMG and kinematics in SI units, with its events.

    Attributes
    ----------
    eeg_uv : ndarray, float32, shape (n, 32)
        EEG in microvolts, channels in file order (``eeg_names``).
    emg : ndarray, float32, shape (m, 5)
        EMG as stored, at ``emg_rate_hz`` (m is about 8 n).
    kin : ndarray, float64, shape (n, 45)
        Kinematics at the EEG rate, columns ``kin_names`` (:data:`KIN_COLUMNS`): positions in m,
        forces in N, angles, torques and ratios as stored.
    eeg_t_s, emg_t_s : ndarray
        Window time of each EEG/kin row and EMG row, s.
    window_start_sample : int
        Index of the window's first sample in the continuous (HS) series at 500 Hz:
        ``round(led_on_series_s * 500) - 1000``; -1 when the file gives no LED-on time.
    led_on_series_s : float
        LED-on on the series clock, s (``trial_start_time`` as stored; AllLifts ``StartTime``).
    grip_force_sign_in_file : int
        Sign compression has in the file's FZ and GF columns (-1 in the real files); the kin
        array keeps the stored sign, :attr:`grip_force_n` is positive compression.
    metadata : dict
        What the reader found about the file's conventions (grip-force sign, its statement, ...).
    """

    participant: int
    series: int
    lift: int
    eeg_uv: np.ndarray
    eeg_names: tuple[str, ...]
    emg: np.ndarray
    emg_names: tuple[str, ...]
    kin: np.ndarray
    kin_names: tuple[str, ...]
    eeg_t_s: np.ndarray
    emg_t_s: np.ndarray
    eeg_rate_hz: float
    emg_rate_hz: float
    events: LiftEvents
    weight_id: int
    weight_kg: float
    surface_id: int
    prev_weight_id: int
    prev_surface_id: int
    source: str
    start_time_in_series_s: float = math.nan
    window_start_sample: int = -1
    led_on_series_s: float = math.nan
    grip_force_sign_in_file: int = -1
    metadata: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of EEG (and kinematic) samples."""
        return int(self.eeg_uv.shape[0])

    @property
    def window_stop_sample(self) -> int:
        """One past the window's last sample in the continuous series (-1 when unknown)."""
        return self.window_start_sample + self.n_samples if self.window_start_sample >= 0 else -1

    @property
    def surface_name(self) -> str:
        """The surface as the forces imply (:data:`SURFACE_NAMES`), or ``'unknown'``."""
        return SURFACE_NAMES.get(self.surface_id, "unknown")

    @property
    def duration_s(self) -> float:
        """Window length, s."""
        return self.n_samples / self.eeg_rate_hz

    def kin_column(self, name: str) -> np.ndarray:
        """One kinematic column by short name (e.g. ``'Px2'``), in the reader's units, shape (n,)."""
        try:
            return self.kin[:, self.kin_names.index(name)]
        except ValueError:
            raise KeyError(f"kinematic column {name!r} not in {self.kin_names}") from None

    def _cols(self, names: Sequence[str]) -> np.ndarray:
        idx = [self.kin_names.index(n) for n in names]
        return self.kin[:, idx]

    @property
    def grip_force_n(self) -> np.ndarray:
        """Grip force GF as positive compression, N, shape (n,), whatever sign the file used."""
        return self.grip_force_sign_in_file * self.kin_column("GF")

    @property
    def load_force_n(self) -> np.ndarray:
        """Load force LF, N, shape (n,)."""
        return self.kin_column("LF")

    def nan_report(self) -> dict[str, int]:
        """Number of samples holding a NaN, per stream (``eeg``, ``emg``, ``kin``)."""
        return nan_report(self)


@dataclass
class Series:
    """All lifts of one series, as read from a ``WS_P{p}_S{s}.mat`` file."""

    participant: int
    series: int
    lifts: list[Lift]
    source: str
    name: str = ""

    def __len__(self) -> int:
        return len(self.lifts)


@dataclass
class AllLifts:
    """The ``P`` struct of a ``P{p}_AllLifts.mat`` file.

    Attributes
    ----------
    table : ndarray, float64, shape (n_lifts, 43)
        ``P.AllLifts``; times in seconds of window time, forces N, aperture cm.
    col_names : tuple of str
        ``P.ColNames`` as stored.
    """

    table: np.ndarray
    col_names: tuple[str, ...]
    source: str

    def column(self, name: str) -> np.ndarray:
        """One column by its name (``P.ColNames``), shape (n_lifts,)."""
        try:
            return self.table[:, self.col_names.index(name)]
        except ValueError:
            raise KeyError(f"{self.source}: no column {name!r}; columns are {self.col_names}") from None

    def row(self, participant: int, series: int, lift: int) -> dict[str, float]:
        """The row of one lift as a dict (column name -> value).

        Raises
        ------
        KeyError
            If no row has that participant, series and lift.
        """
        part, run, lf = self.table[:, 0], self.table[:, 1], self.table[:, 2]
        hit = np.flatnonzero((part == participant) & (run == series) & (lf == lift))
        if hit.size == 0:
            raise KeyError(f"{self.source}: no row for participant {participant}, series {series}, "
                           f"lift {lift}")
        values = self.table[hit[0]]
        return {name: float(v) for name, v in zip(self.col_names, values)}

    def rows_for_series(self, participant: int, series: int) -> dict[int, dict[str, float]]:
        """All rows of one series, keyed by lift number (1-based)."""
        out = {}
        sel = np.flatnonzero((self.table[:, 0] == participant) & (self.table[:, 1] == series))
        for i in sel:
            out[int(self.table[i, 2])] = {n: float(v) for n, v in zip(self.col_names, self.table[i])}
        return out


@dataclass
class HSSeries(_KinematicViews):
    """A continuous series (``HS_P{p}_S{s}.mat``) in SI units.

    ``kin`` holds the 36 columns of :data:`HS_KIN_COLUMNS` (positions in m), or is None for a
    series without kinematics (``HS_P{p}_ST.mat``).
    """

    participant: int
    series: Any
    eeg_uv: np.ndarray
    eeg_names: tuple[str, ...]
    eeg_rate_hz: float
    emg: np.ndarray | None
    emg_names: tuple[str, ...]
    emg_rate_hz: float
    kin: np.ndarray | None
    kin_names: tuple[str, ...]
    kin_rate_hz: float
    env: np.ndarray | None
    env_names: tuple[str, ...]
    misc: np.ndarray | None
    misc_names: tuple[str, ...]
    source: str
    name: str = ""
    grip_force_sign_in_file: int = -1
    metadata: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of EEG (and kinematic) samples."""
        return int(self.eeg_uv.shape[0])

    @property
    def duration_s(self) -> float:
        """Length of the series, s."""
        return self.n_samples / self.eeg_rate_hz

    def _need_kin(self) -> np.ndarray:
        if self.kin is None:
            raise DatasetError(self.source, "hs.kin", "no kinematics in this series",
                               "a series with hs.kin (not the EEG-only HS_P{p}_ST.mat)")
        return self.kin

    def kin_column(self, name: str) -> np.ndarray:
        """One kinematic column by short name (e.g. ``'Px2'``), in the reader's units, shape (n,)."""
        kin = self._need_kin()
        try:
            return kin[:, self.kin_names.index(name)]
        except ValueError:
            raise KeyError(f"kinematic column {name!r} not in {self.kin_names}") from None

    def _cols(self, names: Sequence[str]) -> np.ndarray:
        kin = self._need_kin()
        return kin[:, [self.kin_names.index(n) for n in names]]

    @property
    def grip_force_n(self) -> np.ndarray:
        """Grip force (FZ1 + FZ2) / 2 as positive compression, N, shape (n,)."""
        fz = self._cols(("FZ1", "FZ2"))
        return self.grip_force_sign_in_file * 0.5 * (fz[:, 0] + fz[:, 1])

    @property
    def load_force_n(self) -> np.ndarray:
        """Load force FX1 + FX2, N, shape (n,)."""
        fx = self._cols(("FX1", "FX2"))
        return fx[:, 0] + fx[:, 1]



def grip_force_sign(gf: np.ndarray) -> int:
    """The sign compression has in a stored grip-force (or plate normal-force) signal: -1 or +1.

    Decided on the samples of clear contact (magnitude above half the 99.9th percentile of |gf|),
    which a grasp loads to several N whichever sign the file uses; noise about zero does not vote.
    Returns -1 (the real files' convention) when the signal holds no contact (below 0.2 N).
    """
    x = np.asarray(gf, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return -1
    mag = np.abs(x)
    top = float(np.percentile(mag, 99.9))
    if top < 0.2:
        return -1
    strong = x[mag > 0.5 * top]
    return 1 if float(np.sum(strong)) > 0.0 else -1


def _sign_statement(sign: int, what: str) -> str:
    return (f"{what} stored with compression {'negative' if sign < 0 else 'positive'} "
            f"(sign {sign:+d}); grip_force_n is positive compression")


# ---------------------------------------------------------------------------------------------
# Low-level MAT helpers (loadmat(squeeze_me=False, struct_as_record=True) layout)
# ---------------------------------------------------------------------------------------------
def _loadmat(path: Path, var: str) -> Any:
    """Load one variable of a MAT file, turning every failure into a DatasetError."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, var, "file does not exist", "a MATLAB 5 MAT-file at this path")
    try:
        mat = scipy.io.loadmat(str(path), squeeze_me=False, struct_as_record=True,
                               chars_as_strings=True, variable_names=[var])
    except NotImplementedError as exc:  # v7.3 (HDF5)
        raise DatasetError(path, var, f"unsupported MAT version ({exc})",
                           "a MATLAB 5 MAT-file (as distributed), not v7.3/HDF5") from exc
    except (ValueError, OSError, EOFError, TypeError, IndexError, KeyError, zlib.error,
            scipy.io.matlab.MatReadError, UnicodeDecodeError, MemoryError, AttributeError) as exc:
        raise DatasetError(path, var, f"file cannot be read, truncated or corrupt "
                           f"({type(exc).__name__}: {exc})",
                           "a complete MATLAB 5 MAT-file") from exc
    if var not in mat:
        try:
            present = sorted(w[0] for w in scipy.io.whosmat(str(path)))
        except Exception:  # noqa: BLE001 - only used to enrich the message
            present = []
        raise DatasetError(path, var, f"struct missing (variables present: {present})",
                           f"a struct named '{var}'")
    return mat[var]


def _as_record(x: Any, path: Path, where: str) -> np.void:
    """Unwrap a 1 x 1 struct (structured ndarray) into its record."""
    while isinstance(x, np.ndarray) and x.dtype == object and x.size == 1:
        x = x.flat[0]
    if isinstance(x, np.ndarray) and x.dtype.names is not None:
        if x.size != 1:
            raise DatasetError(path, where, f"struct array of {x.size} elements",
                               "a single (1 x 1) struct")
        return x.flat[0]
    if isinstance(x, np.void) and x.dtype.names is not None:
        return x
    raise DatasetError(path, where, f"not a struct ({type(x).__name__})", "a MATLAB struct")


def _struct_elements(x: Any, path: Path, where: str) -> list[np.void]:
    """Elements of a struct array (1 x n or n x 1), or of a cell array of structs."""
    if isinstance(x, np.ndarray) and x.dtype.names is not None:
        return [e for e in x.ravel()]
    if isinstance(x, np.ndarray) and x.dtype == object:
        return [_as_record(e, path, f"{where}{{{i + 1}}}") for i, e in enumerate(x.ravel())]
    raise DatasetError(path, where, f"not a struct array ({type(x).__name__})",
                       "a 1 x n struct array, one element per lift")


def _get(rec: np.void, name: str, path: Path, where: str) -> Any:
    names = rec.dtype.names or ()
    if name not in names:
        raise DatasetError(path, f"{where}.{name}", f"field missing (fields present: {list(names)})",
                           f"a field '{name}'")
    return rec[name]


def _as_str(x: Any) -> str:
    while isinstance(x, np.ndarray) and x.dtype == object and x.size == 1:
        x = x.flat[0]
    if isinstance(x, str):
        return x.strip()
    if isinstance(x, np.ndarray):
        if x.size == 0:
            return ""
        if x.dtype.kind in "US":
            return "".join(str(s) for s in x.ravel()).strip()
        if x.dtype.kind in "iuf" and x.size == 1:
            return str(x.item())
    return str(x).strip()


def _as_cellstr(x: Any, path: Path, where: str) -> tuple[str, ...]:
    if isinstance(x, np.ndarray) and x.dtype == object:
        return tuple(_as_str(e) for e in x.ravel())
    if isinstance(x, np.ndarray) and x.dtype.kind in "US":  # char matrix: one row per name
        return tuple(str(s).strip() for s in x.ravel())
    raise DatasetError(path, where, f"not a cell array of strings ({type(x).__name__})",
                       "a cell array of channel names")


def _as_float(x: Any, path: Path, where: str, allow_empty: bool = False) -> float:
    while isinstance(x, np.ndarray) and x.dtype == object and x.size == 1:
        x = x.flat[0]
    arr = np.asarray(x)
    if arr.size == 0 and allow_empty:
        return math.nan
    if arr.size != 1 or arr.dtype.kind not in "iufb":
        raise DatasetError(path, where, f"value of shape {arr.shape} and type {arr.dtype}",
                           "a numeric scalar")
    return float(arr.ravel()[0])


def _as_int_id(x: Any, path: Path, where: str) -> int:
    """An id field; negative, NaN or empty (e.g. the *_prev fields of a first lift) -> -1."""
    v = _as_float(x, path, where, allow_empty=True)
    if not math.isfinite(v) or v < 0:
        return -1
    return int(round(v))


def _as_matrix(x: Any, path: Path, where: str, n_cols: int | None = None,
               what: str = "") -> np.ndarray:
    arr = x
    while isinstance(arr, np.ndarray) and arr.dtype == object and arr.size == 1:
        arr = arr.flat[0]
    arr = np.asarray(arr)
    if arr.dtype.kind not in "iufb" or arr.ndim != 2:
        raise DatasetError(path, where, f"array of shape {arr.shape} and type {arr.dtype}",
                           f"a numeric samples x {n_cols if n_cols else 'channels'} matrix{what}")
    if n_cols is not None and arr.shape[1] != n_cols:
        if arr.shape[0] == n_cols and arr.shape[1] != n_cols:
            found = f"shape {arr.shape} (channels along rows)"
        else:
            found = f"shape {arr.shape} ({arr.shape[1]} columns)"
        raise DatasetError(path, where, found, f"(samples, {n_cols}){what}")
    return arr


def _as_vector(x: Any, path: Path, where: str, n: int) -> np.ndarray:
    arr = np.asarray(x)
    if arr.dtype.kind not in "iuf" or arr.size != n or (arr.ndim == 2 and min(arr.shape) != 1):
        raise DatasetError(path, where, f"array of shape {arr.shape}", f"a vector of {n} times (s)")
    return arr.astype(np.float64).ravel()


def _kin_to_si(kin: np.ndarray, names: Sequence[str]) -> np.ndarray:
    out = np.array(kin, dtype=np.float64, copy=True)
    for j, n in enumerate(names):
        if n in KIN_POSITION_COLUMNS:
            out[:, j] *= 0.01
    return out


def _short_kin_names(full: Sequence[str], path: Path, where: str,
                     expected: Sequence[str]) -> tuple[list[int], tuple[str, ...]]:
    """Map the file's kinematic names to short names; return column order that yields ``expected``."""
    shorts = [re.split(r"\s+-\s+|\s+", s.strip(), maxsplit=1)[0] if s.strip() else "" for s in full]
    pos = {s: i for i, s in enumerate(shorts)}
    missing = [e for e in expected if e not in pos]
    if missing or len(shorts) != len(expected):
        raise DatasetError(path, where, f"{len(shorts)} names, missing {missing}",
                           f"{len(expected)} kinematic names ({expected[0]} .. {expected[-1]}, "
                           f"e.g. '{kin_full_name(expected[18])}')")
    return [pos[e] for e in expected], tuple(expected)


# ---------------------------------------------------------------------------------------------
# Readers
# ---------------------------------------------------------------------------------------------
_ALL_LIFTS_EVENT_COLUMNS = {
    "led_on_s": "LEDOn", "led_off_s": "LEDOff", "hand_start_s": "tHandStart",
    "first_digit_touch_s": "tFirstDigitTouch", "both_digit_touch_s": "tBothDigitTouch",
    "load_phase_start_s": "tBothStartLoadPhase", "lift_off_s": "tLiftOff", "replace_s": "tReplace",
    "both_released_s": "tBothReleased", "hand_stop_s": "tHandStop",
    "grip_aperture_max_s": "tGripAparture_Max",
}


def _window_led_time(value: float, trial_start: float, t0: float, t1: float) -> float:
    """An LED time stored in a window field, as window time.

    A value inside the window is window time already; one that only fits on the series clock
    (the window starts at ``trial_start - 2 s``, ``trial_start`` being LED-on) is converted.
    """
    if not math.isfinite(value):
        return math.nan
    if t0 - 1.0 <= value <= t1 + 1.0:
        return value
    if math.isfinite(trial_start):
        start = trial_start - WINDOW_LEAD_S
        if t0 - 1.0 <= value - start <= t1 + 1.0:
            return value - start
    return value


@dataclass
class _WsHeader:
    """What ``ws`` says about its series: participant, series and channel names (kinematic columns
    in the file's order, ``kin_order`` taking them to :data:`KIN_COLUMNS`'s)."""

    participant: int
    series: int
    eeg_names: tuple
    emg_names: tuple
    kin_names: tuple
    kin_order: list

    @property
    def kin_in_order(self) -> bool:
        return self.kin_order == list(range(len(KIN_COLUMNS)))


@dataclass
class _WindowSignals:
    """One window's signals, checked: EEG (uV, float32), EMG (float32), kinematics (SI, in
    :data:`KIN_COLUMNS` order) and the EEG's and EMG's times (s)."""

    eeg_uv: np.ndarray
    emg: np.ndarray
    kin_si: np.ndarray
    eeg_t_s: np.ndarray
    emg_t_s: np.ndarray


def _read_ws_header(ws: np.void, path: Path) -> _WsHeader:
    """Participant, series and channel names of a ``ws`` struct, the channel counts checked."""
    for f in _WS_FIELDS:
        _get(ws, f, path, "ws")
    participant = int(_as_float(ws["participant"], path, "ws.participant"))
    series_val = ws["series"]
    try:
        series = int(_as_float(series_val, path, "ws.series"))
    except DatasetError:
        series = int(re.sub(r"\D", "", _as_str(series_val)) or -1)
    names = _as_record(ws["names"], path, "ws.names")
    eeg_names = _as_cellstr(_get(names, "eeg", path, "ws.names"), path, "ws.names.eeg")
    emg_names = _as_cellstr(_get(names, "emg", path, "ws.names"), path, "ws.names.emg")
    kin_full = _as_cellstr(_get(names, "kin", path, "ws.names"), path, "ws.names.kin")
    if len(eeg_names) != len(EEG_CHANNELS):
        raise DatasetError(path, "ws.names.eeg", f"{len(eeg_names)} names",
                           f"{len(EEG_CHANNELS)} EEG channel names")
    if len(emg_names) != len(EMG_CHANNELS):
        raise DatasetError(path, "ws.names.emg", f"{len(emg_names)} names",
                           f"{len(EMG_CHANNELS)} EMG channel names")
    kin_order, kin_names = _short_kin_names(kin_full, path, "ws.names.kin", KIN_COLUMNS)
    return _WsHeader(participant, series, eeg_names, emg_names, kin_names, kin_order)


def _read_window_signals(win: np.void, header: _WsHeader, path: Path, where: str) -> _WindowSignals:
    """The signals of window ``where`` (``ws.win(i)``), their shapes checked against each other."""
    eeg = _as_matrix(win["eeg"], path, f"{where}.eeg", len(EEG_CHANNELS),
                     f" ({len(EEG_CHANNELS)} EEG channels)")
    n = eeg.shape[0]
    kin = _as_matrix(win["kin"], path, f"{where}.kin", len(KIN_COLUMNS),
                     f" ({len(KIN_COLUMNS)} kinematic columns)")
    if kin.shape[0] != n:
        raise DatasetError(path, f"{where}.kin", f"{kin.shape[0]} rows",
                           f"{n} rows, as many as {where}.eeg")
    emg = _as_matrix(win["emg"], path, f"{where}.emg", len(EMG_CHANNELS),
                     f" ({len(EMG_CHANNELS)} EMG channels)")
    ratio = int(round(EMG_RATE_HZ / EEG_RATE_HZ))
    if abs(emg.shape[0] - ratio * n) > _EMG_ROW_SLACK:
        raise DatasetError(path, f"{where}.emg", f"{emg.shape[0]} rows",
                           f"about {ratio * n} rows ({ratio} x the {n} EEG rows)")
    eeg_t = _as_vector(win["eeg_t"], path, f"{where}.eeg_t", n)
    emg_t = _as_vector(win["emg_t"], path, f"{where}.emg_t", emg.shape[0])
    if not header.kin_in_order:
        kin = kin[:, header.kin_order]
    return _WindowSignals(eeg_uv=np.multiply(eeg, EEG_UNIT_UV, dtype=np.float32),
                          emg=np.asarray(emg, dtype=np.float32), kin_si=_kin_to_si(kin, header.kin_names),
                          eeg_t_s=eeg_t, emg_t_s=emg_t)


def _read_window_events(win: np.void, eeg_t_s: np.ndarray, all_lifts_row: dict | None, path: Path,
                        where: str) -> tuple[LiftEvents, float]:
    """The window's events (LED times on the window's clock, completed from the lift's AllLifts row
    when given) and the LED-on time on the series clock (s; NaN when neither file has it)."""
    t0, t1 = float(eeg_t_s[0]), float(eeg_t_s[-1])
    trial_start = _as_float(win["trial_start_time"], path, f"{where}.trial_start_time", True)
    trial_end = _as_float(win["trial_end_time"], path, f"{where}.trial_end_time", True)
    ev = LiftEvents(
        led_on_s=_window_led_time(_as_float(win["LEDon"], path, f"{where}.LEDon", True),
                                  trial_start, t0, t1),
        led_off_s=_window_led_time(_as_float(win["LEDoff"], path, f"{where}.LEDoff", True),
                                   trial_start, t0, t1),
        trial_start_time_s=trial_start, trial_end_time_s=trial_end,
    )
    start_in_series = math.nan
    if all_lifts_row is not None:
        for attr, col in _ALL_LIFTS_EVENT_COLUMNS.items():
            v = all_lifts_row.get(col, math.nan)
            if math.isfinite(v):
                setattr(ev, attr, v)
        start_in_series = all_lifts_row.get("StartTime", math.nan)
    led_on_series = trial_start if math.isfinite(trial_start) else start_in_series
    return ev, led_on_series


def _read_window(win: np.void, index: int, header: _WsHeader, all_lifts_row: dict | None, path: Path) -> Lift:
    """Lift ``index + 1`` of the series from its element of ``ws.win``."""
    where = f"ws.win({index + 1})"
    for f in WIN_FIELDS:
        _get(win, f, path, where)
    sig = _read_window_signals(win, header, path, where)
    ev, led_on_series = _read_window_events(win, sig.eeg_t_s, all_lifts_row, path, where)
    weight_id = _as_int_id(win["weight_id"], path, f"{where}.weight_id")
    window_start = (int(round(led_on_series * EEG_RATE_HZ)) - int(round(WINDOW_LEAD_S * EEG_RATE_HZ))
                    if math.isfinite(led_on_series) else -1)
    return Lift(
        participant=header.participant, series=header.series, lift=index + 1,
        eeg_uv=sig.eeg_uv, eeg_names=header.eeg_names, emg=sig.emg, emg_names=header.emg_names,
        kin=sig.kin_si, kin_names=header.kin_names, eeg_t_s=sig.eeg_t_s, emg_t_s=sig.emg_t_s,
        eeg_rate_hz=EEG_RATE_HZ, emg_rate_hz=EMG_RATE_HZ, events=ev,
        weight_id=weight_id, weight_kg=WEIGHT_KG.get(weight_id, math.nan),
        surface_id=_as_int_id(win["surf_id"], path, f"{where}.surf_id"),
        prev_weight_id=_as_int_id(win["weight_prev_id"], path, f"{where}.weight_prev_id"),
        prev_surface_id=_as_int_id(win["surf_prev_id"], path, f"{where}.surf_prev_id"),
        source=str(path), start_time_in_series_s=led_on_series,
        window_start_sample=window_start, led_on_series_s=led_on_series,
    )


def _stamp_grip_force_sign(lifts: Sequence[Lift], path: Path) -> None:
    """Decide the file's grip-force sign over every window's GF column and note it on each lift."""
    sign = grip_force_sign(np.concatenate([lf.kin_column("GF") for lf in lifts]))
    statement = _sign_statement(sign, f"{path.name}: GF (kin column 42) and FZ1/FZ2")
    for lf in lifts:
        lf.grip_force_sign_in_file = sign
        lf.metadata = {"grip_force_sign_in_file": sign, "grip_force_convention": statement,
                       "window_start_convention": "round(trial_start_time * 500) - 1000, "
                                                  "trial_start_time = LED-on on the series clock"}


def read_ws(path: str | Path, all_lifts: "AllLifts | None" = None) -> Series:
    """Read a ``WS_P{p}_S{s}.mat`` file.

    Parameters
    ----------
    path : str or Path
        The file.
    all_lifts : AllLifts, optional
        The participant's ``P{p}_AllLifts.mat``; when given, the event times of each lift are
        completed from its row (touch, load phase, lift-off, replace, release, hand start/stop).

    Returns
    -------
    Series
        One :class:`Lift` per element of ``ws.win``.

    Raises
    ------
    DatasetError
        Missing or unreadable file, missing struct or field, wrong channel count or shapes.
    """
    path = Path(path)
    ws = _as_record(_loadmat(path, "ws"), path, "ws")
    header = _read_ws_header(ws, path)
    elements = _struct_elements(ws["win"], path, "ws.win")
    if not elements:
        raise DatasetError(path, "ws.win", "an empty struct array", "one element per lift")
    rows = all_lifts.rows_for_series(header.participant, header.series) if all_lifts is not None else {}
    lifts = [_read_window(win, i, header, rows.get(i + 1), path) for i, win in enumerate(elements)]
    # the sign is a property of the file: decided over every window's GF column
    _stamp_grip_force_sign(lifts, path)
    return Series(participant=header.participant, series=header.series, lifts=lifts, source=str(path),
                  name=_as_str(ws["name"]))


def read_all_lifts(path: str | Path) -> AllLifts:
    """Read a ``P{p}_AllLifts.mat`` file (struct ``P`` with ``AllLifts`` and ``ColNames``).

    Raises
    ------
    DatasetError
        Missing or unreadable file, missing field, or a table whose columns do not match ColNames.
    """
    path = Path(path)
    p = _as_record(_loadmat(path, "P"), path, "P")
    table = _as_matrix(_get(p, "AllLifts", path, "P"), path, "P.AllLifts", len(ALL_LIFTS_COLUMNS),
                       f" ({len(ALL_LIFTS_COLUMNS)} columns)")
    col_names = _as_cellstr(_get(p, "ColNames", path, "P"), path, "P.ColNames")
    if len(col_names) != table.shape[1]:
        raise DatasetError(path, "P.ColNames", f"{len(col_names)} names",
                           f"{table.shape[1]} names, one per column of P.AllLifts")
    return AllLifts(table=np.asarray(table, dtype=np.float64), col_names=col_names, source=str(path))


def _read_sig(hs: np.void, name: str, path: Path, n_cols: int | None,
              optional: bool = False) -> tuple[np.ndarray | None, tuple[str, ...], float]:
    names = hs.dtype.names or ()
    if name not in names:
        if optional:
            return None, (), math.nan
        _get(hs, name, path, "hs")
    raw = hs[name]
    if isinstance(raw, np.ndarray) and raw.size == 0:
        if optional:
            return None, (), math.nan
        raise DatasetError(path, f"hs.{name}", "an empty field", "a struct with sig, names, samplingrate")
    rec = _as_record(raw, path, f"hs.{name}")
    for f in _SIG_FIELDS:
        _get(rec, f, path, f"hs.{name}")
    sig_raw = rec["sig"]
    if isinstance(sig_raw, np.ndarray) and sig_raw.size == 0 and optional:
        return None, (), math.nan
    sig = _as_matrix(sig_raw, path, f"hs.{name}.sig", n_cols)
    sig_names = _as_cellstr(rec["names"], path, f"hs.{name}.names")
    if len(sig_names) != sig.shape[1]:
        raise DatasetError(path, f"hs.{name}.names", f"{len(sig_names)} names",
                           f"{sig.shape[1]} names, one per column of hs.{name}.sig")
    rate = _as_float(rec["samplingrate"], path, f"hs.{name}.samplingrate")
    return sig, sig_names, rate


def read_hs(path: str | Path) -> HSSeries:
    """Read a continuous series ``HS_P{p}_S{s}.mat`` (or the EEG-only ``HS_P{p}_ST.mat``).

    Returns
    -------
    HSSeries
        EEG in uV (float32), EMG as stored, kinematics (36 columns) with positions in m.

    Raises
    ------
    DatasetError
        Missing or unreadable file, missing field, wrong channel counts or mismatched lengths.
    """
    path = Path(path)
    hs = _as_record(_loadmat(path, "hs"), path, "hs")
    for f in ("name", "participant", "series", "eeg"):
        _get(hs, f, path, "hs")
    eeg, eeg_names, eeg_rate = _read_sig(hs, "eeg", path, len(EEG_CHANNELS))
    emg, emg_names, emg_rate = _read_sig(hs, "emg", path, len(EMG_CHANNELS), optional=True)
    kin, kin_full, kin_rate = _read_sig(hs, "kin", path, len(HS_KIN_COLUMNS), optional=True)
    env, env_names, _ = _read_sig(hs, "env", path, None, optional=True)
    misc, misc_names, _ = _read_sig(hs, "misc", path, None, optional=True)
    kin_names: tuple[str, ...] = ()
    if kin is not None:
        order, kin_names = _short_kin_names(kin_full, path, "hs.kin.names", HS_KIN_COLUMNS)
        if kin.shape[0] != eeg.shape[0]:
            raise DatasetError(path, "hs.kin.sig", f"{kin.shape[0]} rows",
                               f"{eeg.shape[0]} rows, as many as hs.eeg.sig")
        kin = _kin_to_si(kin[:, order], kin_names)
    participant = int(_as_float(hs["participant"], path, "hs.participant"))
    try:
        series: Any = int(_as_float(hs["series"], path, "hs.series"))
    except DatasetError:
        series = _as_str(hs["series"])
    sign, metadata = -1, {}
    if kin is not None:
        fz = kin[:, [kin_names.index("FZ1"), kin_names.index("FZ2")]]
        sign = grip_force_sign(0.5 * (fz[:, 0] + fz[:, 1]))
        metadata = {"grip_force_sign_in_file": sign,
                    "grip_force_convention": _sign_statement(sign, f"{path.name}: FZ1/FZ2")}
    return HSSeries(
        participant=participant, series=series,
        eeg_uv=np.multiply(eeg, EEG_UNIT_UV, dtype=np.float32), eeg_names=eeg_names,
        eeg_rate_hz=eeg_rate,
        emg=None if emg is None else np.asarray(emg, dtype=np.float32), emg_names=emg_names,
        emg_rate_hz=emg_rate, kin=kin, kin_names=kin_names, kin_rate_hz=kin_rate,
        env=env, env_names=env_names, misc=misc, misc_names=misc_names, source=str(path),
        name=_as_str(hs["name"]), grip_force_sign_in_file=sign, metadata=metadata,
    )


# ---------------------------------------------------------------------------------------------
# NaN helpers (a NaN is not an error for the reader; the replay flags it)
# ---------------------------------------------------------------------------------------------
def find_nan_samples(signal: np.ndarray) -> np.ndarray:
    """Row indices of a (samples x channels) array that hold at least one NaN.

    Parameters
    ----------
    signal : ndarray, shape (n,) or (n, c)

    Returns
    -------
    ndarray of int64, sorted sample indices.
    """
    arr = np.asarray(signal)
    if arr.ndim not in (1, 2):
        raise ValueError(f"signal: expected a 1-D or 2-D array, got shape {arr.shape}")
    if arr.dtype.kind != "f":
        return np.zeros(0, dtype=np.int64)
    bad = np.isnan(arr) if arr.ndim == 1 else np.isnan(arr).any(axis=1)
    return np.flatnonzero(bad).astype(np.int64)


def nan_report(lift: Lift) -> dict[str, int]:
    """Number of samples holding a NaN in each stream of a lift.

    Returns
    -------
    dict
        ``{'eeg': n_eeg_rows, 'emg': n_emg_rows, 'kin': n_kin_rows}``.
    """
    return {"eeg": int(find_nan_samples(lift.eeg_uv).size),
            "emg": int(find_nan_samples(lift.emg).size),
            "kin": int(find_nan_samples(lift.kin).size)}


# ---------------------------------------------------------------------------------------------
# A folder of P1..P12 as distributed
# ---------------------------------------------------------------------------------------------
_WS_RE = re.compile(r"^WS_P(\d+)_S(\d+)\.mat$")
_P_RE = re.compile(r"^P(\d+)$")


class WayEegGal:
    """A WAY-EEG-GAL folder (``P1/ .. P12/``, as unpacked from the distributed zips).

    Files are looked for in ``root/P{p}/``, and also directly in ``root`` (a folder holding one
    participant's files).

    Parameters
    ----------
    root : str or Path
        The dataset folder.
    """

    def __init__(self, root: str | Path):
        root = Path(root).expanduser()
        if not root.is_dir():
            raise DatasetError(root, "root", "folder does not exist",
                               "a WAY-EEG-GAL folder holding P1/ .. P12/")
        self.root = root
        self._all_lifts_cache: dict[int, AllLifts | None] = {}

    def __repr__(self) -> str:
        return f"WayEegGal({str(self.root)!r})"

    def _ws_files(self) -> dict[int, dict[int, Path]]:
        found: dict[int, dict[int, Path]] = {}
        folders = [self.root] + [d for d in sorted(self.root.iterdir())
                                 if d.is_dir() and _P_RE.match(d.name)]
        for folder in folders:
            for f in folder.iterdir():
                m = _WS_RE.match(f.name)
                if m:
                    found.setdefault(int(m.group(1)), {}).setdefault(int(m.group(2)), f)
        return found

    def participants(self) -> list[int]:
        """Participants with at least one WS file, sorted."""
        return sorted(self._ws_files())

    def series(self, participant: int) -> list[int]:
        """Series numbers of one participant that have a WS file, sorted.

        Raises
        ------
        DatasetError
            If the participant has no files.
        """
        files = self._ws_files()
        if participant not in files:
            raise DatasetError(self.root, f"P{participant}",
                               f"participant not found (participants present: {sorted(files)})",
                               f"a folder P{participant}/ with WS_P{participant}_S*.mat files")
        return sorted(files[participant])

    def ws_path(self, participant: int, series: int) -> Path:
        """Path of a WS file; raises DatasetError naming what exists if it is absent."""
        _check_int("participant", participant)
        _check_int("series", series)
        available = self.series(participant)
        if series not in available:
            folder = self._participant_folder(participant)
            raise DatasetError(folder, f"WS_P{participant}_S{series}.mat",
                               f"series not found (series present: {available})",
                               f"one of series {available}")
        return self._ws_files()[participant][series]

    def _participant_folder(self, participant: int) -> Path:
        d = self.root / f"P{participant}"
        return d if d.is_dir() else self.root

    def hs_path(self, participant: int, series: int | str) -> Path:
        """Path of an HS file (``series`` may be ``'T'`` for the withheld EEG-only series)."""
        name = f"HS_P{participant}_S{series}.mat"
        for folder in (self.root / f"P{participant}", self.root):
            if (folder / name).is_file():
                return folder / name
        raise DatasetError(self._participant_folder(participant), name, "file does not exist",
                           "an HS file for this participant and series")

    def all_lifts(self, participant: int) -> AllLifts | None:
        """The participant's ``P{p}_AllLifts.mat``, or None if the folder has none."""
        if participant not in self._all_lifts_cache:
            name = f"P{participant}_AllLifts.mat"
            path = None
            for folder in (self.root / f"P{participant}", self.root):
                if (folder / name).is_file():
                    path = folder / name
                    break
            self._all_lifts_cache[participant] = read_all_lifts(path) if path else None
        return self._all_lifts_cache[participant]

    def load_series(self, participant: int, series: int) -> Series:
        """Read one series, with event times merged from ``P{p}_AllLifts.mat`` when present."""
        path = self.ws_path(participant, series)
        return read_ws(path, all_lifts=self.all_lifts(participant))

    def has_hs(self, participant: int, series: int | str) -> bool:
        """Whether the continuous series ``HS_P{p}_S{s}.mat`` exists in the folder."""
        name = f"HS_P{participant}_S{series}.mat"
        return any((folder / name).is_file() for folder in (self.root / f"P{participant}", self.root))

    def load_hs(self, participant: int, series: int | str) -> HSSeries:
        """Read one continuous series (EEG, EMG, 36 kinematic columns, env, misc)."""
        return read_hs(self.hs_path(participant, series))

    def lifts(self, participant: int, series: int | Iterable[int] | None = None,
              lifts: Iterable[int] | None = None) -> list[Lift]:
        """Lifts of one participant.

        Parameters
        ----------
        participant : int
        series : int, iterable of int, or None
            Series to read; None reads all of the participant's series.
        lifts : iterable of int, optional
            1-based lift numbers within each series; None keeps all.

        Raises
        ------
        DatasetError
            Unknown participant or series, or a lift number a series does not have.
        """
        if series is None:
            series_list = self.series(participant)
        elif isinstance(series, (int, np.integer)):
            series_list = [int(series)]
        else:
            series_list = [int(s) for s in series]
        wanted = None if lifts is None else [int(x) for x in lifts]
        out: list[Lift] = []
        for s in series_list:
            ser = self.load_series(participant, s)
            if wanted is None:
                out.extend(ser.lifts)
                continue
            for k in wanted:
                if not 1 <= k <= len(ser.lifts):
                    raise DatasetError(ser.source, f"ws.win({k})",
                                       f"lift {k} not in series {s} ({len(ser.lifts)} lifts)",
                                       f"a lift number in 1..{len(ser.lifts)}")
                out.append(ser.lifts[k - 1])
        return out


def _check_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an int, got {value!r} ({type(value).__name__})")
