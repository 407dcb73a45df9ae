"""Timing baselines: predictors that read no signal, only where the lift is in time (ROS-free).

The grasp-and-lift task is stereotyped: the hand leaves its rest position a few hundred ms after the LED
comes on, reaches the object at one place, lifts it, holds it until the LED goes off, puts it back and
returns. A predictor that knows only the time since LED-on (the experiment issues the cue, so a live
system knows it too) and outputs the training lifts' mean hand position at that time already scores a
high PCC. Two such predictors stand beside every decoder:

* :class:`CueLockedTemplate`: the training lifts' mean index and thumb positions as a function of the
  time since LED-on, at the sampling rate's resolution. A decoder that only detects the trial's phase
  (on real data: the visual response to the LED) scores about what this scores.
* :class:`EventWarpedTemplate`: the same mean trajectory, but on a time axis warped piecewise linearly
  through each lift's own recorded events (hand start, first touch, lift-off, LED-off, replace,
  release, hand stop). It uses the lift's future events, so no online system has it: it is an upper
  bound of what timing alone gives.

Both are fitted on training lifts only (:meth:`fit`) and predict the target of every scheduled window
of any lift (:func:`template_predictions`). "Beyond timing" is then the residual PCC
(:func:`bci_learning.metrics.residual_headline`): the prediction minus the template against the truth
minus the template, per axis.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["WARP_EVENTS", "CueLockedTemplate", "EventWarpedTemplate", "TimingBaselines", "template_predictions",
           "target_times_since_cue_s", "save_timing_baselines", "load_timing_baselines",
           "timing_baselines_for_decoder"]

#: The events an event-warped template aligns, in the order they happen in a lift (LiftEvents fields).
WARP_EVENTS = ("led_on_s", "hand_start_s", "first_digit_touch_s", "lift_off_s", "led_off_s", "replace_s",
               "both_released_s", "hand_stop_s")

#: A template bin needs this many training lifts; elsewhere the nearest bin that has them is used.
_MIN_LIFTS_PER_BIN = 3


def _led_on_s(record) -> float:
    ev = getattr(record, "events", None)
    t = getattr(ev, "led_on_s", math.nan) if ev is not None else math.nan
    if not math.isfinite(t):
        raise ValueError(f"lift {record.key} has no LED-on time (events.led_on_s): a timing baseline needs "
                         "each lift's cue")
    return float(t)


def target_times_since_cue_s(record, rows: np.ndarray) -> np.ndarray:
    """Time since LED-on (s) of rows `rows` of a lift record (its ``eeg_t_s`` is window time)."""
    if record.eeg_t_s is None:
        raise ValueError(f"lift {record.key} has no sample times (eeg_t_s): a timing baseline needs them")
    return np.asarray(record.eeg_t_s, np.float64)[np.asarray(rows, np.int64)] - _led_on_s(record)


@dataclass
class _BinnedMean:
    """Mean of (n, D) values binned on a time axis at ``1 / rate_hz`` resolution."""

    rate_hz: float
    first_bin: int
    mean: np.ndarray          # (n_bins, D)
    lifts_per_bin: np.ndarray  # (n_bins,)

    @classmethod
    def fit(cls, times_s: Sequence[np.ndarray], values: Sequence[np.ndarray], rate_hz: float) -> "_BinnedMean":
        bins = [np.rint(np.asarray(t) * rate_hz).astype(np.int64) for t in times_s]
        lo = min(int(b.min()) for b in bins if b.size)
        hi = max(int(b.max()) for b in bins if b.size)
        d = values[0].shape[1]
        total = np.zeros((hi - lo + 1, d))
        count = np.zeros(hi - lo + 1)
        for b, v in zip(bins, values):
            ok = np.isfinite(v).all(axis=1)
            np.add.at(total, b[ok] - lo, v[ok])
            np.add.at(count, b[ok] - lo, 1.0)
        good = np.flatnonzero(count >= _MIN_LIFTS_PER_BIN)
        if good.size == 0:
            raise ValueError(f"no time bin holds {_MIN_LIFTS_PER_BIN} training lifts: too few lifts to fit a template")
        mean = np.full_like(total, np.nan)
        mean[good] = total[good] / count[good, None]
        # a bin with too few lifts takes the nearest bin that has enough
        near = good[np.clip(np.searchsorted(good, np.arange(mean.shape[0])), 0, good.size - 1)]
        prev = good[np.clip(np.searchsorted(good, np.arange(mean.shape[0])) - 1, 0, good.size - 1)]
        idx = np.arange(mean.shape[0])
        pick = np.where(np.abs(prev - idx) <= np.abs(near - idx), prev, near)
        return cls(float(rate_hz), lo, mean[pick], count)

    def __call__(self, times_s: np.ndarray) -> np.ndarray:
        b = np.rint(np.asarray(times_s, np.float64) * self.rate_hz).astype(np.int64) - self.first_bin
        return self.mean[np.clip(b, 0, self.mean.shape[0] - 1)]


@dataclass
class CueLockedTemplate:
    """The training lifts' mean targets (index then thumb, m) as a function of the time since LED-on.

    Fitted on the rows of each training lift (its owned samples); a time outside what the training lifts
    cover takes the nearest covered time's mean.
    """

    binned: _BinnedMean
    n_lifts: int
    lift_keys: tuple = field(default_factory=tuple)
    name: str = "cue-locked template"

    @classmethod
    def fit(cls, records: Sequence, rate_hz: float | None = None) -> "CueLockedTemplate":
        """Fit on `records` (training lifts: bci_data.series.LiftRecord with events, eeg_t_s, targets_m)."""
        if not records:
            raise ValueError("a cue-locked template needs at least one training lift")
        rate = float(rate_hz or records[0].eeg_rate_hz)
        times = [target_times_since_cue_s(r, np.arange(r.n_samples)) for r in records]
        binned = _BinnedMean.fit(times, [np.asarray(r.targets_m, np.float64) for r in records], rate)
        return cls(binned, len(records), tuple(r.key for r in records))

    def predict(self, record, rows: np.ndarray) -> np.ndarray:
        """Targets (len(rows), 6), m, of rows `rows` of lift `record`: the mean at their time since LED-on."""
        return self.binned(target_times_since_cue_s(record, rows))


def _anchors(events, names: Sequence[str] = WARP_EVENTS) -> np.ndarray:
    """The lift's event times relative to LED-on (s) for `names`; NaN where missing or out of order."""
    t = np.array([float(getattr(events, n, math.nan)) for n in names])
    t = t - t[0]
    last = -math.inf
    for i, v in enumerate(t):  # keep an increasing sequence: an event out of order is dropped
        if not math.isfinite(v) or v <= last:
            t[i] = math.nan
        else:
            last = v
    return t


def _warp(times_s: np.ndarray, own: np.ndarray, canonical: np.ndarray) -> np.ndarray:
    """Map times (relative to LED-on) through the piecewise-linear map own anchors -> canonical anchors,
    slope 1 beyond the first and last anchor both have."""
    ok = np.isfinite(own) & np.isfinite(canonical)
    a, c = own[ok], canonical[ok]
    out = np.interp(times_s, a, c)
    out = np.where(times_s < a[0], c[0] + (times_s - a[0]), out)
    return np.where(times_s > a[-1], c[-1] + (times_s - a[-1]), out)


@dataclass
class EventWarpedTemplate:
    """The mean trajectory on a canonical time axis, warped onto each lift's own recorded events.

    The canonical anchors are the training lifts' mean event times (relative to LED-on); each training
    lift's rows are mapped onto them before averaging, and a lift's rows are mapped the same way to
    read the template. It reads the lift's own (future) events: an upper bound of timing alone.
    """

    binned: _BinnedMean
    canonical_s: np.ndarray
    n_lifts: int
    lift_keys: tuple = field(default_factory=tuple)
    name: str = "event-warped template"

    @classmethod
    def fit(cls, records: Sequence, rate_hz: float | None = None) -> "EventWarpedTemplate":
        if not records:
            raise ValueError("an event-warped template needs at least one training lift")
        rate = float(rate_hz or records[0].eeg_rate_hz)
        own = np.array([_anchors(r.events) for r in records])
        have = np.isfinite(own)
        canonical = np.where(have.any(axis=0), np.where(have, own, 0.0).sum(axis=0) / np.maximum(have.sum(axis=0), 1),
                             np.nan)  # an event no training lift has is left out of the warp
        canonical[0] = 0.0
        times, values = [], []
        for r, a in zip(records, own):
            t = target_times_since_cue_s(r, np.arange(r.n_samples))
            times.append(_warp(t, a, canonical))
            values.append(np.asarray(r.targets_m, np.float64))
        return cls(_BinnedMean.fit(times, values, rate), canonical, len(records), tuple(r.key for r in records))

    def predict(self, record, rows: np.ndarray) -> np.ndarray:
        t = target_times_since_cue_s(record, rows)
        return self.binned(_warp(t, _anchors(record.events), self.canonical_s))


@dataclass
class TimingBaselines:
    """Both timing baselines, fitted on one set of training lifts."""

    cue: CueLockedTemplate
    warped: EventWarpedTemplate
    train_mean_m: np.ndarray  # (6,) the training lifts' mean targets, m (the training-mean floor)

    @classmethod
    def fit(cls, records: Sequence, rate_hz: float | None = None) -> "TimingBaselines":
        targets = np.concatenate([np.asarray(r.targets_m, np.float64) for r in records]) if records else np.zeros((0, 6))
        mean = np.nanmean(targets, axis=0) if len(targets) else np.full(6, np.nan)
        return cls(CueLockedTemplate.fit(records, rate_hz), EventWarpedTemplate.fit(records, rate_hz), mean)


def template_predictions(template, records: Sequence, lift_of: np.ndarray, target_rows: np.ndarray) -> np.ndarray:
    """The template's prediction (N, 6), m, of each scored window: window i targets row
    ``target_rows[i]`` of lift ``records[lift_of[i]]`` (a WindowIndex's ``last_sample + delay``)."""
    lift_of = np.asarray(lift_of, np.int64)
    target_rows = np.asarray(target_rows, np.int64)
    out = np.zeros((lift_of.size, 6))
    for i in np.unique(lift_of):
        sel = lift_of == i
        out[sel] = template.predict(records[int(i)], target_rows[sel])
    return out


def _binned_arrays(prefix: str, b: _BinnedMean) -> dict:
    return {f"{prefix}rate_hz": np.float64(b.rate_hz), f"{prefix}first_bin": np.int64(b.first_bin),
            f"{prefix}mean": b.mean, f"{prefix}lifts_per_bin": b.lifts_per_bin}


def _binned_from(prefix: str, z) -> _BinnedMean:
    return _BinnedMean(float(z[f"{prefix}rate_hz"]), int(z[f"{prefix}first_bin"]), np.asarray(z[f"{prefix}mean"]),
                       np.asarray(z[f"{prefix}lifts_per_bin"]))


def save_timing_baselines(tb: TimingBaselines, path) -> Path:
    """Write `tb` to an ``.npz`` file (the templates are a few thousand bins of 6 values)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = np.array(["P{}-S{}-L{}".format(*k) for k in tb.cue.lift_keys])
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **_binned_arrays("cue_", tb.cue.binned), **_binned_arrays("warped_", tb.warped.binned),
             canonical_s=tb.warped.canonical_s, train_mean_m=tb.train_mean_m, lift_keys=keys)
    tmp.replace(path)
    return path


def load_timing_baselines(path) -> TimingBaselines:
    """Read what :func:`save_timing_baselines` wrote (a clear error for a file that is not one)."""
    from bci_data.split import parse_lift_key

    try:
        with np.load(path, allow_pickle=False) as z:
            keys = tuple(parse_lift_key(str(k)) for k in z["lift_keys"])
            cue = CueLockedTemplate(_binned_from("cue_", z), len(keys), keys)
            warped = EventWarpedTemplate(_binned_from("warped_", z), np.asarray(z["canonical_s"]), len(keys), keys)
            return TimingBaselines(cue, warped, np.asarray(z["train_mean_m"]))
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{path}: not a timing-baselines file ({e}); expected what "
                         "bci_learning.timing_baselines.save_timing_baselines writes") from None


def timing_baselines_for_decoder(decoder, *, data_root=None, cache_path=None) -> TimingBaselines:
    """The timing baselines of a decoder's own training lifts (its checkpoint's split), fitted on the
    dataset it was trained on (``data_root``, default the one its metadata names), cached in
    `cache_path` when given. ``decoder``: a Decoder, or its checkpoint's metadata (a dict: no torch)."""
    from pathlib import Path

    from bci_data.series import load_lifts
    from bci_data.split import Split

    if cache_path is not None and Path(cache_path).is_file():
        return load_timing_baselines(cache_path)
    meta = decoder if isinstance(decoder, dict) else decoder.meta
    training = meta.get("training") or {}
    split = Split.from_dict(training["split"])
    root = data_root or (training.get("data") or {}).get("root")
    if not root:
        raise ValueError("the decoder's metadata names no dataset (training.data.root): pass data_root")
    participants = sorted({k[0] for k in split.train})
    series = sorted({k[1] for k in split.train})
    recs = load_lifts(root, participants, series=series, use_emg=False, progress=False)
    train = set(split.train)
    tb = TimingBaselines.fit([r for r in recs if r.key in train])
    if cache_path is not None:
        save_timing_baselines(tb, cache_path)
    return tb
