"""The WAY-EEG-GAL reader: the stand-in's files, a MATLAB-style struct-array file, and bad input."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io

from bci_data.dataset import (ALL_LIFTS_COLUMNS, EEG_CHANNELS, EMG_CHANNELS, HS_KIN_COLUMNS,
                                     KIN_COLUMNS, WEIGHT_KG, WIN_FIELDS, DatasetError, WayEegGal,
                                     find_nan_samples, kin_full_name, nan_report, read_all_lifts,
                                     read_hs, read_ws)


@pytest.fixture(scope="module")
def ds(standin_root):
    return WayEegGal(standin_root)


@pytest.fixture(scope="module")
def series1(ds):
    return ds.load_series(1, 1)


def ws_file(root: Path) -> Path:
    return root / "P1" / "WS_P1_S1.mat"


# ---------------------------------------------------------------------------------------------
# the stand-in read back
# ---------------------------------------------------------------------------------------------
def test_folder_is_addressed_by_participant_and_series(ds):
    assert ds.participants() == [1]
    assert ds.series(1) == [1]
    assert ds.ws_path(1, 1).name == "WS_P1_S1.mat"


def test_shapes_names_and_dtypes(series1):
    assert series1.participant == 1 and series1.series == 1
    assert len(series1.lifts) == 34  # weight series: 34 lifts
    for k, lift in enumerate(series1.lifts, start=1):
        n = lift.n_samples
        assert lift.lift == k
        assert lift.eeg_uv.shape == (n, 32) and lift.eeg_uv.dtype == np.float32
        assert lift.emg.shape == (8 * n, 5) and lift.emg.dtype == np.float32
        assert lift.kin.shape == (n, 45) and lift.kin.dtype == np.float64
        assert lift.eeg_names == EEG_CHANNELS
        assert lift.emg_names == EMG_CHANNELS
        assert lift.kin_names == KIN_COLUMNS
        assert lift.eeg_rate_hz == 500.0 and lift.emg_rate_hz == 4000.0
        np.testing.assert_allclose(np.diff(lift.eeg_t_s), 0.002, atol=1e-9)
        np.testing.assert_allclose(np.diff(lift.emg_t_s), 0.00025, atol=1e-9)
        assert 8.0 < lift.duration_s < 9.5  # P1's windows: 8.5-8.7 s (median per series)
        assert lift.targets_m.shape == (n, 6)
        np.testing.assert_allclose(lift.midpoint_m, 0.5 * (lift.index_m + lift.thumb_m))


def test_units_against_the_raw_file(standin_root, series1):
    """EEG: stored 0.1 uV units x 0.1 = uV; positions: stored cm / 100 = m; forces unchanged."""
    raw = scipy.io.loadmat(str(ws_file(standin_root)), squeeze_me=True, struct_as_record=False)["ws"]
    win = raw.win[4]
    lift = series1.lifts[4]
    np.testing.assert_array_equal(lift.eeg_uv, (win.eeg * np.float32(0.1)).astype(np.float32))
    col = list(KIN_COLUMNS)
    np.testing.assert_allclose(lift.kin_column("Px2"), win.kin[:, col.index("Px2")] / 100.0)
    np.testing.assert_allclose(lift.kin_column("Pz1"), win.kin[:, col.index("Pz1")] / 100.0)
    # GF is stored negative (compression negative), as in the real files; the reader flips it
    assert lift.grip_force_sign_in_file == -1
    np.testing.assert_array_equal(lift.grip_force_n, -win.kin[:, col.index("GF")])
    hold = (lift.eeg_t_s > lift.events.lift_off_s + 0.5) & (lift.eeg_t_s < lift.events.led_off_s)
    assert np.all(lift.grip_force_n[hold] > 0.5) and np.all(win.kin[hold, col.index("GF")] < 0)
    assert "compression negative" in lift.metadata["grip_force_convention"]
    # a reach is tens of cm: in metres the hand travels between 0.15 and 0.6
    travel = np.linalg.norm(lift.midpoint_m - lift.midpoint_m[0], axis=1).max()
    assert 0.15 < travel < 0.6
    # EEG in tens of microvolts
    assert 5.0 < float(np.median(lift.eeg_uv.std(axis=0))) < 80.0


def test_events_and_conditions(series1):
    prev = -1
    for lift in series1.lifts:
        ev = lift.events
        assert ev.led_on_s == 2.0
        assert (2.0 < ev.hand_start_s < ev.first_digit_touch_s <= ev.both_digit_touch_s
                < ev.load_phase_start_s < ev.lift_off_s < ev.led_off_s < ev.replace_s
                < ev.both_released_s < ev.hand_stop_s < lift.duration_s)
        assert ev.hand_start_s < ev.grip_aperture_max_s < ev.both_digit_touch_s
        # the object is off the table at mid-hold, and on it before lift-off
        t = lift.eeg_t_s
        height = lift.object_height_m
        base = np.median(height[t < ev.hand_start_s])
        mid_hold = np.argmin(np.abs(t - 0.5 * (ev.lift_off_s + ev.led_off_s)))
        assert height[mid_hold] - base > 0.015
        assert abs(height[np.argmin(np.abs(t - ev.load_phase_start_s))] - base) < 0.002
        assert lift.weight_id in (1, 2, 4) and lift.weight_kg == WEIGHT_KG[lift.weight_id]
        assert lift.surface_id == 3
        assert lift.prev_weight_id == prev
        prev = lift.weight_id
        # real conventions: trial_start_time is LED-on on the series clock, the window 2 s before
        assert lift.led_on_series_s == lift.events.trial_start_time_s == lift.start_time_in_series_s
        assert lift.window_start_sample == int(round(lift.led_on_series_s * 500)) - 1000
        assert lift.surface_name == "sandpaper"
        assert lift.nan_report() == {"eeg": 0, "emg": 0, "kin": 0}


def test_all_lifts_file(standin_root, series1):
    al = read_all_lifts(standin_root / "P1" / "P1_AllLifts.mat")
    assert al.col_names == ALL_LIFTS_COLUMNS
    assert al.table.shape == (34, 43)
    row = al.row(1, 1, 7)
    lift = series1.lifts[6]
    assert row["CurW"] == lift.weight_id and row["CurS"] == lift.surface_id
    assert row["tLiftOff"] == lift.events.lift_off_s
    assert row["BlockType"] == 1
    with pytest.raises(KeyError, match="lift 35"):
        al.row(1, 1, 35)


def test_hs_holds_the_windows_at_their_start_time(ds, series1):
    assert ds.has_hs(1, 1) and not ds.has_hs(1, 2)
    hs = ds.load_hs(1, 1)
    assert hs.eeg_uv.shape[1] == 32 and hs.kin.shape == (hs.eeg_uv.shape[0], 36)
    assert hs.emg.shape == (8 * hs.eeg_uv.shape[0], 5)
    assert hs.kin_names == HS_KIN_COLUMNS and hs.eeg_names == EEG_CHANNELS
    assert hs.env.shape[1] == 2 and hs.misc.shape[1] == 6
    assert (hs.eeg_rate_hz, hs.emg_rate_hz, hs.kin_rate_hz) == (500.0, 4000.0, 500.0)
    # every series starts its first lift's LED at 2.002 s (P1), the window at sample 1
    assert series1.lifts[0].led_on_series_s == 2.002 and series1.lifts[0].window_start_sample == 1
    for lift in series1.lifts:
        s0 = int(round(lift.events.trial_start_time_s * 500.0)) - 1000
        assert s0 == lift.window_start_sample
        n = lift.n_samples
        np.testing.assert_array_equal(hs.eeg_uv[s0:s0 + n], lift.eeg_uv)
        np.testing.assert_array_equal(hs.emg[8 * s0:8 * (s0 + n)], lift.emg)
        np.testing.assert_array_equal(hs.kin[s0:s0 + n], lift.kin[:, :36])
        # env follows the object's weight and surface during the lift
        assert hs.env[s0 + 1000, 1] == lift.weight_id and hs.env[s0 + 1000, 0] == lift.surface_id
        assert lift.events.trial_end_time_s == (s0 + n) / 500.0
    # consecutive weight-series windows overlap: the same HS samples sit in two windows
    a, b = series1.lifts[0], series1.lifts[1]
    assert b.window_start_sample < a.window_stop_sample
    k = a.window_stop_sample - b.window_start_sample
    np.testing.assert_array_equal(a.eeg_uv[-k:], b.eeg_uv[:k])
    # the series' derived signals, with grip force positive like the lifts'
    assert hs.n_samples == hs.eeg_uv.shape[0] and hs.grip_force_sign_in_file == -1
    s0, n = a.window_start_sample, a.n_samples
    np.testing.assert_allclose(hs.grip_force_n[s0:s0 + n], a.grip_force_n, atol=1e-12)
    np.testing.assert_allclose(hs.load_force_n[s0:s0 + n], a.load_force_n, atol=1e-12)
    np.testing.assert_array_equal(hs.midpoint_m[s0:s0 + n], a.midpoint_m)
    np.testing.assert_array_equal(hs.targets_m[s0:s0 + n], a.targets_m)
    np.testing.assert_array_equal(hs.object_height_m[s0:s0 + n], a.object_height_m)
    assert hs.index_m.shape == hs.thumb_m.shape == (hs.n_samples, 3)


def _flip_grip_sign(src: Path, dst: Path, var: str) -> None:
    """Rewrite a stand-in file with compression stored positive (FZ1, FZ2 and the GF columns)."""
    mat = scipy.io.loadmat(str(src), squeeze_me=False, struct_as_record=True)
    rec = mat[var][0, 0]
    cols = [HS_KIN_COLUMNS.index(c) for c in ("FZ1", "FZ2")]
    if var == "ws":
        cols += [KIN_COLUMNS.index(c) for c in ("IndGF", "ThuGF", "GF")]
        for w in rec["win"].ravel():
            w["kin"][:, cols] *= -1.0
    else:
        rec["kin"][0, 0]["sig"][:, cols] *= -1.0
    scipy.io.savemat(str(dst), {var: mat[var]}, format="5", oned_as="column")


@pytest.mark.parametrize("flip", [False, True], ids=["stored negative", "stored positive"])
def test_grip_force_is_positive_whichever_sign_the_file_uses(standin_root, tmp_path, series1, flip):
    ws_src, hs_src = ws_file(standin_root), standin_root / "P1" / "HS_P1_S1.mat"
    if flip:
        _flip_grip_sign(ws_src, tmp_path / "WS_P1_S1.mat", "ws")
        _flip_grip_sign(hs_src, tmp_path / "HS_P1_S1.mat", "hs")
        ws_src, hs_src = tmp_path / "WS_P1_S1.mat", tmp_path / "HS_P1_S1.mat"
    ser, hs = read_ws(ws_src), read_hs(hs_src)
    expected = 1 if flip else -1
    assert hs.grip_force_sign_in_file == expected
    assert f"sign {expected:+d}" in hs.metadata["grip_force_convention"]
    for lift, ref in zip(ser.lifts, series1.lifts):
        assert lift.grip_force_sign_in_file == expected
        assert lift.metadata["grip_force_sign_in_file"] == expected
        np.testing.assert_allclose(lift.grip_force_n, ref.grip_force_n)
        assert lift.grip_force_n.max() > 2.0 and lift.grip_force_n.min() > -0.1
    np.testing.assert_allclose(hs.grip_force_n.max(), max(x.grip_force_n.max() for x in ser.lifts))


# ---------------------------------------------------------------------------------------------
# a file written the way MATLAB writes struct arrays reads the same
# ---------------------------------------------------------------------------------------------
def _matlab_style_ws(series, n_lifts: int) -> dict:
    """Build a ws struct as MATLAB would save it: 1 x n struct array, row cells, doubles, (1,1)."""
    def scalar(v):
        return np.array([[float(v)]])

    def row_cell(strings):
        c = np.empty((1, len(strings)), dtype=object)
        for i, s in enumerate(strings):
            c[0, i] = np.array([s])
        return c

    # MATLAB orders fields as created; use an order unlike the stand-in's
    fields = list(reversed(WIN_FIELDS))
    win = np.zeros((1, n_lifts), dtype=[(f, object) for f in fields])
    for i in range(n_lifts):
        lift = series.lifts[i]
        kin = lift.kin.copy()
        for j, name in enumerate(KIN_COLUMNS):
            if name[0] == "P" and name[1] in "xyz":
                kin[:, j] *= 100.0  # back to cm
        w = win[0, i]
        w["eeg"] = np.round(lift.eeg_uv.astype(np.float64) * 10.0)  # double, 0.1 uV units
        w["kin"] = kin
        w["emg"] = lift.emg.astype(np.float64)
        w["eeg_t"] = lift.eeg_t_s.reshape(1, -1)  # row vectors, as MATLAB's 0:dt:T gives
        w["emg_t"] = lift.emg_t_s.reshape(1, -1)
        w["trial_start_time"] = scalar(lift.events.trial_start_time_s)
        w["trial_end_time"] = scalar(lift.events.trial_end_time_s)
        w["LEDon"] = scalar(lift.events.led_on_s)
        w["LEDoff"] = scalar(lift.events.led_off_s)
        w["weight"] = scalar(lift.weight_kg)
        w["weight_id"] = scalar(lift.weight_id)
        w["surf"] = np.array(["silk"])
        w["surf_id"] = scalar(lift.surface_id)
        w["weight_prev"] = scalar(-1 if lift.prev_weight_id < 0 else WEIGHT_KG[lift.prev_weight_id])
        w["weight_prev_id"] = scalar(lift.prev_weight_id)
        w["surf_prev"] = scalar(-1)
        w["surf_prev_id"] = scalar(lift.prev_surface_id)
    names = np.zeros((1, 1), dtype=[("eeg", object), ("kin", object), ("emg", object)])
    names[0, 0]["eeg"] = row_cell(EEG_CHANNELS)
    names[0, 0]["kin"] = row_cell([kin_full_name(c) for c in KIN_COLUMNS])
    names[0, 0]["emg"] = row_cell(EMG_CHANNELS)
    ws = np.zeros((1, 1), dtype=[("name", object), ("participant", object), ("series", object),
                                 ("names", object), ("win", object)])
    ws[0, 0]["name"] = np.array(["WS_P1_S1"])
    ws[0, 0]["participant"] = scalar(1)
    ws[0, 0]["series"] = scalar(1)
    ws[0, 0]["names"] = names
    ws[0, 0]["win"] = win
    return {"ws": ws}


def test_matlab_style_struct_array_reads_the_same(tmp_path, series1):
    path = tmp_path / "WS_P1_S1.mat"
    scipy.io.savemat(str(path), _matlab_style_ws(series1, 3), format="5")
    other = read_ws(path)
    assert len(other.lifts) == 3 and other.participant == 1 and other.series == 1
    for a, b in zip(other.lifts, series1.lifts[:3]):
        assert a.eeg_names == b.eeg_names and a.emg_names == b.emg_names
        assert a.kin_names == b.kin_names
        assert a.eeg_uv.dtype == np.float32
        np.testing.assert_allclose(a.eeg_uv, b.eeg_uv, rtol=1e-6, atol=1e-4)
        np.testing.assert_array_equal(a.emg, b.emg)
        np.testing.assert_allclose(a.kin, b.kin, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(a.eeg_t_s, b.eeg_t_s)
        assert a.events.led_on_s == b.events.led_on_s == 2.0
        assert a.events.led_off_s == b.events.led_off_s
        assert (a.weight_id, a.surface_id, a.prev_weight_id, a.prev_surface_id) == \
            (b.weight_id, b.surface_id, b.prev_weight_id, b.prev_surface_id)


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------
def _tiny_ws(n_lifts=2, n=50) -> dict:
    """A small, valid ws struct in the stand-in's layout."""
    rng = np.random.default_rng(0)
    win = np.empty((1, n_lifts), dtype=[(f, object) for f in WIN_FIELDS])
    for i in range(n_lifts):
        w = win[0, i]
        w["eeg"] = rng.normal(0, 100, (n, 32)).astype(np.float32)
        w["kin"] = rng.normal(0, 1, (n, 45))
        w["emg"] = rng.normal(0, 1, (8 * n, 5)).astype(np.float32)
        w["eeg_t"] = (np.arange(n) / 500.0).reshape(-1, 1)
        w["emg_t"] = (np.arange(8 * n) / 4000.0).reshape(-1, 1)
        for f in ("trial_start_time", "LEDon", "LEDoff", "trial_end_time", "weight", "weight_id",
                  "surf", "surf_id", "weight_prev", "weight_prev_id", "surf_prev", "surf_prev_id"):
            w[f] = 1.0
    cell = lambda names: np.array(list(names), dtype=object).reshape(-1, 1)  # noqa: E731
    return {"ws": {"name": "WS_P1_S1", "participant": 1.0, "series": 1.0,
                   "names": {"eeg": cell(EEG_CHANNELS), "emg": cell(EMG_CHANNELS),
                             "kin": cell(kin_full_name(c) for c in KIN_COLUMNS)},
                   "win": win}}


def _save(path: Path, content: dict) -> Path:
    scipy.io.savemat(str(path), content, format="5")
    return path


def test_tiny_valid_file_reads(tmp_path):
    s = read_ws(_save(tmp_path / "ok.mat", _tiny_ws()))
    assert len(s.lifts) == 2 and s.lifts[0].n_samples == 50


def test_missing_file(tmp_path):
    path = tmp_path / "P1" / "WS_P1_S4.mat"
    with pytest.raises(DatasetError, match=r"WS_P1_S4\.mat: field 'ws': file does not exist"):
        read_ws(path)


def test_truncated_file(tmp_path, standin_root):
    src = ws_file(standin_root)
    data = src.read_bytes()
    path = tmp_path / "WS_P1_S1.mat"
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(DatasetError) as err:
        read_ws(path)
    msg = str(err.value)
    assert str(path) in msg and "'ws'" in msg and "truncated or corrupt" in msg
    assert "complete MATLAB 5 MAT-file" in msg


def test_not_a_mat_file(tmp_path):
    path = tmp_path / "WS_P1_S1.mat"
    path.write_bytes(b"this is not a MAT file" * 20)
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        read_ws(path)


def test_file_without_the_struct(tmp_path):
    path = _save(tmp_path / "WS_P1_S1.mat", {"other": np.zeros(3)})
    with pytest.raises(DatasetError, match=r"field 'ws': struct missing \(variables present: \['other'\]\)"):
        read_ws(path)


def test_struct_without_a_needed_field(tmp_path):
    content = _tiny_ws()
    fields = [f for f in WIN_FIELDS if f != "kin"]
    win = np.empty((1, 2), dtype=[(f, object) for f in fields])
    for i in range(2):
        for f in fields:
            win[0, i][f] = content["ws"]["win"][0, i][f]
    content["ws"]["win"] = win
    path = _save(tmp_path / "WS_P1_S1.mat", content)
    with pytest.raises(DatasetError) as err:
        read_ws(path)
    msg = str(err.value)
    assert str(path) in msg and "field 'ws.win(1).kin': field missing" in msg
    assert "expected a field 'kin'" in msg

    content = _tiny_ws()
    del content["ws"]["names"]
    path = _save(tmp_path / "WS_P1_S2.mat", content)
    with pytest.raises(DatasetError, match=r"field 'ws.names': field missing"):
        read_ws(path)


def test_wrong_channel_count(tmp_path):
    content = _tiny_ws()
    content["ws"]["win"][0, 1]["eeg"] = np.zeros((50, 31), dtype=np.float32)
    path = _save(tmp_path / "WS_P1_S1.mat", content)
    with pytest.raises(DatasetError) as err:
        read_ws(path)
    msg = str(err.value)
    assert str(path) in msg
    assert "field 'ws.win(2).eeg': shape (50, 31) (31 columns); expected (samples, 32) (32 EEG channels)" in msg

    content = _tiny_ws()
    content["ws"]["names"]["eeg"] = content["ws"]["names"]["eeg"][:30]
    with pytest.raises(DatasetError, match=r"'ws.names.eeg': 30 names; expected 32 EEG channel names"):
        read_ws(_save(tmp_path / "WS_P1_S2.mat", content))

    content = _tiny_ws()
    content["ws"]["win"][0, 0]["emg"] = np.zeros((400, 4), dtype=np.float32)
    with pytest.raises(DatasetError, match=r"'ws.win\(1\).emg'.*expected \(samples, 5\)"):
        read_ws(_save(tmp_path / "WS_P1_S3.mat", content))


def test_wrong_shapes(tmp_path):
    content = _tiny_ws()
    content["ws"]["win"][0, 0]["kin"] = np.zeros((49, 45))
    with pytest.raises(DatasetError, match=r"'ws.win\(1\).kin': 49 rows; expected 50 rows"):
        read_ws(_save(tmp_path / "a.mat", content))
    content = _tiny_ws()
    content["ws"]["win"][0, 0]["emg"] = np.zeros((100, 5), dtype=np.float32)
    with pytest.raises(DatasetError, match=r"'ws.win\(1\).emg': 100 rows; expected about 400 rows"):
        read_ws(_save(tmp_path / "b.mat", content))
    content = _tiny_ws()
    content["ws"]["win"][0, 1]["eeg_t"] = np.zeros((10, 1))
    with pytest.raises(DatasetError, match=r"'ws.win\(2\).eeg_t'.*expected a vector of 50 times"):
        read_ws(_save(tmp_path / "c.mat", content))
    content = _tiny_ws()
    content["ws"]["names"]["kin"] = content["ws"]["names"]["kin"][:44]
    with pytest.raises(DatasetError, match=r"'ws.names.kin': 44 names, missing \['GFLFRatio'\]; "
                                           r"expected 45 kinematic names"):
        read_ws(_save(tmp_path / "d.mat", content))


def test_kin_columns_are_mapped_by_name(tmp_path):
    content = _tiny_ws(n_lifts=1)
    names = [kin_full_name(c) for c in KIN_COLUMNS]
    order = np.random.default_rng(1).permutation(45)
    kin = content["ws"]["win"][0, 0]["kin"]
    content["ws"]["names"]["kin"] = np.array([names[i] for i in order], dtype=object).reshape(-1, 1)
    content["ws"]["win"][0, 0]["kin"] = kin[:, order]
    lift = read_ws(_save(tmp_path / "e.mat", content)).lifts[0]
    np.testing.assert_allclose(lift.kin_column("GF"), kin[:, KIN_COLUMNS.index("GF")])
    np.testing.assert_allclose(lift.kin_column("Px2"), kin[:, KIN_COLUMNS.index("Px2")] / 100.0)


def test_unknown_participant_and_series(standin_root, tmp_path):
    ds = WayEegGal(standin_root)
    with pytest.raises(DatasetError) as err:
        ds.load_series(7, 1)
    msg = str(err.value)
    assert str(standin_root) in msg and "field 'P7'" in msg and "participants present: [1]" in msg
    with pytest.raises(DatasetError) as err:
        ds.load_series(1, 5)
    msg = str(err.value)
    assert str(standin_root / "P1") in msg and "WS_P1_S5.mat" in msg and "series present: [1]" in msg
    with pytest.raises(DatasetError, match=r"lift 40 not in series 1 \(34 lifts\)"):
        ds.lifts(1, 1, lifts=[40])
    with pytest.raises(DatasetError, match="folder does not exist"):
        WayEegGal(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match="HS_P1_S4.mat: file does not exist|HS_P1_S4.mat'"):
        ds.load_hs(1, 4)


def test_nan_samples_are_read_and_reported(tmp_path):
    content = _tiny_ws()
    eeg = content["ws"]["win"][0, 0]["eeg"]
    eeg[[3, 17], 5] = np.nan
    eeg[17, 9] = np.nan
    content["ws"]["win"][0, 0]["kin"][40, 0] = np.nan
    lift = read_ws(_save(tmp_path / "WS_P1_S1.mat", content)).lifts[0]
    np.testing.assert_array_equal(find_nan_samples(lift.eeg_uv), [3, 17])
    assert nan_report(lift) == {"eeg": 2, "emg": 0, "kin": 1}


def test_lifts_selection(ds):
    lifts = ds.lifts(1, lifts=[2, 5])
    assert [x.lift for x in lifts] == [2, 5]
    assert len(ds.lifts(1)) == 34


def test_hs_errors(tmp_path, standin_root):
    hs = scipy.io.loadmat(str(standin_root / "P1" / "HS_P1_S1.mat"), squeeze_me=False,
                          struct_as_record=True)["hs"]
    # keep the file small: first 1000 samples
    rec = hs[0, 0]
    for name, f in (("eeg", 1), ("kin", 1), ("env", 1), ("misc", 1), ("emg", 8)):
        rec[name][0, 0]["sig"] = rec[name][0, 0]["sig"][: 1000 * f]
    path = tmp_path / "HS_P1_S1.mat"
    scipy.io.savemat(str(path), {"hs": hs}, format="5")
    small = read_hs(path)
    assert small.eeg_uv.shape == (1000, 32) and small.kin.shape == (1000, 36)
    rec["eeg"][0, 0]["sig"] = rec["eeg"][0, 0]["sig"][:, :30]
    scipy.io.savemat(str(path), {"hs": hs}, format="5")
    with pytest.raises(DatasetError, match=r"'hs.eeg.sig': shape \(1000, 30\).*expected \(samples, 32\)"):
        read_hs(path)


def test_eeg_only_hs_series(tmp_path, standin_root):
    """HS_P{p}_ST.mat holds EEG only: it reads, and asking it for kinematics names what is missing."""
    hs = scipy.io.loadmat(str(standin_root / "P1" / "HS_P1_S1.mat"), squeeze_me=False,
                          struct_as_record=True)["hs"]
    rec = hs[0, 0]
    rec["eeg"][0, 0]["sig"] = rec["eeg"][0, 0]["sig"][:1000]
    for name in ("kin", "emg", "env", "misc"):
        rec[name] = np.zeros((0, 0))
    rec["series"] = np.array(["T"])
    (tmp_path / "P1").mkdir()
    path = tmp_path / "P1" / "HS_P1_ST.mat"
    scipy.io.savemat(str(path), {"hs": hs}, format="5")
    ds = WayEegGal(tmp_path)
    assert ds.has_hs(1, "T") and not ds.has_hs(1, 1)
    st = ds.load_hs(1, "T")
    assert st.series == "T" and st.n_samples == 1000 and st.kin is None and st.emg is None
    with pytest.raises(DatasetError, match="no kinematics in this series"):
        st.grip_force_n
