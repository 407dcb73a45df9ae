"""A lab's own recordings, written for the tests: a few seconds of the stand-in's EEG (its first lift of
participant 1, series 1) as an XDF file (LabRecorder's layout: an EEG stream and a marker stream) and as
an EDF file (MNE's export), each with the lift's trial events under a lab's own marker texts, and the
channel maps that replay them."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from bci_data.dataset import EEG_CHANNELS, EEG_RATE_HZ, WayEegGal
from bci_data.series import recording
from bci_data.standin import default_dataset

#: the lab's marker texts for the trial events
LAB_MARKERS = {"trial_start": "Trial/Begin", "led_on": "Stim/LED on", "led_off": "Stim/LED off",
               "trial_end": "Trial/End"}


def standin_span(seconds: float | None = None):
    """(eeg_uv (n x 32), [(sample, event name)]) of the stand-in's lift 1 (participant 1, series 1),
    cut to ``seconds`` (the events that fall inside)."""
    rec = recording(WayEegGal(default_dataset()), 1, 1, [1])
    n = rec.n_samples if seconds is None else min(rec.n_samples, int(round(seconds * EEG_RATE_HZ)))
    events = [(int(e.sample_index), e.name) for e in rec.events if e.sample_index < n]
    return np.asarray(rec.eeg_uv[:n], np.float64), events


def write_lab_xdf(path, seconds: float | None = None, t0_s: float = 1000.0, rate_hz: float = EEG_RATE_HZ,
                  drop_channel: str | None = None) -> tuple[Path, list, np.ndarray]:
    """An XDF file of the span: stream 'LabAmp' (type EEG, microvolts) and 'LabMarkers' (type Markers).
    Returns (path, events, eeg_uv)."""
    from tests.eeg_source_node.xdf_writer import XdfStream, write_xdf

    eeg, events = standin_span(seconds)
    labels = list(EEG_CHANNELS)
    if drop_channel is not None:
        k = labels.index(drop_channel)
        labels.pop(k)
        eeg = np.delete(eeg, k, axis=1)
    t = t0_s + np.arange(eeg.shape[0]) / rate_hz
    streams = [XdfStream("LabAmp", "EEG", rate_hz, labels, t, eeg.astype(np.float32)),
               XdfStream("LabMarkers", "Markers", 0.0, ["marker"], np.array([t0_s + s / rate_hz for s, _ in events]),
                         [[LAB_MARKERS[name]] for _, name in events], channel_format="string", unit="")]
    return write_xdf(path, streams), events, eeg


def write_lab_edf(path, seconds: float | None = None) -> tuple[Path, list, np.ndarray]:
    """An EDF file of the span, its channels named 'EEG <name>', in volts as MNE writes them, with the
    events as annotations. Returns (path, events, eeg_uv)."""
    import mne

    eeg, events = standin_span(seconds)
    info = mne.create_info([f"EEG {c}" for c in EEG_CHANNELS], EEG_RATE_HZ, ch_types="eeg")
    raw = mne.io.RawArray(eeg.T * 1e-6, info, verbose="error")
    raw.set_annotations(mne.Annotations([s / EEG_RATE_HZ for s, _ in events], [0.0] * len(events),
                                        [LAB_MARKERS[name] for _, name in events]))
    mne.export.export_raw(str(path), raw, fmt="edf", overwrite=True, verbose="error")
    return Path(path), events, eeg


def write_channel_map(path, *, prefix: str = "", xdf: bool = False, unit: str | None = None) -> Path:
    """A channel map: each decoder input from the file's '<prefix><name>', the lab's marker texts."""
    d = {"participant": 3, "eeg": {"channels": {c: f"{prefix}{c}" for c in EEG_CHANNELS}},
         "events": {text: name for name, text in LAB_MARKERS.items()}}
    if unit is not None:
        d["eeg"]["unit"] = unit
    if xdf:
        d["xdf"] = {"eeg": {"name": "LabAmp"}, "markers": {"type": "Markers"}}
    Path(path).write_text(yaml.safe_dump(d, sort_keys=False))
    return Path(path)
