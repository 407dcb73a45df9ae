"""Lab Streaming Layer acquisition, ROS-free: find an outlet, check that it fits, map its channels by name.

A live amplifier replaces the replay through :mod:`eeg_source_node.lsl_source_node`; this module holds
what that node does that is not ROS: resolving a stream by name and/or type (:func:`resolve_stream`),
reading its channel labels and units from the stream's ``desc/channels/channel`` metadata
(:func:`channel_labels`), refusing a stream whose rate or channels do not fit (:func:`check_stream`,
raising :class:`LslStreamError` with what was expected and what the stream has), and cutting the
pulled samples into chunks with contiguous sample indices (:class:`Rechunker`), a gap in the LSL
timestamps being counted and shown as a jump in ``first_sample``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

__all__ = ["LslStreamError", "StreamRequirement", "StreamLayout", "resolve_stream", "channel_labels",
           "map_channels", "unit_scale_to_uv", "check_stream", "Rechunker", "lsl_to_wall_offset_s"]


class LslStreamError(ValueError):
    """An LSL stream that cannot be found or does not fit what the graph expects."""


@dataclass(frozen=True)
class StreamRequirement:
    """What a stream must be for the graph to use it.

    Attributes
    ----------
    kind : str
        'eeg', 'emg', 'kinematics' or 'sensors' (used in messages).
    name, type : str
        LSL stream name and type to resolve ('' = not constrained; at least one must be given).
    channels : tuple of str
        The channels published, in this order.
    stream_channels : tuple of str
        The labels in the stream that carry ``channels`` (same order); empty = the same names.
    rate_hz : float
        Required nominal sampling rate, Hz.
    unit_scale : float
        Factor from the stream's values to the published unit; 0 = from the channels' unit metadata
        (EEG and EMG: volts, millivolts or microvolts to uV).
    """

    kind: str
    name: str
    type: str
    channels: tuple
    rate_hz: float
    stream_channels: tuple = ()
    unit_scale: float = 0.0

    def describe(self) -> str:
        """'name='X' type='EEG'' for messages."""
        parts = [f"name={self.name!r}" if self.name else "", f"type={self.type!r}" if self.type else ""]
        return " ".join(p for p in parts if p) or "any stream"


@dataclass
class StreamLayout:
    """How to read a checked stream: the column of each published channel, and the scale to apply."""

    kind: str
    stream_name: str
    source_id: str
    rate_hz: float
    n_stream_channels: int
    columns: np.ndarray
    channels: tuple
    scale: float
    ignored_labels: list = field(default_factory=list)


def resolve_stream(req: StreamRequirement, timeout_s: float):
    """The StreamInfo of the outlet matching ``req`` (name and/or type), waiting up to ``timeout_s``.

    Raises
    ------
    LslStreamError
        When no such stream is found (the message lists the streams that are visible), or when
        neither name nor type is given.
    """
    import pylsl

    if not req.name and not req.type:
        raise LslStreamError(f"{req.kind}: give the LSL stream's name or type to resolve")
    if not timeout_s > 0:
        raise LslStreamError(f"{req.kind}: resolve timeout must be > 0 s, got {timeout_s!r}")
    preds = [f"name='{req.name}'" if req.name else "", f"type='{req.type}'" if req.type else ""]
    pred = " and ".join(p for p in preds if p)
    found = pylsl.resolve_bypred(pred, minimum=1, timeout=timeout_s)
    if not found:
        visible = pylsl.resolve_streams(wait_time=min(1.0, timeout_s))
        listing = ", ".join(f"{s.name()!r} (type {s.type()!r}, {s.channel_count()} ch, {s.nominal_srate():g} Hz)"
                            for s in visible) or "none"
        raise LslStreamError(f"{req.kind}: no LSL stream with {req.describe()} found within {timeout_s:g} s; "
                             f"visible streams: {listing}")
    return found[0]


def channel_labels(info) -> tuple[list[str], list[str]]:
    """Labels and units of a stream's channels, from its ``desc/channels/channel`` metadata.

    Returns two lists (one entry per channel found; empty when the stream has no such metadata).
    """
    labels, units = [], []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        labels.append(ch.child_value("label"))
        units.append(ch.child_value("unit"))
        ch = ch.next_sibling("channel")
    return labels, units


def map_channels(labels: Sequence[str], wanted: Sequence[str], *, what: str) -> np.ndarray:
    """Column index in ``labels`` of each name in ``wanted`` (exact match first, then case-insensitive).

    Raises
    ------
    LslStreamError
        When a wanted name is missing or ambiguous; the message lists the missing names and the
        stream's labels.
    """
    labels = list(labels)
    exact = {}
    for i, lab in enumerate(labels):
        exact.setdefault(lab, i)
    folded: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        folded.setdefault(lab.strip().lower(), []).append(i)
    cols, missing, ambiguous = [], [], []
    for name in wanted:
        if name in exact and labels.count(name) == 1:
            cols.append(exact[name])
            continue
        hits = folded.get(name.strip().lower(), [])
        if len(hits) == 1:
            cols.append(hits[0])
        elif not hits:
            missing.append(name)
        else:
            ambiguous.append(name)
    if missing or ambiguous:
        msg = f"{what}: "
        if missing:
            msg += f"channels {missing} are missing"
        if ambiguous:
            msg += ("; " if missing else "") + f"channels {ambiguous} appear more than once"
        raise LslStreamError(msg + f"; expected the {len(wanted)} channels {list(wanted)}; the stream has "
                                   f"{len(labels)}: {labels}")
    return np.asarray(cols, dtype=np.intp)


_UNIT_TO_UV = {"uv": 1.0, "µv": 1.0, "μv": 1.0, "microvolt": 1.0, "microvolts": 1.0,
               "mv": 1e3, "millivolt": 1e3, "millivolts": 1e3,
               "v": 1e6, "volt": 1e6, "volts": 1e6, "nv": 1e-3, "nanovolt": 1e-3, "nanovolts": 1e-3}


def unit_scale_to_uv(units: Sequence[str], *, what: str) -> float:
    """Factor from a stream's voltage unit (all channels alike) to microvolts; 1 when no unit is given.

    Raises
    ------
    LslStreamError
        When the channels' units differ or one is not a voltage unit.
    """
    found = {u.strip().lower() for u in units if u and u.strip()}
    if not found:
        return 1.0
    unknown = sorted(u for u in found if u not in _UNIT_TO_UV)
    if unknown:
        raise LslStreamError(f"{what}: channel unit {unknown} is not a voltage unit; expected microvolts, "
                             f"millivolts or volts (or set the unit scale parameter)")
    scales = {_UNIT_TO_UV[u] for u in found}
    if len(scales) > 1:
        raise LslStreamError(f"{what}: channels have different units {sorted(found)}; expected one unit")
    return scales.pop()


def check_stream(info, req: StreamRequirement) -> StreamLayout:
    """Check a resolved stream's full info (``inlet.info()``) against ``req``; the layout to read it.

    Raises
    ------
    LslStreamError
        When the nominal rate differs from ``req.rate_hz``, the channel format is not numeric, or
        channels are missing; the message names the stream, what it has and what was expected.
    """
    import pylsl

    what = f"{req.kind} stream {info.name()!r} (type {info.type()!r})"
    rate = float(info.nominal_srate())
    if rate <= 0 or abs(rate - req.rate_hz) > 1e-6 * req.rate_hz:
        raise LslStreamError(f"{what}: nominal rate is {rate:g} Hz; expected {req.rate_hz:g} Hz "
                             f"(this graph does not resample)")
    if info.channel_format() in (pylsl.cf_string, getattr(pylsl, "cf_undefined", 0)):
        raise LslStreamError(f"{what}: channel format is not numeric; expected float32, double or integers")
    labels, units = channel_labels(info)
    n = int(info.channel_count())
    if len(labels) != n or not all(labels):
        raise LslStreamError(f"{what}: the stream describes {len([x for x in labels if x])} channel labels "
                             f"(desc/channels/channel/label) for {n} channels; expected a label for each, "
                             f"to find the channels {list(req.channels)} by name")
    stream_names = tuple(req.stream_channels) or tuple(req.channels)
    if len(stream_names) != len(req.channels):
        raise LslStreamError(f"{req.kind}: {len(stream_names)} stream channel labels given for "
                             f"{len(req.channels)} channels; expected one per channel")
    cols = map_channels(labels, stream_names, what=what)
    if req.unit_scale:
        scale = float(req.unit_scale)
    elif req.kind in ("eeg", "emg"):
        scale = unit_scale_to_uv([units[c] for c in cols], what=what)
    else:
        scale = 1.0
    ignored = [lab for i, lab in enumerate(labels) if i not in set(cols.tolist())]
    return StreamLayout(kind=req.kind, stream_name=info.name(), source_id=info.source_id(), rate_hz=rate,
                        n_stream_channels=n, columns=cols, channels=tuple(req.channels), scale=scale,
                        ignored_labels=ignored)


def lsl_to_wall_offset_s(n_reads: int = 5) -> float:
    """Wall clock (``time.time``) minus the LSL clock (``pylsl.local_clock``), s: the tightest of a few reads."""
    import pylsl

    best = None
    for _ in range(max(1, n_reads)):
        a = time.time()
        lsl = pylsl.local_clock()
        b = time.time()
        if best is None or b - a < best[0]:
            best = (b - a, 0.5 * (a + b) - lsl)
    return best[1]


@dataclass
class OutChunk:
    """A chunk ready to publish: samples from ``first_sample`` on, with the LSL time of the first one."""

    first_sample: int
    data: np.ndarray
    first_timestamp_s: float


class Rechunker:
    """Cuts samples pulled from an inlet into chunks of ``chunk_samples``, counting samples and gaps.

    Parameters
    ----------
    chunk_samples : int
        Samples per published chunk.
    rate_hz : float
        Nominal rate, Hz.
    gap_threshold_s : float
        A jump of the timestamps by more than this beyond one sample period is a gap: the sample
        counter advances by the samples missed, so subscribers see it in ``first_sample``.
    max_wait_s : float
        A partial chunk older than this (s, by arrival) is published as it is.
    """

    def __init__(self, chunk_samples: int, rate_hz: float, *, gap_threshold_s: float = 0.1,
                 max_wait_s: float = 0.05):
        if int(chunk_samples) < 1:
            raise ValueError(f"chunk_samples must be >= 1, got {chunk_samples!r}")
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        self.chunk_samples = int(chunk_samples)
        self.rate_hz = float(rate_hz)
        self.gap_threshold_s = float(gap_threshold_s)
        self.max_wait_s = float(max_wait_s)
        self.next_sample = 0  # index of the next sample to be published
        self.gaps = 0
        self.missed_samples = 0
        self._buf: list[np.ndarray] = []
        self._buf_ts: list[np.ndarray] = []
        self._buf_first = 0
        self._buf_n = 0
        self._buf_since: float | None = None
        self._last_ts: float | None = None
        self.last_timestamp_s: float | None = None

    def push(self, data: np.ndarray, timestamps: np.ndarray, now_s: float | None = None) -> list[OutChunk]:
        """Add samples (k x channels) with their LSL timestamps (k,); returns the chunks now complete."""
        now_s = time.monotonic() if now_s is None else now_s
        data = np.asarray(data, dtype=np.float32)
        timestamps = np.asarray(timestamps, dtype=float)
        if data.shape[0] == 0:
            return self.flush_due(now_s)
        out: list[OutChunk] = []
        # a gap before this block?
        if self._last_ts is not None:
            jump_s = float(timestamps[0]) - self._last_ts
            if jump_s - 1.0 / self.rate_hz > self.gap_threshold_s:
                missed = int(round(jump_s * self.rate_hz)) - 1
                out.extend(self._emit_all())
                self.gaps += 1
                self.missed_samples += missed
                self.next_sample += missed
        self._last_ts = float(timestamps[-1])
        self.last_timestamp_s = self._last_ts
        if self._buf_n == 0:
            self._buf_first = self.next_sample
            self._buf_since = now_s
        self._buf.append(data)
        self._buf_ts.append(timestamps)
        self._buf_n += data.shape[0]
        self.next_sample += data.shape[0]
        if self._buf_n >= self.chunk_samples:
            all_data = np.concatenate(self._buf)
            all_ts = np.concatenate(self._buf_ts)
            n_full = (self._buf_n // self.chunk_samples) * self.chunk_samples
            for a in range(0, n_full, self.chunk_samples):
                out.append(OutChunk(self._buf_first + a, all_data[a:a + self.chunk_samples],
                                    float(all_ts[a])))
            rest = all_data[n_full:]
            self._buf = [rest] if rest.shape[0] else []
            self._buf_ts = [all_ts[n_full:]] if rest.shape[0] else []
            self._buf_first += n_full
            self._buf_n = rest.shape[0]
            self._buf_since = now_s if self._buf_n else None
        out.extend(self.flush_due(now_s))
        return out

    def flush_due(self, now_s: float | None = None) -> list[OutChunk]:
        """The pending partial chunk, when it has waited longer than ``max_wait_s``."""
        now_s = time.monotonic() if now_s is None else now_s
        if self._buf_n and self._buf_since is not None and now_s - self._buf_since >= self.max_wait_s:
            return self._emit_all()
        return []

    def _emit_all(self) -> list[OutChunk]:
        if not self._buf_n:
            return []
        data = np.concatenate(self._buf)
        ts = np.concatenate(self._buf_ts)
        chunk = OutChunk(self._buf_first, data, float(ts[0]))
        self._buf, self._buf_ts, self._buf_n, self._buf_since = [], [], 0, None
        self._buf_first = self.next_sample
        return [chunk]

    def sample_index_at(self, timestamp_s: float) -> int:
        """Index (at this stream's rate) of the sample nearest to LSL time ``timestamp_s`` (>= 0)."""
        if self.last_timestamp_s is None or not math.isfinite(timestamp_s):
            return 0
        idx = self.next_sample - 1 + int(round((timestamp_s - self.last_timestamp_s) * self.rate_hz))
        return max(idx, 0)
