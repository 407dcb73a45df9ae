"""Rows by absolute sample index in one growable array (ROS-free): the monitor's record of the true hand.

A dict of NumPy rows costs some 250 bytes a sample (1.8 million samples, about 450 MB, for an hour at
500 Hz); this table costs the row itself (12 bytes for three float32 columns) and a flag, and copies in
one step. A row written again (a restarted source counts from 0 again) replaces the old one, as a dict
would.
"""
from __future__ import annotations

import numpy as np

__all__ = ["SampleTable"]


class SampleTable:
    """Rows of ``n_cols`` float32 values keyed by absolute sample index (any int, in any order)."""

    def __init__(self, n_cols: int = 3, capacity: int = 4096):
        self.n_cols = int(n_cols)
        self._base: int | None = None  # sample index of row 0
        self._data = np.full((int(capacity), self.n_cols), np.nan, np.float32)
        self._have = np.zeros(int(capacity), bool)

    def _reserve(self, lo: int, hi: int) -> None:
        """Make the rows of sample indices lo .. hi-1 addressable."""
        if self._base is None:
            self._base = lo
        cap = self._have.size
        if lo >= self._base and hi - self._base <= cap:
            return
        new_base = min(self._base, lo)
        need = max(hi, self._base + cap) - new_base
        new_cap = max(cap, 1)
        while new_cap < need:
            new_cap *= 2
        data = np.full((new_cap, self.n_cols), np.nan, np.float32)
        have = np.zeros(new_cap, bool)
        off = self._base - new_base
        data[off:off + cap] = self._data
        have[off:off + cap] = self._have
        self._data, self._have, self._base = data, have, new_base

    def put(self, first_sample: int, rows) -> None:
        """Rows (n, n_cols) for sample indices first_sample .. first_sample + n - 1."""
        rows = np.asarray(rows, np.float32).reshape(-1, self.n_cols)
        n = rows.shape[0]
        if n == 0:
            return
        first = int(first_sample)
        self._reserve(first, first + n)
        i = first - self._base
        self._data[i:i + n] = rows
        self._have[i:i + n] = True

    def get(self, sample_index: int, default=None):
        """The row at ``sample_index`` (a float32 array of n_cols), or ``default``."""
        if self._base is None:
            return default
        i = int(sample_index) - self._base
        if 0 <= i < self._have.size and self._have[i]:
            return self._data[i]
        return default

    def __len__(self) -> int:
        return int(self._have.sum())

    def __contains__(self, sample_index) -> bool:
        return self.get(sample_index) is not None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(sample indices (k,), rows (k, n_cols)) of every row held, in index order."""
        if self._base is None:
            return np.zeros(0, np.int64), np.zeros((0, self.n_cols), np.float32)
        idx = np.flatnonzero(self._have)
        return idx + self._base, self._data[idx]

    @property
    def nbytes(self) -> int:
        return self._data.nbytes + self._have.nbytes
