"""Lifts as the copilot needs them, from the shared data layer (``bci_data.series``). ROS-free.

A :class:`CopilotLift` is one lift's owned samples of the continuously filtered series (the decoder's
``bci_data.series.LiftRecord``) with per-sample motion-state labels, the external sensors and the
task events at sample indices. :func:`recording_of_lifts` is what the copilot node sees on a replay
of a span of lifts: the same samples, filtered from the span's first sample, as one recording.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from bci_common.graph import EVENT_ORDER
from bci_data.series import LiftRecord
from bci_data.series import lift_event_samples as series_event_samples

from .states import UNLABELLED, motion_state_labels

__all__ = ["CopilotLift", "copilot_lift", "lift_event_samples", "window_event_samples", "load_copilot_lifts",
           "recording_of_lifts"]


@dataclass
class CopilotLift:
    """One lift with what the copilot needs.

    Attributes
    ----------
    record : bci_data.series.LiftRecord
        The lift's owned samples of the filtered series: EEG (n, C) in uV, EMG (n, C_emg) or None,
        targets (n, 6) in m, channel names and rates.
    labels : int8 (n,) motion state per sample (``copilot_node.states``), -1 when unknown
    sensors : float32 (n, 3) grip force (N), load force (N), object height (m)
    events : list of (sample_index, name), in order (trial_start, led_on, led_off, trial_end)
    """

    record: object
    labels: np.ndarray
    sensors: np.ndarray
    events: list

    key = property(lambda self: self.record.key)
    eeg = property(lambda self: self.record.eeg)
    emg = property(lambda self: self.record.emg)
    targets_m = property(lambda self: self.record.targets_m)
    n_samples = property(lambda self: self.record.n_samples)


def lift_event_samples(record: LiftRecord) -> list[tuple[int, str]]:
    """The task events of one lift's record at sample indices of the record (0 = its first sample).

    As the replay publishes them (``bci_data.series.lift_event_samples``): trial_start at the first
    owned sample, LED on and off on the series clock, trial_end at the last owned sample.
    """
    if record.span is None or record.events is None:
        raise ValueError(f"lift {record.key}: the record carries no span and events (read it with "
                         "bci_data.series.lift_records)")
    return [(s - int(record.series_start), name)
            for s, name in series_event_samples(record.span, record.events, record.eeg_rate_hz)]


def window_event_samples(lift) -> list[tuple[int, str]]:
    """The task events of one WS window (a ``bci_data.dataset.Lift``) at its row indices.

    trial_start at 0, LED on and off at their window times rounded to a row (clipped into the
    window), trial_end at the last row; unknown (NaN) LED times are left out.
    """
    import math

    n = int(lift.n_samples)
    t0 = float(np.asarray(lift.eeg_t_s)[0]) if n else 0.0
    ev = [(0, "trial_start")]
    for name, attr in (("led_on", "led_on_s"), ("led_off", "led_off_s")):
        t = float(getattr(lift.events, attr))
        if math.isfinite(t):
            ev.append((int(min(max(round((t - t0) * float(lift.eeg_rate_hz)), 0), n - 1)), name))
    ev.append((n - 1, "trial_end"))
    ev.sort(key=lambda e: (e[0], EVENT_ORDER[e[1]]))
    return ev


def copilot_lift(record: LiftRecord) -> CopilotLift:
    """A lift's record (``bci_data.series.lift_records``) with labels, sensors and events."""
    labels = motion_state_labels(record.events, record.eeg_t_s)
    return CopilotLift(record=record, labels=labels, sensors=np.asarray(record.sensors, np.float32),
                       events=lift_event_samples(record))


def load_copilot_lifts(root, participants: Sequence[int], *, series: Sequence[int] | None = None,
                       keys: Sequence[tuple] | None = None, use_emg: bool = False, settings=None,
                       progress: bool = True) -> list[CopilotLift]:
    """Read the copilot's lifts from a WAY-EEG-GAL folder (real or stand-in) through the shared layer.

    Parameters
    ----------
    root : path
    participants : sequence of int
    series : sequence of int, optional (default: all)
    keys : sequence of (participant, series, lift), optional
        Only these lifts (and only their series are read).
    use_emg : bool
        Also filter EMG (for an EEG+EMG decoder).
    settings : bci_data.preprocessing.FilterSettings, optional
    progress : bool
    """
    from bci_data.dataset import WayEegGal
    from bci_data.series import filter_series, lift_records, read_series
    from tqdm.auto import tqdm

    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset folder {root} does not exist")
    ds = WayEegGal(root)
    want = None if keys is None else {tuple(int(v) for v in k) for k in keys}
    jobs = []
    for p in participants:
        for s in (list(series) if series is not None else ds.series(int(p))):
            if want is None or any(k[0] == int(p) and k[1] == int(s) for k in want):
                jobs.append((int(p), int(s)))
    out = []
    for p, s in tqdm(jobs, desc="load lifts", unit="series", disable=not progress, dynamic_ncols=True):
        fs = filter_series(read_series(ds, p, s), use_emg=use_emg, settings=settings)
        out += [copilot_lift(r) for r in lift_records(fs) if want is None or r.key in want]
    return sorted(out, key=lambda lift: lift.key)


def recording_of_lifts(root, participant: int, series, lifts: Sequence[int] | None = None, *,
                       use_emg: bool = False, settings=None) -> CopilotLift:
    """What the copilot node sees on a replay of ``lifts``: the replayed span as one recording.

    The span (``bci_data.series.recording``: the series from the first lift's first owned sample to
    the last one's last, no sample twice) is filtered from its first sample, each stretch without a
    jump from its own first sample (a jump is a gap, where a streaming node starts again); row ``i``
    is stream sample ``i`` (samples a WS-only folder lacks are NaN rows); the events are the replay's;
    rows no lift owns are unlabelled.
    The result is gated like one long lift (``copilot_node.offline_gating.gate_lift``).

    Parameters
    ----------
    root : path or bci_data.dataset.WayEegGal
    participant : int
    series : int or sequence of int
    lifts : sequence of int, optional
        Consecutive lift numbers (default: the whole series).
    use_emg : bool
    settings : bci_data.preprocessing.FilterSettings, optional
    """
    from bci_data.dataset import WayEegGal
    from bci_data.preprocessing import preprocess_arrays
    from bci_data.series import recording

    ds = root if isinstance(root, WayEegGal) else WayEegGal(root)
    rec = recording(ds, int(participant), series, lifts)
    stream = rec.stream_samples()
    n = int(stream[-1]) + 1  # rows of the result = stream sample indices (missing samples are NaN)
    eeg = np.full((n, rec.eeg_uv.shape[1]), np.nan, np.float32)
    emg = np.full((n, rec.emg.shape[1]), np.nan, np.float32) if use_emg else None
    targets = np.full((n, 6), np.nan, np.float64)
    sensors = np.full((n, 3), np.nan, np.float32)
    labels = np.full(n, UNLABELLED, np.int8)
    r = int(round(rec.emg_rate_hz / rec.eeg_rate_hz))
    for row, k, first in rec.segments():
        e, m = preprocess_arrays(rec.eeg_uv[row:row + k], rec.eeg_rate_hz,
                                 rec.emg[r * row:r * (row + k)] if use_emg else None, rec.emg_rate_hz, settings)
        eeg[first:first + k] = e
        if use_emg:
            emg[first:first + k] = m
        targets[first:first + k] = rec.targets_m[row:row + k]
        sensors[first:first + k] = rec.sensors[row:row + k]
    for _key, row, k, events, t0 in rec.lift_rows:
        s0 = int(stream[row])
        labels[s0:s0 + k] = motion_state_labels(events, t0 + np.arange(k) / rec.eeg_rate_hz)
    events = [(e.sample_index, e.name) for e in rec.events]
    first_key = rec.lift_keys[0]
    record = LiftRecord(first_key[0], first_key[1], first_key[2], eeg, emg, targets, rec.eeg_names, rec.emg_names,
                        rec.eeg_rate_hz, rec.emg_rate_hz, series_start=0)
    return CopilotLift(record=record, labels=labels, sensors=sensors, events=events)
