"""The shared data layer on synthetic series: ownership, filtering from the series' start, the replayed
span, and a split by lift that puts no sample in two sets."""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from bci_data.series import (LiftRecord, expected_window_count, filter_series, lift_records, owned_spans,
                             read_series, recording, sample_owners)
from bci_data.split import leave_one_series_out, shared_sample_fractions, split_lifts, window_sample_sets
from bci_data.windows import window_last_samples

RATE = 500.0
KIN = ("Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3")


@dataclass
class _Lift:
    """What bci_data.dataset.Lift gives (the fields the data layer reads), cut from a series."""

    participant: int
    series: int
    lift: int
    eeg_uv: np.ndarray
    emg: np.ndarray
    kin: np.ndarray
    window_start_sample: int
    led_on_series_s: float
    events: object
    eeg_t_s: np.ndarray
    eeg_names: tuple = tuple(f"E{i}" for i in range(4))
    emg_names: tuple = ("M0", "M1")
    kin_names: tuple = KIN
    eeg_rate_hz: float = RATE
    emg_rate_hz: float = 8 * RATE
    weight_id: int = 1
    weight_kg: float = 0.165
    surface_id: int = 3
    source: str = "WS_P1_S1.mat"

    n_samples = property(lambda self: int(self.eeg_uv.shape[0]))
    targets_m = property(lambda self: self.kin[:, :6])
    grip_force_n = property(lambda self: self.kin[:, 0] * 0 + 1.0)
    load_force_n = property(lambda self: self.kin[:, 1] * 0 + 2.0)
    object_height_m = property(lambda self: self.kin[:, 2] * 0)


def _series(n=30000, led_on_s=(4.0, 10.8, 17.6, 24.4, 38.0), length_s=8.6, seed=0, series=1):
    """A continuous series and windows cut from it (LED-on 2 s into each window): the first four
    overlap as in a weight series, the last one stands alone after a rest."""
    rng = np.random.default_rng(seed)
    eeg = rng.normal(0, 10, (n, 4)).astype(np.float32)
    emg = rng.normal(0, 1, (8 * n, 2)).astype(np.float32)
    kin = np.cumsum(rng.normal(0, 1e-4, (n, 6)), axis=0)
    lifts = []
    for k, t in enumerate(led_on_s):
        a = int(round(t * RATE)) - 1000
        m = int(length_s * RATE)
        ev = SimpleNamespace(led_on_s=2.0, led_off_s=5.6)
        lifts.append(_Lift(1, series, k + 1, eeg[a:a + m], emg[8 * a:8 * (a + m)], kin[a:a + m], a, t, ev,
                           np.arange(m) / RATE))
    hs = SimpleNamespace(eeg_uv=eeg, emg=emg, kin=kin, targets_m=kin[:, :6], grip_force_n=np.ones(n),
                         load_force_n=np.full(n, 2.0), object_height_m=np.zeros(n), n_samples=n,
                         eeg_names=lifts[0].eeg_names, emg_names=lifts[0].emg_names, kin_names=KIN,
                         eeg_rate_hz=RATE, emg_rate_hz=8 * RATE, source="HS_P1_S1.mat")
    return hs, lifts


class _Folder:
    """The part of bci_data.dataset.WayEegGal the data layer uses, over synthetic series."""

    def __init__(self, series: dict, with_hs=True):
        self._s = series
        self.with_hs = with_hs

    def load_series(self, p, s):
        return SimpleNamespace(lifts=self._s[s][1])

    def has_hs(self, p, s):
        return self.with_hs

    def load_hs(self, p, s):
        return self._s[s][0]

    def ws_path(self, p, s):
        from pathlib import Path
        return Path(f"WS_P{p}_S{s}.mat")


def test_each_sample_has_one_owner_and_ownership_starts_before_led_on():
    starts, ends, on = [0, 3400, 6800, 15000], [4300, 7700, 11100, 19300], [1000, 4400, 7800, 16000]
    owner = sample_owners(starts, ends, on, 20000, lead_samples=400)
    spans = owned_spans(owner, 4)
    # overlapping windows: the boundary is 0.8 s (400 samples) before the next LED-on
    assert spans[0] == (0, 4000) and spans[1] == (4000, 7400) and spans[2] == (7400, 11100)
    # a window alone keeps all its samples; rest between windows belongs to nobody
    assert spans[3] == (15000, 19300)
    assert (owner[11100:15000] == -1).all() and (owner[19300:] == -1).all()
    with pytest.raises(ValueError, match="window end"):
        sample_owners([10], [5], [7], 20, lead_samples=0)


def test_records_are_the_owned_samples_of_the_series_filtered_from_its_start():
    hs, lifts = _series()
    ds = _Folder({1: (hs, lifts)})
    raw = read_series(ds, 1, 1)
    assert raw.source.startswith("HS") and raw.covered.all()
    fs = filter_series(raw, use_emg=True)
    recs = lift_records(fs)
    assert [r.lift for r in recs] == [1, 2, 3, 4, 5]
    # owned samples tile the windows without overlap
    rows = np.concatenate([r.series_samples for r in recs])
    assert np.unique(rows).size == rows.size
    assert recs[1].series_start == int(round(10.8 * RATE)) - 400
    # the record holds the series' filtered samples, not the lift filtered from its own first sample
    from bci_data.preprocessing import preprocess_arrays
    whole, _ = preprocess_arrays(hs.eeg_uv, RATE)
    np.testing.assert_array_equal(recs[2].eeg, whole[recs[2].series_start:recs[2].series_start + recs[2].n_samples])
    alone, _ = preprocess_arrays(lifts[2].eeg_uv, RATE)
    off = recs[2].series_start - lifts[2].window_start_sample
    assert np.sqrt(np.mean((alone[off:off + 250] - recs[2].eeg[:250]) ** 2)) > 0.1
    # window times follow the owned rows (LED-on = 2.0 s in window time)
    assert recs[1].eeg_t_s[0] == pytest.approx(2.0 - 0.8)


def test_ws_only_folder_merges_overlapping_windows_on_the_series_clock():
    hs, lifts = _series()
    raw = read_series(_Folder({1: (hs, lifts)}, with_hs=False), 1, 1)
    assert raw.source.startswith("WS")
    seg = raw.segments()
    assert seg == [(lifts[0].window_start_sample, lifts[3].window_start_sample + lifts[3].n_samples),
                   (lifts[4].window_start_sample, lifts[4].window_start_sample + lifts[4].n_samples)]
    a, b = seg[0]
    np.testing.assert_array_equal(raw.eeg_uv[a:b], hs.eeg_uv[a:b])
    np.testing.assert_array_equal(raw.emg[8 * a:8 * b], hs.emg[8 * a:8 * b])
    # windows that disagree where they overlap are refused
    bad = list(lifts)
    e = bad[1].eeg_uv.copy()
    e[0, 0] += 1.0
    bad[1] = _Lift(**{**bad[1].__dict__, "eeg_uv": e})
    with pytest.raises(ValueError, match="differ from the overlapping window"):
        read_series(_Folder({1: (hs, bad)}, with_hs=False), 1, 1)


def test_no_sample_index_lies_in_two_sets_on_overlapping_lifts():
    """Lifts whose windows overlap (as in a weight series), split by lift: the series samples the
    windows of each set read (input) or score (target) are disjoint between sets."""
    led = [4.0 + 6.8 * k for k in range(12)]
    hs, lifts = _series(n=int((led[-1] + 8) * RATE), led_on_s=led)
    recs = lift_records(filter_series(read_series(_Folder({1: (hs, lifts)}), 1, 1), use_emg=False))
    assert len(recs) == 12
    window, delay, step = 250, 100, 50
    # windows of the raw WS lifts (the old way) share samples between lifts
    old = [LiftRecord(1, 1, lift.lift, lift.eeg_uv, None, lift.targets_m, (), (), RATE, 0.0,
                      series_start=lift.window_start_sample) for lift in lifts]
    split = split_lifts(recs, n_val=3, n_test=3, seed=1)
    by = {r.key: r for r in recs}
    by_old = {r.key: r for r in old}
    before = shared_sample_fractions({n: [by_old[k] for k in ks] for n, ks in split.sets().items()},
                                     window=window, delay_samples=delay, step=step)
    assert before["test|train"]["inputs"] > 0.05
    sets = {n: [by[k] for k in ks] for n, ks in split.sets().items()}
    used = {}
    for name, rs in sets.items():
        inputs, targets = window_sample_sets(rs, window=window, delay_samples=delay, step=step)
        assert inputs and targets
        used[name] = inputs | targets
    assert not used["train"] & used["test"]
    assert not used["train"] & used["val"]
    assert not used["val"] & used["test"]
    after = shared_sample_fractions(sets, window=window, delay_samples=delay, step=step)
    assert all(v["inputs"] == 0 and v["targets"] == 0 for v in after.values())


def test_leave_one_series_out_tests_a_whole_series():
    keys = [(1, s, lift) for s in (1, 2, 3) for lift in range(1, 11)]
    sp = leave_one_series_out(keys, 2, n_val=4, seed=0)
    assert sp.test == [(1, 2, lift) for lift in range(1, 11)]
    assert len(sp.val) == 4 and len(sp.train) == 16 and not {k[1] for k in sp.train + sp.val} & {2}
    assert "leave-one-series-out" in sp.to_dict()["protocol"]
    with pytest.raises(ValueError, match="no lift in series 5"):
        leave_one_series_out(keys, 5)


def test_recording_of_a_span_holds_each_series_sample_once_with_events_on_the_series_clock():
    hs, lifts = _series()
    ds = _Folder({1: (hs, lifts)})
    rec = recording(ds, 1, 1, [2, 3, 4])
    recs = lift_records(filter_series(read_series(ds, 1, 1), use_emg=False))
    a, b = recs[1].series_start, recs[3].series_start + recs[3].n_samples
    np.testing.assert_array_equal(rec.eeg_uv, hs.eeg_uv[a:b])
    np.testing.assert_array_equal(rec.emg, hs.emg[8 * a:8 * b])
    assert rec.segments() == [(0, b - a, 0)]
    on = [e for e in rec.events if e.name == "led_on"]
    assert [e.lift for e in on] == [2, 3, 4]
    assert on[0].sample_index == int(round(10.8 * RATE)) - a
    off = [e for e in rec.events if e.name == "led_off"]
    assert off[0].sample_index - on[0].sample_index == int(round(3.6 * RATE))
    names = [e.name for e in rec.events]
    assert names == ["trial_start", "led_on", "led_off", "trial_end"] * 3
    assert expected_window_count(rec, 250, 50) == (b - a - 250) // 50 + 1
    assert expected_window_count(rec, 250, 50, repeat=3) == (3 * (b - a) - 250) // 50 + 1  # passes run on
    with pytest.raises(ValueError, match="not consecutive"):
        recording(ds, 1, 1, [1, 3])
    # the whole series when no lift is named
    assert recording(ds, 1, 1).n_samples == hs.n_samples


def test_recording_of_a_ws_only_folder_jumps_over_missing_samples():
    hs, lifts = _series()
    rec = recording(_Folder({1: (hs, lifts)}, with_hs=False), 1, 1, [4, 5])
    seg = rec.segments()
    assert len(seg) == 2
    gap = lifts[4].window_start_sample - (lifts[3].window_start_sample + lifts[3].n_samples)
    assert seg[1][2] - (seg[0][2] + seg[0][1]) == gap
    n = sum(s[1] for s in seg)
    assert expected_window_count(rec, 250, 50) == sum(
        window_last_samples(k, window=250, step=50, first_sample=f).size for _, k, f in seg)
    assert rec.n_samples == n and np.isfinite(rec.eeg_uv).all()
