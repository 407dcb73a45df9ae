"""A lab's own recording as the replay plays it: XDF (pyxdf) or any format MNE reads (EDF, BDF,
BrainVision, FIF, ...), its channels mapped onto the decoder's inputs by a channel map (ROS-free).

:func:`read_recording_file` returns a :class:`bci_data.series.Recording`, which
``eeg_source_node.replay_plan.ReplayPlan`` plays exactly as a WAY-EEG-GAL span (same streams, pacing,
speeds and sample counters). It refuses, before anything is published, a file that cannot be read in
full (truncated or corrupt), whose channels cannot fill the decoder's inputs, or whose rate is not the
graph's (500 Hz EEG, 4 kHz EMG; no resampling is done): a :class:`RecordingError` naming the file, what
is missing and what was expected. Truncation is found by the file's own bookkeeping where the readers
pass over it: an XDF stream's footer (its sample count), an EDF/BDF header's count of data records;
other formats as their MNE reader finds it.

The channel map (YAML; every key optional)::

    participant: 7                 # reported on /trial/events (default 0)
    eeg:
      unit: V                      # unit of the values as read: V, mV, uV or nV (default: V for the
                                   # formats MNE reads, which gives volts; an XDF stream's channel unit
                                   # metadata, else uV)
      scale_to_uv: 1.0e6           # or the factor itself (overrides unit)
      channels:                    # decoder input -> the file's channel (absent: the same name)
        Fp1: "EEG Fp1-Ref"
        C3: "EEG C3-Ref"
    emg:                           # needed only by an EEG+EMG decoder (5 inputs at 4 kHz)
      unit: uV
      channels: {"Anterior Deltoid": "EMG1"}
    sensors:                       # optional: the copilot's sensors (N, N, m), else none are published
      channels: {grip_force_n: "GF", load_force_n: "LF", object_height_m: "H"}
      scale: {grip_force_n: 1.0}
    events:                        # annotation or marker text -> trial event (default: the names
      "LED on": led_on             # trial_start, led_on, led_off, trial_end themselves)
      "LED off": led_off
      "S  1": trial_start
      "S  2": trial_end
    xdf:                           # XDF only: which streams (by name and/or type)
      eeg: {type: EEG}
      emg: {name: MyEMG}
      markers: {type: Markers}

A recording has no kinematics: none are published (the run's report then has no accuracy against a
recorded hand). Each ``trial_start`` begins a lift (numbered 1, 2, ... on /trial/events).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from bci_common.graph import EVENT_CODES, EVENT_ORDER, SENSOR_CHANNELS
from bci_data.series import RecordedEvent, Recording

__all__ = ["RecordingError", "ChannelMap", "StreamMap", "load_channel_map", "read_recording_file",
           "XDF_SUFFIXES", "UNIT_TO_UV"]

XDF_SUFFIXES = (".xdf", ".xdfz")
#: factor from a unit to microvolts
UNIT_TO_UV = {"V": 1e6, "mV": 1e3, "uV": 1.0, "µV": 1.0, "μV": 1.0, "microvolts": 1.0, "nV": 1e-3}


class RecordingError(ValueError):
    """A recording the replay cannot play: the message names the file, what is wrong and what was expected."""

    def __init__(self, path, found: str, expected: str):
        self.path, self.found, self.expected = str(path), found, expected
        super().__init__(f"{self.path}: {found}; expected {expected}")


@dataclass
class StreamMap:
    """How one stream's inputs come from the file: decoder input -> file channel, and the scale."""

    channels: dict = field(default_factory=dict)
    unit: str | None = None
    scale_to_uv: float | None = None
    scale: dict = field(default_factory=dict)  # per channel (sensors)

    def source_name(self, name: str) -> str:
        return str(self.channels.get(name) or name)


@dataclass
class ChannelMap:
    """The parsed channel map (see the module docstring)."""

    eeg: StreamMap = field(default_factory=StreamMap)
    emg: StreamMap | None = None
    sensors: StreamMap | None = None
    events: dict = field(default_factory=lambda: {n: n for n in EVENT_CODES})
    xdf: dict = field(default_factory=dict)
    participant: int = 0
    path: str = "(default channel map)"


def load_channel_map(path: str | Path | None) -> ChannelMap:
    """Read a channel map YAML (None or '' = the defaults: the decoder's names, the events' own names).

    Raises
    ------
    RecordingError
        A file that does not exist or is not such a map, naming the key and what it should be.
    """
    if not path:
        return ChannelMap()
    path = Path(path)
    if not path.is_file():
        raise RecordingError(path, "the channel map does not exist", "a YAML file (see eeg_source_node's README)")
    try:
        d = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise RecordingError(path, f"not YAML ({e})", "a YAML channel map") from None
    if not isinstance(d, dict):
        raise RecordingError(path, f"holds a {type(d).__name__}", "a mapping with keys eeg, emg, sensors, events, xdf")
    unknown = sorted(set(d) - {"eeg", "emg", "sensors", "events", "xdf", "participant"})
    if unknown:
        raise RecordingError(path, f"unknown key(s) {unknown}", "keys among eeg, emg, sensors, events, xdf, participant")
    out = ChannelMap(path=str(path), participant=int(d.get("participant", 0) or 0), xdf=dict(d.get("xdf") or {}))
    out.eeg = _stream_map(path, "eeg", d.get("eeg")) or StreamMap()
    out.emg = _stream_map(path, "emg", d.get("emg"))
    out.sensors = _stream_map(path, "sensors", d.get("sensors"))
    if d.get("events") is not None:
        ev = d["events"]
        bad = {k: v for k, v in (ev.items() if isinstance(ev, dict) else []) if v not in EVENT_CODES}
        if not isinstance(ev, dict) or bad:
            raise RecordingError(path, f"events: {bad or ev!r}", f"a mapping of the file's event text to one of "
                                                                 f"{sorted(EVENT_CODES)}")
        out.events = {str(k): str(v) for k, v in ev.items()}
    return out


def _stream_map(path, key: str, d) -> StreamMap | None:
    if d is None:
        return None
    if not isinstance(d, dict) or not isinstance(d.get("channels", {}) or {}, dict):
        raise RecordingError(path, f"{key}: {d!r}", "a mapping with 'channels' (input: file channel) and 'unit'")
    unit = d.get("unit")
    if unit is not None and str(unit) not in UNIT_TO_UV:
        raise RecordingError(path, f"{key}.unit is {unit!r}", f"one of {sorted(UNIT_TO_UV)}")
    scale = d.get("scale_to_uv")
    return StreamMap(channels={str(k): str(v) for k, v in (d.get("channels") or {}).items()},
                     unit=None if unit is None else str(unit), scale_to_uv=None if scale is None else float(scale),
                     scale=dict(d.get("scale") or {}))


# ------------------------------------------------------------------------------------------------ reading
@dataclass
class _Stream:
    """A stream as read: samples (n x channels) with its channel names, rate (Hz), t0 (s) and units."""

    data: np.ndarray
    names: list
    rate_hz: float
    t0_s: float = 0.0
    units: list = field(default_factory=list)


def read_recording_file(path, channel_map: ChannelMap | None = None, *, eeg_channels: Sequence[str],
                        eeg_rate_hz: float, emg_channels: Sequence[str] = (), emg_rate_hz: float | None = None,
                        need_emg: bool = False) -> Recording:
    """The recording at ``path`` as a replay plays it, its channels mapped onto the decoder's inputs.

    Parameters
    ----------
    path : path
        XDF (``.xdf``, ``.xdfz``) or any file ``mne.io.read_raw`` reads.
    channel_map : ChannelMap, optional
    eeg_channels, emg_channels : sequence of str
        The decoder's inputs, in order (the checkpoint's).
    eeg_rate_hz, emg_rate_hz : float
        Hz the decoder was trained at; the file must have them.
    need_emg : bool
        Refuse a file without the EMG inputs (an EEG+EMG decoder); otherwise EMG is played when present.

    Raises
    ------
    RecordingError
    """
    path = Path(path)
    cmap = channel_map or ChannelMap()
    if not path.is_file():
        raise RecordingError(path, "the file does not exist", "an XDF, EDF, BDF, BrainVision (.vhdr) or FIF file")
    streams, events = (_read_xdf(path, cmap) if path.suffix.lower() in XDF_SUFFIXES else _read_mne(path, cmap))
    eeg = streams["eeg"]
    if eeg is None or eeg.data.shape[0] == 0:
        raise RecordingError(path, "no EEG samples", f"{len(eeg_channels)} EEG channels at {eeg_rate_hz:g} Hz")
    _check_rate(path, "EEG", eeg.rate_hz, eeg_rate_hz)
    eeg_uv = _pick(path, "EEG", eeg, cmap.eeg, eeg_channels, _default_unit(path))
    n = eeg_uv.shape[0]
    emg_uv = None
    emg_src = streams.get("emg") or (eeg if cmap.emg is not None else None)
    want_emg = need_emg or (cmap.emg is not None and emg_src is not None)
    if want_emg and emg_channels:
        if emg_src is None:
            raise RecordingError(path, "no EMG stream", f"{len(emg_channels)} EMG channels at {emg_rate_hz:g} Hz "
                                                        f"for an EEG+EMG decoder ({list(emg_channels)})")
        _check_rate(path, "EMG", emg_src.rate_hz, float(emg_rate_hz))
        emg_uv = _pick(path, "EMG", emg_src, cmap.emg or StreamMap(), emg_channels, _default_unit(path))
        emg_uv = _fit_emg(path, emg_uv, n, int(round(float(emg_rate_hz) / eeg_rate_hz)))
    sensors = None
    if cmap.sensors is not None:
        sensors = _pick(path, "sensors", eeg, cmap.sensors, SENSOR_CHANNELS, None, scale_is_uv=False)
    rec_events = _trial_events(events, cmap, eeg.t0_s, eeg_rate_hz, n)
    lifts = sorted({(e.participant, e.series, e.lift) for e in rec_events})
    return Recording(participant=cmap.participant, eeg_uv=eeg_uv, emg=emg_uv, kin=np.zeros((n, 0), np.float32),
                     targets_m=np.zeros((n, 0), np.float32), sensors=sensors, eeg_names=tuple(eeg_channels),
                     emg_names=tuple(emg_channels) if emg_uv is not None else (), kin_names=(),
                     eeg_rate_hz=float(eeg_rate_hz), emg_rate_hz=float(emg_rate_hz or 8 * eeg_rate_hz),
                     pieces=[(1, 0, 0, n, 0)], events=rec_events, lift_keys=lifts, lift_rows=[],
                     sources=[f"{path.name} ({n} samples, {n / eeg_rate_hz:.1f} s)"])


def _default_unit(path: Path) -> str:
    return "uV" if path.suffix.lower() in XDF_SUFFIXES else "V"


def _check_rate(path, what: str, got_hz: float, want_hz: float) -> None:
    if not abs(float(got_hz) - float(want_hz)) <= 1e-6 * float(want_hz):
        raise RecordingError(path, f"{what} sampled at {got_hz:g} Hz",
                             f"{want_hz:g} Hz, the decoder's checkpoint's rate (resample the file first)")


def _pick(path, what: str, s: _Stream, m: StreamMap, inputs: Sequence[str], default_unit: str | None,
          scale_is_uv: bool = True) -> np.ndarray:
    """The stream's columns feeding ``inputs``, in order, scaled (to uV for EEG/EMG)."""
    index = {name: k for k, name in enumerate(s.names)}
    missing = [(i, m.source_name(i)) for i in inputs if m.source_name(i) not in index]
    if missing:
        shown = ", ".join(f"{i!r}" + (f" (file channel {src!r})" if src != i else "") for i, src in missing[:8])
        raise RecordingError(path, f"{what}: {len(missing)} of the decoder's {len(inputs)} inputs are not in the "
                                   f"file: {shown}{' ...' if len(missing) > 8 else ''}",
                             f"the file's channels (it has {s.names[:40]}) to hold them, or a channel map "
                             f"naming the file channel of each input")
    cols = [index[m.source_name(i)] for i in inputs]
    data = np.asarray(s.data[:, cols], np.float64)
    if scale_is_uv:
        if m.scale_to_uv is not None:
            factor = np.full(len(cols), m.scale_to_uv)
        elif m.unit is not None:
            factor = np.full(len(cols), UNIT_TO_UV[m.unit])
        else:
            units = [s.units[c] if c < len(s.units) and s.units[c] in UNIT_TO_UV else default_unit for c in cols]
            factor = np.array([UNIT_TO_UV[u or "uV"] for u in units])
    else:
        factor = np.array([float(m.scale.get(i, 1.0)) for i in inputs])
    return (data * factor).astype(np.float32)


def _fit_emg(path, emg: np.ndarray, n_eeg: int, ratio: int) -> np.ndarray:
    """EMG of exactly ``ratio`` x the EEG samples (a trailing partial EEG sample's EMG dropped)."""
    if emg.shape[0] < ratio * n_eeg:
        raise RecordingError(path, f"EMG holds {emg.shape[0]} samples", f"at least {ratio} x {n_eeg} (the EEG's)")
    return emg[:ratio * n_eeg]


def _trial_events(events: list, cmap: ChannelMap, t0_s: float, rate_hz: float, n: int) -> list[RecordedEvent]:
    """(time s, text) -> RecordedEvents on the EEG's sample clock; a trial_start begins the next lift."""
    mapped = []
    for t_s, text in events:
        name = cmap.events.get(str(text).strip())
        if name is None:
            continue
        smp = int(round((float(t_s) - t0_s) * rate_hz))
        if 0 <= smp < n:
            mapped.append((smp, EVENT_ORDER[name], name))
    mapped.sort()
    out, lift = [], 0
    for smp, _, name in mapped:
        if name == "trial_start" or lift == 0:
            lift += 1
        out.append(RecordedEvent(name, smp, cmap.participant, 1, lift, 0, float("nan"), 0))
    return out


def _check_edf_complete(path: Path) -> None:
    """An EDF/BDF file must hold the data records its header declares: MNE reads a truncated one up to where
    it ends (a warning at most)."""
    width = 3 if path.suffix.lower() == ".bdf" else 2  # bytes per sample
    with open(path, "rb") as f:
        head = f.read(256)
        try:
            header_bytes, n_records, n_signals = int(head[184:192]), int(head[236:244]), int(head[252:256])
        except ValueError:
            raise RecordingError(path, "its header is not an EDF/BDF header", "a complete EDF or BDF file") from None
        f.seek(256 + n_signals * 216)  # label 16, transducer 80, unit 8, 4 x min/max 8, prefilter 80
        per_record = [int(f.read(8)) for _ in range(n_signals)]
    want = header_bytes + max(0, n_records) * sum(per_record) * width
    have = path.stat().st_size
    if have < want:
        raise RecordingError(path, f"the file is truncated: {have} bytes, its header declares {n_records} data "
                                   f"records ({want} bytes)", "a complete EDF or BDF file")


def _read_mne(path: Path, cmap: ChannelMap):
    import mne

    if path.suffix.lower() in (".edf", ".bdf"):
        _check_edf_complete(path)
    try:
        raw = mne.io.read_raw(str(path), preload=True, verbose="error")
    except Exception as e:
        raise RecordingError(path, f"cannot be read ({type(e).__name__}: {e})",
                             "a complete file of a format MNE reads (EDF, BDF, BrainVision .vhdr, FIF, ...)") from None
    data = raw.get_data().T  # volts for EEG/EMG channels (MNE's SI units)
    stream = _Stream(data, list(raw.ch_names), float(raw.info["sfreq"]), 0.0)
    # onsets are relative to orig_time (the measurement date, where the data start at first_time), or to the
    # first sample when orig_time is None
    offset_s = raw.first_time if raw.annotations.orig_time is not None else 0.0
    events = [(float(a["onset"]) - offset_s, a["description"]) for a in raw.annotations]
    return {"eeg": stream, "emg": None}, events


def _read_xdf(path: Path, cmap: ChannelMap):
    import pyxdf

    try:
        streams, _ = pyxdf.load_xdf(str(path), synchronize_clocks=True, dejitter_timestamps=False, verbose=False)
    except Exception as e:
        raise RecordingError(path, f"cannot be read as XDF ({type(e).__name__}: {e})", "a complete XDF file") from None
    sel = cmap.xdf or {}
    eeg = _xdf_stream(path, streams, sel.get("eeg") or {"type": "EEG"}, "EEG")
    emg = _xdf_stream(path, streams, sel["emg"], "EMG") if sel.get("emg") else None
    markers = _xdf_stream(path, streams, sel.get("markers") or {"type": "Markers"}, "markers", required=False)
    for s in (eeg, emg, markers):
        if s is not None:
            _check_xdf_complete(path, s)
    out = {"eeg": _xdf_signal(path, eeg), "emg": _xdf_signal(path, emg) if emg is not None else None}
    events = []
    if markers is not None:
        for t, value in zip(markers["time_stamps"], markers["time_series"]):
            events.append((float(t), value[0] if isinstance(value, (list, tuple, np.ndarray)) else value))
    return out, events


def _xdf_stream(path, streams, want: dict, what: str, required: bool = True):
    def info(s, key):
        v = s["info"].get(key, [""])
        return v[0] if isinstance(v, list) and v else v

    hits = [s for s in streams if all(str(info(s, k)) == str(v) for k, v in want.items())]
    if not hits:
        if not required:
            return None
        have = [(info(s, "name"), info(s, "type")) for s in streams]
        raise RecordingError(path, f"no {what} stream with {want} (streams: {have})",
                             f"an XDF stream matching {want} (set xdf.{what.lower()} in the channel map)")
    return hits[0]


def _check_xdf_complete(path, s) -> None:
    """A stream's footer (written when the recording ends) must be there and count the samples read: pyxdf
    reads a truncated file up to where it ends, without saying so."""
    name = s["info"]["name"][0]
    footer = s.get("footer") or {}
    info = footer.get("info") or {}
    if not info:
        raise RecordingError(path, f"stream {name!r} has no footer: the file is truncated (or its recording did not "
                                   f"end)", "a complete XDF file, as LabRecorder writes it when the recording stops")
    try:
        declared = int(info["sample_count"][0])
    except (KeyError, IndexError, ValueError, TypeError):
        return
    got = len(s["time_stamps"])
    if got != declared:
        raise RecordingError(path, f"stream {name!r} holds {got} samples, its footer counts {declared}: the file is "
                                   f"truncated or corrupt", "a complete XDF file")


def _xdf_signal(path, s) -> _Stream:
    info = s["info"]
    rate = float(info["nominal_srate"][0])
    data = np.asarray(s["time_series"], np.float64)
    n_ch = int(info["channel_count"][0])
    if data.ndim != 2 or data.shape[1] != n_ch:
        raise RecordingError(path, f"stream {info['name'][0]!r} holds data of shape {data.shape}",
                             f"(n_samples, {n_ch}) as its header declares")
    names, units = [], []
    try:
        for ch in info["desc"][0]["channels"][0]["channel"]:
            names.append(str(ch.get("label", [""])[0]))
            units.append(str(ch.get("unit", [""])[0]) if ch.get("unit") else "")
    except (KeyError, IndexError, TypeError):
        names = []
    if len(names) != n_ch:
        names = [f"ch{k + 1}" for k in range(n_ch)]
        units = []
    t = np.asarray(s["time_stamps"], np.float64)
    return _Stream(data, names, rate, float(t[0]) if t.size else 0.0, units)
