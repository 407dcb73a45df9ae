"""The synthetic stand-in: format, determinism, command line, default cache, and its physiology."""
from __future__ import annotations

import json
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from bci_data import standin
from bci_data.standin import emg as standin_emg
from bci_data.standin import participant, plan, series
from bci_data.dataset import ALL_LIFTS_COLUMNS, EEG_CHANNELS, WayEegGal, read_all_lifts, read_ws


@pytest.fixture(scope="module")
def ds(standin_root):
    return WayEegGal(standin_root)


@pytest.fixture(scope="module")
def lifts(ds):
    return ds.load_series(1, 1).lifts


@pytest.fixture(scope="module")
def all_lifts(ds):
    return ds.all_lifts(1)


def _win_arrays(ws: dict, field: str) -> list[np.ndarray]:
    return [ws["win"][0, i][field] for i in range(ws["win"].shape[1])]


# ---------------------------------------------------------------------------------------------
# command line, determinism, merging, default cache
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cli_root(tmp_path_factory, python_exe) -> Iterator[Path]:
    root = tmp_path_factory.mktemp("cli")
    proc = subprocess.run(
        [python_exe, "-m", "bci_data.standin", "--out", str(root), "--participants", "1",
         "--series", "4", "--seed", "3", "--no-hs"],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"\nstand-in: one series of {summary['lifts']} lifts generated and written in "
          f"{summary['seconds']:.2f} s (command line, one process)")
    assert summary["lifts"] == 34
    yield root
    shutil.rmtree(root, ignore_errors=True)


def test_cli_writes_the_format(cli_root):
    files = sorted(p.name for p in (cli_root / "P1").iterdir())
    assert files == ["P1_AllLifts.mat", "WS_P1_S4.mat"]  # --no-hs
    series = read_ws(cli_root / "P1" / "WS_P1_S4.mat")
    assert len(series.lifts) == 34
    stamp = json.loads((cli_root / standin.STAMP_NAME).read_text())
    assert (stamp["seed"], stamp["with_hs"], stamp["movement_dose"], stamp["tuning"]) == (3, False, 1.0, "linear")


def test_same_seed_same_data_across_processes(cli_root):
    t0 = time.perf_counter()
    out = standin.generate_series(1, 4, seed=3)
    print(f"\nstand-in: generate_series (34 lifts, in memory) took {time.perf_counter() - t0:.2f} s")
    from_cli = read_ws(cli_root / "P1" / "WS_P1_S4.mat")
    assert len(from_cli.lifts) == out["ws"]["win"].shape[1]
    for lift, eeg, emg, kin in zip(from_cli.lifts, _win_arrays(out["ws"], "eeg"),
                                   _win_arrays(out["ws"], "emg"), _win_arrays(out["ws"], "kin")):
        np.testing.assert_array_equal(lift.eeg_uv, np.multiply(eeg, 0.1, dtype=np.float32))
        np.testing.assert_array_equal(lift.emg, emg)
        np.testing.assert_array_equal(lift.kin_column("GF"), kin[:, 41])
    table = read_all_lifts(cli_root / "P1" / "P1_AllLifts.mat").table
    np.testing.assert_array_equal(np.isnan(table), np.isnan(out["all_lifts"]))
    np.testing.assert_array_equal(np.nan_to_num(table), np.nan_to_num(out["all_lifts"]))


def test_different_seed_or_participant_differs():
    a = plan.plan_series(participant.make_participant(1, 3), 4, 3)[1]
    b = plan.plan_series(participant.make_participant(1, 4), 4, 4)[1]
    assert [p.t["tLiftOff"] for p in a] != [p.t["tLiftOff"] for p in b]
    p1, p2 = participant.make_participant(1, 0), participant.make_participant(2, 0)
    assert np.linalg.norm(p1.rest_cm - p2.rest_cm) > 0.5
    c = np.corrcoef(p1.lf_topos.ravel(), p2.lf_topos.ravel())[0, 1]
    assert abs(c) < 0.9  # a different scalp mixing of the movement-related sources
    # participant 1 keeps the published P1 means; others are drawn around them
    assert p1.aperture_max_cm == 12.8 and p1.hand_start_mean_s == 2.34
    assert p2.aperture_max_cm != 12.8


def test_all_lifts_rows_of_other_series_are_kept(cli_root):
    standin.generate_dataset(cli_root, participants=[1], series=[7], seed=3, with_hs=False,
                             progress=False)
    al = read_all_lifts(cli_root / "P1" / "P1_AllLifts.mat")
    assert al.table.shape == (34 + 34, 43)
    assert sorted(set(al.column("Run").tolist())) == [4.0, 7.0]
    assert (al.column("BlockType")[al.column("Run") == 7] == 1).all()
    assert WayEegGal(cli_root).series(1) == [4, 7]


def test_bad_arguments(python_exe, tmp_path):
    proc = subprocess.run([python_exe, "-m", "bci_data.standin", "--out", str(tmp_path),
                           "--series", "10"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "series: 10 is not allowed; expected [1, 2, 3, 4, 5, 6, 7, 8, 9]" in proc.stderr
    with pytest.raises(ValueError, match="participants: 0 is not allowed"):
        standin.generate_dataset(tmp_path, participants=[0])
    with pytest.raises(ValueError, match="seed: expected a non-negative int"):
        standin.generate_dataset(tmp_path, seed=-1)


def test_default_dataset_is_cached_and_stamped(tmp_path, monkeypatch):
    monkeypatch.setattr(standin.cache, "DEFAULT_PARTICIPANTS", (2,))
    monkeypatch.setattr(standin.cache, "DEFAULT_SERIES", (4,))
    monkeypatch.setenv("BCI_CACHE_DIR", str(tmp_path / "cache"))
    root = standin.default_dataset(with_hs=False)
    assert root == tmp_path / "cache" / "standin"
    ws = root / "P2" / "WS_P2_S4.mat"
    first = ws.stat().st_mtime_ns
    t0 = time.perf_counter()
    assert standin.default_dataset(with_hs=False) == root
    assert time.perf_counter() - t0 < 2.0 and ws.stat().st_mtime_ns == first  # not regenerated
    stamp = root / "STANDIN_STAMP.json"
    data = json.loads(stamp.read_text())
    assert data["generator"] == standin.generator_stamp()
    data["generator"] = "an older generator"
    stamp.write_text(json.dumps(data))
    standin.default_dataset(with_hs=False)
    assert ws.stat().st_mtime_ns != first  # a changed generator regenerates
    assert json.loads(stamp.read_text())["generator"] == standin.generator_stamp()
    assert len(WayEegGal(root).lifts(2)) == 34


def test_series_make_up():
    pm = participant.make_participant(1, 0)
    for s in range(1, 10):
        block, plans, _ = plan.plan_series(pm, s, 0)
        weights = {p.weight_id for p in plans}
        surfaces = {p.surface_id for p in plans}
        if s in (1, 4, 7, 8, 9):
            assert (block, weights, surfaces, len(plans)) == (1, {1, 2, 4}, {3}, 34)
        elif s in (2, 6):
            assert (block, weights, surfaces, len(plans)) == (2, {2}, {1, 2, 3}, 34)
        else:
            assert (block, weights, surfaces, len(plans)) == (3, {1, 2}, {1, 3}, 28)
        assert plans[0].prev_weight_id == -1
        assert all(b.prev_weight_id == a.weight_id for a, b in zip(plans, plans[1:]))
    with pytest.raises(ValueError, match="series: 10 is not a series of the protocol"):
        series.simulate_series(pm, 10, 0)


# ---------------------------------------------------------------------------------------------
# physiology (participant 1: the real P1's figures)
# ---------------------------------------------------------------------------------------------
P1_MEANS_S = {"tHandStart": 2.34, "tGripAparture_Max": 2.88, "tFirstDigitTouch": 3.07,
              "tBothDigitTouch": 3.09, "tBothStartLoadPhase": 3.14, "tLiftOff": 3.35,
              "LEDOff": 5.61, "tReplace": 6.38, "tBothReleased": 6.60, "tHandStop": 7.12}


def test_event_times_follow_the_real_participant(all_lifts):
    for name, mean in P1_MEANS_S.items():
        got = np.mean(all_lifts.column(name))
        assert abs(got - mean) < 0.12, (name, got, mean)
    assert abs(np.mean(all_lifts.column("Dur_Reach")) - 0.73) < 0.05
    assert abs(np.mean(all_lifts.column("tReplace") - all_lifts.column("LEDOff")) - 0.76) < 0.06
    assert np.all(all_lifts.column("LEDOn") == 2.0)


def test_grip_aperture_and_reach(lifts, all_lifts):
    ap_max, rest, hold, speed = [], [], [], []
    for lift in lifts:
        ev = lift.events
        t = lift.eeg_t_s
        ap_cm = 100.0 * np.linalg.norm(lift.index_m - lift.thumb_m, axis=1)
        reach = (t >= ev.hand_start_s) & (t <= ev.both_digit_touch_s)
        ap_max.append(ap_cm[reach].max())
        rest.append(np.median(ap_cm[t < ev.hand_start_s - 0.1]))
        hold.append(np.median(ap_cm[(t > ev.lift_off_s) & (t < ev.led_off_s)]))
        # the aperture peaks in the reach, before the digits touch the object
        assert ev.hand_start_s < t[np.flatnonzero(reach)[np.argmax(ap_cm[reach])]] < ev.first_digit_touch_s
        wrist = lift.wrist_m * 100.0
        v = np.linalg.norm(np.gradient(wrist, 1 / 500.0, axis=0), axis=1)
        v = np.convolve(v, np.ones(10) / 10, mode="same")
        speed.append(v[(t >= ev.hand_start_s) & (t <= ev.first_digit_touch_s)].max())
    assert abs(np.mean(ap_max) - 12.8) < 0.4 and np.std(ap_max) < 0.7
    assert np.all(np.array(rest) < 6.0) and np.all(np.abs(np.array(hold) - 6.0) < 1.0)
    np.testing.assert_allclose(all_lifts.column("GripAparture_Max"), ap_max, atol=0.05)
    assert abs(np.mean(speed) - 73.5) < 12.0  # P1: 73.5 (7.2) cm/s


def test_forces_by_weight(lifts, all_lifts):
    cur_w = all_lifts.column("CurW")
    lf_hold = {w: all_lifts.column("LF_Hold")[cur_w == w].mean() for w in (1, 2, 4)}
    gf_hold = {w: all_lifts.column("GF_Hold")[cur_w == w].mean() for w in (1, 2, 4)}
    assert lf_hold[1] < lf_hold[2] < lf_hold[4]
    assert gf_hold[1] < gf_hold[2] < gf_hold[4]
    for w, expected in ((1, 1.72), (2, 3.43), (4, 6.73)):  # P1's LF_Hold by weight
        assert abs(lf_hold[w] - expected) / expected < 0.1, (w, lf_hold[w])
    assert np.all(all_lifts.column("GF_Max") > all_lifts.column("GF_Hold"))
    for lift in lifts:
        ev, t, gf, lf = lift.events, lift.eeg_t_s, lift.grip_force_n, lift.load_force_n
        # weight-series windows overlap: the previous lift's release may lie in the first second
        free = ((t > 1.2) & (t < ev.first_digit_touch_s - 0.03)) | (t > ev.both_released_s + 0.03)
        assert np.abs(gf[free]).max() < 0.1 and np.abs(lf[free]).max() < 0.1
        # load force reaches the object's weight at lift-off
        i = np.argmin(np.abs(t - ev.lift_off_s))
        hold = (t > ev.led_off_s - 0.5) & (t < ev.led_off_s)
        assert abs(lf[i] - lf[hold].mean()) < 0.15 * lf[hold].mean() + 0.05


def test_object_rises_only_between_lift_off_and_replace(lifts):
    for lift in lifts:
        ev, t = lift.events, lift.eeg_t_s
        h_cm = 100.0 * (lift.object_height_m - np.median(lift.object_height_m[t < ev.hand_start_s]))
        lifted = (t >= ev.lift_off_s) & (t <= ev.replace_s)
        own = t > 1.2  # the previous lift's replace may lie in an overlapping window's first second
        assert np.abs(h_cm[~lifted & own]).max() < 0.2
        assert 2.0 < h_cm[lifted].max() < 10.0  # a few cm
        first_up = t[np.flatnonzero((h_cm > 0.2) & own)[0]]
        assert ev.lift_off_s <= first_up < ev.lift_off_s + 0.2
        # the hand carries the object: both rise together
        hold = lifted & (t < ev.led_off_s)
        mid_z = lift.midpoint_m[:, 2]
        assert np.corrcoef(mid_z[hold], lift.object_height_m[hold])[0, 1] > 0.95


def test_eeg_amplitude_blinks_alpha_and_mains(lifts):
    eeg = np.concatenate([x.eeg_uv - x.eeg_uv.mean(axis=0) for x in lifts[:12]])
    std = eeg.std(axis=0)
    assert 10.0 < np.median(std) < 60.0  # tens of microvolts
    fp1, o1, oz = (EEG_CHANNELS.index(c) for c in ("Fp1", "O1", "Oz"))
    # blinks: large deflections at Fp1, not at O1 (in the blinks' band, 0.5-4 Hz)
    sos = scipy.signal.butter(2, [0.5, 4.0], btype="band", fs=500.0, output="sos")
    bp = scipy.signal.sosfiltfilt(sos, eeg, axis=0)
    assert np.percentile(np.abs(bp[:, fp1]), 99.9) > 60.0
    assert np.percentile(np.abs(bp[:, fp1]), 99.9) > 1.5 * np.percentile(np.abs(bp[:, o1]), 99.9)
    f, p = scipy.signal.welch(eeg, fs=500.0, nperseg=1000, axis=0)
    band = (f > 4) & (f < 40)
    peak = f[band][np.argmax(p[band, oz])]
    assert 8.0 <= peak <= 13.0
    i50, i45, i55 = (np.argmin(np.abs(f - x)) for x in (50.0, 45.0, 55.0))
    assert np.median(p[i50] / (0.5 * (p[i45] + p[i55]))) > 2.0


def test_mu_beta_desynchronise_over_left_motor_cortex(lifts):
    sos = scipy.signal.butter(4, [8.0, 30.0], btype="band", fs=500.0, output="sos")
    left = [EEG_CHANNELS.index(c) for c in ("C3", "CP5", "CP1", "FC5", "FC1")]
    right = [EEG_CHANNELS.index(c) for c in ("C4", "CP6", "CP2", "FC6", "FC2")]
    move, rest = {"l": [], "r": []}, {"l": [], "r": []}
    for lift in lifts:
        car = lift.eeg_uv - lift.eeg_uv.mean(axis=1, keepdims=True)
        x = scipy.signal.sosfiltfilt(sos, car, axis=0) ** 2
        t, ev = lift.eeg_t_s, lift.events
        m = (t > ev.hand_start_s) & (t < ev.first_digit_touch_s)
        r = (t > 0.3) & (t < 1.8)
        for k, ch in (("l", left), ("r", right)):
            move[k].append(x[m][:, ch].mean())
            rest[k].append(x[r][:, ch].mean())
    ratio_l = np.mean(move["l"]) / np.mean(rest["l"])
    ratio_r = np.mean(move["r"]) / np.mean(rest["r"])
    assert ratio_l < 0.85 and ratio_l < ratio_r


@pytest.fixture(scope="module")
def simulated():
    """One series of participant 1 with EEG components separated (seed of the session fixture)."""
    pm = participant.make_participant(1, 1234)
    _, plans, sig = series.simulate_series(pm, 1, 1234)
    _, _, mov = series.simulate_series(pm, 1, 1234, eeg_components=("movement",))
    kin, ap = sig.kin_cm, sig.aperture_cm
    rng = np.random.default_rng(5)
    emg, parts = standin_emg.simulate_emg(pm, plans, kin, ap, -kin[:, 41], rng, return_parts=True)
    return pm, plans, kin, ap, sig.eeg_uv, mov.eeg_uv, emg, parts


def _lagged_fit_r(x: np.ndarray, y: np.ndarray, lag: int) -> float:
    """Mean correlation of y(t + lag) (each column) with its least-squares fit from x(t), fitted
    on the first half of the samples and scored on the second."""
    y = y.reshape(len(y), -1)
    xs, ys = (x[:len(x) - lag], y[lag:]) if lag >= 0 else (x[-lag:], y[:len(y) + lag])
    half = len(ys) // 2
    a = np.c_[xs, np.ones(len(xs))]
    w = np.linalg.lstsq(a[:half], ys[:half], rcond=None)[0]
    pred = a[half:] @ w
    return float(np.mean([np.corrcoef(pred[:, j], ys[half:, j])[0, 1] for j in range(y.shape[1])]))


def test_movement_component_is_small_and_leads_the_hand(simulated):
    pm, plans, kin, ap, full, movement, _, _ = simulated
    sos = scipy.signal.butter(2, [0.1, 3.0], btype="band", fs=500.0, output="sos")
    car = lambda x: x - x.mean(axis=1, keepdims=True)  # noqa: E731
    mov = scipy.signal.sosfiltfilt(sos, car(movement), axis=0)[::5]  # 100 Hz
    eeg = scipy.signal.sosfiltfilt(sos, car(full), axis=0)[::5]
    assert 0.5 < mov.std(axis=0).max() < 8.0  # a few microvolts at best
    assert np.median(eeg.std(axis=0)) > 4.0 * np.median(mov.std(axis=0))  # low SNR
    hand = 0.5 * (kin[:, [19, 23, 27]] + kin[:, [20, 24, 28]])[::5]
    vel = np.gradient(hand, 0.01, axis=0)
    lags = np.arange(-10, 41, 2)  # -100 .. 400 ms at 100 Hz
    r = np.array([_lagged_fit_r(mov, vel, lag) for lag in lags])
    best_s = lags[np.argmax(r)] / 100.0
    print(f"\nmovement component: best lead {best_s * 1000:.0f} ms (model lead {pm.lead_s * 1000:.0f} ms),"
          f" r alone {r.max():.2f}")
    assert 0.1 <= best_s <= 0.3 and abs(best_s - pm.lead_s) <= 0.05
    assert r.max() > 0.5  # the component itself tracks the hand
    r_full = _lagged_fit_r(eeg, vel, int(pm.lead_s * 100))
    print(f"linear read-out of hand velocity from the full EEG: r = {r_full:.2f}")
    assert 0.02 < r_full < 0.6  # present in the real EEG, but weak


def _envelopes(emg: np.ndarray, n: int) -> np.ndarray:
    """RMS envelope per 500 Hz sample, smoothed over 100 ms, shape (n, 5)."""
    env = np.sqrt((emg.reshape(n, 8, 5) ** 2).mean(axis=1))
    k = np.ones(50) / 50
    return np.stack([np.convolve(env[:, j], k, mode="same") for j in range(5)], axis=1)


def test_emg_comes_from_what_each_muscle_must_produce(simulated):
    pm, plans, kin, ap, full, _, emg, parts = simulated
    n = kin.shape[0]
    env = _envelopes(emg, n)
    gf = -kin[:, 41]  # stored negative, as in the real files
    r = lambda a, b: np.corrcoef(a, b)[0, 1]  # noqa: E731
    assert r(env[:, 4], gf) > 0.5 and r(env[:, 2], gf) > 0.5   # FDI, flexor digitorum: grip
    # holding a heavier object takes more shoulder and elbow torque
    hold = {1: [], 4: []}
    for p in plans:
        if p.weight_id in hold:
            a = p.start_sample + int((p.t["tLiftOff"] + 0.5) * 500)
            b = p.start_sample + int(p.t["LEDOff"] * 500)
            hold[p.weight_id].append(env[a:b].mean(axis=0))
    h1, h4 = np.mean(hold[1], axis=0), np.mean(hold[4], axis=0)
    print(f"\nhold EMG, 660 g / 165 g: deltoid {h4[0] / h1[0]:.2f}, brachioradialis {h4[1] / h1[1]:.2f}")
    assert h4[0] > 1.1 * h1[0] and h4[1] > 1.3 * h1[1]
    # the arm resting on the table between lifts needs little shoulder torque
    rest = np.concatenate([np.arange(p.start_sample + 200, p.start_sample + 800) for p in plans[1:]])
    assert env[rest, 0].mean() < 0.5 * np.mean([h[0] for h in hold[1]])


def test_emg_varies_as_real_emg_does(simulated):
    pm, plans, kin, ap, _, _, emg, parts = simulated
    n = kin.shape[0]
    # co-contraction drawn anew for each lift
    assert np.std(np.log(parts.lift_cocontraction)) > 0.25
    # the same weight held from lift to lift: the EMG varies much more than the load force does
    env = _envelopes(emg, n)
    per_lift_env, per_lift_lf = [], []
    for p in plans:
        if p.weight_id == 2:
            a = p.start_sample + int((p.t["tLiftOff"] + 0.5) * 500)
            b = p.start_sample + int(p.t["LEDOff"] * 500)
            per_lift_env.append(env[a:b, 1].mean())
            per_lift_lf.append(kin[a:b, 38].mean())
    cv = lambda x: np.std(x) / np.mean(x)  # noqa: E731
    assert cv(per_lift_env) > 3.0 * cv(per_lift_lf)
    # signal-dependent noise: the activation's fluctuation about its drive grows with the drive
    drive = parts.demand + parts.cocontraction
    resid = parts.activation - drive - pm.tone[None, :]
    j = 4  # first dorsal interosseus
    high, low = drive[:, j] > np.percentile(drive[:, j], 90), drive[:, j] < np.percentile(drive[:, j], 30)
    assert resid[high, j].std() > 3.0 * resid[low, j].std()
    # each electrode's gain drifts over the series
    assert np.all(parts.gain.std(axis=0) > 0.01)
    # crosstalk: the flexor's activity shows on the neighbouring extensor electrode
    assert pm.emg_crosstalk[3, 2] > 0.0 and pm.emg_crosstalk[0, 4] == 0.0


def test_every_participant_lead_is_drawn_from_one_distribution():
    leads = np.array([participant.make_participant(p, 0).lead_s for p in range(1, 13)])
    assert np.all((leads >= 0.1) & (leads <= 0.3)) and leads.std() > 0.03
    assert participant.make_participant(1, 0).lead_s != 0.2


# ---------------------------------------------------------------------------------------------
# the real files' conventions: AllLifts within P1's figures (docs/way-eeg-gal.md)
# ---------------------------------------------------------------------------------------------
SEED = 1234  # the session fixture's seed


@pytest.fixture(scope="module")
def tables(all_lifts):
    """P1's AllLifts rows of a weight (from the file), a friction and a mixed series."""
    return {1: all_lifts.table, 2: standin.all_lifts_table(1, 2, SEED),
            3: standin.all_lifts_table(1, 3, SEED)}


def _col(table, name):
    return table[:, ALL_LIFTS_COLUMNS.index(name)]


def test_all_lifts_table_is_what_the_file_holds(all_lifts):
    np.testing.assert_array_equal(np.nan_to_num(standin.all_lifts_table(1, 1, SEED), nan=-7.0),
                                  np.nan_to_num(all_lifts.table, nan=-7.0))


def test_spacing_window_length_and_overlap_by_block_type(tables, lifts):
    pm = participant.make_participant(1, SEED)
    for s_id, table in tables.items():
        start = _col(table, "StartTime")
        assert start[0] == 2.002  # every series' first LED-on, as P1's
        assert np.all(_col(table, "LEDOn") == 2.0)  # event times in window time
        plans = plan.plan_series(pm, s_id, SEED)[1]
        w0 = np.array([p.start_sample for p in plans])
        w1 = w0 + np.array([p.n_samples for p in plans])
        np.testing.assert_array_equal(np.round(start * 500).astype(int) - 1000, w0)
        length = (w1 - w0) / 500.0
        assert 8.45 <= np.median(length) <= 8.75  # P1: 8.5-8.7 s median per series
        spacing = np.diff(start)
        overlap = (w1[:-1] - w0[1:]) / 500.0
        block = int(_col(table, "BlockType")[0])
        print(f"\nS{s_id} block {block}: spacing median {np.median(spacing):.2f} s "
              f"({spacing.min():.2f}-{spacing.max():.2f}), window {np.median(length):.2f} s, "
              f"overlapping {np.mean(overlap > 0):.2f}, overlap median {np.median(overlap):.2f} s")
        if block == 1:  # weight series: 6.8 s (5.7-8.6), every pair overlapping by 1.7 s median
            assert 6.4 <= np.median(spacing) <= 7.2 and spacing.min() >= 5.699 and spacing.max() <= 9.0
            assert np.all(overlap > 0) and 1.3 <= np.median(overlap) <= 2.2
        else:  # friction and mixed: about 15 s (12.9-19.7), none overlapping, 6-11 s of rest
            assert 14.0 <= np.median(spacing) <= 16.0
            assert spacing.min() >= 12.899 and spacing.max() <= 19.701
            assert np.all(overlap < 0) and 5.0 <= np.median(-overlap) <= 11.0
    # the written windows have the planned lengths
    np.testing.assert_array_equal([x.n_samples for x in lifts],
                                  [p.n_samples for p in plan.plan_series(pm, 1, SEED)[1]])


def test_forces_by_surface_and_weight_as_p1(tables):
    t = np.vstack(list(tables.values()))
    gf, lf = _col(t, "GF_Hold"), _col(t, "LF_Hold")
    surf, weight = _col(t, "CurS"), _col(t, "CurW")
    ratio = {s: float(np.median(gf[surf == s] / lf[surf == s])) for s in (1, 2, 3)}
    print(f"\nGF/LF at hold by surface 1/2/3: {ratio[1]:.2f} / {ratio[2]:.2f} / {ratio[3]:.2f} "
          "(P1: 2.53 / 2.32 / 1.29)")
    for s, p1 in ((1, 2.53), (2, 2.32), (3, 1.29)):
        assert abs(ratio[s] - p1) / p1 < 0.15, (s, ratio[s], p1)
    assert ratio[3] < ratio[2] and ratio[3] < ratio[1]  # sandpaper the grippiest
    for w, p1 in ((1, 1.72), (2, 3.43), (4, 6.73)):  # P1's LF_Hold by weight
        assert abs(np.median(lf[weight == w]) - p1) / p1 < 0.1
    # GF_Hold by weight (P1's medians 3.3 / 6.5 / 6.3 N over all its series); the weight-series
    # share of the pooled lifts sets weight 2's, so weights 1 and 4 are held to P1's
    gfw = {w: float(np.median(gf[weight == w])) for w in (1, 2, 4)}
    print(f"GF_Hold median by weight 1/2/4: {gfw[1]:.2f} / {gfw[2]:.2f} / {gfw[4]:.2f} (P1: 3.3 / 6.5 / 6.3)")
    assert abs(gfw[1] - 3.3) / 3.3 < 0.2 and abs(gfw[4] - 6.3) / 6.3 < 0.2
    assert 3.3 < gfw[2] < 8.0
    for name, (m, sd) in {"GF_Max": (7.5, 2.7), "LF_Max": (4.2, 1.8), "GF_Hold": (5.6, 2.2),
                          "LF_Hold": (3.6, 1.7)}.items():
        assert abs(np.mean(_col(t, name)) - m) < sd, name
