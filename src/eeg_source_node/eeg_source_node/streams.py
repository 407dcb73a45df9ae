"""What a replay publishes, chunk by chunk: lifts of WAY-EEG-GAL cut into the graph's streams (ROS-free).

A replay plays a selection of lifts (windows of ``WS_Px_Sy.mat``), one after the other, ``repeat``
times, as one continuous recording. Each stream counts its samples from 0 when the replay begins and
never restarts: the lifts are laid end to end, so ``first_sample`` is contiguous across lifts and
repeats (a jump in it would mean a gap). Each step of the replay covers ``chunk_samples`` EEG samples
(the last chunk of a lift is shorter when the chunk length does not divide the lift's length) and
carries, for the same stretch of time:

=============  ================================================  ======  ===============  ============
stream         channels                                          rate    unit             frame_id
=============  ================================================  ======  ===============  ============
``eeg``        the file's 32 EEG channels                        500 Hz  uV               ""
``emg``        the file's 5 EMG channels, 8 x the EEG samples    4 kHz   uV (as stored)   ""
``kinematics`` the 45 ``kin`` columns (short names: Px2 ...)      500 Hz  SI (see below)   way_eeg_gal
``sensors``    grip_force_n, load_force_n, object_height_m       500 Hz  SI (N, N, m)     way_eeg_gal
=============  ================================================  ======  ===============  ============

Kinematics are as the reader returns them: positions in m (the file's cm / 100), forces and derived
forces in N, angles, torques and ratios as recorded; ``unit`` says ``SI`` and each channel's name
says which quantity it is. Trial events (trial start and end, LED on and off) are given with their
sample index at the EEG rate, in the step whose EEG chunk holds that sample.

EMG samples of a lift are cut at 8 x the EEG chunk boundaries (EMG sample ``8 i .. 8 i + 7`` lies
in the time of EEG sample ``i``); a lift whose EMG is not exactly 8 x its EEG length keeps all its EMG
samples (the last chunk takes the rest), and :attr:`ReplayPlan.emg_misaligned_lifts` lists it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator, Sequence

import numpy as np

# the graph's constants (sensor channels, trial event codes, the dataset's frame) are defined once there
from bci_common.graph import DATASET_FRAME, EVENT_NAMES, LED_OFF, LED_ON, SENSOR_CHANNELS, TRIAL_END, TRIAL_START  # noqa: F401

__all__ = ["StreamSpec", "Chunk", "TrialEventSpec", "Step", "ReplayPlan", "SENSOR_CHANNELS",
           "TRIAL_START", "LED_ON", "LED_OFF", "TRIAL_END", "EVENT_NAMES", "chunk_samples_for"]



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
class TrialEventSpec:
    """A trial event: code (TRIAL_START...), EEG sample index since the stream began, the lift's facts."""

    event: int
    sample_index: int
    participant: int
    series: int
    lift: int
    weight_id: int
    weight_kg: float
    surface_id: int

    @property
    def event_name(self) -> str:
        """'trial_start', 'led_on', 'led_off' or 'trial_end'."""
        return EVENT_NAMES[self.event]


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
    repeat_index, lift_position : int
        Which pass over the selection (0-based) and which lift of the selection (0-based).
    last_of_lift : bool
        True for the lift's last chunk.
    """

    eeg_first_sample: int
    eeg_n_samples: int
    start_time_s: float
    end_time_s: float
    chunks: dict
    events: list = field(default_factory=list)
    repeat_index: int = 0
    lift_position: int = 0
    last_of_lift: bool = False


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


@dataclass
class _PreparedLift:
    position: int
    participant: int
    series: int
    lift: int
    weight_id: int
    weight_kg: float
    surface_id: int
    eeg: np.ndarray
    emg: np.ndarray
    kin: np.ndarray
    sensors: np.ndarray
    event_offsets: list  # (code, sample offset within the lift)
    source: str


class ReplayPlan:
    """The chunk sequence of a replay of ``lifts``, played ``repeat`` times.

    Parameters
    ----------
    lifts : sequence of Lift
        Lifts as :mod:`bci_data.dataset` returns them (``eeg_uv``, ``emg``, ``kin``,
        ``kin_names``, rates, ``events``, ``grip_force_n`` ...), all with the same channels and rates.
    chunk_samples : int
        EEG samples per chunk (>= 1); EMG chunks hold ``emg_rate / eeg_rate`` times as many.
    repeat : int
        Passes over the selection (>= 1), or 0 to repeat forever.

    Raises
    ------
    ValueError
        When ``lifts`` is empty, a lift's arrays do not match its channel names or each other, lifts
        differ in channels or rates, the EMG rate is not an integer multiple of the EEG rate, or
        ``chunk_samples`` / ``repeat`` is out of range. The message names the lift and the field.
    """

    def __init__(self, lifts: Sequence, chunk_samples: int, repeat: int = 1):
        lifts = list(lifts)
        if not lifts:
            raise ValueError("lifts is empty: a replay needs at least one lift")
        if isinstance(chunk_samples, bool) or int(chunk_samples) != chunk_samples or chunk_samples < 1:
            raise ValueError(f"chunk_samples must be an integer >= 1, got {chunk_samples!r}")
        if isinstance(repeat, bool) or int(repeat) != repeat or repeat < 0:
            raise ValueError(f"repeat must be an integer >= 0 (0 = forever), got {repeat!r}")
        self.chunk_samples = int(chunk_samples)
        self.repeat = int(repeat)
        first = lifts[0]
        self.eeg_rate_hz = float(first.eeg_rate_hz)
        self.emg_rate_hz = float(first.emg_rate_hz)
        ratio = self.emg_rate_hz / self.eeg_rate_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"{_where(first)}: emg rate {self.emg_rate_hz} Hz is not an integer multiple "
                             f"of the eeg rate {self.eeg_rate_hz} Hz")
        self.emg_per_eeg = int(round(ratio))
        self.streams = {
            "eeg": StreamSpec("eeg", tuple(first.eeg_names), self.eeg_rate_hz, "uV"),
            "emg": StreamSpec("emg", tuple(first.emg_names), self.emg_rate_hz, "uV"),
            "kinematics": StreamSpec("kinematics", tuple(first.kin_names), self.eeg_rate_hz, "SI",
                                     DATASET_FRAME),
            "sensors": StreamSpec("sensors", SENSOR_CHANNELS, self.eeg_rate_hz, "SI", DATASET_FRAME),
        }
        self.emg_misaligned_lifts: list[str] = []
        self._lifts = [self._prepare(i, lift) for i, lift in enumerate(lifts)]

    # ---------------------------------------------------------------- preparation
    def _prepare(self, position: int, lift) -> _PreparedLift:
        where = _where(lift)
        for name, rate in (("eeg_rate_hz", self.eeg_rate_hz), ("emg_rate_hz", self.emg_rate_hz)):
            if float(getattr(lift, name)) != rate:
                raise ValueError(f"{where}: {name} is {getattr(lift, name)}, the other lifts have {rate}")
        for stream, names_attr in (("eeg", "eeg_names"), ("emg", "emg_names"), ("kinematics", "kin_names")):
            if tuple(getattr(lift, names_attr)) != self.streams[stream].channel_names:
                raise ValueError(f"{where}: {names_attr} {tuple(getattr(lift, names_attr))} differ from the "
                                 f"first lift's {self.streams[stream].channel_names}")
        eeg = _as_2d(lift.eeg_uv, "eeg_uv", len(self.streams["eeg"].channel_names), where)
        emg = _as_2d(lift.emg, "emg", len(self.streams["emg"].channel_names), where)
        kin = _as_2d(lift.kin, "kin", len(self.streams["kinematics"].channel_names), where)
        n = eeg.shape[0]
        if n == 0:
            raise ValueError(f"{where}: eeg_uv has no samples")
        if kin.shape[0] != n:
            raise ValueError(f"{where}: kin has {kin.shape[0]} samples, eeg_uv has {n}; expected the same")
        sensors = np.column_stack([np.asarray(lift.grip_force_n, dtype=np.float32),
                                   np.asarray(lift.load_force_n, dtype=np.float32),
                                   np.asarray(lift.object_height_m, dtype=np.float32)])
        if sensors.shape[0] != n:
            raise ValueError(f"{where}: grip/load force and object height have {sensors.shape[0]} samples, "
                             f"eeg_uv has {n}")
        if emg.shape[0] != self.emg_per_eeg * n:
            self.emg_misaligned_lifts.append(f"{where}: emg has {emg.shape[0]} samples, "
                                             f"{self.emg_per_eeg} x eeg = {self.emg_per_eeg * n}")
        events = [(TRIAL_START, 0)]
        t0 = float(np.asarray(lift.eeg_t_s)[0]) if len(lift.eeg_t_s) else 0.0
        for code, attr in ((LED_ON, "led_on_s"), (LED_OFF, "led_off_s")):
            t = float(getattr(lift.events, attr))
            if math.isfinite(t):
                events.append((code, int(min(max(round((t - t0) * self.eeg_rate_hz), 0), n - 1))))
        events.append((TRIAL_END, n - 1))
        events.sort(key=lambda e: (e[1], e[0]))
        return _PreparedLift(position=position, participant=int(lift.participant), series=int(lift.series),
                             lift=int(lift.lift), weight_id=int(lift.weight_id),
                             weight_kg=float(lift.weight_kg), surface_id=int(lift.surface_id),
                             eeg=eeg, emg=emg, kin=kin, sensors=sensors, event_offsets=events,
                             source=str(getattr(lift, "source", "")))

    # ---------------------------------------------------------------- facts
    @property
    def n_lifts(self) -> int:
        """Number of lifts in one pass."""
        return len(self._lifts)

    def samples_per_pass(self) -> dict:
        """Samples of each stream in one pass over the selection."""
        return {"eeg": sum(p.eeg.shape[0] for p in self._lifts),
                "emg": sum(p.emg.shape[0] for p in self._lifts),
                "kinematics": sum(p.eeg.shape[0] for p in self._lifts),
                "sensors": sum(p.eeg.shape[0] for p in self._lifts)}

    def steps_per_pass(self) -> int:
        """Number of steps (EEG chunks) in one pass."""
        return sum(-(-p.eeg.shape[0] // self.chunk_samples) for p in self._lifts)

    def duration_per_pass_s(self) -> float:
        """Replay time of one pass, s."""
        return self.samples_per_pass()["eeg"] / self.eeg_rate_hz

    def lift_ids(self) -> list[tuple[int, int, int]]:
        """(participant, series, lift) of each lift of the selection, in replay order."""
        return [(p.participant, p.series, p.lift) for p in self._lifts]

    # ---------------------------------------------------------------- iteration
    def iter_steps(self, start_samples: dict | None = None) -> Iterator[Step]:
        """Yield the replay's steps in order.

        Parameters
        ----------
        start_samples : dict, optional
            Stream name -> index of the first sample to publish (default 0 for every stream), so a
            replay started again continues the sample counters instead of restarting them.

        Yields
        ------
        Step
        """
        offsets = {"eeg": 0, "emg": 0}
        if start_samples:
            offsets.update({k: int(v) for k, v in start_samples.items() if k in offsets})
        c = self.chunk_samples
        r = self.emg_per_eeg
        repeat_index = 0
        while self.repeat == 0 or repeat_index < self.repeat:
            for p in self._lifts:
                n = p.eeg.shape[0]
                m = p.emg.shape[0]
                ev_i = 0
                for a in range(0, n, c):
                    b = min(a + c, n)
                    last = b == n
                    ea, eb = min(r * a, m), (m if last else min(r * b, m))
                    first = offsets["eeg"] + a
                    chunks = {
                        "eeg": Chunk("eeg", first, p.eeg[a:b]),
                        "kinematics": Chunk("kinematics", first, p.kin[a:b]),
                        "sensors": Chunk("sensors", first, p.sensors[a:b]),
                    }
                    if eb > ea:
                        chunks["emg"] = Chunk("emg", offsets["emg"] + ea, p.emg[ea:eb])
                    events = []
                    while ev_i < len(p.event_offsets) and p.event_offsets[ev_i][1] < b:
                        code, off = p.event_offsets[ev_i]
                        events.append(TrialEventSpec(code, offsets["eeg"] + off, p.participant, p.series,
                                                     p.lift, p.weight_id, p.weight_kg, p.surface_id))
                        ev_i += 1
                    yield Step(eeg_first_sample=first, eeg_n_samples=b - a,
                               start_time_s=first / self.eeg_rate_hz,
                               end_time_s=(first + b - a) / self.eeg_rate_hz,
                               chunks=chunks, events=events, repeat_index=repeat_index,
                               lift_position=p.position, last_of_lift=last)
                offsets["eeg"] += n
                offsets["emg"] += m
            repeat_index += 1


def _where(lift) -> str:
    src = getattr(lift, "source", "") or "lift"
    return (f"{src} (participant {getattr(lift, 'participant', '?')}, series {getattr(lift, 'series', '?')}, "
            f"lift {getattr(lift, 'lift', '?')})")


def _as_2d(a, field_name: str, n_channels: int, where: str) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[1] != n_channels:
        raise ValueError(f"{where}: {field_name} has shape {a.shape}, expected (n_samples, {n_channels})")
    return np.ascontiguousarray(a, dtype=np.float32)
