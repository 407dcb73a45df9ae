"""Physiological model behind the synthetic WAY-EEG-GAL stand-in (private to :mod:`.standin`).

The figures come from one real participant (P1, 294 lifts; see the dataset description): participant
1 of the stand-in takes them as its means, the others are drawn around them. Nothing here is chosen for
a decoder's score: each term is a physiological or physical process with its textbook size.

One series is simulated as a continuous recording at 500 Hz (EMG at 4 kHz); the lift windows are cut
from it, so the HS file and the WS windows hold the same samples.

Units inside this module: positions in cm (as in the files), forces N, EEG uV, EMG uV, times s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.fft

from .dataset import EEG_CHANNELS, EEG_RATE_HZ, EMG_RATE_HZ, KIN_COLUMNS

FS = EEG_RATE_HZ
EMG_FACTOR = int(round(EMG_RATE_HZ / EEG_RATE_HZ))
G_MS2 = 9.81
#: hold load force by weight id (N), P1's figures: the object's effective mass times g
LF_HOLD_N = {1: 1.72, 2: 3.43, 4: 6.73}
#: hold grip force as GF = k_surface * LF + GF_OFFSET_N (Johansson & Westling 1984: the grip force
#: scales with the load by a factor set by the friction, plus a safety margin). Fitted to P1's figures:
#: the median GF/LF at hold by surface (silk 2.53, suede 2.32, sandpaper 1.29 at the median load of
#: 3.43 N) and the median GF_Hold of the heaviest weight (6.3 N at 6.73 N of load, sandpaper only).
GF_OFFSET_N = 2.48
SURFACE_GF_PER_LF = {1: 2.53 - GF_OFFSET_N / 3.43, 2: 2.32 - GF_OFFSET_N / 3.43, 3: 1.29 - GF_OFFSET_N / 3.43}
#: surface names by id, as the forces imply (3 the grippiest)
SURFACE_NAMES = {1: "silk", 2: "suede", 3: "sandpaper"}
#: series make-up of the real protocol: block type, weight ids, surface ids, lifts
SERIES_MAKEUP = {
    **{s: (1, (1, 2, 4), (3,), 34) for s in (1, 4, 7, 8, 9)},
    **{s: (2, (2,), (1, 2, 3), 34) for s in (2, 6)},
    **{s: (3, (1, 2), (1, 3), 28) for s in (3, 5)},
}
#: time between consecutive LED-on cues by block type (s): median, log-SD, range. P1: 6.8 s
#: (5.7-8.6) in the weight series, about 15 s (12.9-19.7) in the friction and mixed series
LIFT_SPACING_S = {1: (6.8, 0.09, 5.7, 8.6), 2: (15.0, 0.11, 12.9, 19.7), 3: (15.0, 0.11, 12.9, 19.7)}
#: LED-on of every series' first lift on the series clock (P1's StartTime of lift 1)
FIRST_LED_ON_S = 2.002
#: a window starts this long before its LED-on (window time of the LED cue)
WINDOW_LEAD_S = 2.0
#: the hand rests at least this long between one lift's hand stop and the next reach
MIN_REST_S = 0.5

# 10-20 positions on the unit sphere (x right, y front, z up); FCz is the recording reference
_ELECTRODE_XYZ = {
    "Fp1": (-0.330, 0.941, -0.078), "Fp2": (0.331, 0.940, -0.078), "F7": (-0.848, 0.512, -0.138),
    "F3": (-0.595, 0.629, 0.500), "Fz": (0.004, 0.661, 0.751), "F4": (0.607, 0.636, 0.478),
    "F8": (0.846, 0.515, -0.139), "FC5": (-0.929, 0.224, 0.294), "FC1": (-0.375, 0.287, 0.881),
    "FC2": (0.386, 0.293, 0.875), "FC6": (0.930, 0.233, 0.286), "T7": (-0.977, -0.186, -0.108),
    "C3": (-0.707, -0.126, 0.696), "Cz": (0.004, -0.091, 0.996), "C4": (0.721, -0.117, 0.683),
    "T8": (0.979, -0.173, -0.109), "TP9": (-0.796, -0.432, -0.425), "CP5": (-0.818, -0.479, 0.318),
    "CP1": (-0.326, -0.435, 0.839), "CP2": (0.352, -0.431, 0.831), "CP6": (0.831, -0.460, 0.311),
    "TP10": (0.795, -0.434, -0.423), "P7": (-0.702, -0.712, -0.024), "P3": (-0.481, -0.715, 0.508),
    "Pz": (0.003, -0.701, 0.714), "P4": (0.499, -0.704, 0.507), "P8": (0.707, -0.707, -0.025),
    "PO9": (-0.466, -0.832, -0.301), "O1": (-0.252, -0.965, 0.076), "Oz": (0.001, -0.992, 0.127),
    "O2": (0.256, -0.964, 0.076), "PO10": (0.466, -0.832, -0.301), "FCz": (0.004, 0.295, 0.955),
}
_POS = np.array([_ELECTRODE_XYZ[n] for n in EEG_CHANNELS + ("FCz",)], dtype=np.float64)
_POS /= np.linalg.norm(_POS, axis=1, keepdims=True)
_N_EEG = len(EEG_CHANNELS)
_LEFT_MOTOR = ("C3", "CP5", "CP1", "FC5", "FC1")


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(a @ b, -1.0, 1.0))


def _blob(center: np.ndarray, sigma_rad: float) -> np.ndarray:
    """Gaussian scalp pattern over the 33 positions (32 channels + reference)."""
    d = _angle(_POS, _unit(center))
    return np.exp(-0.5 * (d / sigma_rad) ** 2)


def _jitter_dir(rng: np.random.Generator, center: np.ndarray, sd_rad: float) -> np.ndarray:
    return _unit(_unit(center) + rng.normal(0.0, sd_rad, 3))


def min_jerk(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Minimum-jerk profile rising from 0 at ``t0`` to 1 at ``t1`` (Flash & Hogan 1985)."""
    tau = np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0)
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def _bump(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Smooth bump, 0 at the ends and 1 in the middle: 64 tau^3 (1 - tau)^3."""
    tau = np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0)
    return 64.0 * tau ** 3 * (1.0 - tau) ** 3


def _spectral_noise(rng: np.random.Generator, n: int, n_ch: int, fs: float, shape,
                    dtype=np.float64) -> np.ndarray:
    """Gaussian noise with the amplitude spectrum ``shape(f)``, each channel unit variance.

    Made in the frequency domain on a fast FFT length and cut to ``n`` samples (float32 inside).
    """
    n_fft = scipy.fft.next_fast_len(n, real=True)
    f = np.fft.rfftfreq(n_fft, 1.0 / fs)
    amp = np.asarray(shape(f), dtype=np.float32)
    amp[0] = 0.0
    spec = np.empty((f.size, n_ch), dtype=np.complex64)
    spec.real = rng.standard_normal((f.size, n_ch), dtype=np.float32)
    spec.imag = rng.standard_normal((f.size, n_ch), dtype=np.float32)
    spec *= amp[:, None]
    x = scipy.fft.irfft(spec, n=n_fft, axis=0, overwrite_x=True)[:n].astype(dtype)
    x /= np.maximum(x[::7].std(axis=0), 1e-12)
    return x


def _pink(rng, n, n_ch, fs, exponent, f_min=0.03):
    return _spectral_noise(rng, n, n_ch, fs, lambda f: 1.0 / np.maximum(f, f_min) ** (exponent / 2))


def _narrowband(rng, n, n_ch, fs, f0, bw):
    return _spectral_noise(rng, n, n_ch, fs, lambda f: np.exp(-0.5 * ((f - f0) / bw) ** 2))


def _lowpass_noise(rng, n, n_ch, fs, fc):
    return _spectral_noise(rng, n, n_ch, fs, lambda f: np.exp(-0.5 * (f / fc) ** 2))


def _lognormal(rng, sd):
    return float(math.exp(rng.normal(0.0, sd)))


# ---------------------------------------------------------------------------------------------
# Participant
# ---------------------------------------------------------------------------------------------
@dataclass
class ParticipantModel:
    """Fixed properties of one simulated participant (geometry, timing, EEG mixing, amplitudes)."""

    participant: int
    # timing (s, window time) and hand
    hand_start_mean_s: float
    reach_dur_s: float
    release_dur_s: float
    stop_after_release_s: float
    load_dur_s: float
    aperture_max_cm: float
    aperture_rest_cm: float
    aperture_object_cm: float
    aperture_release_open_cm: float
    lift_height_cm: float
    window_tail_s: float          # window end after LED-off (P1: 3.0 s)
    spacing_scale: float          # participant's pace between lifts (P1: 1)
    grip_ratio_scale: float
    grip_overshoot: float
    index_lf_share: float
    # geometry (cm, tracker frame: x right, y forward, z up)
    rest_cm: np.ndarray
    grasp_cm: np.ndarray
    object_sensor_cm: np.ndarray
    reach_arc_cm: np.ndarray
    retract_arc_cm: np.ndarray
    grip_axis_rest: np.ndarray
    grip_axis_grasp: np.ndarray
    wrist_rest_cm: np.ndarray
    wrist_grasp_cm: np.ndarray
    angle_rest_deg: np.ndarray    # (12,) Ae1..4, Ar1..4, Az1..4
    angle_grasp_deg: np.ndarray
    # EEG
    bg_rms_uv: float
    bg_exponent: float
    bg_mixing: np.ndarray         # (33, 33) volume-conduction smoothing
    alpha_hz: float
    alpha_uv: float
    alpha_topo: np.ndarray        # (33,)
    mu_hz: float
    mu_uv: float
    beta_hz: float
    beta_uv: float
    mu_left_topo: np.ndarray
    mu_right_topo: np.ndarray
    erd_depth: float
    blink_uv: float
    blink_topo: np.ndarray
    line_uv: np.ndarray           # (32,)
    line_phase: np.ndarray        # (32,)
    lead_s: float
    lf_feature_weights: np.ndarray  # (n_sources, n_features)
    lf_topos: np.ndarray          # (33, n_sources) uV per unit source
    mrcp_uv: float
    mrcp_topo: np.ndarray
    channel_noise_uv: float
    # EMG
    emg_amp_uv: np.ndarray        # (5,)
    emg_floor_uv: np.ndarray      # (5,)
    emg_delay_s: float
    emg_crosstalk: np.ndarray     # (5, 5)


def make_participant(participant: int, seed: int) -> ParticipantModel:
    """Draw participant ``participant``'s fixed properties from ``seed`` (P1: the real P1's means)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7001, int(participant)]))
    other = 0.0 if participant == 1 else 1.0  # P1 keeps the published P1 figures as its means

    def around(mean, sd):
        v = rng.normal(0.0, sd)
        return mean + other * v

    def scaled(mean, sd_log):
        v = rng.normal(0.0, sd_log)
        return mean * math.exp(other * v)

    # ---- timing and hand -------------------------------------------------------------------
    hand_start = around(2.34, 0.07)
    reach_dur = scaled(0.73, 0.10)
    release = scaled(0.22, 0.15)
    stop_after = scaled(0.52, 0.10)
    load_dur = scaled(0.22, 0.2)
    ap_max = around(12.8, 0.9)
    ap_rest = rng.uniform(3.0, 4.5)
    ap_obj = rng.uniform(5.6, 6.4)
    ap_open = rng.uniform(1.5, 3.0)
    lift_h = rng.uniform(3.5, 6.5)
    # ---- geometry --------------------------------------------------------------------------
    object_base = np.array([rng.normal(0.0, 2.0), rng.normal(40.0, 2.0), 0.0])
    grasp = object_base + np.array([0.0, 0.0, 4.0]) + rng.normal(0.0, 0.3, 3)
    reach_dist = scaled(30.0, 0.08)
    direction = _unit([rng.normal(0.15, 0.08), 1.0, rng.normal(-0.05, 0.05)])
    rest = grasp - reach_dist * direction
    obj_sensor = object_base + np.array([0.0, rng.normal(0.0, 0.5), rng.uniform(9.0, 11.0)])
    reach_arc = np.array([rng.normal(1.5, 1.0), 0.0, rng.uniform(2.0, 5.0)])
    retract_arc = np.array([rng.normal(1.0, 1.0), 0.0, rng.uniform(1.5, 4.0)])
    yaw_g = rng.normal(0.25, 0.12)
    grip_axis_grasp = _unit([math.cos(yaw_g), math.sin(yaw_g), rng.normal(0.1, 0.05)])
    yaw_r = yaw_g + rng.normal(0.5, 0.15)
    grip_axis_rest = _unit([math.cos(yaw_r), math.sin(yaw_r), rng.normal(0.3, 0.1)])
    wrist_grasp = np.array([rng.normal(-3.0, 1.0), rng.normal(-8.0, 1.0), rng.normal(4.0, 1.0)])
    wrist_rest = wrist_grasp + rng.normal(0.0, 1.0, 3) + np.array([1.0, 1.0, -1.5])
    angle_rest = rng.uniform(-60.0, 60.0, 12)
    angle_grasp = angle_rest + rng.normal(0.0, 12.0, 12)
    angle_grasp[[0, 4, 8]] = angle_rest[[0, 4, 8]]  # the object's sensor does not turn
    # ---- EEG -------------------------------------------------------------------------------
    d = _angle(_POS, _POS.T)  # (33, 33)
    sigma = rng.uniform(0.35, 0.5)
    bg_mixing = np.exp(-0.5 * (d / sigma) ** 2)
    bg_mixing /= np.linalg.norm(bg_mixing, axis=1, keepdims=True)
    occ = _jitter_dir(rng, [0.0, -0.95, 0.25], 0.12)
    alpha_topo = _blob(occ, rng.uniform(0.45, 0.6))
    left_m1 = _POS[[EEG_CHANNELS.index(c) for c in _LEFT_MOTOR]].mean(axis=0)
    mu_left = _blob(_jitter_dir(rng, left_m1, 0.08), rng.uniform(0.35, 0.5))
    right_m1 = left_m1 * np.array([-1.0, 1.0, 1.0])
    mu_right = _blob(_jitter_dir(rng, right_m1, 0.08), rng.uniform(0.35, 0.5))
    eye = _unit([0.0, 0.93, -0.37])
    de = _angle(_POS, eye)
    blink_topo = np.minimum(np.exp(-(de - de[0]) / 0.45), 1.0)
    line_uv = rng.lognormal(math.log(scaled(1.5, 0.4)), 0.6, _N_EEG)
    line_phase = rng.uniform(0.0, 2 * math.pi, _N_EEG)
    # movement-related low-frequency sources: left M1, SMA, left dorsal premotor, left parietal
    centers = [left_m1, [0.0, 0.1, 1.0], [-0.45, 0.45, 0.75], [-0.4, -0.6, 0.7]]
    n_feat = 8
    weights = rng.normal(0.0, 1.0, (len(centers), n_feat))
    weights /= np.linalg.norm(weights, axis=1, keepdims=True)
    lf_uv = scaled(2.5, 0.3)
    topos = []
    for c in centers:
        c = _jitter_dir(rng, c, 0.1)
        neg = _jitter_dir(rng, c + rng.normal(0.0, 1.0, 3) * 0.5, 0.05)
        topo = _blob(c, rng.uniform(0.3, 0.45)) - rng.uniform(0.3, 0.7) * _blob(neg, 0.5)
        topo /= np.max(np.abs(topo))
        topos.append(topo * lf_uv * _lognormal(rng, 0.25) * rng.choice([-1.0, 1.0]))
    mrcp_topo = _blob(_jitter_dir(rng, [-0.2, 0.05, 1.0], 0.08), 0.45)
    emg_amp = np.array([60.0, 45.0, 70.0, 50.0, 80.0]) * np.exp(other * rng.normal(0.0, 0.35, 5)
                                                               + rng.normal(0.0, 0.1, 5))
    emg_floor = rng.uniform(1.5, 4.0, 5)
    crosstalk = np.eye(5)
    forearm = [1, 2, 3]  # brachioradialis, flexor and extensor digitorum lie side by side
    for i in forearm:
        for j in forearm:
            if i != j:
                crosstalk[i, j] = rng.uniform(0.05, 0.2)
    return ParticipantModel(
        participant=participant, hand_start_mean_s=hand_start, reach_dur_s=reach_dur,
        release_dur_s=release, stop_after_release_s=stop_after, load_dur_s=load_dur,
        aperture_max_cm=ap_max, aperture_rest_cm=ap_rest, aperture_object_cm=ap_obj,
        aperture_release_open_cm=ap_open, lift_height_cm=lift_h,
        window_tail_s=float(np.clip(around(3.0, 0.45), 2.6, 4.4)), spacing_scale=scaled(1.0, 0.06),
        grip_ratio_scale=scaled(1.0, 0.15), grip_overshoot=rng.uniform(0.05, 0.15),
        index_lf_share=rng.uniform(0.42, 0.58),
        rest_cm=rest, grasp_cm=grasp, object_sensor_cm=obj_sensor, reach_arc_cm=reach_arc,
        retract_arc_cm=retract_arc, grip_axis_rest=grip_axis_rest, grip_axis_grasp=grip_axis_grasp,
        wrist_rest_cm=wrist_rest, wrist_grasp_cm=wrist_grasp, angle_rest_deg=angle_rest,
        angle_grasp_deg=angle_grasp,
        bg_rms_uv=scaled(20.0, 0.2), bg_exponent=rng.uniform(1.0, 1.4), bg_mixing=bg_mixing,
        alpha_hz=rng.uniform(9.0, 11.5), alpha_uv=scaled(10.0, 0.35), alpha_topo=alpha_topo,
        mu_hz=rng.uniform(10.0, 12.5), mu_uv=scaled(7.0, 0.3), beta_hz=rng.uniform(18.0, 24.0),
        beta_uv=scaled(4.0, 0.3), mu_left_topo=mu_left, mu_right_topo=mu_right,
        erd_depth=rng.uniform(0.35, 0.6), blink_uv=scaled(100.0, 0.25), blink_topo=blink_topo,
        line_uv=line_uv, line_phase=line_phase, lead_s=rng.uniform(0.1, 0.3) if other else 0.2,
        lf_feature_weights=weights, lf_topos=np.array(topos).T, mrcp_uv=scaled(4.0, 0.3),
        mrcp_topo=mrcp_topo, channel_noise_uv=rng.uniform(1.0, 2.5),
        emg_amp_uv=emg_amp, emg_floor_uv=emg_floor, emg_delay_s=rng.uniform(0.03, 0.07),
        emg_crosstalk=crosstalk,
    )


# ---------------------------------------------------------------------------------------------
# Lift events
# ---------------------------------------------------------------------------------------------
@dataclass
class LiftPlan:
    """Conditions and event times (window time, s) of one simulated lift."""

    weight_id: int
    surface_id: int
    prev_weight_id: int
    prev_surface_id: int
    t: dict = field(default_factory=dict)  # event name -> window time, s
    n_samples: int = 0
    start_sample: int = 0  # window start, sample of the continuous series


def _conditions(rng: np.random.Generator, series: int) -> tuple[int, list[tuple[int, int]]]:
    block, weights, surfaces, n = SERIES_MAKEUP[series]
    combos = [(w, s) for w in weights for s in surfaces]
    seq = [combos[i % len(combos)] for i in range(n)]
    rng.shuffle(seq)
    return block, seq


def _draw_events(rng: np.random.Generator, pm: ParticipantModel, w: int, w_prev: int) -> dict:
    def clip(v, lo, hi):
        return float(min(max(v, lo), hi))

    e: dict[str, float] = {"LEDOn": 2.0}
    hs = clip(rng.normal(pm.hand_start_mean_s, 0.10), 2.12, 2.9)
    reach = clip(pm.reach_dur_s * math.exp(rng.normal(0.0, 0.08 / 0.73)), 0.45, 1.2)
    e["tHandStart"] = hs
    first = hs + reach
    thumb_first = rng.random() < 0.6
    d_both = clip(abs(rng.normal(0.0, 0.025)), 0.002, 0.1)
    e["tThumbTouch"] = first if thumb_first else first + d_both
    e["tIndTouch"] = first + d_both if thumb_first else first
    e["tFirstDigitTouch"] = first
    e["tBothDigitTouch"] = first + d_both
    frac = clip(rng.normal(0.74, 0.05), 0.55, 0.88)
    e["tGripAparture_Max"] = hs + frac * reach
    preload = clip(rng.normal(0.045, 0.03), 0.01, 0.15)
    load_start = e["tBothDigitTouch"] + preload
    # the load-force rate is planned for the weight expected from the last lift (sensorimotor
    # memory): a heavier object than expected prolongs the load phase, a lighter one shortens it
    expected = LF_HOLD_N[w_prev] if w_prev in LF_HOLD_N else LF_HOLD_N[2]
    load_dur = pm.load_dur_s * (LF_HOLD_N[w] / LF_HOLD_N[2]) ** 0.35
    load_dur *= (LF_HOLD_N[w] / expected) ** 0.3 * math.exp(rng.normal(0.0, 0.3))
    load_dur = clip(load_dur, 0.06, 0.8)
    lag = abs(rng.normal(0.0, 0.012))
    e["tBothStartLoadPhase"] = load_start
    if rng.random() < 0.5:
        e["tIndStartLoadPhase"], e["tThuStartLoadPhase"] = load_start, load_start - lag
    else:
        e["tIndStartLoadPhase"], e["tThuStartLoadPhase"] = load_start - lag, load_start
    e["tLiftOff"] = load_start + load_dur
    e["LEDOff"] = e["tLiftOff"] + clip(rng.normal(2.26, 0.12), 1.3, 3.0)
    e["tReplace"] = e["LEDOff"] + clip(rng.normal(0.76, 0.11), 0.45, 1.2)
    rel = clip(pm.release_dur_s * math.exp(rng.normal(0.0, 0.3)), 0.08, 0.6)
    e["tBothReleased"] = e["tReplace"] + rel
    lag = clip(abs(rng.normal(0.03, 0.03)), 0.0, rel - 0.02)
    if rng.random() < 0.5:
        e["tIndRelease"], e["tThuRelease"] = e["tBothReleased"], e["tBothReleased"] - lag
    else:
        e["tIndRelease"], e["tThuRelease"] = e["tBothReleased"] - lag, e["tBothReleased"]
    e["tHandStop"] = e["tBothReleased"] + clip(
        pm.stop_after_release_s * math.exp(rng.normal(0.0, 0.06 / 0.52)), 0.35, 0.8)
    # kinematic phase boundaries (not in AllLifts)
    e["_reach0"] = hs - 0.04
    e["_up_dur"] = clip(rng.normal(0.45, 0.06) * (1.1 if w == 4 else 1.0), 0.25, 0.6)
    e["_down_dur"] = clip(rng.normal(0.45, 0.07), 0.3, 0.62)
    e["_retract0"] = e["tBothReleased"] - 0.10
    e["_retract1"] = e["tHandStop"] + 0.12
    # load and grip forces decline together once the object touches the table (release phase)
    e["_unload_dur"] = clip(0.7 * rel * math.exp(rng.normal(0.0, 0.1)), 0.05, 0.4)
    return e


def plan_series(pm: ParticipantModel, series: int, seed: int) -> tuple[int, list[LiftPlan], int]:
    """Conditions, event times and window placement of every lift of a series.

    Returns
    -------
    block_type, plans, n_series_samples
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7002, pm.participant, int(series)]))
    block, seq = _conditions(rng, series)
    plans: list[LiftPlan] = []
    w_prev, s_prev = -1, -1
    for w, s in seq:
        plan = LiftPlan(weight_id=w, surface_id=s, prev_weight_id=w_prev, prev_surface_id=s_prev)
        plan.t = _draw_events(rng, pm, w, w_prev)
        plan.n_samples = int(round((plan.t["LEDOff"] + pm.window_tail_s + rng.normal(0.0, 0.04))
                                   * FS))
        plans.append(plan)
        w_prev, s_prev = w, s
    med, sd_log, lo, hi = LIFT_SPACING_S[block]
    lead = int(round(WINDOW_LEAD_S * FS))
    led = int(round(FIRST_LED_ON_S * FS))
    for i, plan in enumerate(plans):
        plan.start_sample = led - lead
        if i + 1 < len(plans):
            nxt = plans[i + 1]
            spacing = med * pm.spacing_scale * math.exp(rng.normal(0.0, sd_log))
            while not lo <= spacing <= hi:  # a truncated log-normal: P1's range, no pile-up at its ends
                spacing = med * pm.spacing_scale * math.exp(rng.normal(0.0, sd_log))
            # the next reach begins once this lift's hand has stopped and rested
            spacing = max(spacing, plan.t["tHandStop"] + MIN_REST_S - nxt.t["_reach0"])
            led += int(round(spacing * FS))
    last = plans[-1]
    n_total = last.start_sample + last.n_samples + int(round(rng.uniform(2.0, 4.0) * FS))
    return block, plans, n_total


# ---------------------------------------------------------------------------------------------
# Kinematics and forces of the continuous series
# ---------------------------------------------------------------------------------------------
_K = {n: i for i, n in enumerate(KIN_COLUMNS)}


@dataclass
class SeriesSignals:
    kin_cm: np.ndarray      # (N, 45) file units (positions cm)
    eeg_uv: np.ndarray      # (N, 32)
    emg_uv: np.ndarray      # (8N, 5)
    env: np.ndarray         # (N, 2) surface id, weight id
    misc: np.ndarray        # (N, 6)
    aperture_cm: np.ndarray  # (N,)


def _segment(t_series: np.ndarray, t0: float, t1: float) -> slice:
    i0 = int(np.searchsorted(t_series, t0, side="left"))
    i1 = int(np.searchsorted(t_series, t1, side="left"))
    return slice(i0, i1)


def simulate_kinematics(pm: ParticipantModel, plans: list[LiftPlan], n: int,
                        rng: np.random.Generator, grip_sign: int = -1
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, angles and forces of a series (45 columns, file units), aperture and hand state.

    Returns
    -------
    kin_cm : (n, 45); aperture_cm : (n,); engaged : (n,) 1 while a lift is in progress
    """
    t = np.arange(n) / FS
    mid = np.empty((n, 3))
    ap = np.empty(n)
    orient = np.zeros(n)       # 0 at rest, 1 in grasp posture
    lift = np.zeros((n, 3))    # displacement of object and hand while lifted (cm)
    lf = np.zeros(n)
    gf = np.zeros(n)
    ind_gate = np.zeros(n)
    thu_gate = np.zeros(n)
    rests = [pm.rest_cm + rng.normal(0.0, 0.8, 3) for _ in range(len(plans) + 1)]
    ap_rests = [pm.aperture_rest_cm + rng.normal(0.0, 0.3) for _ in range(len(plans) + 1)]
    mid[:] = rests[0]
    ap[:] = ap_rests[0]
    share = np.full(n, pm.index_lf_share)
    for i, plan in enumerate(plans):
        e = {k: v + plan.start_sample / FS for k, v in plan.t.items() if not k.startswith("_") or
             k in ("_reach0", "_retract0", "_retract1")}
        g = pm.grasp_cm + rng.normal(0.0, 0.25, 3)
        r0, r1 = e["_reach0"], e["tFirstDigitTouch"]
        q0, q1 = e["_retract0"], e["_retract1"]
        # reach
        sl = _segment(t, r0, r1)
        tt = t[sl]
        s = min_jerk(tt, r0, r1)[:, None]
        arc = pm.reach_arc_cm * _lognormal(rng, 0.2)
        mid[sl] = rests[i] + (g - rests[i]) * s + _bump(tt, r0, r1)[:, None] * arc
        orient[sl] = s[:, 0]
        # grasp, lift, hold, replace
        sl = _segment(t, r1, q0)
        mid[sl] = g
        orient[sl] = 1.0
        lo, rp = e["tLiftOff"], e["tReplace"]
        up1 = lo + plan.t["_up_dur"]
        dn0 = rp - plan.t["_down_dur"]
        h = pm.lift_height_cm * _lognormal(rng, 0.1) * (0.92 if plan.weight_id == 4 else 1.0)
        hvec = np.array([rng.normal(0.0, 0.3), rng.normal(0.0, 0.3), h])
        sl_l = _segment(t, lo, rp)
        tl = t[sl_l]
        prof = min_jerk(tl, lo, up1) - min_jerk(tl, dn0, rp)
        sway_w = min_jerk(tl, up1, up1 + 0.3) * (1.0 - min_jerk(tl, dn0 - 0.3, dn0))
        sway = np.zeros((tl.size, 3))
        for _ in range(3):
            f = rng.uniform(0.3, 2.0)
            wave = np.sin(2 * np.pi * f * tl + rng.uniform(0, 6.3))
            sway += rng.normal(0.0, 0.08, 3)[None, :] * wave[:, None]
        lift[sl_l] = prof[:, None] * hvec + sway * sway_w[:, None]
        # retract
        sl = _segment(t, q0, q1)
        tt = t[sl]
        s = min_jerk(tt, q0, q1)[:, None]
        arc = pm.retract_arc_cm * _lognormal(rng, 0.2)
        mid[sl] = g + (rests[i + 1] - g) * s + _bump(tt, q0, q1)[:, None] * arc
        orient[sl] = 1.0 - s[:, 0]
        mid[q1 <= t] = rests[i + 1]
        # aperture
        a_max = pm.aperture_max_cm + rng.normal(0.0, 0.3)
        a_obj = pm.aperture_object_cm + rng.normal(0.0, 0.05)
        tap, tb = e["tGripAparture_Max"], e["tBothDigitTouch"]
        rel_end = e["tBothReleased"] + 0.05
        a_open = a_obj + pm.aperture_release_open_cm * _lognormal(rng, 0.2)
        sl = _segment(t, r0, q1 + 0.1)
        tt = t[sl]
        a = np.where(tt < tap, ap_rests[i] + (a_max - ap_rests[i]) * min_jerk(tt, r0, tap),
                     a_max + (a_obj - a_max) * min_jerk(tt, tap, tb))
        a = np.where(tt >= rp, a_obj + (a_open - a_obj) * min_jerk(tt, rp, rel_end), a)
        a = np.where(tt >= rel_end, a_open + (ap_rests[i + 1] - a_open) * min_jerk(tt, rel_end, q1 + 0.1), a)
        ap[sl] = a
        ap[q1 + 0.1 <= t] = ap_rests[i + 1]
        # ---- forces --------------------------------------------------------------------------
        w_n = LF_HOLD_N[plan.weight_id] * _lognormal(rng, 0.015)
        mass = w_n / G_MS2
        ls = e["tBothStartLoadPhase"]
        ld = lo - ls
        sl = _segment(t, e["tFirstDigitTouch"] - 0.02, e["tBothReleased"] + 0.02)
        tt = t[sl]
        # the force starts rising just before the detected load phase, once both digits touch
        ramp0 = max(ls - 0.25 * ld, e["tBothDigitTouch"] + 0.005)
        lf_seg = w_n * min_jerk(tt, ramp0, lo)
        in_lift = (tt >= lo) & (tt < rp)
        if in_lift.any():
            z_m = lift[sl][:, 2] * 0.01
            acc = np.gradient(np.gradient(z_m, 1.0 / FS), 1.0 / FS)
            lf_seg = np.where(in_lift, mass * (G_MS2 + acc), lf_seg)
        after = tt >= rp
        lf_seg = np.where(after, w_n * (1.0 - min_jerk(tt, rp, rp + plan.t["_unload_dur"])), lf_seg)
        k = SURFACE_GF_PER_LF[plan.surface_id] * pm.grip_ratio_scale * _lognormal(rng, 0.08)
        c_n = GF_OFFSET_N * pm.grip_ratio_scale * _lognormal(rng, 0.12)
        pre = min(max(rng.normal(0.4, 0.1), 0.1), c_n)
        over = pm.grip_overshoot * _lognormal(rng, 0.25) * (
            1.3 if plan.prev_weight_id in LF_HOLD_N and LF_HOLD_N[plan.prev_weight_id] > w_n else 1.0)
        ov = over * min_jerk(tt, ramp0, lo + 0.08) * np.exp(-np.maximum(tt - lo - 0.08, 0.0) / 0.5)
        margin = (pre * min_jerk(tt, e["tFirstDigitTouch"], ls) + (c_n - pre) * min_jerk(tt, ramp0, lo)) * \
            (1.0 - min_jerk(tt, rp, rp + plan.t["_unload_dur"]))
        gf_seg = margin + k * lf_seg * (1.0 + ov)
        lf[sl] = lf_seg
        gf[sl] = gf_seg
        ind_g = min_jerk(tt, e["tIndTouch"], e["tIndTouch"] + 0.02) * \
            (1.0 - min_jerk(tt, rp, e["tIndRelease"]))
        thu_g = min_jerk(tt, e["tThumbTouch"], e["tThumbTouch"] + 0.02) * \
            (1.0 - min_jerk(tt, rp, e["tThuRelease"]))
        ind_gate[sl] = ind_g
        thu_gate[sl] = thu_g
        share[sl] = np.clip(pm.index_lf_share + rng.normal(0.0, 0.02), 0.3, 0.7)
    # ---- positions of the four sensors -----------------------------------------------------
    axis = (pm.grip_axis_rest[None, :] * (1.0 - orient[:, None]) +
            pm.grip_axis_grasp[None, :] * orient[:, None])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    hand = mid + lift
    index = hand + 0.5 * ap[:, None] * axis
    thumb = hand - 0.5 * ap[:, None] * axis
    wrist = hand + (pm.wrist_rest_cm[None, :] * (1.0 - orient[:, None]) +
                    pm.wrist_grasp_cm[None, :] * orient[:, None])
    obj = pm.object_sensor_cm[None, :] + lift
    drift = _lowpass_noise(rng, n, 3, FS, 0.1) * 0.08
    kin = np.zeros((n, len(KIN_COLUMNS)))
    for k, p in enumerate((obj, index, thumb, wrist), start=1):
        noise = rng.normal(0.0, 0.012, (n, 3))
        pk = p + noise + (drift if k > 1 else 0.0)
        kin[:, _K[f"Px{k}"]] = pk[:, 0]
        kin[:, _K[f"Py{k}"]] = pk[:, 1]
        kin[:, _K[f"Pz{k}"]] = pk[:, 2]
    # angles (degrees): rest posture turning to grasp posture with the hand
    ang = pm.angle_rest_deg[None, :] + (pm.angle_grasp_deg - pm.angle_rest_deg)[None, :] * orient[:, None]
    ang += rng.normal(0.0, 0.15, ang.shape)
    ang[:, [0, 4, 8]] += (lift[:, 2:3] / max(pm.lift_height_cm, 1.0)) * 1.5  # object tilts a little
    for j, name in enumerate([f"A{a}{k}" for a in "erz" for k in range(1, 5)]):
        kin[:, _K[name]] = ang[:, j]
    # forces on the plates (plate 1 index, plate 2 thumb): FZ normal (-grip), FX load, FY tangential
    ind_gf = gf * ind_gate * (1.0 + 0.02)
    thu_gf = gf * thu_gate * (1.0 - 0.02)
    both = ind_gate * thu_gate  # the object is loaded only through both digits
    ind_lf = lf * share * both
    thu_lf = lf * (1.0 - share) * both
    fnoise = lambda: rng.normal(0.0, 0.006, n)  # noqa: E731
    kin[:, _K["FZ1"]] = grip_sign * ind_gf + fnoise()
    kin[:, _K["FZ2"]] = grip_sign * thu_gf + fnoise()
    kin[:, _K["FX1"]] = ind_lf + fnoise()
    kin[:, _K["FX2"]] = thu_lf + fnoise()
    tang = _lowpass_noise(rng, n, 2, FS, 1.0) * 0.04
    kin[:, _K["FY1"]] = tang[:, 0] * ind_gf + fnoise()
    kin[:, _K["FY2"]] = tang[:, 1] * thu_gf + fnoise()
    arm = 0.004  # m, contact point off the plate centre
    kin[:, _K["TX1"]] = arm * kin[:, _K["FY1"]] + rng.normal(0, 2e-4, n)
    kin[:, _K["TX2"]] = arm * kin[:, _K["FY2"]] + rng.normal(0, 2e-4, n)
    kin[:, _K["TY1"]] = arm * ind_gf * 0.3 + rng.normal(0, 2e-4, n)
    kin[:, _K["TY2"]] = arm * thu_gf * 0.3 + rng.normal(0, 2e-4, n)
    kin[:, _K["TZ1"]] = arm * kin[:, _K["FX1"]] + rng.normal(0, 2e-4, n)
    kin[:, _K["TZ2"]] = arm * kin[:, _K["FX2"]] + rng.normal(0, 2e-4, n)
    derive_force_columns(kin, grip_sign)
    engaged = np.zeros(n)
    for plan in plans:
        off = plan.start_sample / FS
        engaged[_segment(t, off + plan.t["LEDOn"], off + plan.t["tHandStop"])] = 1.0
    return kin, ap, engaged


def derive_force_columns(kin: np.ndarray, grip_sign: int = -1) -> None:
    """Fill the 9 derived columns (36-44) from the plate forces, in place.

    LF = FX1 + FX2 and GF = (FZ1 + FZ2) / 2, with the sign the plates' normal force is stored with
    (``grip_sign``: -1, compression negative, as in the real files); the ratios are compression over
    load, |GF| / LF, where |LF| > 0.2 N, else 0.
    """
    ind_lf, thu_lf = kin[:, _K["FX1"]], kin[:, _K["FX2"]]
    ind_gf, thu_gf = kin[:, _K["FZ1"]], kin[:, _K["FZ2"]]
    lf = ind_lf + thu_lf
    gf = 0.5 * (ind_gf + thu_gf)
    kin[:, _K["IndLF"]] = ind_lf
    kin[:, _K["ThuLF"]] = thu_lf
    kin[:, _K["LF"]] = lf
    kin[:, _K["IndGF"]] = ind_gf
    kin[:, _K["ThuGF"]] = thu_gf
    kin[:, _K["GF"]] = gf
    for out, num, den in (("IndRatio", grip_sign * ind_gf, ind_lf),
                          ("ThuRatio", grip_sign * thu_gf, thu_lf),
                          ("GFLFRatio", grip_sign * gf, lf)):
        ok = np.abs(den) > 0.2
        kin[:, _K[out]] = np.where(ok, num / np.where(ok, den, 1.0), 0.0)


# ---------------------------------------------------------------------------------------------
# EEG
# ---------------------------------------------------------------------------------------------
def _interp_keypoints(t: np.ndarray, keys: list[tuple[float, float]]) -> np.ndarray:
    keys = sorted(keys)
    return np.interp(t, [k[0] for k in keys], [k[1] for k in keys], left=0.0, right=0.0)


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    kernel = np.ones(width) / width
    return np.convolve(np.pad(x, (width // 2, width - 1 - width // 2), mode="edge"), kernel, "valid")


EEG_COMPONENTS = ("background", "alpha", "mu_beta", "movement", "blinks", "noise", "line", "offsets")


def simulate_eeg(pm: ParticipantModel, plans: list[LiftPlan], kin: np.ndarray, aperture: np.ndarray,
                 grip_n: np.ndarray, engaged: np.ndarray, rng: np.random.Generator,
                 components: tuple[str, ...] = EEG_COMPONENTS) -> np.ndarray:
    """EEG of a series in uV, referenced to FCz, shape (n, 32).

    ``components`` selects the terms to include (all by default; the random draws are the same
    whichever are chosen, so a term can be inspected alone).
    """
    unknown = set(components) - set(EEG_COMPONENTS)
    if unknown:
        raise ValueError(f"components: unknown {sorted(unknown)}; expected some of {EEG_COMPONENTS}")
    on = {c: (1.0 if c in components else 0.0) for c in EEG_COMPONENTS}
    n = kin.shape[0]
    t = np.arange(n) / FS
    n_pos = _POS.shape[0]
    # 1/f background through volume conduction
    bg = _pink(rng, n, n_pos, FS, pm.bg_exponent) @ pm.bg_mixing.T
    pot = bg * pm.bg_rms_uv * on["background"]
    # occipital alpha, waxing and waning, damped while the participant attends to the task
    alpha_env = np.exp(0.4 * _lowpass_noise(rng, n, 1, FS, 0.15)[:, 0])
    alpha_env *= 1.0 - 0.3 * _smooth(engaged, int(0.5 * FS))
    alpha = _narrowband(rng, n, 1, FS, pm.alpha_hz, 0.6)[:, 0] * alpha_env * pm.alpha_uv
    pot += alpha[:, None] * pm.alpha_topo[None, :] * on["alpha"]
    # sensorimotor mu and beta with event-related desynchronisation contralateral to the right hand
    erd_keys: list[tuple[float, float]] = []
    pmbr_keys: list[tuple[float, float]] = []
    mrcp_keys: list[tuple[float, float]] = []
    for plan in plans:
        off = plan.start_sample / FS
        e = {k: v + off for k, v in plan.t.items()}
        erd_keys += [(e["LEDOn"] + 0.15, 0.0), (e["tHandStart"], 1.0), (e["tLiftOff"] + 0.4, 1.0),
                     (e["tLiftOff"] + 0.8, 0.6), (e["LEDOff"] + 0.2, 0.6), (e["tReplace"], 1.0),
                     (e["tHandStop"], 1.0), (e["tHandStop"] + 0.5, 0.0)]
        pmbr_keys += [(e["tHandStop"] + 0.3, 0.0), (e["tHandStop"] + 0.8, 1.0),
                      (e["tHandStop"] + 1.6, 0.0)]
        mrcp_keys += [(e["LEDOn"] + 0.25, 0.0), (e["tHandStart"], -1.0),
                      (e["tFirstDigitTouch"] + 0.3, 0.0), (e["tReplace"] - 0.6, 0.0),
                      (e["tReplace"] - 0.1, -0.5), (e["tHandStop"] + 0.3, 0.0)]
    erd = _smooth(_interp_keypoints(t, erd_keys), int(0.15 * FS))
    pmbr = _smooth(_interp_keypoints(t, pmbr_keys), int(0.15 * FS))
    mu_mod_l = np.clip(1.0 - pm.erd_depth * erd, 0.2, None)
    beta_mod_l = np.clip(1.0 - pm.erd_depth * erd + 0.4 * pmbr, 0.2, None)
    mu_mod_r = np.clip(1.0 - 0.35 * pm.erd_depth * erd, 0.2, None)
    slow = np.exp(0.25 * _lowpass_noise(rng, n, 4, FS, 0.2))
    osc = _narrowband(rng, n, 4, FS, pm.mu_hz, 0.8)
    osc[:, 2:] = _narrowband(rng, n, 2, FS, pm.beta_hz, 2.5)
    mb = on["mu_beta"]
    pot += (osc[:, 0] * slow[:, 0] * mu_mod_l * pm.mu_uv * mb)[:, None] * pm.mu_left_topo[None, :]
    pot += (osc[:, 1] * slow[:, 1] * mu_mod_r * pm.mu_uv * 0.8 * mb)[:, None] * pm.mu_right_topo[None, :]
    pot += (osc[:, 2] * slow[:, 2] * beta_mod_l * pm.beta_uv * mb)[:, None] * pm.mu_left_topo[None, :]
    pot += (osc[:, 3] * slow[:, 3] * pm.beta_uv * 0.8 * mb)[:, None] * pm.mu_right_topo[None, :]
    # movement-related low-frequency activity: populations tuned to hand velocity, position, grip,
    # leading the movement by lead_s, seen through the participant's fixed mixing
    hand = 0.5 * (kin[:, [_K["Px2"], _K["Py2"], _K["Pz2"]]] + kin[:, [_K["Px3"], _K["Py3"], _K["Pz3"]]])
    hand_s = np.stack([_smooth(hand[:, j], 10) for j in range(3)], axis=1)
    vel = np.gradient(hand_s, 1.0 / FS, axis=0)
    feats = np.column_stack([vel, hand_s - pm.rest_cm[None, :], aperture - pm.aperture_rest_cm,
                             grip_n])
    feats = (feats - feats.mean(axis=0)) / np.maximum(feats.std(axis=0), 1e-9)
    shift = int(round(pm.lead_s * FS))
    led = np.empty_like(feats)
    led[: n - shift] = feats[shift:]
    led[n - shift:] = feats[-1]
    gain_keys = []
    for plan in plans:
        off = plan.start_sample / FS
        g = max(rng.normal(1.0, 0.25), 0.3)
        gain_keys += [(off + plan.t["LEDOn"], g), (off + plan.t["tHandStop"] + 1.0, g)]
    gain = np.interp(t, [k[0] for k in gain_keys], [k[1] for k in gain_keys])
    sources = led @ pm.lf_feature_weights.T
    sources /= np.maximum(sources.std(axis=0), 1e-9)
    sources *= gain[:, None]
    pot += (sources @ pm.lf_topos.T) * on["movement"]
    mrcp = _smooth(_interp_keypoints(t, mrcp_keys), int(0.2 * FS)) * pm.mrcp_uv
    pot += mrcp[:, None] * pm.mrcp_topo[None, :] * on["movement"]
    # eye blinks, suppressed while the task is in progress
    rate_hz = 0.3
    cand = np.cumsum(rng.exponential(1.0 / rate_hz, int(n / FS * rate_hz * 2) + 10))
    cand = cand[cand < n / FS - 1.0]
    keep = rng.random(cand.size) > 0.8 * engaged[(cand * FS).astype(int)]
    blink = np.zeros(n)
    tb = np.arange(int(0.6 * FS)) / FS
    shape = (tb / 0.06) ** 2 * np.exp(-tb / 0.06)
    shape /= shape.max()
    for tc in cand[keep]:
        i0 = int(tc * FS)
        seg = blink[i0:i0 + tb.size]
        seg += shape[: seg.size] * pm.blink_uv * _lognormal(rng, 0.25)
    pot += blink[:, None] * pm.blink_topo[None, :] * on["blinks"]
    # reference (FCz), then electrode and amplifier noise per channel
    eeg = pot[:, :_N_EEG] - pot[:, _N_EEG:_N_EEG + 1]
    eeg += _pink(rng, n, _N_EEG, FS, 1.0) * pm.channel_noise_uv * on["noise"]
    eeg += rng.normal(0.0, 0.5, eeg.shape) * on["noise"]
    # 50 Hz mains, slowly varying in amplitude
    line_env = 1.0 + 0.2 * _lowpass_noise(rng, n, 1, FS, 0.05)[:, 0]
    f_line = 50.0 + rng.normal(0.0, 0.003)
    eeg += (line_env[:, None] * pm.line_uv[None, :] * on["line"]) * np.sin(
        2 * np.pi * f_line * t[:, None] + pm.line_phase[None, :])
    # electrode offsets and per-series gain (impedances change between series)
    eeg *= rng.normal(1.0, 0.04, _N_EEG)[None, :]
    eeg += rng.normal(0.0, 15.0, _N_EEG)[None, :] * on["offsets"]
    return eeg


# ---------------------------------------------------------------------------------------------
# EMG
# ---------------------------------------------------------------------------------------------
def simulate_emg(pm: ParticipantModel, kin: np.ndarray, aperture: np.ndarray, grip_n: np.ndarray,
                 rng: np.random.Generator) -> np.ndarray:
    """EMG of a series at 4 kHz in uV, shape (8 n, 5): envelopes by muscle role times band-limited
    noise, plus a noise floor. Muscle activity leads the movement by the electromechanical delay."""
    n = kin.shape[0]
    wrist = kin[:, [_K["Px4"], _K["Py4"], _K["Pz4"]]]
    wrist_s = np.stack([_smooth(wrist[:, j], 10) for j in range(3)], axis=1)
    vel = np.gradient(wrist_s, 1.0 / FS, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    reach_cm = np.linalg.norm(pm.grasp_cm - pm.rest_cm)
    hand = 0.5 * (kin[:, [_K["Px2"], _K["Py2"], _K["Pz2"]]] + kin[:, [_K["Px3"], _K["Py3"], _K["Pz3"]]])
    extension = np.clip(np.linalg.norm(hand - pm.rest_cm[None, :], axis=1) / reach_cm, 0.0, 1.5)
    ap_s = _smooth(aperture, 10)
    dap = np.gradient(ap_s, 1.0 / FS)
    opening = np.clip(dap, 0.0, None) / 30.0
    closing = np.clip(-dap, 0.0, None) / 30.0
    ap_level = np.clip((ap_s - pm.aperture_rest_cm) / max(pm.aperture_max_cm - pm.aperture_rest_cm, 1), 0, 1)
    gf = np.clip(_smooth(grip_n, 10), 0.0, None) / 8.0
    lf = np.clip(_smooth(kin[:, _K["LF"]], 10), 0.0, None) / 6.7
    vz_up = np.clip(vel[:, 2], 0.0, None) / 20.0
    sp = speed / 75.0
    env = np.column_stack([
        0.05 + 0.55 * sp + 0.3 * extension + 0.2 * vz_up,                 # anterior deltoid
        0.04 + 0.55 * lf + 0.3 * vz_up + 0.15 * sp,                       # brachioradialis
        0.04 + 0.75 * gf + 0.15 * closing,                                # flexor digitorum
        0.05 + 0.6 * opening + 0.25 * ap_level + 0.12 * gf,               # extensor digitorum
        0.04 + 0.8 * gf + 0.25 * closing,                                 # first dorsal interosseus
    ])
    env *= np.exp(0.15 * _lowpass_noise(rng, n, 5, FS, 0.5))
    shift = int(round(pm.emg_delay_s * FS))
    env = np.vstack([env[shift:], np.repeat(env[-1:], shift, axis=0)])
    m = n * EMG_FACTOR
    t_in = np.arange(n, dtype=np.float64)
    t_out = np.arange(m, dtype=np.float64) / EMG_FACTOR
    amp = pm.emg_amp_uv.astype(np.float32)
    fl, fh = rng.uniform(40.0, 70.0), rng.uniform(140.0, 220.0)
    carrier = _spectral_noise(
        rng, m, 5, EMG_RATE_HZ,
        lambda f: (f / fl) ** 2 / (1.0 + (f / fl) ** 2) / np.sqrt(1.0 + (f / fh) ** 4) * (f > 10.0),
        dtype=np.float32)
    for j in range(5):  # in place: carrier becomes the active EMG of each muscle
        carrier[:, j] *= np.interp(t_out, t_in, env[:, j]).astype(np.float32) * amp[j]
    emg = carrier @ pm.emg_crosstalk.T.astype(np.float32)
    emg += rng.standard_normal((m, 5), dtype=np.float32) * pm.emg_floor_uv.astype(np.float32)[None, :]
    mains_uv, mains_phase = rng.uniform(0.3, 1.5, 5), rng.uniform(0, 6.3, 5)
    wt = 2 * np.pi * 50.0 * np.arange(m) / EMG_RATE_HZ
    sin_wt, cos_wt = np.sin(wt).astype(np.float32), np.cos(wt).astype(np.float32)
    for j in range(5):
        emg[:, j] += (mains_uv[j] * math.cos(mains_phase[j])) * sin_wt
        emg[:, j] += (mains_uv[j] * math.sin(mains_phase[j])) * cos_wt
    return emg


# ---------------------------------------------------------------------------------------------
# Whole series
# ---------------------------------------------------------------------------------------------
def simulate_series(pm: ParticipantModel, series: int, seed: int, grip_sign: int = -1,
                    kinematics_only: bool = False) -> tuple[int, list[LiftPlan], SeriesSignals]:
    """Simulate one series: plan, kinematics, EEG, EMG, env and misc channels.

    ``kinematics_only`` stops after the kinematics and forces (the same samples as a full run;
    ``eeg_uv``, ``emg_uv``, ``env`` and ``misc`` are then None).
    """
    if series not in SERIES_MAKEUP:
        raise ValueError(f"series: {series} is not a series of the protocol; expected one of "
                         f"{sorted(SERIES_MAKEUP)}")
    block, plans, n = plan_series(pm, series, seed)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7003, pm.participant, int(series)]))
    if grip_sign not in (-1, 1):
        raise ValueError(f"grip_sign: expected -1 (compression stored negative) or +1, got {grip_sign!r}")
    kin, ap, engaged = simulate_kinematics(pm, plans, n, rng, grip_sign)
    grip_n = grip_sign * kin[:, _K["GF"]]
    if kinematics_only:
        return block, plans, SeriesSignals(kin_cm=kin, eeg_uv=None, emg_uv=None, env=None,
                                           misc=None, aperture_cm=ap)
    eeg = simulate_eeg(pm, plans, kin, ap, grip_n, engaged, rng)
    emg = simulate_emg(pm, kin, ap, grip_n, rng)
    t = np.arange(n) / FS
    env = np.zeros((n, 2))
    misc = np.zeros((n, 6))
    env[:, 0], env[:, 1] = plans[0].surface_id, plans[0].weight_id
    for i, plan in enumerate(plans):
        off = plan.start_sample / FS
        if i > 0:  # the experimenter's rig changes the object between lifts, while the hand rests
            prev = plans[i - 1]
            t_change = 0.5 * (prev.start_sample / FS + prev.t["tHandStop"] + off + plan.t["LEDOn"])
            env[t >= t_change, 0] = plan.surface_id
            env[t >= t_change, 1] = plan.weight_id
        misc[_segment(t, off + plan.t["LEDOn"], off + plan.t["LEDOff"]), 3] = 1.0  # ParticipantLED
        misc[_segment(t, off + plan.t["tLiftOff"], off + plan.t["tReplace"]), 0] = 1.0  # Button
    misc[:, 0] = 1.0 - misc[:, 0]  # button pressed while the object rests on the table
    misc[:, 1] = (env[:, 1] > 1).astype(float)  # magnet holds the extra weight
    misc[:, 2] = 0.0
    misc[:, 4] = 24.0 + 0.3 * _lowpass_noise(rng, n, 1, FS, 0.002)[:, 0]
    misc[:, 5] = 25.0 + 0.3 * _lowpass_noise(rng, n, 1, FS, 0.002)[:, 0]
    return block, plans, SeriesSignals(kin_cm=kin, eeg_uv=eeg, emg_uv=emg, env=env, misc=misc,
                                       aperture_cm=ap)


def lift_measures(plan: LiftPlan, kin_cm: np.ndarray, aperture_cm: np.ndarray,
                  grip_sign: int = -1) -> dict[str, float]:
    """Force, speed and aperture measures of one lift, from its window's signals (AllLifts columns).

    ``kin_cm`` and ``aperture_cm`` are the window's rows (window time = row / 500 Hz).
    """
    e = plan.t
    n = kin_cm.shape[0]
    tw = np.arange(n) / FS

    def sel(a, b):
        return (tw >= a) & (tw <= b)

    gf = _smooth(grip_sign * kin_cm[:, _K["GF"]], 5)
    lf = _smooth(kin_cm[:, _K["LF"]], 5)
    dgf = np.gradient(_smooth(gf, 10), 1.0 / FS)
    dlf = np.gradient(_smooth(lf, 10), 1.0 / FS)
    out: dict[str, float] = {}
    win = sel(e["tFirstDigitTouch"], e["LEDOff"])
    for name, x in (("GF", gf), ("LF", lf)):
        i = np.flatnonzero(win)[np.argmax(x[win])]
        out[f"{name}_Max"], out[f"t{name}_Max"] = float(x[i]), float(tw[i])
    win = sel(e["tFirstDigitTouch"], e["tLiftOff"] + 0.3)
    for name, x in (("GF", dgf), ("LF", dlf)):
        i = np.flatnonzero(win)[np.argmax(x[win])]
        out[f"d{name}_Max"], out[f"td{name}_Max"] = float(x[i]), float(tw[i])
    hold = sel(e["LEDOff"] - 0.5, e["LEDOff"])
    out["GF_Hold"], out["LF_Hold"] = float(gf[hold].mean()), float(lf[hold].mean())
    wrist = kin_cm[:, [_K["Px4"], _K["Py4"], _K["Pz4"]]]
    ws = np.stack([_smooth(wrist[:, j], 10) for j in range(3)], axis=1)
    speed = np.linalg.norm(np.gradient(ws, 1.0 / FS, axis=0), axis=1)
    out["tPeakVelHandReach"] = float(speed[sel(e["tHandStart"] - 0.1, e["tFirstDigitTouch"])].max())
    out["tPeakVelHandRetract"] = float(speed[sel(e["tBothReleased"] - 0.2, e["tHandStop"] + 0.2)].max())
    reach = sel(e["tHandStart"], e["tBothDigitTouch"])
    i = np.flatnonzero(reach)[np.argmax(aperture_cm[reach])]
    idx = kin_cm[:, [_K["Px2"], _K["Py2"], _K["Pz2"]]]
    thu = kin_cm[:, [_K["Px3"], _K["Py3"], _K["Pz3"]]]
    measured_ap = np.linalg.norm(idx - thu, axis=1)
    j = np.flatnonzero(reach)[np.argmax(measured_ap[reach])]
    out["GripAparture_Max"] = float(measured_ap[j])
    out["tGripAparture_Max"] = float(tw[i])
    return out
