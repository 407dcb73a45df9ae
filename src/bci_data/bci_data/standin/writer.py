"""Writing a stand-in series in the distributed format: the HS struct, WS windows cut from it,
and the rows of ``P{p}_AllLifts.mat``."""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import scipy.io

from ..dataset import (ALL_LIFTS_COLUMNS, EEG_CHANNELS, EEG_RATE_HZ, EEG_UNIT_UV, EMG_CHANNELS,
                       EMG_RATE_HZ, HS_KIN_COLUMNS, KIN_COLUMNS, KIN_RATE_HZ, WEIGHT_KG, WIN_FIELDS,
                       DatasetError, kin_full_name, read_all_lifts)
from .measures import lift_measures
from .participant import check_movement_knobs, make_participant
from .plan import SERIES_MAKEUP
from .series import simulate_series
from .signals import EMG_FACTOR

DEFAULT_SEED = 0
#: the settings file of a generated folder (:func:`dataset_settings`)
STAMP_NAME = "STANDIN_STAMP.json"
#: settings a folder may hold several of: those of the union of what was written into it
_UNION_KEYS = ("participants", "series", "with_hs", "write_sources")
ENV_NAMES = ("Surface", "Weight")
MISC_NAMES = ("Button", "Magnet", "SurfaceLED", "ParticipantLED", "Temperature1", "Temperature2")


def generator_stamp() -> str:
    """Hash of the generator's code: a changed generator gives a different stamp."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for path in sorted(here.glob("*.py")) + [here.parent / "kinematics.py"]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    # the format constants the writer takes from the reader's module
    h.update(repr((EEG_CHANNELS, EMG_CHANNELS, KIN_COLUMNS, HS_KIN_COLUMNS, ALL_LIFTS_COLUMNS,
                   WIN_FIELDS, EEG_UNIT_UV, [kin_full_name(c) for c in KIN_COLUMNS])).encode())
    return h.hexdigest()[:16]


def _cell(names: Sequence[str]) -> np.ndarray:
    """A column cell array of strings, as MATLAB's ``{'a'; 'b'}``."""
    out = np.empty((len(names), 1), dtype=object)
    for i, n in enumerate(names):
        out[i, 0] = str(n)
    return out


def _check_ids(name: str, values: Iterable[int], allowed: Iterable[int] | None) -> list[int]:
    try:
        vals = [int(v) for v in values]
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a sequence of ints, got {values!r}") from None
    if not vals:
        raise ValueError(f"{name}: expected at least one value, got none")
    allowed_set = None if allowed is None else set(allowed)
    for v in vals:
        if v < 1 or (allowed_set is not None and v not in allowed_set):
            raise ValueError(f"{name}: {v} is not allowed; expected "
                             f"{sorted(allowed_set) if allowed_set else 'positive ints'}")
    return sorted(set(vals))


def _all_lifts_rows(participant: int, series: int, block: int, plans: list, kin: np.ndarray,
                    aperture_cm: np.ndarray, grip_sign: int) -> np.ndarray:
    """Rows of ``P.AllLifts`` for one series: StartTime is LED-on on the series clock, the event
    times and measures are window time."""
    rows = np.full((len(plans), len(ALL_LIFTS_COLUMNS)), np.nan)
    col = {c: i for i, c in enumerate(ALL_LIFTS_COLUMNS)}
    for i, plan in enumerate(plans):
        s0, n = plan.start_sample, plan.n_samples
        led_on_series_s = (s0 + int(round(plan.t["LEDOn"] * EEG_RATE_HZ))) / EEG_RATE_HZ
        r = rows[i]
        e = plan.t
        r[col["Part"]], r[col["Run"]], r[col["Lift"]] = participant, series, i + 1
        r[col["CurW"]], r[col["CurS"]] = plan.weight_id, plan.surface_id
        r[col["PrevW"]] = plan.prev_weight_id if plan.prev_weight_id > 0 else np.nan
        r[col["PrevS"]] = plan.prev_surface_id if plan.prev_surface_id > 0 else np.nan
        r[col["StartTime"]] = led_on_series_s
        r[col["BlockType"]] = block
        for name in ("LEDOn", "LEDOff", "tIndTouch", "tThumbTouch", "tFirstDigitTouch",
                     "tBothDigitTouch", "tIndStartLoadPhase", "tThuStartLoadPhase",
                     "tBothStartLoadPhase", "tLiftOff", "tReplace", "tIndRelease", "tThuRelease",
                     "tBothReleased", "tHandStart", "tHandStop"):
            r[col[name]] = e[name]
        for name, v in lift_measures(plan, kin[s0:s0 + n], aperture_cm[s0:s0 + n],
                                                   grip_sign).items():
            r[col[name]] = v
        r[col["Dur_Reach"]] = e["tFirstDigitTouch"] - e["tHandStart"]
        r[col["Dur_Preload"]] = e["tBothStartLoadPhase"] - e["tBothDigitTouch"]
        r[col["Dur_LoadPhase"]] = e["tLiftOff"] - e["tBothStartLoadPhase"]
        r[col["Dur_Release"]] = e["tBothReleased"] - e["tReplace"]
    return rows


def all_lifts_table(participant: int, series: int, seed: int = DEFAULT_SEED,
                    grip_sign: int = -1) -> np.ndarray:
    """The ``P.AllLifts`` rows :func:`generate_series` writes for one series, from its kinematics
    and forces alone (no EEG or EMG simulated: a few seconds instead of tens), shape (n_lifts, 43)."""
    participant = _check_ids("participant", [participant], None)[0]
    series = _check_ids("series", [series], SERIES_MAKEUP)[0]
    pm = make_participant(participant, seed)
    block, plans, sig = simulate_series(pm, series, seed, grip_sign, kinematics_only=True)
    return _all_lifts_rows(participant, series, block, plans, sig.kin_cm, sig.aperture_cm, grip_sign)


def generate_series(participant: int, series: int, seed: int = DEFAULT_SEED,
                    grip_sign: int = -1, *, movement_dose: float = 1.0,
                    movement_lead_s: float | None = None, tuning: str = "linear",
                    mixing_drift: float = 0.0) -> dict:
    """Simulate one series and return the MAT structs to write (no file is written).

    The knobs of the movement component (``movement_dose``, ``movement_lead_s``, ``tuning``,
    ``mixing_drift``) are those of :func:`generate_dataset`.

    The series is one continuous recording (the ``hs`` struct); each window of ``ws.win`` is a
    sample-exact copy of it from 2 s before the lift's LED-on, with the real files' conventions:
    ``trial_start_time`` (and AllLifts ``StartTime``) is the LED-on time on the series clock, so the
    window starts at sample ``round(trial_start_time * 500) - 1000``; ``LEDon`` and ``LEDoff`` (and
    every AllLifts event time) are window time (LED-on = 2.0 s); ``trial_end_time`` is the window's
    end on the series clock. ``grip_sign`` is the sign the plates' normal force (FZ1, FZ2) and the
    GF columns are stored with: -1 (compression negative, as the real files), or +1.

    Returns
    -------
    dict with keys ``ws`` (the ``ws`` struct as a dict), ``hs`` (the ``hs`` struct),
    ``all_lifts`` (rows of ``P.AllLifts``, shape (n_lifts, 43)) and ``sources`` (the noiseless
    movement sources, float32 (n_hs_samples, 5), ``eeg.SOURCE_NAMES``, aligned to the HS EEG).
    """
    participant = _check_ids("participant", [participant], None)[0]
    series = _check_ids("series", [series], SERIES_MAKEUP)[0]
    pm = make_participant(participant, seed, movement_dose=movement_dose,
                          movement_lead_s=movement_lead_s, tuning=tuning, mixing_drift=mixing_drift)
    block, plans, sig = simulate_series(pm, series, seed, grip_sign)
    eeg_raw = np.round(sig.eeg_uv / EEG_UNIT_UV).astype(np.float32)  # stored in 0.1 uV units
    emg = sig.emg_uv.astype(np.float32)
    kin = sig.kin_cm
    f = EMG_FACTOR
    win = np.empty((1, len(plans)), dtype=[(name, object) for name in WIN_FIELDS])
    for i, plan in enumerate(plans):
        s0, n = plan.start_sample, plan.n_samples
        led_on_series_s = (s0 + int(round(plan.t["LEDOn"] * EEG_RATE_HZ))) / EEG_RATE_HZ
        w = win[0, i]
        w["eeg"] = eeg_raw[s0:s0 + n]
        w["kin"] = kin[s0:s0 + n]
        w["emg"] = emg[s0 * f:(s0 + n) * f]
        w["eeg_t"] = (np.arange(n) / EEG_RATE_HZ).reshape(-1, 1)
        w["emg_t"] = (np.arange(n * f) / EMG_RATE_HZ).reshape(-1, 1)
        w["trial_start_time"] = float(led_on_series_s)
        w["LEDon"] = float(plan.t["LEDOn"])
        w["LEDoff"] = float(plan.t["LEDOff"])
        w["trial_end_time"] = float((s0 + n) / EEG_RATE_HZ)
        w["weight"] = float(WEIGHT_KG[plan.weight_id])
        w["weight_id"] = float(plan.weight_id)
        w["surf"] = float(plan.surface_id)
        w["surf_id"] = float(plan.surface_id)
        w["weight_prev"] = float(WEIGHT_KG[plan.prev_weight_id]) if plan.prev_weight_id > 0 else -1.0
        w["weight_prev_id"] = float(plan.prev_weight_id)
        w["surf_prev"] = float(plan.prev_surface_id)
        w["surf_prev_id"] = float(plan.prev_surface_id)
    rows = _all_lifts_rows(participant, series, block, plans, kin, sig.aperture_cm, grip_sign)
    ws = {
        "name": f"WS_P{participant}_S{series}",
        "participant": float(participant),
        "series": float(series),
        "names": {"eeg": _cell(EEG_CHANNELS), "kin": _cell([kin_full_name(c) for c in KIN_COLUMNS]),
                  "emg": _cell(EMG_CHANNELS)},
        "win": win,
    }

    def sig_struct(x, names, rate):
        return {"sig": x, "names": _cell(names), "samplingrate": float(rate)}

    hs = {
        "name": f"HS_P{participant}_S{series}",
        "participant": float(participant),
        "series": float(series),
        "emg": sig_struct(emg, EMG_CHANNELS, EMG_RATE_HZ),
        "eeg": sig_struct(eeg_raw, EEG_CHANNELS, EEG_RATE_HZ),
        "kin": sig_struct(np.ascontiguousarray(kin[:, :len(HS_KIN_COLUMNS)]),
                          [kin_full_name(c) for c in HS_KIN_COLUMNS], KIN_RATE_HZ),
        "env": sig_struct(sig.env, ENV_NAMES, KIN_RATE_HZ),
        "misc": sig_struct(sig.misc, MISC_NAMES, KIN_RATE_HZ),
    }
    return {"ws": ws, "hs": hs, "all_lifts": rows,
            "sources": sig.movement_sources.astype(np.float32)}


def _write_all_lifts(path: Path, participant: int, new_rows: list[np.ndarray]) -> None:
    rows = np.vstack(new_rows) if new_rows else np.zeros((0, len(ALL_LIFTS_COLUMNS)))
    if path.exists():
        try:
            old = read_all_lifts(path).table
        except DatasetError:
            old = np.zeros((0, len(ALL_LIFTS_COLUMNS)))
        replaced = set(np.unique(rows[:, 1]).tolist())
        keep = old[~np.isin(old[:, 1], list(replaced))] if old.size else old
        rows = np.vstack([keep, rows])
    order = np.lexsort((rows[:, 2], rows[:, 1]))
    scipy.io.savemat(str(path), {"P": {"AllLifts": rows[order], "ColNames": _cell(ALL_LIFTS_COLUMNS)}},
                     format="5", do_compression=False, oned_as="column")


def sources_path(root: str | Path, participant: int, series: int) -> Path:
    """Where :func:`generate_dataset` with ``write_sources`` puts a series' movement sources."""
    return Path(root).expanduser() / f"P{int(participant)}" / f"SOURCES_P{int(participant)}_S{int(series)}.npy"


def read_movement_sources(root: str | Path, participant: int, series: int) -> np.ndarray:
    """The noiseless movement sources of one series, float32 (n_hs_samples, 5).

    Columns ``eeg.SOURCE_NAMES``; row i is HS EEG sample i, so a WS window starting at HS sample
    ``round(trial_start_time * 500) - 1000`` holds rows from there. Written by
    :func:`generate_dataset` with ``write_sources=True``.

    Raises
    ------
    FileNotFoundError
        If the folder holds no sources for that series.
    """
    path = sources_path(root, participant, series)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no movement sources for participant {participant}, "
                                f"series {series}; generate the folder with write_sources=True")
    return np.load(path)


def _dataset_stamp(root: Path, want: dict) -> tuple[dict, bool]:
    """The stamp of ``root`` once this call has written it (one setting per folder), and whether
    the call replaces another setting (whose HS and sources files it does not rewrite are stale)."""
    path = root / STAMP_NAME
    try:
        have = json.loads(path.read_text())
    except (OSError, ValueError):
        return want, False
    cover = set(want["participants"]) >= set(have.get("participants", ())) and \
        set(want["series"]) >= set(have.get("series", ()))
    same = {k: v for k, v in want.items() if k not in _UNION_KEYS}
    old = {k: have.get(k) for k in same}
    if old != same:
        if cover:  # every file of the old setting is rewritten
            return want, True
        diff = ", ".join(f"{k}={old[k]!r} (now {same[k]!r})" for k in same if old[k] != same[k])
        raise ValueError(f"root: {root} holds a stand-in generated with {diff}; write this setting "
                         "into another folder, or regenerate all its participants and series")
    return {**want, "participants": sorted(set(want["participants"]) | set(have["participants"])),
            "series": sorted(set(want["series"]) | set(have["series"])),
            "with_hs": bool(want["with_hs"] and have.get("with_hs")),
            "write_sources": bool(want["write_sources"] and have.get("write_sources"))}, False


def dataset_settings(participants: Iterable[int], series: Iterable[int], seed: int, with_hs: bool,
                     grip_sign: int, write_sources: bool, **knobs) -> dict:
    """The settings a stand-in folder is generated with, as its ``STANDIN_STAMP.json`` holds them
    (checked; ``knobs``: those of :func:`~.participant.check_movement_knobs`)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a non-negative int, got {seed!r}")
    if grip_sign not in (-1, 1) or isinstance(grip_sign, bool):
        raise ValueError(f"grip_sign: expected -1 (compression stored negative, as the real files) "
                         f"or +1, got {grip_sign!r}")
    for name, v in (("with_hs", with_hs), ("write_sources", write_sources)):
        if not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{name}: expected True or False, got {v!r}")
    return {"generator": generator_stamp(), "participants": _check_ids("participants", participants, None),
            "series": _check_ids("series", series, SERIES_MAKEUP), "seed": int(seed),
            "with_hs": bool(with_hs), "grip_sign": int(grip_sign), **check_movement_knobs(**knobs),
            "write_sources": bool(write_sources)}


def generate_dataset(root: str | Path, participants: Iterable[int] = (1,),
                     series: Iterable[int] = (1,), seed: int = DEFAULT_SEED, with_hs: bool = True,
                     progress: bool = True, grip_sign: int = -1, *, movement_dose: float = 1.0,
                     movement_lead_s: float | None = None, tuning: str = "linear",
                     mixing_drift: float = 0.0, write_sources: bool = False) -> Path:
    """Write a stand-in WAY-EEG-GAL folder, and its ``STANDIN_STAMP.json`` (the settings).

    Parameters
    ----------
    root : str or Path
        Dataset folder; ``root/P{p}/`` is created for each participant.
    participants : iterable of int
        Participant numbers (1, 2, ...).
    series : iterable of int
        Series numbers, 1..9 (make-up as in the real protocol: 1, 4, 7, 8, 9 weight series;
        2, 6 friction; 3, 5 mixed with 28 lifts).
    seed : int
        Seed; the same seed gives the same files. A series does not depend on which other
        participants or series are generated with it.
    with_hs : bool
        Also write the continuous ``HS_P{p}_S{s}.mat`` files.
    progress : bool
        Show a progress bar.
    grip_sign : int
        Sign of compression in the stored FZ and GF columns: -1 as the real files, or +1.
    movement_dose : float
        Scale of the EEG's movement component, >= 0 (1: the stand-in's; 0: none at all).
    movement_lead_s : float or None
        Lead of the movement component over the hand for every participant (s, 0-1); None: each
        participant's own.
    tuning : str
        ``'linear'`` or ``'nonlinear'``: the movement sources as functions of the kinematics.
    mixing_drift : float
        Relative drift of the movement sources' scalp mixing from one series to the next (0: fixed).
    write_sources : bool
        Also write each series' noiseless movement sources, ``P{p}/SOURCES_P{p}_S{s}.npy``
        (:func:`read_movement_sources`).

    Returns
    -------
    Path
        ``root``.

    Raises
    ------
    ValueError
        A bad argument (named, with what is allowed), or ``root`` holding a stand-in of another
        setting that this call does not entirely regenerate.
    """
    knobs = dict(movement_dose=movement_dose, movement_lead_s=movement_lead_s, tuning=tuning,
                 mixing_drift=mixing_drift)
    want = dataset_settings(participants, series, seed, with_hs, grip_sign, write_sources, **knobs)
    parts, sers = want["participants"], want["series"]
    knobs = {k: want[k] for k in knobs}
    root = Path(root).expanduser()
    root.mkdir(parents=True, exist_ok=True)
    stamp, replaced = _dataset_stamp(root, want)
    jobs = [(p, s) for p in parts for s in sers]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), desc="stand-in series", unit="series", file=sys.stderr,
                   disable=None)
    rows_by_p: dict[int, list[np.ndarray]] = {}
    for p, s in jobs:
        folder = root / f"P{p}"
        folder.mkdir(exist_ok=True)
        out = generate_series(p, s, seed, grip_sign, **knobs)
        scipy.io.savemat(str(folder / f"WS_P{p}_S{s}.mat"), {"ws": out["ws"]}, format="5",
                         do_compression=False, oned_as="column")
        hs_path = folder / f"HS_P{p}_S{s}.mat"
        if with_hs:
            scipy.io.savemat(str(hs_path), {"hs": out["hs"]}, format="5",
                             do_compression=False, oned_as="column")
        elif replaced:
            hs_path.unlink(missing_ok=True)  # another setting's
        if write_sources:
            np.save(sources_path(root, p, s), out["sources"])
        elif replaced:
            sources_path(root, p, s).unlink(missing_ok=True)
        rows_by_p.setdefault(p, []).append(out["all_lifts"])
        del out
        if bar is not None:
            bar.set_postfix_str(f"P{p} S{s}")
            bar.update(1)
    if bar is not None:
        bar.close()
    for p, rows in rows_by_p.items():
        _write_all_lifts(root / f"P{p}" / f"P{p}_AllLifts.mat", p, rows)
    (root / STAMP_NAME).write_text(json.dumps(stamp, indent=1))
    return root


