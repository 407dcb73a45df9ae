"""Scalp EEG of a series: background, rhythms, movement-related activity, the visual response to
the LED, eye movements, scalp muscle activity and the recording's own noise.

Each term is one of :data:`EEG_COMPONENTS` and can be switched off; the random draws are the same
whichever are chosen, and the generator's knobs (``ParticipantModel.movement_dose``, ``tuning``,
``mixing_drift``, ``lead_s``) change no draw, so two runs differ only in what a knob changes.
"""
from __future__ import annotations

import numpy as np

from ..dataset import KIN_COLUMNS
from ..kinematics import min_jerk
from .participant import ParticipantModel
from .plan import LiftPlan
from .scalp import _N_EEG, _POS
from .signals import (FS, _interp_keypoints, _lognormal, _lowpass_noise, _narrowband, _pink,
                      _smooth, _spectral_noise)

_K = {n: i for i, n in enumerate(KIN_COLUMNS)}

EEG_COMPONENTS = ("background", "alpha", "mu_beta", "movement", "vep", "saccades", "blinks",
                  "muscle", "noise", "line", "offsets")
#: the noiseless movement sources (:func:`simulate_eeg` with ``return_sources``): four cortical
#: sources tuned to the kinematics (unit SD over a series at dose 1) and the movement-related
#: cortical potential (uV at its peak electrode), each times the dose
SOURCE_NAMES = ("left M1", "SMA", "left PMd", "left parietal", "MRCP")
#: deflections of the visual evoked response to the LED: name, latency (s), amplitude (x vep_uv),
#: width (SD, s), scalp pattern; the flash VEP's sequence (ISCEV, Odom et al. 2016)
VEP_DEFLECTIONS = (("N2", 0.090, -0.6, 0.010, "medial"), ("P2", 0.120, 1.0, 0.014, "medial"),
                   ("N3", 0.165, -0.8, 0.018, "lateral"), ("P3", 0.220, 0.5, 0.025, "medial"))
#: the cortical background's power falls steeply above this (Hz): scalp EEG above about 20-30 Hz
#: is mostly muscle (Whitham et al. 2007), the ``muscle`` component here
BACKGROUND_KNEE_HZ = 30.0
#: time course of a blink (s) and the spontaneous blink rate (per s, Doughty 2001)
_BLINK_TAU_S = 0.06
BLINK_RATE_HZ = 0.3


def _events(plan: LiftPlan) -> dict:
    """A lift's event times on the series clock (s)."""
    off = plan.start_sample / FS
    return {k: v + off for k, v in plan.t.items()}


def _lift_draws(pm: ParticipantModel, plans: list[LiftPlan], rng: np.random.Generator):
    """Each lift's amplitude and lead of the movement-related activity (about ``pm.lead_s``)."""
    gain = [_lognormal(rng, 0.3) for _ in plans]
    jitter = [rng.normal(0.0, pm.lead_jitter_s) for _ in plans]
    lo, hi = max(pm.lead_s - 3 * pm.lead_jitter_s, 0.0), pm.lead_s + 3 * pm.lead_jitter_s
    return gain, [float(np.clip(pm.lead_s + j, lo, hi)) for j in jitter]


def _mu_beta(pm: ParticipantModel, plans: list[LiftPlan], t: np.ndarray,
             rng: np.random.Generator) -> np.ndarray:
    """Sensorimotor mu and beta, desynchronised contralaterally (left) during movement, with the
    post-movement beta rebound (Pfurtscheller & Lopes da Silva 1999), shape (n, 33)."""
    erd_keys: list[tuple[float, float]] = []
    pmbr_keys: list[tuple[float, float]] = []
    for plan in plans:
        e = _events(plan)
        erd_keys += [(e["LEDOn"] + 0.15, 0.0), (e["tHandStart"], 1.0), (e["tLiftOff"] + 0.4, 1.0),
                     (e["tLiftOff"] + 0.8, 0.6), (e["LEDOff"] + 0.2, 0.6), (e["tReplace"], 1.0),
                     (e["tHandStop"], 1.0), (e["tHandStop"] + 0.5, 0.0)]
        pmbr_keys += [(e["tHandStop"] + 0.3, 0.0), (e["tHandStop"] + 0.8, 1.0),
                      (e["tHandStop"] + 1.6, 0.0)]
    n = t.size
    erd = _smooth(_interp_keypoints(t, erd_keys), int(0.15 * FS))
    pmbr = _smooth(_interp_keypoints(t, pmbr_keys), int(0.15 * FS))
    mu_mod_l = np.clip(1.0 - pm.erd_depth * erd, 0.2, None)
    beta_mod_l = np.clip(1.0 - pm.erd_depth * erd + 0.4 * pmbr, 0.2, None)
    mu_mod_r = np.clip(1.0 - 0.35 * pm.erd_depth * erd, 0.2, None)
    slow = np.exp(0.25 * _lowpass_noise(rng, n, 4, FS, 0.2))
    osc = _narrowband(rng, n, 4, FS, pm.mu_hz, 0.8)
    osc[:, 2:] = _narrowband(rng, n, 2, FS, pm.beta_hz, 2.5)
    left = (osc[:, 0] * slow[:, 0] * mu_mod_l * pm.mu_uv
            + osc[:, 2] * slow[:, 2] * beta_mod_l * pm.beta_uv)
    right = (osc[:, 1] * slow[:, 1] * mu_mod_r * pm.mu_uv * 0.8
             + osc[:, 3] * slow[:, 3] * pm.beta_uv * 0.8)
    return left[:, None] * pm.mu_left_topo[None, :] + right[:, None] * pm.mu_right_topo[None, :]


def _tuning_features(pm: ParticipantModel, kin: np.ndarray, aperture: np.ndarray,
                     grip_n: np.ndarray) -> np.ndarray:
    """The kinematic features the movement sources are tuned to, standardised, shape (n, 8).

    ``linear``: the hand's velocity (3), position from rest (3), aperture and grip force.
    ``nonlinear``: the hand's speed, squared lateral and vertical velocity, a saturating tuning to
    the position from rest (tanh of 10 cm) and the aperture (tanh of 4 cm), and a saturating grip
    force (1 - exp(-grip / 2 N)).
    """
    hand = 0.5 * (kin[:, [_K["Px2"], _K["Py2"], _K["Pz2"]]] + kin[:, [_K["Px3"], _K["Py3"], _K["Pz3"]]])
    hand_s = np.stack([_smooth(hand[:, j], 10) for j in range(3)], axis=1)
    vel = np.gradient(hand_s, 1.0 / FS, axis=0)
    d_cm = hand_s - pm.rest_cm[None, :]
    d_ap = aperture - pm.aperture_rest_cm
    if pm.tuning == "linear":
        feats = np.column_stack([vel, d_cm, d_ap, grip_n])
    else:
        feats = np.column_stack([np.linalg.norm(vel, axis=1), vel[:, 0] ** 2, vel[:, 2] ** 2,
                                 np.tanh(d_cm / 10.0), np.tanh(d_ap / 4.0),
                                 1.0 - np.exp(-np.clip(grip_n, 0.0, None) / 2.0)])
    return (feats - feats.mean(axis=0)) / np.maximum(feats.std(axis=0), 1e-9)


def _movement_sources(pm: ParticipantModel, plans: list[LiftPlan], t: np.ndarray, kin: np.ndarray,
                      aperture: np.ndarray, grip_n: np.ndarray, lift_gain: list[float],
                      lift_lead: list[float]) -> np.ndarray:
    """The movement sources at dose 1, shape (n, 5) (:data:`SOURCE_NAMES`).

    Populations tuned to the kinematics (:func:`_tuning_features`) at each lift's lead over the
    hand and with each lift's amplitude; the movement-related cortical potential with the same
    per-lift gain and (jittered) latency.
    """
    feats = _tuning_features(pm, kin, aperture, grip_n)
    gain_keys, lead_keys, mrcp_keys = [], [], []
    for plan, g_k, lead_k in zip(plans, lift_gain, lift_lead):
        e = _events(plan)
        span = (e["LEDOn"] - 0.5, e["tHandStop"] + 0.8)
        gain_keys += [(span[0], g_k), (span[1], g_k)]
        lead_keys += [(span[0], lead_k), (span[1], lead_k)]
        dt = pm.lead_s - lead_k  # a longer lead: the potential earlier
        mrcp_keys += [(e["LEDOn"] + 0.25 + dt, 0.0), (e["tHandStart"] + dt, -g_k),
                      (e["tFirstDigitTouch"] + 0.3 + dt, 0.0), (e["tReplace"] - 0.6 + dt, 0.0),
                      (e["tReplace"] - 0.1 + dt, -0.5 * g_k), (e["tHandStop"] + 0.3 + dt, 0.0)]
    gain = np.interp(t, [k[0] for k in gain_keys], [k[1] for k in gain_keys])
    lead = np.interp(t, [k[0] for k in lead_keys], [k[1] for k in lead_keys])
    t_ahead = np.minimum(t + lead, t[-1])  # the sources now reflect the hand at t + lead
    led = np.column_stack([np.interp(t_ahead, t, feats[:, j]) for j in range(feats.shape[1])])
    sources = led @ pm.lf_feature_weights.T
    sources /= np.maximum(sources.std(axis=0), 1e-9)
    sources *= gain[:, None]
    mrcp = _smooth(_interp_keypoints(t, mrcp_keys), int(0.2 * FS)) * pm.mrcp_uv
    return np.column_stack([sources, mrcp])


def movement_mixing(pm: ParticipantModel, series: int, seed: int) -> np.ndarray:
    """Scalp mixing of the movement sources in series ``series``, shape (33, 4).

    The participant's mixing (``pm.lf_topos``) in series 1; each later series adds a step of a
    random walk: a smooth scalp pattern per source (the background's volume conduction applied to
    white noise) scaled to ``pm.mixing_drift`` times that source's pattern (norm). Drawn from its own
    seed: the series does not depend on the other series generated, and no other draw changes.
    """
    topos = pm.lf_topos.copy()
    if pm.mixing_drift == 0.0:
        return topos
    norm = np.linalg.norm(pm.lf_topos, axis=0)
    for k in range(2, int(series) + 1):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7004, pm.participant, k]))
        step = pm.bg_mixing @ rng.standard_normal(topos.shape)
        topos += pm.mixing_drift * step * (norm / np.linalg.norm(step, axis=0))[None, :]
    return topos


def _vep(pm: ParticipantModel, plans: list[LiftPlan], t: np.ndarray,
         rng: np.random.Generator) -> np.ndarray:
    """Visual evoked response to the LED going on and off over the occipital cortex, shape (n, 33).

    :data:`VEP_DEFLECTIONS`, shifted by the participant's latency; per LED event a latency jitter
    (``pm.vep_latency_jitter_s``) and an amplitude x log-N(0.3); the LED-off response
    ``pm.vep_off_ratio`` of the LED-on response.
    """
    n = t.size
    course = {"medial": np.zeros(n), "lateral": np.zeros(n)}
    w = int(0.4 * FS)
    for plan in plans:
        e = _events(plan)
        for name, ratio in (("LEDOn", 1.0), ("LEDOff", pm.vep_off_ratio)):
            t0 = e[name] + pm.vep_latency_shift_s + rng.normal(0.0, pm.vep_latency_jitter_s)
            amp = pm.vep_uv * ratio * _lognormal(rng, 0.3)
            i0 = int(np.searchsorted(t, e[name]))
            sl = slice(i0, min(i0 + w, n))
            for _, lat, rel, sd, where in VEP_DEFLECTIONS:
                course[where][sl] += amp * rel * np.exp(-0.5 * ((t[sl] - t0 - lat) / sd) ** 2)
    return (course["medial"][:, None] * pm.vep_topo_medial[None, :]
            + course["lateral"][:, None] * pm.vep_topo_lateral[None, :])


def _gaze(pm: ParticipantModel, plans: list[LiftPlan], t: np.ndarray,
          rng: np.random.Generator) -> tuple[np.ndarray, list[float]]:
    """Gaze (deg, horizontal + right, vertical + up) from rest to the object and back, and the time
    of every return saccade.

    The saccade to the object after LED-on (latency ``pm.saccade_latency_s`` x log-N(0.2), 0.1-0.5 s),
    back 0.1-0.4 s after hand stop; duration 2.2 ms/deg x amplitude + 21 ms (the main sequence),
    minimum-jerk profile; the target +-8 % per lift.
    """
    n = t.size
    gaze = np.zeros((n, 2))
    backs = []
    for i, plan in enumerate(plans):
        e = _events(plan)
        go = e["LEDOn"] + float(np.clip(pm.saccade_latency_s * _lognormal(rng, 0.2), 0.1, 0.5))
        target = pm.saccade_target_deg * (1.0 + rng.normal(0.0, 0.08, 2))
        dur = (2.2 * float(np.linalg.norm(target)) + 21.0) / 1000.0
        back = e["tHandStop"] + rng.uniform(0.1, 0.4)
        if i + 1 < len(plans):  # back before the next lift's cue
            back = min(back, _events(plans[i + 1])["LEDOn"] - dur)
        backs.append(back)
        i0, i1 = int(go * FS), min(int((back + dur) * FS) + 2, n)
        tt = t[i0:i1]
        gaze[i0:i1] += (min_jerk(tt, go, go + dur) - min_jerk(tt, back, back + dur))[:, None] * target
    return gaze, backs


def _blinks(pm: ParticipantModel, n: int, engaged: np.ndarray, backs: list[float],
            rng: np.random.Generator) -> np.ndarray:
    """Blinks at Fp1/Fp2, shape (n, 33): spontaneous (:data:`BLINK_RATE_HZ`, 80 % suppressed while a
    lift is in progress), and after each lift with probability ``pm.post_trial_blink_p``, with the
    return saccade (-0.05 to +0.15 s of its onset)."""
    cand = np.cumsum(rng.exponential(1.0 / BLINK_RATE_HZ, int(n / FS * BLINK_RATE_HZ * 2) + 10))
    cand = cand[cand < n / FS - 1.0]
    keep = rng.random(cand.size) > 0.8 * engaged[(cand * FS).astype(int)]
    amp = np.exp(rng.normal(0.0, 0.25, cand.size))
    post = np.array(backs) + rng.uniform(-0.05, 0.15, len(backs))
    post_amp = np.exp(rng.normal(0.0, 0.25, len(backs)))
    post_keep = (rng.random(len(backs)) < pm.post_trial_blink_p) & (post < n / FS - 1.0)
    times = np.concatenate([cand[keep], post[post_keep]])
    amps = np.concatenate([amp[keep], post_amp[post_keep]])
    blink = np.zeros(n)
    tb = np.arange(int(0.6 * FS)) / FS
    shape = (tb / _BLINK_TAU_S) ** 2 * np.exp(-tb / _BLINK_TAU_S)
    shape /= shape.max()
    for tc, a in zip(times, amps):
        i0 = int(tc * FS)
        seg = blink[i0:i0 + tb.size]
        seg += shape[: seg.size] * pm.blink_uv * a
    return blink[:, None] * pm.blink_topo[None, :]


def _scalp_muscle(pm: ParticipantModel, activation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """EMG of the temporalis and neck muscles in the EEG, shape (n, 33).

    Broadband (``pm.scalp_emg_band_hz``) activity of each muscle, its amplitude following the arm's
    muscles that the EMG generator computes (``emg.EmgParts.activation``): the temporalis (jaw
    clenching with the grip) the mean of the flexor digitorum's and first dorsal interosseus's
    activation, the neck's (postural stabilisation of the head while the arm moves) the mean of the
    anterior deltoid's and brachioradialis's; x ``pm.scalp_emg_uv`` per unit activation.
    """
    n = activation.shape[0]
    lo, hi = pm.scalp_emg_band_hz
    carrier = _spectral_noise(
        rng, n, 4, FS, lambda f: (f / lo) ** 4 / (1.0 + (f / lo) ** 4) / np.sqrt(1.0 + (f / hi) ** 4))
    jaw = activation[:, [2, 4]].mean(axis=1)
    neck = activation[:, [0, 1]].mean(axis=1)
    env = np.column_stack([jaw, jaw, neck, neck]) * pm.scalp_emg_uv[None, :]
    return (carrier * env) @ pm.scalp_emg_topos.T


def _recording(pm: ParticipantModel, pot: np.ndarray, t: np.ndarray, on: dict,
               rng: np.random.Generator) -> np.ndarray:
    """The reference (FCz), electrode and amplifier noise, 50 Hz mains, per-series channel gain and
    electrode offsets, shape (n, 32)."""
    n = t.size
    eeg = pot[:, :_N_EEG] - pot[:, _N_EEG:_N_EEG + 1]
    eeg += _pink(rng, n, _N_EEG, FS, 1.0) * pm.channel_noise_uv * on["noise"]
    eeg += rng.normal(0.0, 0.5, eeg.shape) * on["noise"]
    line_env = 1.0 + 0.2 * _lowpass_noise(rng, n, 1, FS, 0.05)[:, 0]
    f_line = 50.0 + rng.normal(0.0, 0.003)
    eeg += (line_env[:, None] * pm.line_uv[None, :] * on["line"]) * np.sin(
        2 * np.pi * f_line * t[:, None] + pm.line_phase[None, :])
    # impedances change between series
    eeg *= rng.normal(1.0, 0.04, _N_EEG)[None, :]
    eeg += rng.normal(0.0, 15.0, _N_EEG)[None, :] * on["offsets"]
    return eeg


def simulate_eeg(pm: ParticipantModel, plans: list[LiftPlan], kin: np.ndarray, aperture: np.ndarray,
                 grip_n: np.ndarray, engaged: np.ndarray, rng: np.random.Generator,
                 components: tuple[str, ...] = EEG_COMPONENTS, *, muscle_activation: np.ndarray,
                 lf_topos: np.ndarray | None = None,
                 return_sources: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """EEG of a series in uV, referenced to FCz, shape (n, 32).

    ``components`` selects the terms to include (all by default; the random draws are the same
    whichever are chosen, so a term can be inspected alone). ``muscle_activation`` (n, 5): the arm's
    muscles' activation (``emg.EmgParts.activation``), for the scalp muscles. ``lf_topos`` (33, 4):
    the movement sources' mixing in this series (:func:`movement_mixing`; default the
    participant's). The movement component is scaled by ``pm.movement_dose``. With
    ``return_sources`` also the noiseless movement sources as they enter the EEG, (n, 5),
    :data:`SOURCE_NAMES` (zero where the movement component is off or the dose 0).
    """
    unknown = set(components) - set(EEG_COMPONENTS)
    if unknown:
        raise ValueError(f"components: unknown {sorted(unknown)}; expected some of {EEG_COMPONENTS}")
    n = kin.shape[0]
    if muscle_activation.shape != (n, 5):
        raise ValueError(f"muscle_activation: expected shape ({n}, 5), got {muscle_activation.shape}")
    on = {c: (1.0 if c in components else 0.0) for c in EEG_COMPONENTS}
    t = np.arange(n) / FS
    pot = _pink(rng, n, _POS.shape[0], FS, pm.bg_exponent, f_knee=BACKGROUND_KNEE_HZ) @ pm.bg_mixing.T
    pot *= pm.bg_rms_uv * on["background"]  # 1/f background through volume conduction
    # occipital alpha, waxing and waning, damped while the participant attends to the task
    alpha_env = np.exp(0.4 * _lowpass_noise(rng, n, 1, FS, 0.15)[:, 0])
    alpha_env *= 1.0 - 0.3 * _smooth(engaged, int(0.5 * FS))
    alpha = _narrowband(rng, n, 1, FS, pm.alpha_hz, 0.6)[:, 0] * alpha_env * pm.alpha_uv
    pot += alpha[:, None] * pm.alpha_topo[None, :] * on["alpha"]
    lift_gain, lift_lead = _lift_draws(pm, plans, rng)
    pot += _mu_beta(pm, plans, t, rng) * on["mu_beta"]
    sources = _movement_sources(pm, plans, t, kin, aperture, grip_n, lift_gain, lift_lead)
    sources *= pm.movement_dose * on["movement"]
    topos = pm.lf_topos if lf_topos is None else lf_topos
    pot += sources[:, :4] @ topos.T + sources[:, 4:5] * pm.mrcp_topo[None, :]
    pot += _vep(pm, plans, t, rng) * on["vep"]
    gaze, backs = _gaze(pm, plans, t, rng)
    pot += (gaze[:, :1] * pm.eog_h_uv_per_deg * pm.eog_h_topo[None, :]
            + gaze[:, 1:] * pm.eog_v_uv_per_deg * pm.eog_v_topo[None, :]) * on["saccades"]
    pot += _blinks(pm, n, engaged, backs, rng) * on["blinks"]
    pot += _scalp_muscle(pm, muscle_activation, rng) * on["muscle"]
    eeg = _recording(pm, pot, t, on, rng)
    return (eeg, sources) if return_sources else eeg
