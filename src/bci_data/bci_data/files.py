"""Files the project writes: JSON made safe for strict readers, written whole or not at all, and caches that
concurrent first uses build once. ROS-free.

* :func:`json_safe` is the one JSON sanitiser: numpy scalars and arrays become numbers and lists, paths
  strings, tuples lists, NaN and infinities ``null`` (JSON has none, and ``allow_nan=False`` readers refuse
  them).
* :func:`write_json` writes through a temporary file and a rename, so a reader never sees half a file.
* :func:`file_lock` and :func:`ensure_cached` are the one cache lock: a cached artefact (the stand-in, the
  default models) is built by the first process that needs it while the others wait, then find it.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["json_safe", "write_json", "file_lock", "ensure_cached"]


def json_safe(o):
    """`o` with every value JSON can hold as it is, and NaN / inf as None (recursively)."""
    if isinstance(o, dict):
        return {str(k): json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if isinstance(o, np.ndarray):
        return json_safe(o.tolist())
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (float, np.floating)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, Path):
        return str(o)
    return o


def write_json(path, obj, *, indent: int | None = 1, sort_keys: bool = False, default=None) -> Path:
    """Write ``json_safe(obj)`` to `path` atomically (a temporary file beside it, then a rename).

    `default` is passed to :func:`json.dumps` for objects JSON cannot hold (e.g. ``str``); without it
    such an object raises TypeError.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(json_safe(obj), indent=indent, sort_keys=sort_keys, allow_nan=False, default=default))
    tmp.replace(path)
    return path


@contextlib.contextmanager
def file_lock(path):
    """Hold an exclusive advisory lock on `path` (created if needed) for the ``with`` block."""
    import fcntl

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def ensure_cached(path, build: Callable[[], object], *, usable: Callable[[Path], bool] | None = None,
                  force: bool = False) -> Path:
    """`path`, built by ``build()`` unless it is already there and usable.

    Concurrent callers serialise on ``path.lock``: the first builds, the others wait and then find it.

    Parameters
    ----------
    path : path of the cached artefact
    build : callable
        Makes the artefact at `path`.
    usable : callable(path) -> bool, optional
        Whether what is there can be used (default: it exists). A cache written by an older version
        of the code may not be.
    force : bool
        Build even when a usable artefact is there.
    """
    path = Path(path)
    usable = usable or (lambda p: p.exists())
    if not force and usable(path):
        return path
    with file_lock(path.with_name(path.name + ".lock")):
        if force or not usable(path):
            build()
    return path
