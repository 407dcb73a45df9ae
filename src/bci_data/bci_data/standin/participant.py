"""One simulated participant's fixed properties: timing, hand geometry, EEG mixing, amplitudes.

Participant 1 takes the real P1's published means (docs/way-eeg-gal.md); the others are drawn
around them, so that participants differ as real ones do.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dataset import EEG_CHANNELS
from .scalp import _LEFT_MOTOR, _N_EEG, _POS, _angle, _blob, _jitter_dir, _unit
from .signals import _lognormal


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
    lead_s: float                 # mean lead of the movement component over the hand (s)
    lead_jitter_s: float          # its SD from lift to lift (s)
    lf_feature_weights: np.ndarray  # (n_sources, n_features)
    lf_topos: np.ndarray          # (33, n_sources) uV per unit source
    mrcp_uv: float
    mrcp_topo: np.ndarray
    channel_noise_uv: float
    # EMG: the arm (for the torques each muscle must produce) and the electrodes
    emg_mvc_uv: np.ndarray        # (5,) EMG amplitude (rms) at maximal voluntary contraction
    emg_floor_uv: np.ndarray      # (5,)
    emg_delay_s: float            # electromechanical delay: activation leads force
    emg_crosstalk: np.ndarray     # (5, 5) electrode j picks up muscle i with weight [j, i]
    shoulder_cm: np.ndarray       # (3,) right shoulder joint, tracker frame
    arm_mass_kg: float            # upper arm + forearm + hand
    forearm_mass_kg: float        # forearm + hand
    forearm_len_m: float          # elbow to grip
    shoulder_mvc_nm: float        # maximal shoulder-flexion torque
    elbow_mvc_nm: float           # maximal elbow-flexion torque
    pinch_mvc_n: float            # maximal precision-grip force
    tone: np.ndarray              # (5,) resting activation (fraction of MVC)
    cocontraction: float          # mean co-contraction during a lift (fraction of MVC)
    cocontraction_sd_log: float   # its spread from lift to lift (log SD)
    sdn_cv: float                 # signal-dependent noise: SD of activation / activation
    gain_drift_sd: float          # electrode gain drift over a series (log SD)
    # visual evoked response to the LED (its deflections: VEP_DEFLECTIONS in eeg.py)
    vep_uv: float                 # amplitude of the largest deflection (P2) at its peak electrode
    vep_latency_shift_s: float    # the participant's shift of every latency
    vep_latency_jitter_s: float   # SD of the latency from lift to lift
    vep_off_ratio: float          # LED-off response / LED-on response
    vep_topo_medial: np.ndarray   # (33,) medial occipital (O1, Oz, O2)
    vep_topo_lateral: np.ndarray  # (33,) lateral occipital (PO9, PO10, P7, P8)
    # eye movements
    saccade_target_deg: np.ndarray  # (2,) gaze shift rest -> object: horizontal (+ right), vertical (+ up)
    saccade_latency_s: float      # median latency of the saccade after LED-on
    eog_h_uv_per_deg: float       # horizontal EOG at F8 per degree
    eog_v_uv_per_deg: float       # vertical EOG at Fp1/Fp2 per degree
    eog_h_topo: np.ndarray        # (33,) F8 = +1, F7 = -1
    eog_v_topo: np.ndarray        # (33,) Fp1/Fp2 = 1
    post_trial_blink_p: float     # probability of a blink with the return saccade after a lift
    # scalp muscles (EMG artefact in the EEG): left/right temporalis, left/right neck
    scalp_emg_topos: np.ndarray   # (33, 4)
    scalp_emg_uv: np.ndarray      # (4,) rms at the peak electrode per unit drive (fraction of MVC)
    scalp_emg_band_hz: tuple      # (low, high) corners of the scalp EMG's spectrum
    # generator knobs (check_movement_knobs): not physiology, the same for every participant
    movement_dose: float = 1.0    # scale of the movement component (0: none)
    tuning: str = "linear"        # the movement sources: "linear" or "nonlinear" in the kinematics
    mixing_drift: float = 0.0     # relative drift of their scalp mixing from series to series
    lead_overridden: bool = False  # lead_s set by the caller (movement_lead_s), not drawn


TUNINGS = ("linear", "nonlinear")
#: the largest lead of the movement component over the hand a caller may set (s)
MAX_MOVEMENT_LEAD_S = 1.0


def _finite_number(name: str, value, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected {allowed}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected {allowed}, got {value!r}")
    return v


def check_movement_knobs(movement_dose=1.0, movement_lead_s=None, tuning="linear",
                         mixing_drift=0.0) -> dict:
    """Check the generator's knobs of the movement component; return them normalised.

    Parameters
    ----------
    movement_dose : float
        Scale of the movement component, >= 0 (1: the stand-in's physiology, 0: none at all).
    movement_lead_s : float or None
        Lead of the movement component over the hand for every participant, s, in
        [0, :data:`MAX_MOVEMENT_LEAD_S`]; None: each participant's own (drawn).
    tuning : str
        One of :data:`TUNINGS`.
    mixing_drift : float
        Relative drift of the movement sources' scalp mixing from one series to the next, >= 0.

    Raises
    ------
    ValueError
        Naming the argument, its value and what is allowed.
    """
    dose = _finite_number("movement_dose", movement_dose, "a finite number >= 0 (1: as default, "
                          "0: no movement component)")
    if dose < 0.0:
        raise ValueError(f"movement_dose: expected a finite number >= 0 (1: as default, 0: no "
                         f"movement component), got {movement_dose!r}")
    lead = None
    if movement_lead_s is not None:
        allowed = f"None or a finite number of seconds in [0, {MAX_MOVEMENT_LEAD_S}]"
        lead = _finite_number("movement_lead_s", movement_lead_s, allowed)
        if not 0.0 <= lead <= MAX_MOVEMENT_LEAD_S:
            raise ValueError(f"movement_lead_s: expected {allowed}, got {movement_lead_s!r}")
    if not isinstance(tuning, str) or tuning not in TUNINGS:
        raise ValueError(f"tuning: expected one of {TUNINGS}, got {tuning!r}")
    drift = _finite_number("mixing_drift", mixing_drift, "a finite number >= 0 (0: fixed mixing)")
    if drift < 0.0:
        raise ValueError(f"mixing_drift: expected a finite number >= 0 (0: fixed mixing), "
                         f"got {mixing_drift!r}")
    return {"movement_dose": dose, "movement_lead_s": lead, "tuning": tuning, "mixing_drift": drift}


def _eye_topos(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scalp patterns of the corneo-retinal dipoles of both eyes turning horizontally (F8 = +1) and
    vertically (Fp1/Fp2 = 1): the potential of a dipole at each eye."""
    eye = np.array([0.32, 0.80, -0.40]) + rng.normal(0.0, 0.02, 3)
    eyes = np.array([eye * np.array([-1.0, 1.0, 1.0]), eye])
    out = []
    for axis, norm_at in ((0, ("F8",)), (2, ("Fp1", "Fp2"))):
        v = np.zeros(_POS.shape[0])
        for e in eyes:
            d = _POS - e
            v += d[:, axis] / np.linalg.norm(d, axis=1) ** 3
        out.append(v / np.mean([v[EEG_CHANNELS.index(c)] for c in norm_at]))
    return out[0], out[1]


def _draw_cue_and_artefacts(rng: np.random.Generator) -> dict:
    """The participant's visual evoked response, eye movements and scalp muscles (drawn for every
    participant: WAY-EEG-GAL publishes none of them)."""
    medial = _blob(_jitter_dir(rng, [0.0, -0.97, 0.0], 0.05), rng.uniform(0.4, 0.5))
    lateral = sum(_blob(_jitter_dir(rng, [sx * 0.6, -0.8, -0.2], 0.05), rng.uniform(0.28, 0.35))
                  for sx in (-1.0, 1.0))
    h_topo, v_topo = _eye_topos(rng)
    side = rng.choice([-1.0, 1.0])
    target = np.array([side * rng.uniform(4.0, 12.0), -rng.uniform(5.0, 15.0)])
    topos = []
    for sx in (-1.0, 1.0):  # temporalis (over T7/T8, F7/F8, FC5/FC6), then the neck's (TP9/TP10)
        topos.append(_blob(_jitter_dir(rng, [sx * 0.95, 0.15, -0.25], 0.05), rng.uniform(0.28, 0.34)))
    for sx in (-1.0, 1.0):
        topos.append(_blob(_jitter_dir(rng, [sx * 0.65, -0.55, -0.55], 0.05), rng.uniform(0.28, 0.34)))
    jaw_uv = 15.0 * _lognormal(rng, 0.5)   # per unit grip activation
    neck_uv = 25.0 * _lognormal(rng, 0.5)  # per unit shoulder/elbow activation
    gains = [jaw_uv * _lognormal(rng, 0.2) for _ in range(2)] + \
            [neck_uv * _lognormal(rng, 0.2) for _ in range(2)]
    return dict(
        vep_uv=4.0 * _lognormal(rng, 0.3), vep_latency_shift_s=rng.normal(0.0, 0.008),
        vep_latency_jitter_s=rng.uniform(0.006, 0.012), vep_off_ratio=rng.uniform(0.4, 0.7),
        vep_topo_medial=medial, vep_topo_lateral=lateral / lateral.max(),
        saccade_target_deg=target, saccade_latency_s=rng.uniform(0.18, 0.23),
        eog_h_uv_per_deg=3.0 * _lognormal(rng, 0.25), eog_v_uv_per_deg=5.0 * _lognormal(rng, 0.25),
        eog_h_topo=h_topo, eog_v_topo=v_topo, post_trial_blink_p=rng.uniform(0.5, 0.8),
        scalp_emg_topos=np.array(topos).T, scalp_emg_uv=np.array(gains),
        scalp_emg_band_hz=(rng.uniform(20.0, 30.0), rng.uniform(120.0, 160.0)),
    )


class _Draws:
    """The participant's random draws: P1 keeps the published P1 figures as its means, the others
    are drawn around them (``around``: additive normal; ``scaled``: log-normal factor).

    Every draw of the participant comes from ``rng`` in one fixed order (the stages of
    :func:`make_participant`, in turn): the order is part of the stand-in's identity.
    """

    def __init__(self, rng: np.random.Generator, participant: int):
        self.rng = rng
        self.other = 0.0 if participant == 1 else 1.0

    def around(self, mean: float, sd: float) -> float:
        v = self.rng.normal(0.0, sd)
        return mean + self.other * v

    def scaled(self, mean: float, sd_log: float) -> float:
        v = self.rng.normal(0.0, sd_log)
        return mean * math.exp(self.other * v)


def _draw_timing_and_hand(draws: _Draws) -> dict:
    """Movement timing (s), aperture (cm) and lift height (cm): ParticipantModel fields."""
    rng = draws.rng
    return dict(
        hand_start_mean_s=draws.around(2.34, 0.07), reach_dur_s=draws.scaled(0.73, 0.10),
        release_dur_s=draws.scaled(0.22, 0.15), stop_after_release_s=draws.scaled(0.52, 0.10),
        load_dur_s=draws.scaled(0.22, 0.2), aperture_max_cm=draws.around(12.8, 0.9),
        aperture_rest_cm=rng.uniform(3.0, 4.5), aperture_object_cm=rng.uniform(5.6, 6.4),
        aperture_release_open_cm=rng.uniform(1.5, 3.0), lift_height_cm=rng.uniform(3.5, 6.5),
    )


def _draw_geometry(draws: _Draws) -> dict:
    """Rest and grasp positions of the hand and the sensors, arcs, grip axes, wrist offsets and
    sensor angles (cm, degrees; tracker frame): ParticipantModel fields."""
    rng = draws.rng
    object_base = np.array([rng.normal(0.0, 2.0), rng.normal(40.0, 2.0), 0.0])
    grasp = object_base + np.array([0.0, 0.0, 4.0]) + rng.normal(0.0, 0.3, 3)
    reach_dist = draws.scaled(30.0, 0.08)
    direction = _unit([rng.normal(0.15, 0.08), 1.0, rng.normal(-0.05, 0.05)])
    rest = grasp - reach_dist * direction
    obj_sensor = object_base + np.array([0.0, rng.normal(0.0, 0.5), rng.uniform(9.0, 11.0)])
    reach_arc = np.array([rng.normal(1.5, 1.0), 0.0, rng.uniform(2.0, 5.0)])
    retract_arc = np.array([rng.normal(1.0, 1.0), 0.0, rng.uniform(1.5, 4.0)])
    yaw_grasp = rng.normal(0.25, 0.12)
    grip_axis_grasp = _unit([math.cos(yaw_grasp), math.sin(yaw_grasp), rng.normal(0.1, 0.05)])
    yaw_rest = yaw_grasp + rng.normal(0.5, 0.15)
    grip_axis_rest = _unit([math.cos(yaw_rest), math.sin(yaw_rest), rng.normal(0.3, 0.1)])
    wrist_grasp = np.array([rng.normal(-3.0, 1.0), rng.normal(-8.0, 1.0), rng.normal(4.0, 1.0)])
    wrist_rest = wrist_grasp + rng.normal(0.0, 1.0, 3) + np.array([1.0, 1.0, -1.5])
    angle_rest = rng.uniform(-60.0, 60.0, 12)
    angle_grasp = angle_rest + rng.normal(0.0, 12.0, 12)
    angle_grasp[[0, 4, 8]] = angle_rest[[0, 4, 8]]  # the object's sensor does not turn
    return dict(rest_cm=rest, grasp_cm=grasp, object_sensor_cm=obj_sensor, reach_arc_cm=reach_arc,
                retract_arc_cm=retract_arc, grip_axis_rest=grip_axis_rest, grip_axis_grasp=grip_axis_grasp,
                wrist_rest_cm=wrist_rest, wrist_grasp_cm=wrist_grasp, angle_rest_deg=angle_rest,
                angle_grasp_deg=angle_grasp)


def _draw_eeg_topographies(draws: _Draws) -> dict:
    """Volume conduction, the rhythms' and the movement sources' scalp patterns, blinks and line
    noise: ParticipantModel fields."""
    rng = draws.rng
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
    line_uv = rng.lognormal(math.log(draws.scaled(1.5, 0.4)), 0.6, _N_EEG)
    line_phase = rng.uniform(0.0, 2 * math.pi, _N_EEG)
    weights, lf_topos = _draw_movement_sources(draws, left_m1)
    mrcp_topo = _blob(_jitter_dir(rng, [-0.2, 0.05, 1.0], 0.08), 0.45)
    return dict(bg_mixing=bg_mixing, alpha_topo=alpha_topo, mu_left_topo=mu_left, mu_right_topo=mu_right,
                blink_topo=blink_topo, line_uv=line_uv, line_phase=line_phase, lf_feature_weights=weights,
                lf_topos=lf_topos, mrcp_topo=mrcp_topo)


def _draw_movement_sources(draws: _Draws, left_m1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The movement-related low-frequency sources (left M1, SMA, left dorsal premotor, left
    parietal): their weights on the kinematic features (n_sources, 8) and their scalp patterns
    (33, n_sources), uV per unit source."""
    rng = draws.rng
    centers = [left_m1, [0.0, 0.1, 1.0], [-0.45, 0.45, 0.75], [-0.4, -0.6, 0.7]]
    n_feat = 8
    weights = rng.normal(0.0, 1.0, (len(centers), n_feat))
    weights /= np.linalg.norm(weights, axis=1, keepdims=True)
    lf_uv = draws.scaled(2.5, 0.3)
    topos = []
    for c in centers:
        c = _jitter_dir(rng, c, 0.1)
        neg = _jitter_dir(rng, c + rng.normal(0.0, 1.0, 3) * 0.5, 0.05)
        topo = _blob(c, rng.uniform(0.3, 0.45)) - rng.uniform(0.3, 0.7) * _blob(neg, 0.5)
        topo /= np.max(np.abs(topo))
        topos.append(topo * lf_uv * _lognormal(rng, 0.25) * rng.choice([-1.0, 1.0]))
    return weights, np.array(topos).T


def _draw_emg_electrodes_and_arm(draws: _Draws, rest_cm: np.ndarray) -> dict:
    """EMG amplitudes at MVC, floors and crosstalk of the electrodes; the shoulder (relative to the
    resting hand ``rest_cm``) and the arm's mass: ParticipantModel fields."""
    rng = draws.rng
    # EMG at MVC: a few hundred uV rms over these muscles (e.g. Merletti & Parker 2004)
    emg_mvc = np.array([500.0, 400.0, 600.0, 450.0, 700.0]) * np.exp(
        draws.other * rng.normal(0.0, 0.3, 5) + rng.normal(0.0, 0.1, 5))
    emg_floor = rng.uniform(1.5, 4.0, 5)
    crosstalk = np.eye(5)
    forearm = [1, 2, 3]  # brachioradialis, flexor and extensor digitorum lie side by side
    for i in forearm:
        for j in forearm:
            if i != j:
                crosstalk[j, i] = rng.uniform(0.05, 0.2)
    crosstalk[4, 2] = rng.uniform(0.01, 0.05)  # the hand's electrode picks up a little flexor
    crosstalk[0, 1] = rng.uniform(0.0, 0.03)
    # the right shoulder: behind, above and to the right of the resting hand
    shoulder = rest_cm + np.array([rng.normal(12.0, 3.0), rng.normal(-22.0, 3.0), rng.normal(32.0, 3.0)])
    arm_mass = draws.scaled(3.6, 0.15)  # about 5 % of body mass (Winter 2009)
    return dict(emg_mvc_uv=emg_mvc, emg_floor_uv=emg_floor, emg_crosstalk=crosstalk, shoulder_cm=shoulder,
                arm_mass_kg=arm_mass)


def _draw_pace_and_amplitudes(draws: _Draws, arm_mass_kg: float) -> dict:
    """Pace, grip, the EEG's amplitudes and rhythms, the movement component's lead, and the arm's
    strength, tone and EMG noise (drawn after the stages above): ParticipantModel fields."""
    rng, around, scaled = draws.rng, draws.around, draws.scaled
    return dict(
        window_tail_s=float(np.clip(around(3.0, 0.45), 2.6, 4.4)), spacing_scale=scaled(1.0, 0.06),
        grip_ratio_scale=scaled(1.0, 0.15), grip_overshoot=rng.uniform(0.05, 0.15),
        index_lf_share=rng.uniform(0.42, 0.58),
        bg_rms_uv=scaled(20.0, 0.2), bg_exponent=rng.uniform(1.0, 1.4),
        alpha_hz=rng.uniform(9.0, 11.5), alpha_uv=scaled(10.0, 0.35),
        mu_hz=rng.uniform(10.0, 12.5), mu_uv=scaled(7.0, 0.3), beta_hz=rng.uniform(18.0, 24.0),
        beta_uv=scaled(4.0, 0.3), erd_depth=rng.uniform(0.35, 0.6), blink_uv=scaled(100.0, 0.25),
        lead_s=rng.uniform(0.1, 0.3), lead_jitter_s=rng.uniform(0.03, 0.06), mrcp_uv=scaled(4.0, 0.3),
        channel_noise_uv=rng.uniform(1.0, 2.5), emg_delay_s=rng.uniform(0.03, 0.07),
        forearm_mass_kg=arm_mass_kg * rng.uniform(0.42, 0.48), forearm_len_m=scaled(0.33, 0.06),
        shoulder_mvc_nm=scaled(55.0, 0.25), elbow_mvc_nm=scaled(60.0, 0.25),
        pinch_mvc_n=scaled(70.0, 0.25), tone=rng.uniform(0.005, 0.015, 5),
        cocontraction=scaled(0.03, 0.3), cocontraction_sd_log=rng.uniform(0.35, 0.55),
        sdn_cv=rng.uniform(0.15, 0.25), gain_drift_sd=rng.uniform(0.08, 0.15),
    )


def make_participant(participant: int, seed: int, *, movement_dose: float = 1.0,
                     movement_lead_s: float | None = None, tuning: str = "linear",
                     mixing_drift: float = 0.0) -> ParticipantModel:
    """Draw participant ``participant``'s fixed properties from ``seed`` (P1: the real P1's means).

    The knobs (:func:`check_movement_knobs`) change no draw: ``movement_lead_s`` replaces the drawn
    ``lead_s``, the others are carried to the EEG (``eeg.simulate_eeg``). The stages draw from one
    generator in turn: timing and hand, geometry, EEG topographies, EMG electrodes and arm, pace and
    amplitudes, then the cue response and artefacts.
    """
    knobs = check_movement_knobs(movement_dose, movement_lead_s, tuning, mixing_drift)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7001, int(participant)]))
    draws = _Draws(rng, participant)
    fields = _draw_timing_and_hand(draws)
    fields.update(_draw_geometry(draws))
    fields.update(_draw_eeg_topographies(draws))
    fields.update(_draw_emg_electrodes_and_arm(draws, fields["rest_cm"]))
    fields.update(_draw_pace_and_amplitudes(draws, fields["arm_mass_kg"]))
    fields.update(_draw_cue_and_artefacts(rng))
    pm = ParticipantModel(participant=participant, **fields, movement_dose=knobs["movement_dose"],
                          tuning=knobs["tuning"], mixing_drift=knobs["mixing_drift"])
    if knobs["movement_lead_s"] is not None:
        pm.lead_s, pm.lead_overridden = knobs["movement_lead_s"], True
    return pm
