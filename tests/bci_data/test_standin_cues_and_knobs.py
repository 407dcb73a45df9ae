"""The stand-in's cue-locked and artefact components (VEP, saccades, blinks, scalp muscle) and the
knobs of its movement component (dose, lead, tuning, mixing drift, sources, variants)."""
from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import scipy.signal

from bci_data import standin
from bci_data.dataset import EEG_CHANNELS, WayEegGal
from bci_data.standin import eeg as standin_eeg
from bci_data.standin import emg as standin_emg
from bci_data.standin import kinematics, participant, plan, series

SEED = 1234
FS = 500.0
CH = {c: i for i, c in enumerate(EEG_CHANNELS)}
ALL_BUT_MOVEMENT = tuple(c for c in standin_eeg.EEG_COMPONENTS if c != "movement")


@pytest.fixture(scope="module")
def state():
    """Participant 1, series 1: plan, kinematics and EMG as simulate_series makes them, and the
    random state the EEG starts from (so the EEG alone can be rerun with other components or knobs)."""
    pm = participant.make_participant(1, SEED)
    _, plans, n = plan.plan_series(pm, 1, SEED)
    rng = np.random.default_rng(np.random.SeedSequence([SEED, 7003, 1, 1]))
    kin, ap, engaged = kinematics.simulate_kinematics(pm, plans, n, rng)
    _, parts = standin_emg.simulate_emg(pm, plans, kin, ap, -kin[:, 41], rng, return_parts=True)
    return {"pm": pm, "plans": plans, "kin": kin, "ap": ap, "engaged": engaged, "parts": parts,
            "rng": rng.bit_generator.state, "cache": {}}


def _eeg(state, components=standin_eeg.EEG_COMPONENTS, **knobs):
    """(eeg_uv, sources) of the state's series with these components and knobs (cached)."""
    key = (tuple(components), tuple(sorted(knobs.items())))
    if key not in state["cache"]:
        pm = participant.make_participant(1, SEED, **knobs)
        rng = np.random.default_rng()
        rng.bit_generator.state = state["rng"]
        state["cache"][key] = standin_eeg.simulate_eeg(
            pm, state["plans"], state["kin"], state["ap"], -state["kin"][:, 41], state["engaged"], rng,
            tuple(components), muscle_activation=state["parts"].activation,
            lf_topos=standin_eeg.movement_mixing(pm, 1, SEED), return_sources=True)
    return state["cache"][key]


def _event_samples(plans, name):
    return np.array([p.start_sample + int(round(p.t[name] * FS)) for p in plans])


def _mask(plans, n, a, b, da=0.0, db=0.0):
    m = np.zeros(n, dtype=bool)
    for p in plans:
        m[p.start_sample + int((p.t[a] + da) * FS):p.start_sample + int((p.t[b] + db) * FS)] = True
    return m


def _locked_average(x, samples, pre=100, post=300):
    ep = np.stack([x[i - pre:i + post] for i in samples])
    return (ep - ep[:, :pre].mean(axis=1, keepdims=True)).mean(axis=0)


# ---------------------------------------------------------------------------------------------
# the dose: 0 is no movement component at all, and it scales the component linearly
# ---------------------------------------------------------------------------------------------
def test_dose_zero_is_the_eeg_without_the_movement_component(state):
    pm0 = participant.make_participant(1, SEED, movement_dose=0.0)
    _, plans, dose0 = series.simulate_series(pm0, 1, SEED)
    _, _, off = series.simulate_series(participant.make_participant(1, SEED), 1, SEED,
                                       eeg_components=ALL_BUT_MOVEMENT)
    np.testing.assert_array_equal(dose0.eeg_uv, off.eeg_uv)  # sample for sample
    assert not np.any(dose0.movement_sources)
    np.testing.assert_array_equal(dose0.eeg_uv, _eeg(state, movement_dose=0.0)[0])
    np.testing.assert_array_equal(dose0.kin_cm, state["kin"])  # the knob changes nothing else
    # dose 1 differs from dose 0 where the hand moves, by the component's few microvolts
    eeg1 = _eeg(state)[0]
    reach = _mask(plans, len(eeg1), "tHandStart", "tFirstDigitTouch")
    diff = eeg1 - dose0.eeg_uv
    diff_rms = (diff[reach] - diff[reach].mean(axis=0)).std(axis=0)
    print(f"\ndose 1 - dose 0 during reaches: rms {diff_rms.max():.2f} uV at the largest channel")
    assert 0.5 < diff_rms.max() < 10.0


def test_dose_scales_the_movement_component_linearly(state):
    e0, s0 = _eeg(state, movement_dose=0.0)
    e1, s1 = _eeg(state)
    e2, s2 = _eeg(state, movement_dose=2.0)
    np.testing.assert_allclose(s2, 2.0 * s1, rtol=1e-12)
    np.testing.assert_allclose(e2 - e0, 2.0 * (e1 - e0), atol=1e-9)
    assert np.abs(e1 - e0).max() > 1.0


# ---------------------------------------------------------------------------------------------
# the visual evoked response to the LED
# ---------------------------------------------------------------------------------------------
def test_vep_is_time_locked_to_the_led_over_occipital_channels(state):
    pm, plans = state["pm"], state["plans"]
    vep = _eeg(state, ("vep",))[0]
    on = _event_samples(plans, "LEDOn")
    avg = _locked_average(vep, on)
    t_ms = (np.arange(-100, 300) / FS) * 1000.0
    occ = [CH[c] for c in ("O1", "Oz", "O2")]
    frontal = [CH[c] for c in ("Fp1", "Fp2", "F7", "F3", "Fz", "F4", "F8")]
    peak = np.abs(avg).max(axis=0)
    for j in occ:  # the flash VEP's P2 (about 120 ms), then the N3
        i_p2 = np.argmax(avg[:, j])
        assert 95.0 <= t_ms[i_p2] <= 150.0, t_ms[i_p2]
        assert 140.0 <= t_ms[np.argmin(np.where(t_ms > t_ms[i_p2], avg[:, j], 0.0))] <= 200.0
        assert 1.0 < avg[i_p2, j] < 10.0  # a few microvolts
    assert peak[frontal].max() < 0.05 * peak[occ].min()
    assert peak[[CH["P7"], CH["P8"], CH["PO9"], CH["PO10"]]].min() > 0.3 * peak[occ].min()
    assert np.all(np.abs(avg[t_ms < 0]) < 1e-9)  # nothing before the LED
    # lift-to-lift jitter of latency and amplitude
    oz = vep[:, CH["Oz"]]
    lat = [np.argmax(oz[i:i + 100]) / FS for i in on]
    amp = [oz[i:i + 100].max() for i in on]
    assert 0.003 < np.std(lat) < 0.03 and np.std(amp) / np.mean(amp) > 0.15
    # the LED-off response: the same shape, smaller
    off_avg = _locked_average(vep, _event_samples(plans, "LEDOff"))
    ratio = off_avg[:, CH["Oz"]].max() / avg[:, CH["Oz"]].max()
    assert 0.25 < ratio < 0.9 and abs(ratio - pm.vep_off_ratio) < 0.2
    # and it is there, if weak, in the full EEG's average over the series' 34 lifts
    sos = scipy.signal.butter(2, [1.0, 30.0], btype="band", fs=FS, output="sos")
    full_avg = _locked_average(scipy.signal.sosfiltfilt(sos, _eeg(state)[0], axis=0), on)
    vep_avg = _locked_average(scipy.signal.sosfiltfilt(sos, vep, axis=0), on)
    w = (t_ms > 50) & (t_ms < 300)
    r = np.mean([np.corrcoef(full_avg[w, j], vep_avg[w, j])[0, 1] for j in occ])
    print(f"\nLED-on average over {len(on)} lifts, full EEG vs VEP alone at O1/Oz/O2: r = {r:.2f}")
    assert r > 0.2


# ---------------------------------------------------------------------------------------------
# eye movements and blinks
# ---------------------------------------------------------------------------------------------
def test_saccades_to_the_object_after_the_cue_and_back(state):
    pm, plans = state["pm"], state["plans"]
    eog = _eeg(state, ("saccades",))[0]
    f7, f8, fp1 = eog[:, CH["F7"]], eog[:, CH["F8"]], eog[:, CH["Fp1"]]
    assert np.corrcoef(f7, f8)[0, 1] < -0.95  # horizontal EOG: F7 and F8 in antiphase
    hold = _mask(plans, len(eog), "tLiftOff", "LEDOff")
    h_uv = pm.saccade_target_deg[0] * pm.eog_h_uv_per_deg
    assert abs(np.median(f8[hold]) - h_uv) < 0.3 * abs(h_uv)  # about 3 uV per degree
    assert np.median(fp1[hold]) < -10.0  # looking down at the object: frontal poles negative
    latency = []
    for i in _event_samples(plans, "LEDOn"):
        moved = np.abs(f8[i:i + 400]) > 0.5 * abs(h_uv)
        latency.append(np.argmax(moved) / FS)
    print(f"\nsaccade after LED-on: median {np.median(latency) * 1000:.0f} ms (model "
          f"{pm.saccade_latency_s * 1000:.0f} ms)")
    assert 0.15 < np.median(latency) < 0.3 and np.std(latency) > 0.01
    back = _mask(plans, len(eog), "tHandStop", "tHandStop", da=0.55, db=0.9)
    assert np.abs(eog[back]).max() < 1e-6  # the gaze is back at rest


def test_blinks_follow_the_end_of_the_trial(state):
    plans = state["plans"]
    fp1 = _eeg(state, ("blinks",))[0][:, CH["Fp1"]]
    peaks, _ = scipy.signal.find_peaks(fp1, height=40.0, distance=int(0.3 * FS))
    n = len(fp1)
    after = _mask(plans, n, "tHandStop", "tHandStop", db=0.8)
    during = _mask(plans, n, "tHandStart", "LEDOff")
    rate_after = after[peaks].sum() / (after.sum() / FS)
    rate_during = during[peaks].sum() / (during.sum() / FS)
    print(f"\nblinks per s: {rate_after:.2f} after the trial, {rate_during:.2f} during it, "
          f"{len(peaks) / (n / FS):.2f} overall")
    assert rate_after > 0.4 and rate_after > 4.0 * rate_during
    assert 0.1 < len(peaks) / (n / FS) < 0.6  # 6-36 a minute


# ---------------------------------------------------------------------------------------------
# scalp muscle activity
# ---------------------------------------------------------------------------------------------
def test_muscle_artefact_rises_over_temporal_channels_in_reach_and_grip(state):
    plans = state["plans"]
    eeg = _eeg(state)[0]
    n = len(eeg)
    move = _mask(plans, n, "tHandStart", "LEDOff")
    rest = _mask(plans, n, "LEDOn", "LEDOn", da=-1.7, db=-0.2) & ~move
    sos = scipy.signal.butter(4, [60.0, 140.0], btype="band", fs=FS, output="sos")
    power = scipy.signal.sosfiltfilt(sos, eeg, axis=0) ** 2
    ratio = power[move].mean(axis=0) / power[rest].mean(axis=0)
    temporal = [CH[c] for c in ("T7", "T8", "TP9", "TP10")]
    midline = [CH[c] for c in ("Cz", "Pz", "Oz", "Fz")]
    print("\n60-140 Hz power, reach to LED-off / rest: " +
          ", ".join(f"{c} {ratio[CH[c]]:.2f}" for c in ("T7", "T8", "TP9", "TP10", "Cz", "Pz")))
    assert ratio[temporal].mean() > 1.5 and ratio[midline].max() < 1.2
    # broadband: a 40 Hz low-pass (the decoder's) keeps a little of it
    muscle = _eeg(state, ("muscle",))[0][:, CH["TP9"]]
    low = scipy.signal.sosfiltfilt(scipy.signal.butter(4, 40.0, fs=FS, output="sos"), muscle)
    kept = low.std() / muscle.std()
    print(f"scalp EMG at TP9 kept by a 40 Hz low-pass: {kept:.2f} of its rms")
    assert 0.1 < kept < 0.6
    # it follows the arm's activation the EMG generator computes
    env = np.convolve(muscle ** 2, np.ones(250) / 250, mode="same")
    drive = state["parts"].activation[:, [0, 1]].mean(axis=1)
    assert np.corrcoef(env, drive)[0, 1] > 0.5


# ---------------------------------------------------------------------------------------------
# lead, tuning, mixing drift
# ---------------------------------------------------------------------------------------------
def _best_lead_s(sources, kin, lags_s=np.arange(0.0, 0.61, 0.02)):
    """Lag at which the sources' least-squares fit of the hand's velocity is best (100 Hz)."""
    x = sources[::5, :4]
    hand = 0.5 * (kin[:, [19, 23, 27]] + kin[:, [20, 24, 28]])[::5]
    vel = np.gradient(hand, 0.01, axis=0)
    r = []
    for lag in (int(round(s * 100)) for s in lags_s):
        xs, ys = x[:len(x) - lag], vel[lag:]
        a = np.c_[xs, np.ones(len(xs))]
        pred = a @ np.linalg.lstsq(a, ys, rcond=None)[0]
        r.append(np.mean([np.corrcoef(pred[:, j], ys[:, j])[0, 1] for j in range(3)]))
    return float(lags_s[int(np.argmax(r))])


def test_lead_override_moves_the_sources_and_nothing_else(state):
    pm = state["pm"]
    pm35 = participant.make_participant(1, SEED, movement_lead_s=0.35)
    assert pm35.lead_s == 0.35 and pm35.lead_overridden and not pm.lead_overridden
    np.testing.assert_array_equal(pm35.lf_topos, pm.lf_topos)
    assert pm35.vep_uv == pm.vep_uv and pm35.lead_jitter_s == pm.lead_jitter_s
    own = _best_lead_s(_eeg(state)[1], state["kin"])
    moved = _best_lead_s(_eeg(state, movement_lead_s=0.35)[1], state["kin"])
    print(f"\nbest lead of the sources over the hand: {own * 1000:.0f} ms (participant's "
          f"{pm.lead_s * 1000:.0f} ms), {moved * 1000:.0f} ms with movement_lead_s=0.35")
    assert abs(own - pm.lead_s) <= 0.04 and abs(moved - 0.35) <= 0.04
    np.testing.assert_array_equal(_eeg(state, ALL_BUT_MOVEMENT, movement_lead_s=0.35)[0],
                                  _eeg(state, ALL_BUT_MOVEMENT)[0])


def test_nonlinear_tuning_is_not_a_linear_read_out_of_the_kinematics(state):
    kin, ap, pm = state["kin"], state["ap"], state["pm"]
    lag = int(round(pm.lead_s * FS))
    hand = 0.5 * (kin[:, [19, 23, 27]] + kin[:, [20, 24, 28]])
    vel = np.gradient(hand, 1 / FS, axis=0)
    x = np.c_[vel, hand, ap, -kin[:, 41], np.ones(len(kin))][lag:]

    def r2(sources):
        y = sources[:len(sources) - lag, :4]
        resid = y - x @ np.linalg.lstsq(x, y, rcond=None)[0]
        return 1.0 - resid.var(axis=0).sum() / y.var(axis=0).sum()

    lin, nonlin = r2(_eeg(state)[1]), r2(_eeg(state, tuning="nonlinear")[1])
    print(f"\nsources explained by a linear function of the kinematics: R2 {lin:.2f} (linear tuning), "
          f"{nonlin:.2f} (nonlinear)")
    assert lin > 0.8 and nonlin < lin - 0.15
    speed = np.linalg.norm(vel, axis=1)[lag:]
    s_nl = _eeg(state, tuning="nonlinear")[1][:len(kin) - lag, :4]
    fit = np.c_[s_nl, np.ones(len(s_nl))]
    pred = fit @ np.linalg.lstsq(fit, speed, rcond=None)[0]
    assert np.corrcoef(pred, speed)[0, 1] > 0.8  # the hand's speed is in the sources


def test_mixing_drifts_from_series_to_series(state):
    pm = participant.make_participant(1, SEED, mixing_drift=0.1)
    m = {s: standin_eeg.movement_mixing(pm, s, SEED) for s in (1, 2, 3)}
    np.testing.assert_array_equal(m[1], pm.lf_topos)
    step = np.linalg.norm(m[2] - m[1], axis=0) / np.linalg.norm(m[1], axis=0)
    np.testing.assert_allclose(step, 0.1, rtol=1e-9)
    assert np.all(np.linalg.norm(m[3] - m[1], axis=0) > np.linalg.norm(m[2] - m[1], axis=0) * 1.05)
    fixed = participant.make_participant(1, SEED)
    np.testing.assert_array_equal(standin_eeg.movement_mixing(fixed, 3, SEED), fixed.lf_topos)
    # drift changes only the movement component's mixing: series 1 is the participant's
    np.testing.assert_array_equal(_eeg(state, mixing_drift=0.1)[0], _eeg(state)[0])


# ---------------------------------------------------------------------------------------------
# variants in the cache, the stamp, the sources file, bad knobs
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def variants(tmp_path_factory):
    cache = tmp_path_factory.mktemp("variant_cache")
    roots = {d: standin.standin_variant(cache, participants=(2,), series=(4,), movement_dose=d,
                                        write_sources=True) for d in (0.0, 1.0)}
    yield cache, roots
    shutil.rmtree(cache, ignore_errors=True)


def test_variants_are_cached_by_their_knobs(variants):
    cache, roots = variants
    assert roots[0.0] != roots[1.0] and roots[0.0].parent == cache
    assert roots[0.0].name.startswith("standin-variant-")
    for dose, root in roots.items():
        stamp = json.loads((root / standin.STAMP_NAME).read_text())
        assert stamp["movement_dose"] == dose and stamp["tuning"] == "linear"
        assert stamp["mixing_drift"] == 0.0 and stamp["movement_lead_s"] is None
        assert stamp["write_sources"] is True and stamp["generator"] == standin.generator_stamp()
        assert stamp["participants"] == [2] and stamp["series"] == [4]
    ws = roots[0.0] / "P2" / "WS_P2_S4.mat"
    first = ws.stat().st_mtime_ns
    assert standin.standin_variant(cache, participants=(2,), series=(4,), movement_dose=0.0) == roots[0.0]
    assert ws.stat().st_mtime_ns == first  # cached (a folder with sources serves a caller needing none)
    lead = standin.standin_variant(cache, participants=(2,), series=(4,), movement_lead_s=0.2)
    assert lead not in roots.values()
    assert json.loads((lead / standin.STAMP_NAME).read_text())["movement_lead_s"] == 0.2
    shutil.rmtree(lead)


def test_variant_data_and_sources(variants):
    _, roots = variants
    s0 = WayEegGal(roots[0.0]).load_series(2, 4)
    s1 = WayEegGal(roots[1.0]).load_series(2, 4)
    src0 = standin.read_movement_sources(roots[0.0], 2, 4)
    src1 = standin.read_movement_sources(roots[1.0], 2, 4)
    assert src1.shape[1] == len(standin.SOURCE_NAMES) and src1.dtype == np.float32
    assert not np.any(src0) and src1.std(axis=0).min() > 0.1
    assert src1.shape[0] >= s1.lifts[-1].window_stop_sample  # one row per HS sample
    for a, b in zip(s0.lifts[:3], s1.lifts[:3]):
        np.testing.assert_array_equal(a.midpoint_m, b.midpoint_m)
        reach = (a.eeg_t_s > a.events.hand_start_s) & (a.eeg_t_s < a.events.first_digit_touch_s)
        assert np.abs(a.eeg_uv[reach] - b.eeg_uv[reach]).max() > 0.5
    # the sources sit where the EEG's movement component is: dose 1 - dose 0 is their mixing
    lift = s1.lifts[1]
    i0 = lift.window_start_sample
    d = (lift.eeg_uv - s0.lifts[1].eeg_uv).astype(np.float64)
    x = np.c_[src1[i0:i0 + lift.n_samples].astype(np.float64), np.ones(lift.n_samples)]
    resid = d - x @ np.linalg.lstsq(x, d, rcond=None)[0]
    assert resid.std() < 0.1 * d.std() + 0.05  # only the 0.1 uV storage rounding is left
    with pytest.raises(FileNotFoundError, match="no movement sources for participant 2, series 5"):
        standin.read_movement_sources(roots[1.0], 2, 5)


def test_a_folder_holds_one_setting(variants, tmp_path):
    _, roots = variants
    root = tmp_path / "ds"
    shutil.copytree(roots[1.0], root)
    with pytest.raises(ValueError, match=r"movement_dose=1\.0 \(now 0\.5\); write this setting into "
                                         "another folder"):
        standin.generate_dataset(root, participants=[2], series=[7], movement_dose=0.5,
                                 with_hs=False, progress=False)
    assert sorted(p.name for p in (root / "P2").iterdir()) == [
        "P2_AllLifts.mat", "SOURCES_P2_S4.npy", "WS_P2_S4.mat"]  # nothing written
    # regenerating all its participants and series replaces the setting, stale sources included
    standin.generate_dataset(root, participants=[2], series=[4], movement_dose=0.5, with_hs=False,
                             progress=False)
    assert sorted(p.name for p in (root / "P2").iterdir()) == ["P2_AllLifts.mat", "WS_P2_S4.mat"]
    stamp = json.loads((root / standin.STAMP_NAME).read_text())
    assert stamp["movement_dose"] == 0.5 and stamp["write_sources"] is False


@pytest.mark.parametrize("kwargs, message", [
    ({"movement_dose": -1.0}, "movement_dose: expected a finite number >= 0 (1: as default, 0: no "
                              "movement component), got -1.0"),
    ({"movement_dose": math.nan}, "movement_dose: expected a finite number >= 0"),
    ({"movement_dose": "2"}, "movement_dose: expected a finite number >= 0"),
    ({"tuning": "cubic"}, "tuning: expected one of ('linear', 'nonlinear'), got 'cubic'"),
    ({"movement_lead_s": -0.1}, "movement_lead_s: expected None or a finite number of seconds in "
                                "[0, 1.0], got -0.1"),
    ({"movement_lead_s": math.inf}, "movement_lead_s: expected None or a finite number"),
    ({"mixing_drift": -0.2}, "mixing_drift: expected a finite number >= 0 (0: fixed mixing), got -0.2"),
    ({"mixing_drift": math.nan}, "mixing_drift: expected a finite number >= 0"),
])
def test_bad_knobs_are_refused(tmp_path, kwargs, message):
    with pytest.raises(ValueError) as exc:
        standin.generate_dataset(tmp_path / "a", **kwargs)
    assert message in str(exc.value)
    with pytest.raises(ValueError) as exc:
        standin.standin_variant(tmp_path / "cache", **kwargs)
    assert message in str(exc.value)
    with pytest.raises(ValueError) as exc:
        participant.make_participant(1, 0, **kwargs)
    assert message in str(exc.value)
    assert not (tmp_path / "a").exists() and not (tmp_path / "cache").exists()


def test_command_line_knobs(tmp_path, capsys):
    assert standin.main(["--out", str(tmp_path / "x"), "--movement-dose", "-1"]) == 2
    assert "error: movement_dose: expected a finite number >= 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        standin.main(["--out", str(tmp_path / "x"), "--tuning", "cubic"])
    assert "invalid choice: 'cubic'" in capsys.readouterr().err
