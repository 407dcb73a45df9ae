"""What a replay publishes, chunk by chunk: a span of a WAY-EEG-GAL series cut into the graph's streams
(ROS-free).

A replay plays a :class:`bci_data.series.Recording`: the continuous series (HS) as an amplifier
delivers it, from the first selected lift's first owned sample to the last one's last (the whole
series when no lift is named; several series one after the other), ``repeat`` times. Every sample of
the series is played once, in order: where two lifts' windows overlap their samples are not played
twice, and nothing is stitched. Each stream counts its samples from 0 when the replay begins and
never restarts (repeats and further series continue the count). A folder with WS files only plays
its windows merged on the series clock; where no window holds the series' samples (rest between
non-overlapping windows) ``first_sample`` jumps by the missing samples, which a receiver sees as a
gap. Each step covers ``chunk_samples`` EEG samples, or as many as the ``chunk_samples`` callable given
to :meth:`ReplayPlan.iter_steps` asks for that step (the replay grows its chunks with the speed,
:func:`scaled_chunk_samples`; only the grouping changes, never the samples, events or counters); the
last chunk before a jump, or of a pass, is shorter when the chunk length does not divide it. A step
carries, for the same stretch of time:

=============  ================================================  ======  ===============  ============
stream         channels                                          rate    unit             frame_id
=============  ================================================  ======  ===============  ============
``eeg``        the file's 32 EEG channels                        500 Hz  uV               ""
``emg``        the file's 5 EMG channels, 8 x the EEG samples    4 kHz   uV (as stored)   ""
``kinematics`` the ``kin`` columns (short names: Px2 ...)        500 Hz  SI (see below)   way_eeg_gal
``sensors``    grip_force_n, load_force_n, object_height_m,      500 Hz  SI (N, N, m, -)  way_eeg_gal
               trial_marker
=============  ================================================  ======  ===============  ============

Kinematics are as the reader returns them (36 columns from an HS file, 45 from WS windows):
positions in m (the file's cm / 100), forces in N, angles, torques and ratios as recorded; ``unit``
says ``SI`` and each channel's name says which quantity it is. Trial events are on the series clock
(``bci_data.series.lift_event_samples``): LED on at ``round(trial_start_time * 500)``, LED off
``LEDoff - LEDon`` later, trial start and end at the first and last sample the lift owns (so two
lifts' events never interleave), each in the step whose EEG chunk holds its sample.

The sensors stream's last channel, ``trial_marker`` (``bci_common.graph.MARKER_CHANNEL``), is the
trials' trigger channel, sample-aligned as an amplifier delivers triggers: 0 on every sample except
those where trial events fall, which hold ``bci_common.graph.marker_value`` of the codes of the events
at that sample (``1 << code`` summed: several events may share a sample). It holds the same events as
the steps' ``events`` (which /trial/events publishes), on every pass.

EMG sample ``8 i .. 8 i + 7`` lies in the time of EEG sample ``i``; EMG chunks are cut at 8 x the
EEG chunk boundaries, and the last chunk of a stretch takes any EMG samples beyond 8 x its EEG
samples (an HS file's EMG may hold one more).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

# the graph's constants (sensor channels, trial event codes, the dataset's frame) are defined once there
from bci_common.graph import (DATASET_FRAME, EVENT_CODES, EVENT_NAMES, LED_OFF, LED_ON,
                               MARKER_CHANNEL, SENSOR_CHANNELS, SENSOR_STREAM_CHANNELS, TRIAL_END, TRIAL_START,
                               marker_value)
from bci_data.series import RecordedEvent

__all__ = ["StreamSpec", "Chunk", "TrialEventSpec", "Step", "ReplayPlan", "SENSOR_CHANNELS",
           "SENSOR_STREAM_CHANNELS", "MARKER_CHANNEL", "TRIAL_START", "LED_ON", "LED_OFF", "TRIAL_END",
           "EVENT_NAMES", "chunk_samples_for", "scaled_chunk_samples"]


@dataclass(frozen=True)
class StreamSpec:
    """One published stream: its channels, rate (Hz), unit and frame."""

    name: str
    channel_names: tuple
    rate_hz: float
    unit: str
    frame_id: str = ""


@dataclass
class Chunk:
    """Consecutive samples of one stream: ``data`` (n x channels, float32) from ``first_sample`` on."""

    stream: str
    first_sample: int
    data: np.ndarray

    @property
    def n_samples(self) -> int:
        """Number of samples (rows)."""
        return int(self.data.shape[0])


@dataclass(frozen=True)
class TrialEventSpec(RecordedEvent):
    """A recorded event (:class:`bci_data.series.RecordedEvent`) as the replay streams it: its sample index
    counted since the stream began (across passes), with the event's code."""

    @property
    def event(self) -> int:
        """TRIAL_START, LED_ON, LED_OFF or TRIAL_END."""
        return EVENT_CODES[self.name]

    @property
    def event_name(self) -> str:
        """'trial_start', 'led_on', 'led_off' or 'trial_end'."""
        return self.name


@dataclass
class Step:
    """One step of the replay: the chunks of every stream over one EEG chunk, and its events.

    Attributes
    ----------
    eeg_first_sample, eeg_n_samples : int
        EEG samples covered: ``eeg_first_sample .. eeg_first_sample + eeg_n_samples - 1``.
    start_time_s, end_time_s : float
        Replay time (s since the stream began) of the first sample and just after the last one.
    chunks : dict
        Stream name -> :class:`Chunk` (a stream with no sample in this step is absent).
    events : list of TrialEventSpec
        Events whose sample lies in this step, in sample order.
    repeat_index, segment_index : int
        Which pass (0-based) and which stretch without a jump in ``first_sample`` (0-based).
    last_of_segment : bool
        True for the stretch's last chunk.
    """

    eeg_first_sample: int
    eeg_n_samples: int
    start_time_s: float
    end_time_s: float
    chunks: dict
    events: list = field(default_factory=list)
    repeat_index: int = 0
    segment_index: int = 0
    last_of_segment: bool = False


def chunk_samples_for(chunk_ms: float, rate_hz: float) -> int:
    """Number of samples in a chunk of ``chunk_ms`` milliseconds at ``rate_hz`` (at least 1).

    Raises
    ------
    ValueError
        When ``chunk_ms`` or ``rate_hz`` is not a positive finite number.
    """
    chunk_ms = float(chunk_ms)
    rate_hz = float(rate_hz)
    if not (math.isfinite(chunk_ms) and chunk_ms > 0):
        raise ValueError(f"chunk_ms must be a positive number of milliseconds, got {chunk_ms!r}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    return max(1, int(round(chunk_ms * 1e-3 * rate_hz)))


def scaled_chunk_samples(speed: float, base_samples: int, max_samples: int) -> int:
    """EEG samples of a step played at ``speed``: the chunk grows with the speed factor.

    ``base_samples`` up to 1x, ``base_samples * ceil(speed)`` above (so about as many steps leave per
    second of wall time at any speed), at most ``max_samples``; as fast as possible (``speed`` 0) every
    step holds ``max_samples``.

    Raises
    ------
    ValueError
        When ``speed`` is negative or not finite, or the sample counts are not integers with
        ``1 <= base_samples <= max_samples``.
    """
    speed = float(speed)
    if not (math.isfinite(speed) and speed >= 0):
        raise ValueError(f"speed must be a finite number >= 0, got {speed!r}")
    for name, v in (("base_samples", base_samples), ("max_samples", max_samples)):
        if isinstance(v, bool) or int(v) != v or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    base, top = int(base_samples), int(max_samples)
    if top < base:
        raise ValueError(f"max_samples ({top}) must be >= base_samples ({base})")
    if speed == 0.0:
        return top
    if speed <= 1.0:
        return base
    return min(top, base * math.ceil(speed))




class ReplayPlan:
    """The chunk sequence of a replay of ``recording``, played ``repeat`` times.

    Parameters
    ----------
    recording : bci_data.series.Recording
        What to stream (``bci_data.series.recording``).
    chunk_samples : int
        EEG samples per chunk (>= 1); EMG chunks hold ``emg_rate / eeg_rate`` times as many.
    repeat : int
        Passes over the recording (>= 1), or 0 to repeat forever.

    Raises
    ------
    ValueError
        When the recording is empty or its arrays do not match its channel names or each other, the
        EMG rate is not an integer multiple of the EEG rate, or ``chunk_samples`` / ``repeat`` is out of
        range. The message names the field.
    """

    def __init__(self, recording, chunk_samples: int, repeat: int = 1):
        if recording is None or int(getattr(recording, "n_samples", 0)) == 0:
            raise ValueError("the recording is empty: a replay needs at least one sample")
        if isinstance(chunk_samples, bool) or int(chunk_samples) != chunk_samples or chunk_samples < 1:
            raise ValueError(f"chunk_samples must be an integer >= 1, got {chunk_samples!r}")
        if isinstance(repeat, bool) or int(repeat) != repeat or repeat < 0:
            raise ValueError(f"repeat must be an integer >= 0 (0 = forever), got {repeat!r}")
        rec = recording
        self.recording = rec
        self.chunk_samples = int(chunk_samples)
        self.repeat = int(repeat)
        self.eeg_rate_hz = float(rec.eeg_rate_hz)
        self.emg_rate_hz = float(rec.emg_rate_hz)
        where = ", ".join(rec.sources) or "recording"
        ratio = self.emg_rate_hz / self.eeg_rate_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"{where}: emg rate {self.emg_rate_hz} Hz is not an integer multiple "
                             f"of the eeg rate {self.eeg_rate_hz} Hz")
        self.emg_per_eeg = int(round(ratio))
        self.streams = {
            "eeg": StreamSpec("eeg", tuple(rec.eeg_names), self.eeg_rate_hz, "uV"),
            "emg": StreamSpec("emg", tuple(rec.emg_names), self.emg_rate_hz, "uV"),
            "kinematics": StreamSpec("kinematics", tuple(rec.kin_names), self.eeg_rate_hz, "SI", DATASET_FRAME),
            "sensors": StreamSpec("sensors", SENSOR_STREAM_CHANNELS, self.eeg_rate_hz, "SI", DATASET_FRAME),
        }
        # a recording without kinematics (no kin_names) or without sensors (sensors None), as a lab's own
        # file may be, plays neither stream
        if not rec.kin_names:
            del self.streams["kinematics"]
        if rec.sensors is None:
            del self.streams["sensors"]
        if rec.emg is None:
            del self.streams["emg"]
        self._eeg = _as_2d(rec.eeg_uv, "eeg_uv", len(rec.eeg_names), where)
        n = self._eeg.shape[0]
        self._kin = _as_2d(rec.kin, "kin", len(rec.kin_names), where) if rec.kin_names else None
        self._sensors = (_as_2d(rec.sensors, "sensors", len(SENSOR_CHANNELS), where) if rec.sensors is not None
                         else None)
        for name, arr in (("kin", self._kin), ("sensors", self._sensors)):
            if arr is not None and arr.shape[0] != n:
                raise ValueError(f"{where}: {name} has {arr.shape[0]} samples, eeg_uv has {n}; expected the same")
        self._emg = None if rec.emg is None else _as_2d(rec.emg, "emg", len(rec.emg_names), where)
        self._segments = list(rec.segments())  # (row, n_rows, stream first sample)
        r = self.emg_per_eeg
        m = 0 if self._emg is None else self._emg.shape[0]
        if m and m < r * n:
            raise ValueError(f"{where}: emg has {m} samples, expected at least {r} x {n} eeg samples")
        self._emg_tail = m - r * n  # EMG samples beyond 8 x the EEG samples, played with the last chunk
        last = self._segments[-1]
        self._pass_samples = int(last[2] + last[1])  # stream samples of one pass (a jump counts its gap)
        self._events = [(int(e.sample_index), EVENT_CODES[e.name], e) for e in rec.events]
        # the trigger channel: each event on its sample's row (rows repeat on every pass, so do the events)
        self._marker = self._marker_column(n)
        if self._sensors is not None:
            self._sensors = np.concatenate([self._sensors, self._marker[:, None]], axis=1)
        self.lift_keys = list(rec.lift_keys)

    def _marker_column(self, n_rows: int) -> np.ndarray:
        """The ``trial_marker`` value of each row of one pass (0 where no event falls)."""
        codes_at: dict[int, list[int]] = {}
        for smp, code, _ in self._events:
            for row, k, first in self._segments:
                if first <= smp < first + k:
                    codes_at.setdefault(row + smp - first, []).append(code)
                    break
            # an event on no played sample (bci_data.series.recording keeps none) has no row to mark
        marker = np.zeros(n_rows, np.float32)
        for row, codes in codes_at.items():
            marker[row] = marker_value(codes)
        return marker

    # ---------------------------------------------------------------- facts
    @property
    def n_lifts(self) -> int:
        """Number of lifts whose owned samples one pass plays."""
        return len(self.lift_keys)

    def samples_per_pass(self) -> dict:
        """Samples of each stream in one pass."""
        n = int(self._eeg.shape[0])
        return {"eeg": n, "emg": 0 if self._emg is None else int(self._emg.shape[0]),
                "kinematics": n if self._kin is not None else 0, "sensors": n if self._sensors is not None else 0}

    def steps_per_pass(self) -> int:
        """Number of steps (EEG chunks) in one pass at the fixed ``chunk_samples``."""
        return sum(-(-k // self.chunk_samples) for _, k, _ in self._segments)

    def duration_per_pass_s(self) -> float:
        """Replay time of one pass, s (a jump over missing samples counts its time)."""
        return self._pass_samples / self.eeg_rate_hz

    def lift_ids(self) -> list[tuple[int, int, int]]:
        """(participant, series, lift) of each lift of a pass, in replay order."""
        return list(self.lift_keys)

    # ---------------------------------------------------------------- iteration
    def iter_steps(self, start_samples: dict | None = None, chunk_samples=None) -> Iterator[Step]:
        """Yield the replay's steps in order.

        Parameters
        ----------
        start_samples : dict, optional
            Stream name -> index of the first sample to publish (default 0 for every stream), so a
            replay started again continues the sample counters instead of restarting them.
        chunk_samples : int or callable, optional
            EEG samples per step: None = the plan's ``chunk_samples``; an integer >= 1; or a callable
            taking no argument, called just before each step is cut, giving that step's EEG samples
            (so a player can follow its speed: the step after a change has the new size). Samples,
            events and ``first_sample`` counters do not depend on it, only how they are grouped.

        Yields
        ------
        Step

        Raises
        ------
        ValueError
            When ``chunk_samples`` (or what the callable returns) is not an integer >= 1.
        """
        offsets = {"eeg": 0, "emg": 0}
        if start_samples:
            offsets.update({k: int(v) for k, v in start_samples.items() if k in offsets})
        if chunk_samples is None:
            chunk_samples = self.chunk_samples
        size_of = chunk_samples if callable(chunk_samples) else (lambda: chunk_samples)
        r = self.emg_per_eeg
        n_rows = int(self._eeg.shape[0])
        repeat_index = 0
        while self.repeat == 0 or repeat_index < self.repeat:
            ev_i = 0
            for seg_i, (row, k, first_stream) in enumerate(self._segments):
                a, end = row, row + k
                while a < end:
                    c = size_of()
                    if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c < 1:
                        raise ValueError(f"chunk_samples must be an integer >= 1, got {c!r}")
                    b = min(a + int(c), end)
                    first = offsets["eeg"] + first_stream + (a - row)
                    # in the order they are published: what a window's path waits for first (the EEG, the
                    # EMG a fused decoder needs, the sensors the copilot needs), the true hand last
                    chunks = {"eeg": Chunk("eeg", first, self._eeg[a:b])}
                    if self._emg is not None:
                        eb = r * b + (self._emg_tail if b == n_rows else 0)
                        chunks["emg"] = Chunk("emg", offsets["emg"] + r * (first - offsets["eeg"]),
                                              self._emg[r * a:eb])
                    if self._sensors is not None:
                        chunks["sensors"] = Chunk("sensors", first, self._sensors[a:b])
                    if self._kin is not None:
                        chunks["kinematics"] = Chunk("kinematics", first, self._kin[a:b])
                    end_stream = first - offsets["eeg"] + (b - a)
                    events = []
                    while ev_i < len(self._events) and self._events[ev_i][0] < end_stream:
                        smp, _, e = self._events[ev_i]
                        events.append(TrialEventSpec(e.name, offsets["eeg"] + smp, e.participant, e.series, e.lift,
                                                     e.weight_id, e.weight_kg, e.surface_id))
                        ev_i += 1
                    yield Step(eeg_first_sample=first, eeg_n_samples=b - a, start_time_s=first / self.eeg_rate_hz,
                               end_time_s=(first + b - a) / self.eeg_rate_hz, chunks=chunks, events=events,
                               repeat_index=repeat_index, segment_index=seg_i, last_of_segment=b == end)
                    a = b
            offsets["eeg"] += self._pass_samples
            offsets["emg"] += r * self._pass_samples + self._emg_tail
            repeat_index += 1


def _as_2d(a, field_name: str, n_channels: int, where: str) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[1] != n_channels:
        raise ValueError(f"{where}: {field_name} has shape {a.shape}, expected (n_samples, {n_channels})")
    return np.ascontiguousarray(a, dtype=np.float32)
