"""A WS file cut to some of its lifts: small recordings for tests, demos and bug reports."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["cut_ws_file"]


def cut_ws_file(src: Path, dst: Path, lifts: int | slice, *, participant: int | None = None,
                edit: Callable[[np.ndarray], np.ndarray] | None = None) -> Path:
    """Write a copy of the WS file `src` (``WS_P<p>_S<s>.mat``, the stand-in's or the dataset's) holding
    only some of its lifts.

    Parameters
    ----------
    src, dst : Path
        The file to read and the one to write (its folders are made).
    lifts : int or slice
        The first `lifts` lifts, or the lifts a slice of the lift axis selects (``slice(10, 20)``).
    participant : int, optional
        Write the file as this participant's (the ``participant`` field), e.g. to make a second one.
    edit : callable, optional
        ``edit(win) -> win`` applied to the kept ``win`` struct array before writing (to damage a file on
        purpose: drop a field, cut a channel).

    Returns
    -------
    Path
        `dst`.
    """
    import scipy.io

    ws = scipy.io.loadmat(src)["ws"]
    keep = slice(0, lifts) if isinstance(lifts, int) else lifts
    win = ws["win"][0, 0][:, keep].copy()
    if win.shape[1] == 0:
        raise ValueError(f"{src}: no lift in {keep} (the file has {ws['win'][0, 0].shape[1]})")
    ws["win"][0, 0] = edit(win) if edit is not None else win
    if participant is not None:
        ws["participant"][0, 0] = np.array([[participant]], dtype=float)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(dst, {"ws": ws}, do_compression=False)
    return dst
