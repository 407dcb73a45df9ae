"""The embedded default stand-in and its variants, generated once under the cache folder and stamped
with the generator's code and the settings."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Iterable

from ..files import file_lock as _file_lock
from .writer import DEFAULT_SEED, STAMP_NAME, dataset_settings, generate_dataset, generator_stamp

DEFAULT_PARTICIPANTS = (1, 2)
DEFAULT_SERIES = (1, 2, 3)
__all__ = ["DEFAULT_PARTICIPANTS", "DEFAULT_SERIES", "default_dataset", "standin_variant",
           "generator_stamp"]


def _cache_base(cache_dir: str | Path | None) -> Path:
    return Path(cache_dir or os.environ.get("BCI_CACHE_DIR") or "~/.cache/bci_copilot").expanduser()


def _cached(base: Path, name: str, want: dict) -> Path:
    """``base / name``, generated with the settings ``want`` (:func:`~.writer.dataset_settings`)
    unless its stamp already holds them; under a lock, written into a temporary folder first."""
    root = base / name

    def fresh() -> bool:
        try:
            have = json.loads((root / STAMP_NAME).read_text())
        except (OSError, ValueError):
            return False
        if not want["with_hs"] and have.get("with_hs"):
            have["with_hs"] = False  # a folder with HS files serves a caller that needs none
        if not want["write_sources"] and have.get("write_sources"):
            have["write_sources"] = False  # and one with sources, a caller that needs none
        return have == want

    if fresh():
        return root
    base.mkdir(parents=True, exist_ok=True)
    with _file_lock(base / f"{name}.lock"):
        if fresh():
            return root
        tmp = base / f"{name}.tmp-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        t0 = time.perf_counter()
        knobs = {k: want[k] for k in ("movement_dose", "movement_lead_s", "tuning", "mixing_drift")}
        generate_dataset(tmp, want["participants"], want["series"], seed=want["seed"],
                         with_hs=want["with_hs"], grip_sign=want["grip_sign"],
                         write_sources=want["write_sources"], **knobs)
        if root.exists():
            shutil.rmtree(root)
        tmp.rename(root)
        print(f"stand-in dataset generated in {time.perf_counter() - t0:.1f} s: {root}",
              file=sys.stderr)
    return root


def default_dataset(cache_dir: str | Path | None = None, with_hs: bool = True) -> Path:
    """The embedded default stand-in: participants 1 and 2, series 1, 2 and 3 (96 lifts each).

    Generated on first use under ``cache_dir`` (default ``$BCI_CACHE_DIR``, else
    ``~/.cache/bci_copilot``) in ``standin/``, with a stamp of the generator's code: a changed
    generator regenerates it. The movement component at dose 1, linear, fixed mixing. Safe to call
    from several processes at once.

    Returns
    -------
    Path
        The dataset root.
    """
    want = dataset_settings(DEFAULT_PARTICIPANTS, DEFAULT_SERIES, DEFAULT_SEED, with_hs, -1, False)
    return _cached(_cache_base(cache_dir), "standin", want)


def standin_variant(cache_dir: str | Path | None = None, *, participants: Iterable[int] = (1,),
                    series: Iterable[int] = (1, 2, 3), movement_dose: float = 1.0,
                    movement_lead_s: float | None = None, tuning: str = "linear",
                    mixing_drift: float = 0.0, write_sources: bool = False,
                    with_hs: bool = False) -> Path:
    """A stand-in with the movement component's knobs set, cached like :func:`default_dataset`.

    Generated on first use under ``cache_dir`` in ``standin-variant-<key>/``, the key a hash of the
    participants, series, seed and knobs (a different knob: a different folder); its
    ``STANDIN_STAMP.json`` holds them and the generator's stamp (a changed generator regenerates).
    Seed :data:`~.writer.DEFAULT_SEED`; WS files only unless ``with_hs``.

    Parameters
    ----------
    cache_dir : str or Path, optional
        As :func:`default_dataset`.
    participants, series : iterable of int
        As :func:`~.writer.generate_dataset`.
    movement_dose, movement_lead_s, tuning, mixing_drift, write_sources
        As :func:`~.writer.generate_dataset` (checked: a bad value raises ValueError naming it).
    with_hs : bool
        Also write the continuous HS files.

    Returns
    -------
    Path
        The dataset root.
    """
    want = dataset_settings(participants, series, DEFAULT_SEED, with_hs, -1, write_sources,
                            movement_dose=movement_dose, movement_lead_s=movement_lead_s,
                            tuning=tuning, mixing_drift=mixing_drift)
    keyed = {k: v for k, v in want.items() if k not in ("generator", "with_hs", "write_sources")}
    key = hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()[:12]
    return _cached(_cache_base(cache_dir), f"standin-variant-{key}", want)
