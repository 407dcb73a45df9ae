"""The continuous series below the decoder and the copilot: each sample owned by one lift (ROS-free).

What an amplifier delivers is the continuous series (``HS_Px_Sy.mat``); the lifts' windows
(``WS_Px_Sy.mat``) are cut from it, and in the weight series consecutive windows overlap (see
``docs/way-eeg-gal.md``, "Where a window sits in the series"). This module holds the layer
"lifts -> continuously filtered series -> samples owned by one lift" that training, evaluation and
the replay share:

* :func:`read_series` reads one series as a :class:`RawSeries`: the HS file when the folder has it,
  otherwise the WS windows merged on the series clock (window ``k`` is the series samples from
  ``Lift.window_start_sample``; where two windows overlap they hold the same samples, which appear
  once; where none lies, the series has no samples and :attr:`RawSeries.covered` is False).
* :func:`sample_owners` gives every sample to at most one lift: lift ``k`` owns the samples of its
  window from :data:`OWNERSHIP_LEAD_S` (0.8 s) before its LED-on on, up to where lift ``k + 1``'s
  ownership starts; a sample in only one window belongs to that window's lift.
* :func:`filter_series` runs :mod:`bci_data.preprocessing`'s causal filters over the series from its
  first sample (each covered stretch from its own first sample), exactly what a node filtering the
  replayed stream sees, and :func:`lift_records` cuts each lift's owned samples out of it
  afterwards: a :class:`LiftRecord` per lift, disjoint from every other lift's.
* :func:`recording` is the stretch of one or more series a replay streams for a selection of lifts
  (a contiguous span, no sample twice), with its trial events on the series clock, and
  :func:`expected_window_count` the decoder windows such a replay yields.

Windows are cut afterwards, inside one lift's owned samples, on the series' absolute sample index
(``bci_data.windows``); the split by lift (``bci_data.split``) therefore never puts a sample, as
input or as target, into two sets.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from bci_data.preprocessing import FilterSettings, preprocess_arrays

__all__ = ["OWNERSHIP_LEAD_S", "LiftSpan", "RawSeries", "FilteredSeries", "LiftRecord", "read_series",
           "sample_owners", "owned_spans", "filter_series", "lift_records", "load_series", "load_lifts",
           "lift_event_samples", "RecordedEvent", "Recording", "recording", "expected_window_count",
           "TARGET_COLUMNS", "SENSOR_CHANNELS"]

#: Lift k's ownership starts this long before its LED-on (s): the cue and the reach stay with their lift.
OWNERSHIP_LEAD_S = 0.8
#: Kinematic columns of the decoding targets: index then thumb positions (m).
TARGET_COLUMNS = ("Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3")
#: The copilot's external sensors, in order.
SENSOR_CHANNELS = ("grip_force_n", "load_force_n", "object_height_m")


@dataclass(frozen=True)
class LiftSpan:
    """Where one lift lies in its series (sample indices of the series at the EEG rate).

    Attributes
    ----------
    participant, series, lift : int
    window_start, window_end : int
        The lift's window: series samples ``window_start .. window_end - 1``.
    led_on_sample : int
        Series sample of the LED-on cue (``round(trial_start_time * rate)``).
    owned_start, owned_end : int
        The samples this lift owns (``owned_start == owned_end``: none).
    weight_id, surface_id : int
    weight_kg : float
    """

    participant: int
    series: int
    lift: int
    window_start: int
    window_end: int
    led_on_sample: int
    owned_start: int = 0
    owned_end: int = 0
    weight_id: int = 0
    weight_kg: float = math.nan
    surface_id: int = 0

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.participant, self.series, self.lift)

    @property
    def n_owned(self) -> int:
        return max(0, self.owned_end - self.owned_start)


def sample_owners(window_starts: Sequence[int], window_ends: Sequence[int], led_on_samples: Sequence[int],
                  n_samples: int, *, lead_samples: int) -> np.ndarray:
    """The lift owning each sample of a series (position in the given lifts), -1 for none.

    Lifts are taken in the order given (the series' order). Lift ``k`` takes the samples of its window
    from ``led_on_samples[k] - lead_samples`` on, and the samples of its window nobody holds yet; so
    where windows ``k`` and ``k + 1`` overlap, the boundary lies ``lead_samples`` before lift
    ``k + 1``'s LED-on, and a sample in one window only belongs to that window's lift.

    Parameters
    ----------
    window_starts, window_ends : sequence of int
        Each lift's window, ``[start, end)`` in series samples.
    led_on_samples : sequence of int
        Each lift's LED-on, series samples.
    n_samples : int
        Samples in the series.
    lead_samples : int
        Ownership starts this many samples before LED-on (>= 0).

    Returns
    -------
    ndarray int64 (n_samples,)
    """
    a = np.asarray(window_starts, np.int64)
    b = np.asarray(window_ends, np.int64)
    on = np.asarray(led_on_samples, np.int64)
    if not (a.shape == b.shape == on.shape) or a.ndim != 1:
        raise ValueError(f"window_starts, window_ends and led_on_samples must be 1-D of one length, got "
                         f"{a.shape}, {b.shape}, {on.shape}")
    if np.any(b < a):
        k = int(np.flatnonzero(b < a)[0])
        raise ValueError(f"lift at position {k}: window end {int(b[k])} before its start {int(a[k])}")
    if int(lead_samples) < 0:
        raise ValueError(f"lead_samples must be >= 0, got {lead_samples!r}")
    owner = np.full(int(n_samples), -1, np.int64)
    for k in range(a.size):
        lo, hi = max(0, int(a[k])), min(int(n_samples), int(b[k]))
        if hi <= lo:
            continue
        seg = owner[lo:hi]
        rows = np.arange(lo, hi)
        seg[(seg < 0) | (rows >= on[k] - int(lead_samples))] = k
    return owner


def owned_spans(owner: np.ndarray, n_lifts: int) -> list[tuple[int, int]]:
    """``[start, end)`` of each lift's owned samples (its first contiguous run; ``(0, 0)`` for none)."""
    owner = np.asarray(owner)
    out = []
    for k in range(n_lifts):
        rows = np.flatnonzero(owner == k)
        if rows.size == 0:
            out.append((0, 0))
            continue
        breaks = np.flatnonzero(np.diff(rows) != 1)
        end = rows[breaks[0]] + 1 if breaks.size else rows[-1] + 1
        out.append((int(rows[0]), int(end)))
    return out


# ---------------------------------------------------------------------------------------------------
# Raw series
# ---------------------------------------------------------------------------------------------------
@dataclass
class RawSeries:
    """One series as recorded, from series sample 0 (SI units, as :mod:`bci_data.dataset` gives them).

    Attributes
    ----------
    participant, series : int
    eeg_uv : float32 (n, 32);  emg : float32 (m, 5) at ``emg_rate_hz`` (m = ratio x n) or None
    kin : float64 (n, K), columns ``kin_names`` (positions in m)
    targets_m : float64 (n, 6) index then thumb;  sensors : float32 (n, 3) in :data:`SENSOR_CHANNELS` order
    covered : bool (n,)
        Samples the files hold (all True for an HS file; WS-only: the union of the windows).
    lifts : list of LiftSpan
        In series order, with their owned samples.
    lift_objects : list of bci_data.dataset.Lift
        The WS windows (event times, metadata), same order as ``lifts``.
    source : str
        'HS <path>' or 'WS <path>' (windows merged).
    """

    participant: int
    series: int
    eeg_uv: np.ndarray
    eeg_names: tuple
    emg: np.ndarray | None
    emg_names: tuple
    kin: np.ndarray
    kin_names: tuple
    targets_m: np.ndarray
    sensors: np.ndarray
    eeg_rate_hz: float
    emg_rate_hz: float
    covered: np.ndarray
    lifts: list
    lift_objects: list
    source: str

    @property
    def n_samples(self) -> int:
        return int(self.eeg_uv.shape[0])

    @property
    def emg_per_eeg(self) -> int:
        return int(round(self.emg_rate_hz / self.eeg_rate_hz))

    def segments(self) -> list[tuple[int, int]]:
        """``[start, end)`` of each stretch of covered samples."""
        return _runs(self.covered)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.asarray(mask, bool).astype(np.int8)
    d = np.diff(np.r_[0, m, 0])
    return [(int(a), int(b)) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def _lift_spans(lifts: Sequence, n_samples: int, rate_hz: float) -> list[LiftSpan]:
    starts = [int(lift.window_start_sample) for lift in lifts]
    ends = [s + int(lift.n_samples) for s, lift in zip(starts, lifts)]
    on = [int(round(float(lift.led_on_series_s) * rate_hz)) for lift in lifts]
    owner = sample_owners(starts, ends, on, n_samples, lead_samples=int(round(OWNERSHIP_LEAD_S * rate_hz)))
    spans = owned_spans(owner, len(lifts))
    return [LiftSpan(int(lift.participant), int(lift.series), int(lift.lift), s, e, o, a, b, int(lift.weight_id),
                     float(lift.weight_kg), int(lift.surface_id))
            for lift, s, e, o, (a, b) in zip(lifts, starts, ends, on, spans)]


def _sensor_columns(obj) -> np.ndarray:
    return np.column_stack([np.asarray(obj.grip_force_n, np.float32), np.asarray(obj.load_force_n, np.float32),
                            np.asarray(obj.object_height_m, np.float32)])


def read_series(ds, participant: int, series: int, *, use_hs: bool | None = None) -> RawSeries:
    """Read one series of a :class:`bci_data.dataset.WayEegGal` folder as a continuous recording.

    Parameters
    ----------
    ds : bci_data.dataset.WayEegGal
    participant, series : int
    use_hs : bool, optional
        True: the HS file (an error if there is none); False: the WS windows merged on the series
        clock; None (default): HS when the folder has it.

    Raises
    ------
    bci_data.dataset.DatasetError
        A missing file, or WS windows that disagree with each other (or with the HS file) where they
        should hold the same samples.
    """
    from bci_data.dataset import DatasetError

    lifts = sorted(ds.load_series(participant, series).lifts, key=lambda lift: int(lift.window_start_sample))
    if not lifts:
        raise DatasetError(ds.ws_path(participant, series), "ws.win", "no windows", "at least one lift")
    first = lifts[0]
    rate = float(first.eeg_rate_hz)
    r = int(round(float(first.emg_rate_hz) / rate))
    hs_here = ds.has_hs(participant, series)
    if use_hs is None:
        use_hs = hs_here
    if use_hs:
        hs = ds.load_hs(participant, series)
        if hs.kin is None:
            raise DatasetError(hs.source, "hs.kin", "no kinematics", "a series with kinematics (not ST)")
        n = int(hs.n_samples)
        end = max(int(lift.window_start_sample) + int(lift.n_samples) for lift in lifts)
        if end > n or int(first.window_start_sample) < 0:
            raise DatasetError(hs.source, "hs.eeg.sig", f"{n} samples",
                               f"the windows of {ds.ws_path(participant, series).name} inside it "
                               f"(they reach sample {end})")
        return RawSeries(int(participant), int(series), np.asarray(hs.eeg_uv, np.float32), tuple(hs.eeg_names),
                         None if hs.emg is None else np.asarray(hs.emg, np.float32), tuple(hs.emg_names),
                         np.asarray(hs.kin, np.float64), tuple(hs.kin_names),
                         np.asarray(hs.targets_m, np.float64), _sensor_columns(hs), float(hs.eeg_rate_hz),
                         float(hs.emg_rate_hz), np.ones(n, bool), _lift_spans(lifts, n, rate), lifts,
                         f"HS {hs.source}")
    # WS only: the windows merged on the series clock
    n = max(int(lift.window_start_sample) + int(lift.n_samples) for lift in lifts)
    if int(first.window_start_sample) < 0:
        raise DatasetError(first.source, f"ws.win({first.lift}).trial_start_time",
                           f"window start sample {first.window_start_sample}", "a window inside the series")
    eeg = np.full((n, len(first.eeg_names)), np.nan, np.float32)
    emg = np.full((n * r, len(first.emg_names)), np.nan, np.float32)
    kin = np.full((n, len(first.kin_names)), np.nan, np.float64)
    tgt = np.full((n, 6), np.nan, np.float64)
    sens = np.full((n, 3), np.nan, np.float32)
    covered = np.zeros(n, bool)
    for lift in lifts:
        a = int(lift.window_start_sample)
        b = a + int(lift.n_samples)
        le = np.asarray(lift.eeg_uv, np.float32)
        both = covered[a:b]
        if both.any():
            prev = eeg[a:b][both]
            if not np.array_equal(prev, le[both], equal_nan=True):
                raise DatasetError(lift.source, f"ws.win({lift.lift}).eeg",
                                   "samples that differ from the overlapping window before it",
                                   "overlapping windows holding the same series samples")
        eeg[a:b] = le
        m = np.asarray(lift.emg, np.float32)[: r * int(lift.n_samples)]
        emg[r * a: r * a + m.shape[0]] = m
        kin[a:b] = np.asarray(lift.kin, np.float64)
        tgt[a:b] = np.asarray(lift.targets_m, np.float64)
        sens[a:b] = _sensor_columns(lift)
        covered[a:b] = True
    return RawSeries(int(participant), int(series), eeg, tuple(first.eeg_names), emg, tuple(first.emg_names),
                     kin, tuple(first.kin_names), tgt, sens, rate, float(first.emg_rate_hz), covered,
                     _lift_spans(lifts, n, rate), lifts, f"WS {first.source}")


# ---------------------------------------------------------------------------------------------------
# Filtered series and the lifts' records
# ---------------------------------------------------------------------------------------------------
@dataclass
class FilteredSeries:
    """A series through the causal filters, from its first sample (each covered stretch from its own).

    ``eeg`` (n, C) uV and ``emg`` (n, C_emg) at the EEG rate (or None); uncovered samples are NaN.
    """

    raw: RawSeries
    eeg: np.ndarray
    emg: np.ndarray | None
    settings: FilterSettings

    participant = property(lambda self: self.raw.participant)
    series = property(lambda self: self.raw.series)
    lifts = property(lambda self: self.raw.lifts)
    n_samples = property(lambda self: self.raw.n_samples)


def filter_series(raw: RawSeries, *, use_emg: bool = True, settings: FilterSettings | None = None
                  ) -> FilteredSeries:
    """Filter a series as a streaming node filters it (see :mod:`bci_data.preprocessing`)."""
    settings = settings or FilterSettings()
    n = raw.n_samples
    eeg = np.full((n, raw.eeg_uv.shape[1]), np.nan, np.float32)
    emg = None
    if use_emg:
        if raw.emg is None:
            raise ValueError(f"{raw.source}: the series has no EMG; load it with use_emg=False")
        emg = np.full((n, raw.emg.shape[1]), np.nan, np.float32)
    r = raw.emg_per_eeg
    for a, b in raw.segments():
        e, m = preprocess_arrays(raw.eeg_uv[a:b], raw.eeg_rate_hz, None if emg is None else raw.emg[r * a:r * b],
                                 raw.emg_rate_hz, settings)
        eeg[a:b] = e
        if emg is not None:
            emg[a:b] = m
    return FilteredSeries(raw, eeg, emg, settings)


@dataclass
class LiftRecord:
    """One lift's owned samples of the continuously filtered series.

    Attributes
    ----------
    participant, series, lift : int
    eeg : float32 (n, C) filtered EEG, uV;  emg : float32 (n, C_emg) at the EEG rate, or None
    targets_m : float64 (n, 6) index then thumb positions, m
    eeg_names, emg_names : tuple of str;  eeg_rate_hz, emg_rate_hz : float
    series_start : int
        Series sample of row 0 (the windows' schedule runs on the series' sample index).
    eeg_t_s : float64 (n,)
        Window time of each row (s; LED-on = 2.0), for the lift's event times.
    events : bci_data.dataset.LiftEvents or None
    sensors : float32 (n, 3) grip force (N), load force (N), object height (m), or None
    span : LiftSpan or None
    """

    participant: int
    series: int
    lift: int
    eeg: np.ndarray
    emg: np.ndarray | None
    targets_m: np.ndarray
    eeg_names: tuple
    emg_names: tuple
    eeg_rate_hz: float
    emg_rate_hz: float
    series_start: int = 0
    eeg_t_s: np.ndarray | None = None
    events: object = None
    sensors: np.ndarray | None = None
    span: LiftSpan | None = None

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.participant, self.series, self.lift)

    @property
    def n_samples(self) -> int:
        return int(self.eeg.shape[0])

    @property
    def series_samples(self) -> np.ndarray:
        """Series sample index of each row."""
        return self.series_start + np.arange(self.n_samples)


def lift_records(fs: FilteredSeries) -> list[LiftRecord]:
    """Each lift's owned samples of a filtered series, in series order (lifts owning none left out)."""
    raw = fs.raw
    out = []
    for span, lift in zip(raw.lifts, raw.lift_objects):
        a, b = span.owned_start, span.owned_end
        if b <= a:
            continue
        off = a - span.window_start
        t = np.asarray(lift.eeg_t_s, np.float64)
        t0 = float(t[0]) if t.size else 0.0
        eeg_t = t0 + (off + np.arange(b - a)) / raw.eeg_rate_hz
        out.append(LiftRecord(span.participant, span.series, span.lift, fs.eeg[a:b],
                              None if fs.emg is None else fs.emg[a:b], raw.targets_m[a:b], raw.eeg_names,
                              raw.emg_names, raw.eeg_rate_hz, raw.emg_rate_hz, series_start=a, eeg_t_s=eeg_t,
                              events=lift.events, sensors=raw.sensors[a:b], span=span))
    return out


def load_series(root, participants: Sequence[int], *, series: Sequence[int] | None = None, use_emg: bool = True,
                settings: FilterSettings | None = None, progress: bool = True) -> list[FilteredSeries]:
    """Read and filter every series of `participants` (all series, or `series`) from a WAY-EEG-GAL folder."""
    from bci_data.dataset import WayEegGal

    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset folder {root} does not exist")
    participants = [int(p) for p in participants]
    if not participants:
        raise ValueError("participants must name at least one participant")
    ds = WayEegGal(root)
    jobs = [(p, int(s)) for p in participants for s in (list(series) if series is not None else ds.series(p))]
    out = []
    bar = _tqdm(total=len(jobs), desc="load+filter", unit="series", disable=not progress)
    for p, s in jobs:
        out.append(filter_series(read_series(ds, p, s), use_emg=use_emg, settings=settings))
        bar.update(1)
    bar.close()
    return out


def load_lifts(root, participants: Sequence[int], *, series: Sequence[int] | None = None, use_emg: bool = True,
               settings: FilterSettings | None = None, progress: bool = True) -> list[LiftRecord]:
    """Each lift's owned samples of the continuously filtered series, ordered by participant, series, lift.

    Parameters
    ----------
    root : path
        Dataset folder holding P1/, P2/, ... (real data or the stand-in).
    participants : sequence of int
    series : sequence of int, optional
        Series to read (default: all present for each participant).
    use_emg : bool
        Also filter the EMG (default True; EEG-only models ignore it).
    settings : FilterSettings, optional
    progress : bool
        Show a progress bar.
    """
    recs = [r for fs in load_series(root, participants, series=series, use_emg=use_emg, settings=settings,
                                    progress=progress) for r in lift_records(fs)]
    return sorted(recs, key=lambda r: r.key)


def _tqdm(**kw):
    from tqdm.auto import tqdm

    return tqdm(dynamic_ncols=True, mininterval=0.5, **kw)


# ---------------------------------------------------------------------------------------------------
# Events of a lift, on the series clock
# ---------------------------------------------------------------------------------------------------
EVENT_ORDER = {"trial_start": 0, "led_on": 1, "led_off": 2, "trial_end": 3}


def lift_event_samples(span: LiftSpan, events, rate_hz: float) -> list[tuple[int, str]]:
    """The task events of one lift at series sample indices, in order.

    trial_start at the lift's first owned sample, trial_end at its last; LED on at its series sample
    (``round(trial_start_time * rate)``) and LED off ``(LEDoff - LEDon)`` of window time after it,
    clipped into the owned samples; an unknown (NaN) LED-off is left out. Owned samples of two lifts
    never interleave, so neither do their events.

    Parameters
    ----------
    span : LiftSpan
    events : bci_data.dataset.LiftEvents
        The lift's event times (window time).
    rate_hz : float
    """
    a, b = span.owned_start, span.owned_end
    if b <= a:
        return []
    ev = [(a, "trial_start"), (min(max(span.led_on_sample, a), b - 1), "led_on")]
    on_w, off_w = float(events.led_on_s), float(events.led_off_s)
    if math.isfinite(off_w):
        s = span.led_on_sample + int(round((off_w - (on_w if math.isfinite(on_w) else 2.0)) * float(rate_hz)))
        ev.append((min(max(s, a), b - 1), "led_off"))
    ev.append((b - 1, "trial_end"))
    ev.sort(key=lambda e: (e[0], EVENT_ORDER[e[1]]))
    return ev


# ---------------------------------------------------------------------------------------------------
# What a replay streams
# ---------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordedEvent:
    """A trial event of a recording: name, stream sample index (EEG rate) and the lift's facts."""

    name: str
    sample_index: int
    participant: int
    series: int
    lift: int
    weight_id: int
    weight_kg: float
    surface_id: int


@dataclass
class Recording:
    """The samples a replay of a selection streams: one or more series spans laid end to end.

    Attributes
    ----------
    eeg_uv, kin, sensors, targets_m : (n, ...) rows in stream order;  emg : (ratio x n, C_emg)
    pieces : list of (series, series_start, row_start, n_rows, stream_first_sample)
        Where each contiguous run of rows comes from and the stream index of its first row. Runs
        follow each other without a jump, except where a WS-only folder has no samples between two
        windows: there the stream index jumps by the missing samples (a gap, as a receiver sees one).
    events : list of RecordedEvent, in stream order
    lift_keys : list of (participant, series, lift) whose owned samples the recording holds
    lift_rows : list of (key, row_start, n_rows, LiftEvents, window time of the first row in s)
        The rows each lift owns, with its event times (for per-sample labels)
    """

    participant: int
    eeg_uv: np.ndarray
    emg: np.ndarray | None
    kin: np.ndarray
    targets_m: np.ndarray
    sensors: np.ndarray
    eeg_names: tuple
    emg_names: tuple
    kin_names: tuple
    eeg_rate_hz: float
    emg_rate_hz: float
    pieces: list
    events: list
    lift_keys: list
    lift_rows: list = field(default_factory=list)
    sources: list = field(default_factory=list)

    @property
    def n_samples(self) -> int:
        return int(self.eeg_uv.shape[0])

    def stream_samples(self) -> np.ndarray:
        """Stream index of each row."""
        out = np.zeros(self.n_samples, np.int64)
        for _, _, row, n, first in self.pieces:
            out[row:row + n] = first + np.arange(n)
        return out

    def segments(self) -> list[tuple[int, int, int]]:
        """(row_start, n_rows, stream_first_sample) of each stretch without a jump in the stream index."""
        out: list[list[int]] = []
        for _, _, row, n, first in self.pieces:
            if out and out[-1][2] + out[-1][1] == first and out[-1][0] + out[-1][1] == row:
                out[-1][1] += n
            else:
                out.append([row, n, first])
        return [tuple(x) for x in out]


def _span_of(raw: RawSeries, lift_numbers: Sequence[int] | None) -> tuple[int, int, list]:
    from bci_data.dataset import DatasetError

    spans = [s for s in raw.lifts if s.n_owned > 0]
    if not lift_numbers:
        return 0, raw.n_samples, spans
    by_lift = {s.lift: s for s in raw.lifts}
    wanted = [int(x) for x in lift_numbers]
    missing = [k for k in wanted if k not in by_lift]
    if missing:
        raise DatasetError(raw.source.split(" ", 1)[-1], f"ws.win({missing[0]})",
                           f"lift {missing[0]} not in series {raw.series} (lifts {min(by_lift)}..{max(by_lift)})",
                           f"a lift number in {min(by_lift)}..{max(by_lift)}")
    order = [s.lift for s in raw.lifts]
    pos = sorted(order.index(k) for k in wanted)
    if pos != list(range(pos[0], pos[0] + len(pos))) or len(set(wanted)) != len(wanted):
        raise ValueError(f"lifts {wanted} of series {raw.series} are not consecutive: a replay plays a "
                         f"contiguous span of the series, e.g. lifts {order[pos[0]]}..{order[pos[-1]]}")
    sel = [raw.lifts[i] for i in pos if raw.lifts[i].n_owned > 0]
    if not sel:
        raise ValueError(f"lifts {wanted} of series {raw.series} own no samples")
    return sel[0].owned_start, sel[-1].owned_end, sel


def recording(ds, participant: int, series: int | Iterable[int], lifts: Sequence[int] | None = None, *,
              use_hs: bool | None = None) -> Recording:
    """The stretch of the continuous series that a replay of ``lifts`` streams.

    Parameters
    ----------
    ds : bci_data.dataset.WayEegGal
    participant : int
    series : int or iterable of int
        Series played one after the other.
    lifts : sequence of int, optional
        Consecutive lift numbers of each series; the replay streams the series from the first one's
        first owned sample to the last one's last (rest between lifts included, no sample twice).
        None or empty: the whole series, from its first sample to its last.
    use_hs : bool, optional
        See :func:`read_series`.

    Raises
    ------
    ValueError, bci_data.dataset.DatasetError
        Unknown lifts or series, or lifts that are not consecutive.
    """
    series_list = [int(series)] if isinstance(series, (int, np.integer)) else [int(s) for s in series]
    if not series_list:
        raise ValueError("series is empty: give at least one series")
    parts = []
    for s in series_list:
        raw = read_series(ds, int(participant), s, use_hs=use_hs)
        a, b, sel = _span_of(raw, lifts)
        parts.append((raw, a, b, sel))
    first = parts[0][0]
    for raw, *_ in parts[1:]:
        for attr in ("eeg_names", "emg_names", "kin_names", "eeg_rate_hz", "emg_rate_hz"):
            if getattr(raw, attr) != getattr(first, attr):
                raise ValueError(f"series {raw.series} differs from series {first.series} in {attr}: "
                                 f"{getattr(raw, attr)} against {getattr(first, attr)}")
    r = first.emg_per_eeg
    eeg, emg, kin, tgt, sens, pieces, events, keys, lift_rows = [], [], [], [], [], [], [], [], []
    row = 0
    stream = 0
    for raw, a, b, sel in parts:
        runs = [(max(x, a), min(y, b)) for x, y in raw.segments() if min(y, b) > max(x, a)]
        for x, y in runs:
            if pieces and pieces[-1][0] == raw.series:
                stream += x - (pieces[-1][1] + pieces[-1][3])  # samples missing between two WS windows
            pieces.append((raw.series, x, row, y - x, stream))
            eeg.append(raw.eeg_uv[x:y])
            kin.append(raw.kin[x:y])
            tgt.append(raw.targets_m[x:y])
            sens.append(raw.sensors[x:y])
            if raw.emg is not None:
                emg.append(raw.emg[r * x:r * y])
            row += y - x
            stream += y - x
        to_stream = {}
        for ser, x, rw, n, first_s in pieces:
            if ser == raw.series:
                to_stream[(x, x + n)] = first_s - x
        lift_by_key = {(int(obj.participant), int(obj.series), int(obj.lift)): obj for obj in raw.lift_objects}
        for span in sel:
            lift = lift_by_key[span.key]
            keys.append(span.key)
            for ser, x, rw, n, _ in pieces:
                lo, hi = max(x, span.owned_start), min(x + n, span.owned_end)
                if ser == raw.series and hi > lo:
                    t = np.asarray(lift.eeg_t_s, np.float64)
                    t0 = (float(t[0]) if t.size else 0.0) + (lo - span.window_start) / raw.eeg_rate_hz
                    lift_rows.append((span.key, rw + lo - x, hi - lo, lift.events, t0))
            for smp, name in lift_event_samples(span, lift.events, raw.eeg_rate_hz):
                off = next((d for (x, y), d in to_stream.items() if x <= smp < y), None)
                if off is None:
                    continue
                events.append(RecordedEvent(name, int(smp + off), span.participant, span.series, span.lift,
                                            span.weight_id, span.weight_kg, span.surface_id))
    events.sort(key=lambda e: (e.sample_index, EVENT_ORDER[e.name]))
    return Recording(int(participant), np.concatenate(eeg), np.concatenate(emg) if emg else None,
                     np.concatenate(kin), np.concatenate(tgt), np.concatenate(sens), first.eeg_names,
                     first.emg_names, first.kin_names, first.eeg_rate_hz, first.emg_rate_hz, pieces, events, keys,
                     lift_rows, [raw.source for raw, *_ in parts])


def expected_window_count(rec: Recording, window: int, step: int, repeat: int = 1) -> int:
    """Decoder windows of ``window`` samples every ``step`` that a replay of ``rec``, ``repeat`` times, yields.

    The decoder's schedule (:func:`bci_data.windows.window_last_samples`) on the stream's absolute
    sample index, over each stretch without a jump (a jump is a gap: the decoder starts again after
    it); passes follow each other without a jump, as the replay plays them. Take ``window`` and
    ``step`` from the decoder's checkpoint.
    """
    from bci_data.windows import window_last_samples

    if isinstance(repeat, bool) or int(repeat) != repeat or repeat < 1:
        raise ValueError(f"repeat must be an integer >= 1, got {repeat!r}")
    seg = rec.segments()
    pass_len = seg[-1][2] + seg[-1][1]
    runs: list[list[int]] = []  # [stream first sample, n]
    for k in range(int(repeat)):
        for _, n, first in seg:
            start = first + k * pass_len
            if runs and runs[-1][0] + runs[-1][1] == start:
                runs[-1][1] += n
            else:
                runs.append([start, n])
    return int(sum(window_last_samples(n, window=window, step=step, first_sample=first).size
                   for first, n in runs))
