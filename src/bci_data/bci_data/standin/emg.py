"""Surface EMG of a series, from what each muscle must produce.

Each muscle's activation (fraction of its maximal voluntary contraction, MVC) is the torque or force
it must produce, divided by its maximum:

- anterior deltoid: shoulder flexion against the gravity of the arm (unless the forearm rests on the
  table) and of the held object, plus the torque that accelerates the arm;
- brachioradialis: elbow flexion against the gravity of the forearm and of the object's load force
  (which already holds the object's acceleration while it is lifted), plus the forearm's vertical
  acceleration;
- flexor digitorum and first dorsal interosseus: the grip force (precision grip);
- extensor digitorum: opening the hand (against the fingers' passive stiffness and viscosity) and
  stabilising the wrist while the flexors grip.

To that come co-contraction of every muscle during a lift, drawn anew for each lift; signal-dependent
noise (the SD of the produced activation proportional to its mean, Harris & Wolpert 1998); a resting
tone; each electrode's gain drifting over the series (skin impedance, sweat); crosstalk between the
forearm electrodes; the electromechanical delay (activation leads force by 30-70 ms). The only place
the arm's geometry enters is as the lever arm of gravity about the shoulder; no term is a function of
the hand's position itself.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dataset import EMG_RATE_HZ, KIN_COLUMNS
from .forces import G_MS2
from .participant import ParticipantModel
from .plan import LiftPlan
from .signals import EMG_FACTOR, FS, _lowpass_noise, _smooth, _spectral_noise

_K = {n: i for i, n in enumerate(KIN_COLUMNS)}
MUSCLES = ("anterior deltoid", "brachioradialis", "flexor digitorum", "extensor digitorum",
           "first dorsal interosseus")
#: share of each muscle in a lift's co-contraction (proximal muscles co-contract less)
_COCONTRACTION_SHARE = np.array([0.6, 0.8, 1.0, 1.0, 0.8])


@dataclass
class EmgParts:
    """The terms behind a simulated EMG (at 500 Hz), for inspection and tests."""

    demand: np.ndarray          # (n, 5) activation the task demands (fraction of MVC)
    cocontraction: np.ndarray   # (n, 5) added co-contraction
    activation: np.ndarray      # (n, 5) with signal-dependent noise and tone, before the delay
    gain: np.ndarray            # (n, 5) electrode gain over the series
    lift_cocontraction: np.ndarray  # (n_lifts,) co-contraction level drawn for each lift


def _deriv2(x: np.ndarray, width: int) -> np.ndarray:
    """Second time derivative of a measured signal, smoothed twice over ``width`` samples."""
    xs = _smooth(_smooth(x, width), width)
    return np.gradient(np.gradient(xs, 1.0 / FS), 1.0 / FS)


def _lift_gates(plans: list[LiftPlan], n: int) -> tuple[np.ndarray, np.ndarray, list[slice]]:
    """Arm off the table (1 from the reach to the end of the return, smoothed), lift engagement
    (LED-on to hand stop) and each lift's engaged span in samples."""
    off = np.zeros(n)
    spans = []
    for plan in plans:
        s0 = plan.start_sample
        a = s0 + int(round((plan.t["_reach0"] - 0.05) * FS))
        b = s0 + int(round((plan.t["_retract1"] + 0.05) * FS))
        off[max(a, 0):min(b, n)] = 1.0
        c = s0 + int(round((plan.t["LEDOn"] + 0.2) * FS))
        d = s0 + int(round((plan.t["tHandStop"] + 0.3) * FS))
        spans.append(slice(max(c, 0), min(d, n)))
    return _smooth(off, int(0.1 * FS)), off, spans


def simulate_emg(pm: ParticipantModel, plans: list[LiftPlan], kin: np.ndarray, aperture: np.ndarray,
                 grip_n: np.ndarray, rng: np.random.Generator,
                 return_parts: bool = False) -> np.ndarray | tuple[np.ndarray, EmgParts]:
    """EMG of a series at 4 kHz in uV, shape (8 n, 5), in :data:`MUSCLES` order.

    ``kin`` in file units (cm, N), ``aperture`` cm, ``grip_n`` positive grip force (N).
    With ``return_parts`` also the terms behind it (:class:`EmgParts`).
    """
    n = kin.shape[0]
    t = np.arange(n) / FS
    unsupported, _, spans = _lift_gates(plans, n)
    wrist_m = kin[:, [_K["Px4"], _K["Py4"], _K["Pz4"]]] * 0.01
    acc = np.stack([_deriv2(wrist_m[:, j], 15) for j in range(3)], axis=1)  # m/s^2
    load_n = np.clip(_smooth(kin[:, _K["LF"]], 5), 0.0, None)  # the object's weight + inertia in hand
    grip = np.clip(_smooth(grip_n, 5), 0.0, None)
    # ---- shoulder flexion (anterior deltoid) ------------------------------------------------
    r = wrist_m - pm.shoulder_cm[None, :] * 0.01             # shoulder to hand, m
    lever = np.hypot(r[:, 0], r[:, 1])                         # horizontal lever arm of gravity
    m_arm = pm.arm_mass_kg
    tau_gravity = (0.45 * m_arm * G_MS2 * unsupported + load_n) * lever
    # torque to accelerate the arm: its effective mass at the hand times the acceleration along
    # the direction a shoulder flexion moves the hand (forward and up, perpendicular to the arm)
    reach = np.linalg.norm(r, axis=1)
    e_flex = np.column_stack([np.zeros(n), -r[:, 2], np.hypot(r[:, 0], r[:, 1])])
    e_flex /= np.maximum(np.linalg.norm(e_flex, axis=1, keepdims=True), 1e-9)
    tau_inertia = 0.35 * m_arm * np.sum(acc * e_flex, axis=1) * reach
    shoulder = np.clip(tau_gravity + tau_inertia, 0.0, None) / pm.shoulder_mvc_nm
    # ---- elbow flexion (brachioradialis) ----------------------------------------------------
    l_fa, m_fa = pm.forearm_len_m, pm.forearm_mass_kg
    tau_elbow = (0.43 * l_fa * m_fa * (G_MS2 + acc[:, 2]) * unsupported + l_fa * load_n)
    elbow = np.clip(tau_elbow, 0.0, None) / pm.elbow_mvc_nm
    # ---- the hand ------------------------------------------------------------------------------
    pinch = grip / pm.pinch_mvc_n
    ap_m = _smooth(aperture, 10) * 0.01
    d_ap = np.gradient(ap_m, 1.0 / FS)
    rest_ap = pm.aperture_rest_cm * 0.01
    # finger extension against passive stiffness (about 20 N/m at the tips) and viscosity
    # (the object holds the fingers apart once they grip it)
    free = 1.0 - np.clip(grip / 0.3, 0.0, 1.0)
    opening = np.clip(20.0 * (ap_m - rest_ap) + 2.0 * d_ap, 0.0, None) * free / 15.0
    closing = np.clip(-d_ap, 0.0, None) * 0.05
    demand = np.column_stack([
        shoulder,
        elbow,
        pinch + 0.5 * closing,
        opening + 0.3 * pinch,        # wrist stabilisation while the flexors grip
        1.1 * pinch + closing,        # index abduction and flexion in the precision grip
    ])
    # ---- co-contraction, drawn anew for every lift --------------------------------------------
    level = np.array([pm.cocontraction * math.exp(rng.normal(0.0, pm.cocontraction_sd_log))
                      for _ in plans])
    cc_track = np.zeros(n)
    for lv, sl in zip(level, spans):
        cc_track[sl] = lv
    cc_track = _smooth(cc_track, int(0.3 * FS))
    cocon = cc_track[:, None] * _COCONTRACTION_SHARE[None, :] * np.exp(rng.normal(0.0, 0.2, 5))[None, :]
    # ---- signal-dependent noise, tone ---------------------------------------------------------
    drive = demand + cocon
    sdn = _lowpass_noise(rng, n, 5, FS, 4.0)
    activation = np.clip(drive * (1.0 + pm.sdn_cv * sdn) + pm.tone[None, :], 0.0, 1.0)
    # ---- the electrodes: gain drift over the series -------------------------------------------
    span = max(t[-1], 1.0)
    trend = rng.normal(0.0, pm.gain_drift_sd, 5)[None, :] * (t[:, None] / span - 0.5)
    wander = 0.5 * pm.gain_drift_sd * _lowpass_noise(rng, n, 5, FS, 1.0 / 60.0)
    gain = np.exp(trend + wander)
    # surface EMG amplitude grows a little less than linearly with activation (recruitment, then
    # rate coding; e.g. Lawrence & De Luca 1983)
    env = activation ** 0.9 * gain
    shift = int(round(pm.emg_delay_s * FS))  # the EMG leads the force it produces
    env = np.vstack([env[shift:], np.repeat(env[-1:], shift, axis=0)])
    m = n * EMG_FACTOR
    t_in = np.arange(n, dtype=np.float64)
    t_out = np.arange(m, dtype=np.float64) / EMG_FACTOR
    amp = pm.emg_mvc_uv.astype(np.float32)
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
    if return_parts:
        return emg, EmgParts(demand=demand, cocontraction=cocon, activation=activation, gain=gain,
                             lift_cocontraction=level)
    return emg
