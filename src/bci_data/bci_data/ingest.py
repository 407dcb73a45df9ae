"""Streaming ingestion, once for every consumer of /eeg/raw and /emg/raw (the decoder and the copilot). ROS-free.

:class:`StreamIngest` takes the raw chunks of EEG (and, optionally, EMG) as they arrive and keeps them
filtered, sample for sample as offline processing of the whole recording would (the stateful causal
filters of :mod:`bci_data.preprocessing`; EMG decimated to the EEG rate), in buffers indexed by the
absolute EEG sample index (:class:`SampleBuffer`), so a consumer cuts a window by sample indices, never
by arrival time or chunk size.

One policy for what ``first_sample`` says, for every stream (:meth:`StreamIngest.push_eeg` returns which):

``START``       the first chunk (or the first after :meth:`StreamIngest.reset`): a new segment begins.
``CONTIGUOUS``  the chunk continues the stream.
``GAP``         ``first_sample`` jumped forward: samples are missing. Counted (``<stream>_gaps``,
                ``<stream>_samples_missing``); that stream's filter state and buffer are reset and a new
                segment begins at the chunk, so no window spans the gap.
``RESTART``     ``first_sample`` went back: the source started over. Counted (``stream_restarts``);
                that stream's filter and buffer are reset as for a gap; the consumer resets what it
                holds of the old stream (the copilot its state machine).

A chunk that does not fit (channel names or count, rate, unit, shape, a negative ``first_sample``) is
refused before anything changes: it raises (:class:`FrameRejected`, or the consumer's own error class
for a mismatch with its model) and is counted in ``rejected_frames`` with its reason.
"""
from __future__ import annotations

import math
import mmap
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .preprocessing import FilterSettings, make_eeg_preprocessor, make_emg_preprocessor

__all__ = ["START", "CONTIGUOUS", "GAP", "RESTART", "FrameRejected", "IngestCounters", "SampleBuffer",
           "StreamIngest", "stream_mismatches"]

START, CONTIGUOUS, GAP, RESTART = "start", "contiguous", "gap", "restart"


class FrameRejected(ValueError):
    """A chunk that does not fit the stream it was pushed to; the message says what differs."""


@dataclass
class IngestCounters:
    """What the ingestion counted (published on /diagnostics by the nodes, under these names)."""

    eeg_frames: int = 0
    eeg_samples: int = 0
    eeg_gaps: int = 0
    eeg_samples_missing: int = 0
    emg_frames: int = 0
    emg_samples: int = 0
    emg_gaps: int = 0
    emg_samples_missing: int = 0
    stream_restarts: int = 0
    rejected_frames: int = 0
    last_rejection: str = ""

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class SampleBuffer:
    """Rows of one stream by absolute sample index: row ``i`` of ``data`` is sample ``start + i``.

    Appending costs the rows appended, not the rows held: the rows live in a preallocated block with
    room to grow at its end; when the block is full the rows held move to a new block (of at least
    twice ``max_rows``, or twice what is held), so each row is copied a bounded number of times. Rows
    once written are never written again: what :meth:`get` and :attr:`data` returned stays valid.

    A block of :attr:`MAP_BYTES` or more is an anonymous memory map of its own, unmapped when the last
    view of it goes: a node's memory stays flat however long it runs. (From the heap, glibc's allocator
    raises its threshold for mapping to the size of the first large block freed, serves the later ones
    from the heap and keeps what they leave: a copilot at 1x grew 30 MiB over its first 20 minutes.)

    Parameters
    ----------
    n_channels : int
    max_rows : int, optional
        Keep at most this many of the newest rows (older ones are dropped as rows arrive).
    """

    _MIN_CAPACITY = 256
    MAP_BYTES = 1 << 20

    def __init__(self, n_channels: int, max_rows: int | None = None):
        if max_rows is not None and int(max_rows) < 1:
            raise ValueError(f"max_rows must be >= 1, got {max_rows!r}")
        self.n_channels = int(n_channels)
        self.max_rows = None if max_rows is None else int(max_rows)
        self.clear(0)

    def clear(self, start: int) -> None:
        """Forget every row; the next row appended is sample `start`."""
        self.start = int(start)
        self._block = np.zeros((0, self.n_channels), np.float32)
        self._a = self._b = 0  # the rows held are _block[_a:_b]

    @property
    def data(self) -> np.ndarray:
        """The rows held (a read-only view: row ``i`` is sample ``start + i``)."""
        v = self._block[self._a:self._b]
        v.flags.writeable = False
        return v

    @property
    def end(self) -> int:
        """One past the newest sample held."""
        return self.start + (self._b - self._a)

    def __len__(self) -> int:
        return self._b - self._a

    def append(self, first: int, rows: np.ndarray) -> None:
        """Append `rows` holding samples ``first ..``; `first` must be :attr:`end` (or the buffer empty)."""
        rows = np.asarray(rows, np.float32)
        if rows.ndim != 2 or rows.shape[1] != self.n_channels:
            raise ValueError(f"rows have shape {rows.shape}, expected (n, {self.n_channels})")
        held = self._b - self._a
        if held == 0:
            self.start = int(first)
            self._a = self._b = 0
        elif int(first) != self.end:
            raise ValueError(f"rows appended at sample {first}, the buffer ends at {self.end}")
        n = rows.shape[0]
        if self.max_rows is not None and n >= self.max_rows:  # the chunk alone fills the buffer
            self.start += held + n - self.max_rows
            rows, held, n = rows[n - self.max_rows:], 0, self.max_rows
            self._a = self._b = self._block.shape[0]  # forces a new block below
        if self._b + n > self._block.shape[0]:
            keep = held
            if self.max_rows is not None and keep + n > self.max_rows:  # what the append would drop anyway
                keep = max(0, self.max_rows - n)
            cap = max(self._MIN_CAPACITY, 2 * (keep + n), 2 * (self.max_rows or 0))
            if self.max_rows is not None:
                cap = max(min(cap, 2 * self.max_rows), keep + n)
            block = self._new_block(cap)
            block[:keep] = self._block[self._b - keep:self._b]
            self.start += held - keep
            self._block, self._a, self._b = block, 0, keep
        self._block[self._b:self._b + n] = rows
        self._b += n
        if self.max_rows is not None and self._b - self._a > self.max_rows:
            self.trim_before(self.end - self.max_rows)

    def _new_block(self, rows: int) -> np.ndarray:
        nbytes = rows * self.n_channels * 4
        if nbytes < self.MAP_BYTES:
            return np.empty((rows, self.n_channels), np.float32)
        return np.frombuffer(mmap.mmap(-1, nbytes), np.float32).reshape(rows, self.n_channels)

    def trim_before(self, index: int) -> None:
        """Drop the rows of samples before `index`."""
        k = min(int(index) - self.start, self._b - self._a)
        if k > 0:
            self._a += k
            self.start += k

    def get(self, first: int, last: int) -> np.ndarray | None:
        """Rows of samples ``first .. last`` (inclusive), or None when not all of them are held."""
        a, b = int(first) - self.start, int(last) + 1 - self.start
        if a < 0 or b > self._b - self._a or b <= a:
            return None
        v = self._block[self._a + a:self._a + b]
        v.flags.writeable = False
        return v


def stream_mismatches(stream: str, got_names: Sequence[str], want_names: Sequence[str], got_rate_hz,
                      want_rate_hz: float, expected_by: str = "checkpoint") -> list[str]:
    """What differs between a stream's channels and rate and the expected ones, one phrase each ([] = fits)."""
    got, want = list(got_names), list(want_names)
    problems = []
    if len(got) != len(want):
        problems.append(f"{stream} channel count: stream has {len(got)}, {expected_by} expects {len(want)}")
    elif got != want:
        diff = [f"#{i}: stream '{g}' vs {expected_by} '{w}'" for i, (g, w) in enumerate(zip(got, want)) if g != w]
        more = f" (and {len(diff) - 5} more)" if len(diff) > 5 else ""
        problems.append(f"{stream} channel names differ: " + "; ".join(diff[:5]) + more)
    ok_rate = isinstance(got_rate_hz, (int, float, np.floating, np.integer)) and math.isfinite(got_rate_hz)
    if not ok_rate or abs(float(got_rate_hz) - want_rate_hz) > 1e-6 * want_rate_hz:
        problems.append(f"{stream} sampling rate: stream has {got_rate_hz} Hz, {expected_by} expects "
                        f"{float(want_rate_hz)} Hz")
    return problems


class _Stream:
    """One filtered stream: its preprocessor, buffer (at the EEG rate) and the next expected input sample."""

    def __init__(self, name: str, channels: tuple, rate_hz: float, make_pre: Callable, factor: int,
                 max_rows: int | None):
        self.name, self.channels, self.rate_hz, self.factor = name, channels, rate_hz, factor
        self._make_pre = make_pre
        self.pre = make_pre()
        self.buf = SampleBuffer(len(channels), max_rows)
        self.next: int | None = None  # next expected first_sample, at the stream's own rate
        self.segment_start = 0  # first (EEG-rate) index of the current segment

    def reset(self, first_sample: int | None) -> None:
        self.pre.reset()
        start = 0 if first_sample is None else -(-int(first_sample) // self.factor)
        self.buf.clear(start)
        self.segment_start = start
        self.next = None if first_sample is None else int(first_sample)


class StreamIngest:
    """EEG (and EMG) chunks in, filtered rows out, by absolute EEG sample index.

    Parameters
    ----------
    eeg_channels : sequence of str
        The EEG channel names, in order, every chunk must have.
    eeg_rate_hz : float
    settings : FilterSettings, optional
        The filters (a checkpoint's ``filters.settings``); default the project's.
    emg_channels : sequence of str, optional
        EMG channel names; empty: no EMG stream (``push_emg`` refuses EMG).
    emg_rate_hz : float, optional
        EMG input rate (an integer multiple of the EEG rate); required with EMG.
    max_rows : int, optional
        Keep at most this many filtered rows per stream (default: unbounded; the consumer trims).
    owner : str
        Who expects the streams, for messages ("decoder cnn-1234 does not fit the EEG stream: ...").
    expected_by : str
        How the messages name the expectation ("checkpoint expects 32").
    mismatch_error : exception class
        Raised for a chunk whose channels, rate or unit do not fit (default :class:`FrameRejected`).

    Notes
    -----
    Not thread-safe: push from one thread.
    """

    def __init__(self, eeg_channels: Sequence[str], eeg_rate_hz: float, settings: FilterSettings | None = None, *,
                 emg_channels: Sequence[str] = (), emg_rate_hz: float | None = None, max_rows: int | None = None,
                 owner: str = "the consumer", expected_by: str = "checkpoint",
                 mismatch_error: type[ValueError] = FrameRejected):
        eeg_channels = tuple(eeg_channels)
        emg_channels = tuple(emg_channels or ())
        if not eeg_channels:
            raise ValueError("eeg_channels is empty; expected the EEG channel names")
        if not (isinstance(eeg_rate_hz, (int, float)) and eeg_rate_hz > 0):
            raise ValueError(f"eeg_rate_hz must be > 0 Hz, got {eeg_rate_hz!r}")
        settings = settings or FilterSettings()
        self.eeg_rate_hz = float(eeg_rate_hz)
        self.owner, self.expected_by, self.mismatch_error = owner, expected_by, mismatch_error
        self.counters = IngestCounters()
        self.eeg = _Stream("EEG", eeg_channels, self.eeg_rate_hz,
                           lambda: make_eeg_preprocessor(len(eeg_channels), self.eeg_rate_hz, settings), 1, max_rows)
        self.emg: _Stream | None = None
        if emg_channels:
            if not (isinstance(emg_rate_hz, (int, float)) and emg_rate_hz > 0):
                raise ValueError(f"emg_rate_hz must be > 0 Hz with EMG channels, got {emg_rate_hz!r}")
            factor = int(round(emg_rate_hz / self.eeg_rate_hz))
            if factor < 1 or abs(factor * self.eeg_rate_hz - emg_rate_hz) > 1e-6 * emg_rate_hz:
                raise ValueError(f"emg_rate_hz ({emg_rate_hz} Hz) must be an integer multiple of eeg_rate_hz "
                                 f"({self.eeg_rate_hz} Hz)")
            self.emg = _Stream("EMG", emg_channels, float(emg_rate_hz),
                               lambda: make_emg_preprocessor(len(emg_channels), float(emg_rate_hz), self.eeg_rate_hz,
                                                             settings), factor, max_rows)

    # ------------------------------------------------------------------ views
    @property
    def uses_emg(self) -> bool:
        return self.emg is not None

    @property
    def eeg_buffer(self) -> SampleBuffer:
        return self.eeg.buf

    @property
    def emg_buffer(self) -> SampleBuffer | None:
        return None if self.emg is None else self.emg.buf

    @property
    def segment_start(self) -> int:
        """First EEG index from which every stream is contiguous (no window may start before it)."""
        return self.eeg.segment_start if self.emg is None else max(self.eeg.segment_start, self.emg.segment_start)

    @property
    def buffered_start(self) -> int:
        """First EEG index held by every stream's buffer."""
        return self.eeg.buf.start if self.emg is None else max(self.eeg.buf.start, self.emg.buf.start)

    @property
    def end(self) -> int:
        """One past the newest EEG index held by every stream (0 before any EEG)."""
        if self.eeg.next is None:
            return 0
        if self.emg is None:
            return self.eeg.buf.end
        return min(self.eeg.buf.end, self.emg.buf.end) if self.emg.next is not None else 0

    def window(self, first: int, last: int) -> tuple[np.ndarray, np.ndarray | None] | None:
        """Filtered rows ``first .. last`` of EEG (and EMG), or None when a stream does not hold them all."""
        x = self.eeg.buf.get(first, last)
        if x is None:
            return None
        if self.emg is None:
            return x, None
        xe = self.emg.buf.get(first, last)
        return None if xe is None else (x, xe)

    def trim_before(self, index: int) -> None:
        """Drop every stream's rows before EEG index `index` (a consumer that needs no older window)."""
        self.eeg.buf.trim_before(index)
        if self.emg is not None:
            self.emg.buf.trim_before(index)

    # ------------------------------------------------------------------ input
    def reject(self, reason: str) -> None:
        """Count a chunk refused (here or by the caller) with its reason."""
        self.counters.rejected_frames += 1
        self.counters.last_rejection = reason

    def push_eeg(self, data_uv: np.ndarray, first_sample: int, *, channel_names: Sequence[str] | None = None,
                 rate_hz: float | None = None, unit: str | None = None) -> str:
        """Filter the next EEG chunk (n x C, uV) starting at absolute sample `first_sample` into the buffer.

        `channel_names`, `rate_hz` and `unit`, when given, must fit (names and order; rate; 'uV').

        Returns
        -------
        START, CONTIGUOUS, GAP or RESTART (see the module docstring).

        Raises
        ------
        FrameRejected (or `mismatch_error`)
            The chunk does not fit; it is counted as rejected and nothing else changes.
        """
        return self._push(self.eeg, data_uv, first_sample, channel_names, rate_hz, unit)

    def push_emg(self, data: np.ndarray, first_sample: int, *, channel_names: Sequence[str] | None = None,
                 rate_hz: float | None = None, unit: str | None = None) -> str:
        """Filter the next EMG chunk (m x C_emg, at the EMG rate, `first_sample` counted at that rate).

        Returns and raises as :meth:`push_eeg`; without EMG channels every EMG chunk is refused.
        """
        if self.emg is None:
            msg = f"{self.owner} is EEG-only: it takes no EMG stream"
            self.reject(msg)
            raise self.mismatch_error(msg)
        return self._push(self.emg, data, first_sample, channel_names, rate_hz, unit)

    def reset(self) -> None:
        """Forget every stream's filter state and rows: the next chunks start new segments (nothing counted)."""
        self.eeg.reset(None)
        if self.emg is not None:
            self.emg.reset(None)

    def _check(self, s: _Stream, data, first_sample, channel_names, rate_hz, unit) -> np.ndarray:
        problems = []
        if channel_names is not None or rate_hz is not None:
            problems = stream_mismatches(s.name, s.channels if channel_names is None else channel_names, s.channels,
                                         s.rate_hz if rate_hz is None else rate_hz, s.rate_hz, self.expected_by)
        if unit not in (None, "", "uV"):
            problems.append(f"{s.name} unit: stream has '{unit}', {self.expected_by} expects 'uV'")
        if problems:
            raise self.mismatch_error(f"{self.owner} does not fit the {s.name} stream: " + "; ".join(problems))
        arr = np.asarray(data, dtype=np.float32)
        if arr.ndim != 2 or arr.shape[1] != len(s.channels):
            raise FrameRejected(f"{s.name} chunk has shape {arr.shape}, expected (n_samples, {len(s.channels)})")
        if isinstance(first_sample, bool) or int(first_sample) != first_sample or int(first_sample) < 0:
            raise FrameRejected(f"{s.name} first_sample must be an integer >= 0, got {first_sample!r}")
        return arr

    def _push(self, s: _Stream, data, first_sample, channel_names, rate_hz, unit) -> str:
        try:
            arr = self._check(s, data, first_sample, channel_names, rate_hz, unit)
        except ValueError as e:
            self.reject(str(e))
            raise
        first_sample = int(first_sample)
        c = self.counters
        prefix = s.name.lower()
        setattr(c, f"{prefix}_frames", getattr(c, f"{prefix}_frames") + 1)
        n = arr.shape[0]
        if n == 0:
            return CONTIGUOUS if s.next is not None else START
        if s.next is None:
            kind = START
            s.reset(first_sample)
        elif first_sample == s.next:
            kind = CONTIGUOUS
        elif first_sample > s.next:
            kind = GAP
            setattr(c, f"{prefix}_gaps", getattr(c, f"{prefix}_gaps") + 1)
            setattr(c, f"{prefix}_samples_missing", getattr(c, f"{prefix}_samples_missing") + first_sample - s.next)
            s.reset(first_sample)
        else:
            kind = RESTART
            c.stream_restarts += 1
            s.reset(first_sample)
            # the source started over: the other stream's rows belong to the stream that ended (their
            # indices will come again), so it starts afresh too; its next chunk begins its new segment
            for other in (self.eeg, self.emg):
                if other is not None and other is not s and other.next is not None:
                    other.reset(None)
        setattr(c, f"{prefix}_samples", getattr(c, f"{prefix}_samples") + n)
        s.next = first_sample + n
        if s.factor == 1:
            s.buf.append(first_sample, s.pre.process(arr))
        else:
            first_out, rows = s.pre.process_indexed(arr, first_sample)
            if rows.shape[0]:
                s.buf.append(first_out, rows)
        return kind
