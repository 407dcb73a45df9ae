"""Scalp EEG of a series: background, rhythms, movement-related activity, artefacts."""
from __future__ import annotations

import numpy as np

from ..dataset import KIN_COLUMNS
from .participant import ParticipantModel
from .plan import LiftPlan
from .scalp import _N_EEG, _POS
from .signals import (FS, _interp_keypoints, _lognormal, _lowpass_noise, _narrowband, _pink,
                      _smooth)

_K = {n: i for i, n in enumerate(KIN_COLUMNS)}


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
    # the movement-related activity of each lift: its own amplitude and its own lead over the hand
    lift_gain = [_lognormal(rng, 0.3) for _ in plans]
    lift_lead = [float(np.clip(pm.lead_s + rng.normal(0.0, pm.lead_jitter_s), 0.05, 0.4))
                 for _ in plans]
    for plan, g_k, lead_k in zip(plans, lift_gain, lift_lead):
        off = plan.start_sample / FS
        e = {k: v + off for k, v in plan.t.items()}
        erd_keys += [(e["LEDOn"] + 0.15, 0.0), (e["tHandStart"], 1.0), (e["tLiftOff"] + 0.4, 1.0),
                     (e["tLiftOff"] + 0.8, 0.6), (e["LEDOff"] + 0.2, 0.6), (e["tReplace"], 1.0),
                     (e["tHandStop"], 1.0), (e["tHandStop"] + 0.5, 0.0)]
        pmbr_keys += [(e["tHandStop"] + 0.3, 0.0), (e["tHandStop"] + 0.8, 1.0),
                      (e["tHandStop"] + 1.6, 0.0)]
        dt = pm.lead_s - lead_k  # a longer lead: the potential earlier
        mrcp_keys += [(e["LEDOn"] + 0.25 + dt, 0.0), (e["tHandStart"] + dt, -g_k),
                      (e["tFirstDigitTouch"] + 0.3 + dt, 0.0), (e["tReplace"] - 0.6 + dt, 0.0),
                      (e["tReplace"] - 0.1 + dt, -0.5 * g_k), (e["tHandStop"] + 0.3 + dt, 0.0)]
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
    # leading the movement by each lift's lead (about lead_s), seen through the participant's fixed
    # mixing, with each lift's amplitude
    hand = 0.5 * (kin[:, [_K["Px2"], _K["Py2"], _K["Pz2"]]] + kin[:, [_K["Px3"], _K["Py3"], _K["Pz3"]]])
    hand_s = np.stack([_smooth(hand[:, j], 10) for j in range(3)], axis=1)
    vel = np.gradient(hand_s, 1.0 / FS, axis=0)
    feats = np.column_stack([vel, hand_s - pm.rest_cm[None, :], aperture - pm.aperture_rest_cm,
                             grip_n])
    feats = (feats - feats.mean(axis=0)) / np.maximum(feats.std(axis=0), 1e-9)
    gain_keys, lead_keys = [], []
    for plan, g_k, lead_k in zip(plans, lift_gain, lift_lead):
        off = plan.start_sample / FS
        span = (off + plan.t["LEDOn"] - 0.5, off + plan.t["tHandStop"] + 0.8)
        gain_keys += [(span[0], g_k), (span[1], g_k)]
        lead_keys += [(span[0], lead_k), (span[1], lead_k)]
    gain = np.interp(t, [k[0] for k in gain_keys], [k[1] for k in gain_keys])
    lead = np.interp(t, [k[0] for k in lead_keys], [k[1] for k in lead_keys])
    t_ahead = np.minimum(t + lead, t[-1])  # the sources now reflect the hand at t + lead
    led = np.column_stack([np.interp(t_ahead, t, feats[:, j]) for j in range(feats.shape[1])])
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

