"""Windows cut on sample indices; targets `delay` samples after the window's last sample."""
from __future__ import annotations

import numpy as np
import pytest

from bci_data.series import LiftRecord
from bci_data.split import split_lifts
from bci_learning.training_data import Normalisation, build_window_index
from bci_data.windows import concat_windowsets, delay_to_samples, make_windows, window_last_samples


def _ramp(n, c=32):
    # row i of every channel holds i: each window's content names its own sample indices
    return np.repeat(np.arange(n, dtype=np.float32)[:, None], c, axis=1)


def test_default_windows_indices_and_targets():
    n = 1000
    eeg = _ramp(n)
    targets = np.arange(n, dtype=np.float64)[:, None] * np.ones(6)
    ws = make_windows(eeg, targets)  # window 250, delay 100, step 50
    np.testing.assert_array_equal(ws.last_sample, np.arange(249, n - 100, 50))
    assert ws.eeg.shape == (len(ws.last_sample), 32, 250) and ws.eeg.dtype == np.float32
    for k, last in enumerate(ws.last_sample):
        np.testing.assert_array_equal(ws.eeg[k, 0], np.arange(last - 249, last + 1))  # oldest sample first
    np.testing.assert_array_equal(ws.target_sample, ws.last_sample + 100)
    np.testing.assert_array_equal(ws.y[:, 0], ws.last_sample + 100)  # the target 200 ms after the window
    assert ws.last_sample[-1] + 100 <= n - 1


def test_schedule_follows_absolute_stream_indices():
    # a recording whose row 0 is stream sample 1030: windows end where (index + 1) % step == 0
    last = window_last_samples(600, window=250, step=50, first_sample=1030)
    assert ((last + 1030 + 1) % 50 == 0).all()
    assert last[0] == 269  # first row >= 249 with (1030 + row + 1) % 50 == 0
    assert window_last_samples(100, window=250) .size == 0
    assert window_last_samples(1000, window=75, step=50)[0] == 99


def test_emg_windows_align_with_eeg_windows():
    n = 800
    eeg, emg = _ramp(n), _ramp(n, 5) * 10
    ws = make_windows(eeg, None, emg=emg, require_target=False, window=100, step=25)
    np.testing.assert_array_equal(ws.emg[:, 0, :], ws.eeg[:, 0, :] * 10)
    assert ws.y.shape == (len(ws), 0)


def test_windows_with_nan_are_left_out():
    n = 1000
    eeg = _ramp(n)
    eeg[400, 3] = np.nan  # in windows ending 449 .. 649 (those containing row 400)
    ws = make_windows(eeg, np.zeros((n, 6)))
    assert not set(ws.last_sample.tolist()) & {449, 499, 549, 599, 649}
    assert {249, 299, 349, 399, 699}.issubset(set(ws.last_sample.tolist()))


def test_window_index_matches_make_windows():
    rng = np.random.default_rng(0)
    recs = []
    for lift in range(1, 4):
        n = 900 + 37 * lift
        eeg = rng.normal(0, 10, (n, 32)).astype(np.float32)
        emg = np.abs(rng.normal(0, 3, (n, 5))).astype(np.float32)
        tg = rng.normal(0, 0.1, (n, 6))
        recs.append(LiftRecord(1, 1, lift, eeg, emg, tg, tuple(f"E{i}" for i in range(32)),
                               tuple(f"M{i}" for i in range(5)), 500.0, 4000.0))
    norm = Normalisation.fit(recs, use_emg=True)
    idx = build_window_index(recs, norm, window=250, delay_samples=100, step=50, use_emg=True)
    sets = [make_windows(r.eeg / norm.eeg_scale_uv[None].astype(np.float32), r.targets_m,
                         emg=r.emg / norm.emg_scale[None].astype(np.float32)) for r in recs]
    ref = concat_windowsets(sets)
    x, xe, y = idx.batch(np.arange(len(idx)))
    np.testing.assert_allclose(x, ref.eeg, rtol=1e-6)
    np.testing.assert_allclose(xe, ref.emg, rtol=1e-6)
    np.testing.assert_allclose(idx.y_m, ref.y)
    np.testing.assert_allclose(y, norm.y_out(ref.y), rtol=1e-5)
    np.testing.assert_array_equal(idx.lift_of, ref.lift_index)
    # normalisation statistics come from the given lifts only
    np.testing.assert_allclose(norm.target_mean_m, np.concatenate([r.targets_m for r in recs]).mean(axis=0))


def test_split_is_seeded_per_participant_and_disjoint():
    keys = [(p, s, l) for p in (1, 2) for s in (1, 2) for l in range(1, 35)]
    a = split_lifts(keys, n_val=30, n_test=30, seed=0)
    b = split_lifts(keys, n_val=30, n_test=30, seed=0)
    c = split_lifts(keys, n_val=30, n_test=30, seed=1)
    assert a.to_dict() == b.to_dict() and a.to_dict() != c.to_dict()
    for p in (1, 2):
        assert sum(k[0] == p for k in a.val) == 30 and sum(k[0] == p for k in a.test) == 30
        assert sum(k[0] == p for k in a.train) == 68 - 60
    assert not (set(a.train) & set(a.val)) and not (set(a.val) & set(a.test)) and not (set(a.train) & set(a.test))
    assert sorted(a.train + a.val + a.test) == sorted(keys)
    with pytest.raises(ValueError, match="participant 1 has 68 lifts; n_val=40 \\+ n_test=30 leaves none"):
        split_lifts(keys, n_val=40, n_test=30)


def test_bad_window_arguments():
    with pytest.raises(ValueError, match="window must be an integer >= 1"):
        make_windows(_ramp(10), np.zeros((10, 6)), window=0)
    with pytest.raises(ValueError, match="targets must be"):
        make_windows(_ramp(10), np.zeros((9, 6)))
    assert delay_to_samples(0.2, 500.0) == 100
    with pytest.raises(ValueError, match="not a whole number of samples"):
        delay_to_samples(0.2011, 500.0)
