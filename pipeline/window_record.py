"""The monitor's per-window record on disk, with a streaming summary in memory (ROS-free).

The monitor sees every decoded point (/decoder/hand), every verdict (/copilot/verdict) and every sample
of the true hand (/kinematics/true); the report needs all of them, once, at the end of the run. Held
in memory they grew the runner by about 3.3 kB a window (2.9 GB a day at 1x). Here each is appended,
as it comes, to a file of fixed-size binary records (``numpy`` structured rows: ``hands.bin``,
``verdicts.bin``, ``true_mid.bin`` in the record's folder, the run's output folder by default), through
a 64 kB buffer: the monitor's memory stays what it is after the first minute, whatever the run's
length. :meth:`WindowRecord.read_hands` and the others read them back for the report, as the same
values (floats as float64, the true hand as the float32 the table held).

What the run needs while it runs (how many points and verdicts, how many accepted, the largest batch)
is a :class:`StreamSummary`, updated per record.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from .sample_table import SampleTable

__all__ = ["HAND_DTYPE", "VERDICT_DTYPE", "TRUE_MID_DTYPE", "RecordFile", "StreamSummary", "WindowRecord"]

#: One /decoder/hand: what the report reads of it (pipeline.monitor.HAND_FIELDS, in that order).
HAND_DTYPE = np.dtype([("last", "<i8"), ("delay_s", "<f8"), ("mid", "<f8", (3,)), ("index", "<f8", (3,)),
                       ("thumb", "<f8", (3,)), ("latency_s", "<f8"), ("stamp_ns", "<i8"), ("source_wall_ns", "<i8"),
                       ("recv_wall_ns", "<i8"), ("batch_size", "<i4")])
#: One /copilot/verdict (pipeline.monitor.VERDICT_FIELDS, in that order; the state's name in ASCII).
VERDICT_DTYPE = np.dtype([("last", "<i8"), ("state", "<i4"), ("state_name", "S16"), ("classifier_state", "<i4"),
                          ("confidence", "<f8"), ("threshold", "<f8"), ("accepted", "?"), ("unrely", "?"),
                          ("mid", "<f8", (3,)), ("latency_s", "<f8"), ("stamp_ns", "<i8"), ("recv_wall_ns", "<i8"),
                          ("hops_ns", "<i8", (8,)), ("batch_size", "<i4")])
#: One sample of the true midpoint: its EEG sample index and (x, y, z) in m.
TRUE_MID_DTYPE = np.dtype([("sample", "<i8"), ("mid", "<f4", (3,))])

_STRUCT_CODES = {"i8": "q", "i4": "i", "f8": "d", "f4": "f", "b1": "?"}


def _struct_format(dtype: np.dtype) -> str:
    """The ``struct`` format whose packing is ``dtype``'s row (little-endian, no padding)."""
    parts = []
    for name in dtype.names:
        base, shape = dtype[name].base, dtype[name].shape
        code = f"{base.itemsize}s" if base.kind == "S" else _STRUCT_CODES[f"{base.kind}{base.itemsize}"]
        parts.append(f"{int(np.prod(shape))}{code}" if shape else code)
    fmt = "<" + "".join(parts)
    if struct.calcsize(fmt) != dtype.itemsize:
        raise ValueError(f"no packed struct layout for {dtype}")
    return fmt


class RecordFile:
    """An append-only file of ``dtype`` rows: :meth:`append` packs one (a tuple in the dtype's field order;
    array fields as sequences, strings as str), :meth:`read` returns every row written so far.

    Parameters
    ----------
    path : path
        The file; truncated when opened.
    dtype : numpy.dtype
        A structured dtype of fixed-size fields (see :data:`HAND_DTYPE`).
    """

    def __init__(self, path, dtype: np.dtype):
        self.path = Path(path)
        self.dtype = dtype
        self._struct = struct.Struct(_struct_format(dtype))
        self._shapes = [dtype[n].shape for n in dtype.names]
        self._strings = [dtype[n].base.kind == "S" for n in dtype.names]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb", buffering=1 << 16)
        self.rows = 0

    def append(self, values: Sequence) -> None:
        """Write one row (``len(values)`` must be the number of fields)."""
        flat = []
        for v, shape, is_str in zip(values, self._shapes, self._strings):
            if shape:
                flat.extend(v)
            elif is_str:
                flat.append(str(v).encode("ascii", "replace"))
            else:
                flat.append(v)
        self._file.write(self._struct.pack(*flat))
        self.rows += 1

    def append_rows(self, block: np.ndarray) -> None:
        """Write the rows of a structured array of this file's dtype, in one piece."""
        if block.dtype != self.dtype:
            raise ValueError(f"rows of dtype {block.dtype} cannot go to {self.path.name}, which holds {self.dtype}")
        self._file.write(block.tobytes())
        self.rows += block.shape[0]

    def read(self) -> np.ndarray:
        """Every row written so far, as a structured array (the buffer flushed first)."""
        if not self._file.closed:
            self._file.flush()
        return np.fromfile(self.path, dtype=self.dtype, count=self.rows)

    def close(self) -> None:
        self._file.close()


@dataclass
class StreamSummary:
    """What the run knows of a stream of points without keeping them: how many, how many accepted,
    the largest batch, the first and last window's last sample."""

    n: int = 0
    accepted: int = 0
    max_batch: int = 0
    first_last_sample: int | None = None
    last_last_sample: int | None = None

    def add(self, last_sample: int, batch_size: int, accepted: bool = False) -> None:
        self.n += 1
        self.accepted += int(bool(accepted))
        self.max_batch = max(self.max_batch, int(batch_size))
        if self.first_last_sample is None:
            self.first_last_sample = int(last_sample)
        self.last_last_sample = int(last_sample)


class WindowRecord:
    """The monitor's record of hands, verdicts and the true midpoint: three :class:`RecordFile` in
    ``folder`` and a :class:`StreamSummary` for each stream of points. Not thread-safe (the monitor
    holds its lock)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.hands = RecordFile(self.folder / "hands.bin", HAND_DTYPE)
        self.verdicts = RecordFile(self.folder / "verdicts.bin", VERDICT_DTYPE)
        self.true_mid = RecordFile(self.folder / "true_mid.bin", TRUE_MID_DTYPE)
        self.hand_summary = StreamSummary()
        self.verdict_summary = StreamSummary()

    def add_hand(self, row: tuple) -> None:
        """One /decoder/hand, a tuple in :data:`HAND_DTYPE`'s field order."""
        self.hands.append(row)
        self.hand_summary.add(row[0], row[-1])

    def add_verdict(self, row: tuple) -> None:
        """One /copilot/verdict, a tuple in :data:`VERDICT_DTYPE`'s field order."""
        self.verdicts.append(row)
        self.verdict_summary.add(row[0], row[-1], accepted=row[6])

    def add_true_mid(self, first_sample: int, rows: np.ndarray) -> None:
        """True midpoints (n, 3) of samples first_sample .. first_sample + n - 1."""
        rows = np.asarray(rows, np.float32).reshape(-1, 3)
        block = np.empty(rows.shape[0], TRUE_MID_DTYPE)
        block["sample"] = np.arange(int(first_sample), int(first_sample) + rows.shape[0])
        block["mid"] = rows
        self.true_mid.append_rows(block)

    def read_hands(self) -> list[dict]:
        """Every hand as a dict (the report's form: pipeline.monitor.HAND_FIELDS)."""
        return _as_dicts(self.hands.read())

    def read_verdicts(self) -> list[dict]:
        """Every verdict as a dict (pipeline.monitor.VERDICT_FIELDS; the state's name a str)."""
        out = _as_dicts(self.verdicts.read())
        for v in out:
            v["state_name"] = v["state_name"].decode("ascii")
        return out

    def read_true_mid(self) -> SampleTable:
        """The true midpoint as the table the monitor kept (a sample written again holds its last row)."""
        block = self.true_mid.read()
        table = SampleTable()
        if block.size:
            breaks = np.flatnonzero(np.diff(block["sample"]) != 1) + 1
            for a, b in zip(np.r_[0, breaks], np.r_[breaks, block.size]):
                table.put(int(block["sample"][a]), block["mid"][a:b])
        return table

    def close(self) -> None:
        for f in (self.hands, self.verdicts, self.true_mid):
            f.close()


def _as_dicts(block: np.ndarray) -> list[dict]:
    """Rows of a structured array as dicts of Python values (array fields as tuples)."""
    names = block.dtype.names
    arrays = [n for n in names if block.dtype[n].shape]
    out = []
    for row in block.tolist():
        d = dict(zip(names, row))
        for n in arrays:
            d[n] = tuple(d[n])
        out.append(d)
    return out
