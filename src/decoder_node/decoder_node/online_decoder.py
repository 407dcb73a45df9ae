"""The online decoder (ROS-free): chunks in, one estimate per scheduled window out.

This is the code path of the decoder node, and of :func:`decode_offline`, which replays a recording
through it chunk by chunk. It

* takes each EEG (and EMG) chunk into :class:`bci_data.ingest.StreamIngest` (the ingestion shared with
  the copilot): filtered as it arrives with the stateful causal preprocessors of
  :mod:`bci_data.preprocessing` (EMG decimated to the EEG rate, aligned by sample index), kept in a
  buffer indexed by absolute sample index, a jump in ``first_sample`` counted as a gap (forward) or a
  restart (back) that resets that stream's filter state and buffer;
* cuts a window ending at every scheduled sample (``(last_sample + 1) % step == 0``, see
  :mod:`bci_data.windows`) once both streams have reached it, so windows never depend on
  arrival times or chunk sizes, and never across a gap;
* skips (and counts) windows holding a non-finite sample;
* runs the model on every pending window in one batch (:meth:`StreamingDecoder.infer`), so a caller
  that fell behind catches up without dropping windows.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from bci_data.kinematics import midpoint
from bci_data.ingest import CONTIGUOUS, IngestCounters, StreamIngest
from bci_data.preprocessing import FilterSettings
from bci_data.windows import first_scheduled_last_sample

from bci_learning.checkpoint import CheckpointMismatch, Decoder, check_stream_fits

__all__ = ["WindowJob", "Estimate", "DecoderCounters", "StreamingDecoder", "OfflineResult", "decode_offline",
           "decode_lift"]


@dataclass
class WindowJob:
    """A window ready for the model.

    Attributes
    ----------
    first_sample, last_sample : int
        Absolute EEG sample indices of the window's first and last sample.
    eeg : float32 (C, window), preprocessed uV;  emg : float32 (C_emg, window) or None
    stamp_ns : int
        Time the estimate refers to: time of the last sample (stream clock) + delay, ns.
    source_wall_ns : int
        Wall-clock time at which the source published the chunk holding the last sample, ns.
    receive_wall_ns : int
        Wall-clock time at which the caller took that chunk (0 when not given), ns.
    """

    first_sample: int
    last_sample: int
    eeg: np.ndarray
    emg: np.ndarray | None
    stamp_ns: int
    source_wall_ns: int
    receive_wall_ns: int = 0


@dataclass
class Estimate:
    """One decoded hand position: index then thumb (m) and their midpoint, for the window of `job`,
    with the wall-clock times (ns) its batch went into the model and came back, and the batch's size."""

    job: WindowJob
    y_m: np.ndarray  # (6,)
    inference_start_ns: int = 0
    inference_end_ns: int = 0
    batch_size: int = 1

    @property
    def index_m(self) -> np.ndarray:
        return self.y_m[:3]

    @property
    def thumb_m(self) -> np.ndarray:
        return self.y_m[3:]

    @property
    def midpoint_m(self) -> np.ndarray:
        return midpoint(self.y_m)


@dataclass
class DecoderCounters(IngestCounters):
    """What the online decoder counted (published on /diagnostics by the node): the ingestion's
    counters (:class:`bci_data.ingest.IngestCounters`) and the windows'."""

    windows: int = 0
    windows_nan_skipped: int = 0
    windows_dropped_overflow: int = 0


@dataclass
class _Chunk:
    first_sample: int
    n: int
    stamp_ns: int
    source_wall_ns: int
    receive_wall_ns: int = 0


class StreamingDecoder:
    """Causal streaming inference of one :class:`~bci_learning.checkpoint.Decoder`.

    Parameters
    ----------
    decoder : Decoder
    step : int, optional
        Hop between windows, EEG samples (default: the checkpoint's step).
    max_buffer_s : float
        Longest stretch (s) one stream may run ahead of the other (waiting for the other) before its
        oldest pending windows are dropped and counted (``windows_dropped_overflow``).

    Notes
    -----
    Not thread-safe: call ``push_*`` from one thread (the node's executor), :meth:`infer` from any.
    """

    def __init__(self, decoder: Decoder, *, step: int | None = None, max_buffer_s: float = 30.0):
        if not isinstance(decoder, Decoder):
            raise TypeError(f"decoder must be a bci_learning.checkpoint.Decoder, got {type(decoder).__name__}")
        self.decoder = decoder
        meta = decoder.meta
        self.window = decoder.window
        self.step = int(step) if step else decoder.step
        if self.step < 1:
            raise ValueError(f"step must be >= 1 sample, got {step!r}")
        if not (max_buffer_s > 0):
            raise ValueError(f"max_buffer_s must be > 0, got {max_buffer_s!r}")
        self.delay_ns = int(round(decoder.delay_samples / decoder.eeg_rate_hz * 1e9))
        self.eeg_rate_hz = decoder.eeg_rate_hz
        self.eeg_names = tuple(meta["eeg_channels"])
        self.uses_emg = decoder.uses_emg
        self.emg_names = tuple(meta.get("emg_channels") or ())
        self.emg_rate_hz = float(meta["emg_rate_hz"]) if self.uses_emg else None
        settings = FilterSettings.from_dict((meta.get("filters") or {}).get("settings"))
        self._max_rows = int(max_buffer_s * self.eeg_rate_hz) + self.window
        self.counters = DecoderCounters()
        self.ingest = StreamIngest(self.eeg_names, self.eeg_rate_hz, settings,
                                   emg_channels=self.emg_names if self.uses_emg else (),
                                   emg_rate_hz=self.emg_rate_hz, owner=decoder.model_id, expected_by="checkpoint",
                                   mismatch_error=CheckpointMismatch)
        self.ingest.counters = self.counters  # one set of counters: the ingestion's and the windows'
        self._lock = threading.Lock()
        self._chunks: deque[_Chunk] = deque()
        self._next_last: int | None = None  # next scheduled window end not yet cut

    # ------------------------------------------------------------------ input
    def check_eeg(self, channel_names: Sequence[str], fs_hz: float) -> None:
        """Raise CheckpointMismatch when an EEG frame's channels or rate do not fit the checkpoint."""
        check_stream_fits(self.decoder.meta, channel_names, fs_hz, self.window, stream="EEG")

    def check_emg(self, channel_names: Sequence[str], fs_hz: float) -> None:
        """Raise CheckpointMismatch when an EMG frame's channels or rate do not fit the checkpoint."""
        check_stream_fits(self.decoder.meta, channel_names, fs_hz, None, stream="EMG")

    def reject(self, reason: str) -> None:
        """Count a frame refused by the caller (malformed, mismatching) with its reason."""
        self.ingest.reject(reason)

    def push_eeg(self, data_uv: np.ndarray, first_sample: int, *, stamp_ns: int, source_wall_ns: int,
                 channel_names: Sequence[str] | None = None, fs_hz: float | None = None,
                 unit: str | None = None, receive_wall_ns: int = 0) -> list[WindowJob]:
        """Take the next EEG chunk; return the windows it completes.

        Parameters
        ----------
        data_uv : ndarray (n, C), raw EEG in uV
        first_sample : int, absolute index of the chunk's first sample
        stamp_ns : int, time of the chunk's first sample (stream clock), ns
        source_wall_ns : int, wall-clock time at which the source published the chunk, ns
        receive_wall_ns : int, wall-clock time at which the caller took the chunk, ns (for the latency
            breakdown; 0 = unknown)
        channel_names, fs_hz, unit : optional; when given they are checked against the checkpoint
            (channel names and order, rate; unit 'uV') and a chunk that does not fit raises
            CheckpointMismatch and is not used

        Raises
        ------
        CheckpointMismatch, ValueError
            The chunk does not fit (it is counted as rejected and nothing else changes).
        """
        kind = self.ingest.push_eeg(data_uv, first_sample, channel_names=channel_names, rate_hz=fs_hz, unit=unit)
        n = int(np.shape(data_uv)[0])
        if n == 0:
            return []
        if kind != CONTIGUOUS:  # a new EEG segment: no window reaches back before it
            self._chunks.clear()
            self._next_last = None
        self._chunks.append(_Chunk(int(first_sample), n, int(stamp_ns), int(source_wall_ns), int(receive_wall_ns)))
        return self._cut()

    def push_emg(self, data: np.ndarray, first_sample: int, *, channel_names: Sequence[str] | None = None,
                 fs_hz: float | None = None, unit: str | None = None) -> list[WindowJob]:
        """Take the next EMG chunk (input rate, e.g. 4 kHz); return the windows it completes.

        Raises CheckpointMismatch / ValueError like :meth:`push_eeg`; an EEG-only decoder refuses EMG.
        """
        kind = self.ingest.push_emg(data, first_sample, channel_names=channel_names, rate_hz=fs_hz, unit=unit)
        if int(np.shape(data)[0]) == 0:
            return []
        if kind != CONTIGUOUS:
            self._next_last = None
        return self._cut()

    def reset(self) -> None:
        """Forget both streams' state and buffers: the next chunks start new segments (no gap counted)."""
        self.ingest.reset()
        self._chunks.clear()
        self._next_last = None

    # ------------------------------------------------------------------ windows
    def _stamp_and_wall(self, sample: int) -> tuple[int, int, int]:
        for c in reversed(self._chunks):
            if c.first_sample <= sample < c.first_sample + c.n:
                t = c.stamp_ns + int(round((sample - c.first_sample) * 1e9 / self.eeg_rate_hz))
                return t, c.source_wall_ns, c.receive_wall_ns
        raise AssertionError(f"no EEG chunk holds sample {sample}")

    def _cut(self) -> list[WindowJob]:
        ing = self.ingest
        lo = ing.segment_start + self.window - 1
        if self._next_last is None or self._next_last < lo:
            self._next_last = first_scheduled_last_sample(lo, self.step)
        avail = ing.end
        jobs: list[WindowJob] = []
        while self._next_last < avail:
            last = self._next_last
            first = last - self.window + 1
            lo_buf = ing.buffered_start
            if first < lo_buf:  # rows before a buffer's start are gone (a stream restarted): no window there
                self._next_last = first_scheduled_last_sample(lo_buf + self.window - 1, self.step)
                continue
            x, xe = ing.window(first, last)
            x, xe = x.T, (None if xe is None else xe.T)
            self._next_last = last + self.step
            if not np.isfinite(x).all() or (xe is not None and not np.isfinite(xe).all()):
                self.counters.windows_nan_skipped += 1
                continue
            stamp, wall, received = self._stamp_and_wall(last)
            jobs.append(WindowJob(first, last, np.ascontiguousarray(x), None if xe is None else np.ascontiguousarray(xe),
                                  stamp + self.delay_ns, wall, received))
        # keep only what the next window needs; bound a stream that runs far ahead of the other
        keep_from = self._next_last - self.window + 1
        if self.uses_emg:
            newest = max(ing.eeg_buffer.end, ing.emg_buffer.end)
            if newest - keep_from > self._max_rows:
                new_next = first_scheduled_last_sample(newest - self._max_rows + self.window - 1, self.step)
                self.counters.windows_dropped_overflow += max(0, (new_next - self._next_last) // self.step)
                self._next_last = new_next
                keep_from = self._next_last - self.window + 1
        ing.trim_before(keep_from)
        while self._chunks and self._chunks[0].first_sample + self._chunks[0].n <= keep_from:
            self._chunks.popleft()
        return jobs

    # ------------------------------------------------------------------ model
    def infer(self, jobs: Sequence[WindowJob]) -> list[Estimate]:
        """Run the model on `jobs` in one batch; returns one Estimate per job, in order."""
        if not jobs:
            return []
        x = np.stack([j.eeg for j in jobs])
        xe = np.stack([j.emg for j in jobs]) if self.uses_emg else None
        with self._lock:
            t0 = time.time_ns()
            y = self.decoder.predict_m(x, xe)
            t1 = time.time_ns()
        self.counters.windows += len(jobs)
        return [Estimate(j, y[i], t0, t1, len(jobs)) for i, j in enumerate(jobs)]


@dataclass
class OfflineResult:
    """Predictions of :func:`decode_offline`, one row per window, in window order."""

    last_sample: np.ndarray  # (N,) absolute EEG index of each window's last sample
    y_m: np.ndarray  # (N, 6) index then thumb, m
    stamp_ns: np.ndarray  # (N,) time the estimate refers to
    counters: DecoderCounters = field(default_factory=DecoderCounters)

    @property
    def midpoint_m(self) -> np.ndarray:
        return midpoint(self.y_m)


def decode_offline(decoder: Decoder, eeg_uv: np.ndarray, emg: np.ndarray | None = None, *,
                   first_sample: int = 0, eeg_chunk: int = 10, emg_chunk: int | None = None,
                   step: int | None = None, stamp0_ns: int = 0) -> OfflineResult:
    """Replay a recording through the streaming code path (the node's) and return its predictions.

    Chunks are pushed in time order, EEG and EMG interleaved as a source would publish them.

    Parameters
    ----------
    decoder : Decoder
    eeg_uv : ndarray (n, C), raw EEG (uV)
    emg : ndarray (m, C_emg), raw EMG at its own rate, or None (needed when the decoder uses EMG)
    first_sample : int
        Absolute EEG index of row 0 (EMG row 0 is EMG index ``first_sample * factor``).
    eeg_chunk : int
        EEG samples per chunk (default 10 = 20 ms at 500 Hz).
    emg_chunk : int, optional
        EMG samples per chunk (default ``eeg_chunk * factor``).
    step : int, optional
        Hop (default the checkpoint's).
    stamp0_ns : int
        Stream time of row 0, ns.

    Returns
    -------
    OfflineResult
    """
    if int(eeg_chunk) < 1:
        raise ValueError(f"eeg_chunk must be >= 1, got {eeg_chunk!r}")
    eeg_uv = np.asarray(eeg_uv, dtype=np.float32)
    sd = StreamingDecoder(decoder, step=step)
    if sd.uses_emg and emg is None:
        raise ValueError(f"{decoder.model_id} fuses EMG: pass the recording's EMG")
    factor = 1 if not sd.uses_emg else int(round(sd.emg_rate_hz / sd.eeg_rate_hz))
    emg_chunk = int(emg_chunk or eeg_chunk * factor)
    if emg_chunk < 1:
        raise ValueError(f"emg_chunk must be >= 1, got {emg_chunk!r}")
    period_ns = 1e9 / sd.eeg_rate_hz
    events = []  # (time of the chunk's last sample in EEG samples, kind, start, stop)
    n = eeg_uv.shape[0]
    for a in range(0, n, int(eeg_chunk)):
        b = min(n, a + int(eeg_chunk))
        events.append(((b - 1), 1, "eeg", a, b))
    if sd.uses_emg:
        emg = np.asarray(emg, dtype=np.float32)
        m = emg.shape[0]
        for a in range(0, m, emg_chunk):
            b = min(m, a + emg_chunk)
            events.append(((b - 1) / factor, 0, "emg", a, b))
    events.sort(key=lambda e: (e[0], e[1]))
    jobs: list[WindowJob] = []
    for _, _, kind, a, b in events:
        if kind == "eeg":
            stamp = stamp0_ns + int(round(a * period_ns))
            jobs += sd.push_eeg(eeg_uv[a:b], first_sample + a, stamp_ns=stamp, source_wall_ns=stamp)
        else:
            jobs += sd.push_emg(emg[a:b], first_sample * factor + a)
    est = sd.infer(jobs)
    return OfflineResult(np.array([e.job.last_sample for e in est], np.int64),
                         np.array([e.y_m for e in est]).reshape(-1, 6),
                         np.array([e.job.stamp_ns for e in est], np.int64), sd.counters)


def decode_lift(decoder: Decoder, lift, **kw) -> OfflineResult:
    """:func:`decode_offline` on one :class:`bci_data.dataset.Lift` (raw EEG and, if used, EMG)."""
    return decode_offline(decoder, lift.eeg_uv, lift.emg if decoder.uses_emg else None, **kw)
