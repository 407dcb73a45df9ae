"""The embedded default stand-in, generated once under the cache folder and stamped with the
generator's code."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

from ..dataset import (ALL_LIFTS_COLUMNS, EEG_CHANNELS, EEG_UNIT_UV, EMG_CHANNELS, HS_KIN_COLUMNS,
                       KIN_COLUMNS, WIN_FIELDS, kin_full_name)
from ..files import file_lock as _file_lock
from .writer import DEFAULT_SEED, generate_dataset

DEFAULT_PARTICIPANTS = (1, 2)
DEFAULT_SERIES = (1, 2, 3)
_STAMP_NAME = "STANDIN_STAMP.json"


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


