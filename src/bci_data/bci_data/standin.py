"""Synthetic stand-in for the WAY-EEG-GAL dataset, written in exactly the distributed format.

For chosen participants and series it writes ``P{p}/WS_P{p}_S{s}.mat``, ``P{p}/HS_P{p}_S{s}.mat`` and
``P{p}/P{p}_AllLifts.mat`` (MATLAB 5 MAT-files, the same structs, fields, names and units as the real
files), deterministic by seed. :mod:`bci_data.dataset` reads them through the same code path as
the real dataset.

The physiology (see ``_standin_model``) follows the published description of the task and the figures of
one real participant: minimum-jerk reach, grip aperture, lift, hold and replace on the LED cue, grip and
load forces by weight and surface, EEG with a 1/f background, alpha, mu/beta desynchronisation over the
left motor cortex, blinks, mains and a weak movement-related low-frequency component that leads the
hand, and EMG whose envelopes follow each muscle's role.

Command line::

    python -m bci_data.standin --out DIR --participants 1 2 --series 1 2 3 --seed 0
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import scipy.io

from . import _standin_model as model
from .dataset import (ALL_LIFTS_COLUMNS, EEG_CHANNELS, EEG_RATE_HZ, EEG_UNIT_UV, EMG_CHANNELS,
                      EMG_RATE_HZ, HS_KIN_COLUMNS, KIN_COLUMNS, KIN_RATE_HZ, WEIGHT_KG, WIN_FIELDS,
                      DatasetError, kin_full_name, read_all_lifts)

__all__ = ["generate_dataset", "generate_series", "default_dataset", "DEFAULT_PARTICIPANTS",
           "DEFAULT_SERIES", "DEFAULT_SEED", "SERIES_MAKEUP", "generator_stamp", "main"]

DEFAULT_PARTICIPANTS = (1, 2)
DEFAULT_SERIES = (1, 2, 3)
DEFAULT_SEED = 0
SERIES_MAKEUP = model.SERIES_MAKEUP
ENV_NAMES = ("Surface", "Weight")
MISC_NAMES = ("Button", "Magnet", "SurfaceLED", "ParticipantLED", "Temperature1", "Temperature2")
_STAMP_NAME = "STANDIN_STAMP.json"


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


def generate_series(participant: int, series: int, seed: int = DEFAULT_SEED) -> dict:
    """Simulate one series and return the MAT structs to write (no file is written).

    Returns
    -------
    dict with keys ``ws`` (the ``ws`` struct as a dict), ``hs`` (the ``hs`` struct) and
    ``all_lifts`` (rows of ``P.AllLifts``, shape (n_lifts, 43)).
    """
    participant = _check_ids("participant", [participant], None)[0]
    series = _check_ids("series", [series], SERIES_MAKEUP)[0]
    pm = model.make_participant(participant, seed)
    block, plans, sig = model.simulate_series(pm, series, seed)
    eeg_raw = np.round(sig.eeg_uv / EEG_UNIT_UV).astype(np.float32)  # stored in 0.1 uV units
    emg = sig.emg_uv.astype(np.float32)
    kin = sig.kin_cm
    f = model.EMG_FACTOR
    win = np.empty((1, len(plans)), dtype=[(name, object) for name in WIN_FIELDS])
    rows = np.full((len(plans), len(ALL_LIFTS_COLUMNS)), np.nan)
    col = {c: i for i, c in enumerate(ALL_LIFTS_COLUMNS)}
    for i, plan in enumerate(plans):
        s0, n = plan.start_sample, plan.n_samples
        start_s = s0 / EEG_RATE_HZ
        w = win[0, i]
        w["eeg"] = eeg_raw[s0:s0 + n]
        w["kin"] = kin[s0:s0 + n]
        w["emg"] = emg[s0 * f:(s0 + n) * f]
        w["eeg_t"] = (np.arange(n) / EEG_RATE_HZ).reshape(-1, 1)
        w["emg_t"] = (np.arange(n * f) / EMG_RATE_HZ).reshape(-1, 1)
        w["trial_start_time"] = float(start_s)
        w["LEDon"] = float(plan.t["LEDOn"])
        w["LEDoff"] = float(plan.t["LEDOff"])
        w["trial_end_time"] = float(start_s + n / EEG_RATE_HZ)
        w["weight"] = float(WEIGHT_KG[plan.weight_id])
        w["weight_id"] = float(plan.weight_id)
        w["surf"] = float(plan.surface_id)
        w["surf_id"] = float(plan.surface_id)
        w["weight_prev"] = float(WEIGHT_KG[plan.prev_weight_id]) if plan.prev_weight_id > 0 else -1.0
        w["weight_prev_id"] = float(plan.prev_weight_id)
        w["surf_prev"] = float(plan.prev_surface_id)
        w["surf_prev_id"] = float(plan.prev_surface_id)
        r = rows[i]
        e = plan.t
        r[col["Part"]], r[col["Run"]], r[col["Lift"]] = participant, series, i + 1
        r[col["CurW"]], r[col["CurS"]] = plan.weight_id, plan.surface_id
        r[col["PrevW"]] = plan.prev_weight_id if plan.prev_weight_id > 0 else np.nan
        r[col["PrevS"]] = plan.prev_surface_id if plan.prev_surface_id > 0 else np.nan
        r[col["StartTime"]] = start_s
        r[col["BlockType"]] = block
        for name in ("LEDOn", "LEDOff", "tIndTouch", "tThumbTouch", "tFirstDigitTouch",
                     "tBothDigitTouch", "tIndStartLoadPhase", "tThuStartLoadPhase",
                     "tBothStartLoadPhase", "tLiftOff", "tReplace", "tIndRelease", "tThuRelease",
                     "tBothReleased", "tHandStart", "tHandStop"):
            r[col[name]] = e[name]
        for name, v in model.lift_measures(plan, kin[s0:s0 + n], sig.aperture_cm[s0:s0 + n]).items():
            r[col[name]] = v
        r[col["Dur_Reach"]] = e["tFirstDigitTouch"] - e["tHandStart"]
        r[col["Dur_Preload"]] = e["tBothStartLoadPhase"] - e["tBothDigitTouch"]
        r[col["Dur_LoadPhase"]] = e["tLiftOff"] - e["tBothStartLoadPhase"]
        r[col["Dur_Release"]] = e["tBothReleased"] - e["tReplace"]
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
    return {"ws": ws, "hs": hs, "all_lifts": rows}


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


def generate_dataset(root: str | Path, participants: Iterable[int] = (1,),
                     series: Iterable[int] = (1,), seed: int = DEFAULT_SEED, with_hs: bool = True,
                     progress: bool = True) -> Path:
    """Write a stand-in WAY-EEG-GAL folder.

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

    Returns
    -------
    Path
        ``root``.
    """
    parts = _check_ids("participants", participants, None)
    sers = _check_ids("series", series, SERIES_MAKEUP)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a non-negative int, got {seed!r}")
    root = Path(root).expanduser()
    root.mkdir(parents=True, exist_ok=True)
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
        out = generate_series(p, s, seed)
        scipy.io.savemat(str(folder / f"WS_P{p}_S{s}.mat"), {"ws": out["ws"]}, format="5",
                         do_compression=False, oned_as="column")
        if with_hs:
            scipy.io.savemat(str(folder / f"HS_P{p}_S{s}.mat"), {"hs": out["hs"]}, format="5",
                             do_compression=False, oned_as="column")
        rows_by_p.setdefault(p, []).append(out["all_lifts"])
        del out
        if bar is not None:
            bar.set_postfix_str(f"P{p} S{s}")
            bar.update(1)
    if bar is not None:
        bar.close()
    for p, rows in rows_by_p.items():
        _write_all_lifts(root / f"P{p}" / f"P{p}_AllLifts.mat", p, rows)
    return root


def generator_stamp() -> str:
    """Hash of the generator's code: a changed generator gives a different stamp."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in sorted(["standin.py"] + [p.name for p in here.glob("_standin_*.py")]):
        h.update(name.encode())
        h.update((here / name).read_bytes())
    # the format constants the writer takes from the reader's module
    h.update(repr((EEG_CHANNELS, EMG_CHANNELS, KIN_COLUMNS, HS_KIN_COLUMNS, ALL_LIFTS_COLUMNS,
                   WIN_FIELDS, EEG_UNIT_UV, [kin_full_name(c) for c in KIN_COLUMNS])).encode())
    return h.hexdigest()[:16]


@contextlib.contextmanager
def _file_lock(path: Path):
    import fcntl
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def default_dataset(cache_dir: str | Path | None = None, with_hs: bool = True) -> Path:
    """The embedded default stand-in: participants 1 and 2, series 1, 2 and 3 (96 lifts each).

    Generated on first use under ``cache_dir`` (default ``$BCI_CACHE_DIR``, else
    ``~/.cache/bci_copilot``) in ``standin/``, with a stamp of the generator's code: a changed
    generator regenerates it. Safe to call from several processes at once.

    Returns
    -------
    Path
        The dataset root.
    """
    base = Path(cache_dir or os.environ.get("BCI_CACHE_DIR") or "~/.cache/bci_copilot").expanduser()
    root = base / "standin"
    want = {"generator": generator_stamp(), "participants": list(DEFAULT_PARTICIPANTS),
            "series": list(DEFAULT_SERIES), "seed": DEFAULT_SEED, "with_hs": bool(with_hs)}

    def fresh() -> bool:
        try:
            have = json.loads((root / _STAMP_NAME).read_text())
        except (OSError, ValueError):
            return False
        if not with_hs and have.get("with_hs"):
            have["with_hs"] = False  # a folder with HS files serves a caller that needs none
        return have == want

    if fresh():
        return root
    with _file_lock(base / "standin.lock"):
        if fresh():
            return root
        tmp = base / f"standin.tmp-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        t0 = time.perf_counter()
        generate_dataset(tmp, DEFAULT_PARTICIPANTS, DEFAULT_SERIES, seed=DEFAULT_SEED,
                         with_hs=with_hs)
        (tmp / _STAMP_NAME).write_text(json.dumps(want, indent=1))
        if root.exists():
            shutil.rmtree(root)
        tmp.rename(root)
        print(f"stand-in dataset generated in {time.perf_counter() - t0:.1f} s: {root}",
              file=sys.stderr)
    return root


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: write a stand-in dataset folder."""
    ap = argparse.ArgumentParser(
        prog="python -m bci_data.standin",
        description="Write a synthetic WAY-EEG-GAL folder (WS, HS and AllLifts MAT-files).")
    ap.add_argument("--out", required=True, help="dataset folder to write (P{p}/ inside)")
    ap.add_argument("--participants", type=int, nargs="+", default=[1], help="participant numbers")
    ap.add_argument("--series", type=int, nargs="+", default=[1], help="series numbers, 1..9")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="random seed")
    ap.add_argument("--no-hs", action="store_true", help="do not write the HS (continuous) files")
    args = ap.parse_args(argv)
    try:
        t0 = time.perf_counter()
        root = generate_dataset(args.out, args.participants, args.series, seed=args.seed,
                                with_hs=not args.no_hs)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    n_lifts = sum(SERIES_MAKEUP[s][3] for s in set(args.series)) * len(set(args.participants))
    print(json.dumps({"root": str(root), "participants": sorted(set(args.participants)),
                      "series": sorted(set(args.series)), "seed": args.seed, "lifts": n_lifts,
                      "seconds": round(dt, 2)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
