"""One whole series: plan, kinematics and forces, EEG, EMG, env and misc channels."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dataset import KIN_COLUMNS
from .eeg import EEG_COMPONENTS, movement_mixing, simulate_eeg
from .emg import simulate_emg
from .kinematics import simulate_kinematics
from .participant import ParticipantModel
from .plan import SERIES_MAKEUP, LiftPlan, plan_series
from .signals import FS, _lowpass_noise, _segment

_K = {n: i for i, n in enumerate(KIN_COLUMNS)}


@dataclass
class SeriesSignals:
    kin_cm: np.ndarray      # (N, 45) file units (positions cm)
    eeg_uv: np.ndarray      # (N, 32)
    emg_uv: np.ndarray      # (8N, 5)
    env: np.ndarray         # (N, 2) surface id, weight id
    misc: np.ndarray        # (N, 6)
    aperture_cm: np.ndarray  # (N,)
    movement_sources: np.ndarray | None = None  # (N, 5) eeg.SOURCE_NAMES, as they enter the EEG


def simulate_series(pm: ParticipantModel, series: int, seed: int, grip_sign: int = -1,
                    kinematics_only: bool = False,
                    eeg_components: tuple[str, ...] = EEG_COMPONENTS
                    ) -> tuple[int, list[LiftPlan], SeriesSignals]:
    """Simulate one series: plan, kinematics, EMG, EEG, env and misc channels.

    ``kinematics_only`` stops after the kinematics and forces (the same samples as a full run;
    ``eeg_uv``, ``emg_uv``, ``env`` and ``misc`` are then None). ``eeg_components``: the EEG's
    terms (``eeg.EEG_COMPONENTS``, all by default; the other signals are the same whichever).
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
    emg, parts = simulate_emg(pm, plans, kin, ap, grip_n, rng, return_parts=True)
    eeg, sources = simulate_eeg(pm, plans, kin, ap, grip_n, engaged, rng, eeg_components,
                                muscle_activation=parts.activation,
                                lf_topos=movement_mixing(pm, series, seed), return_sources=True)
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
                                       aperture_cm=ap, movement_sources=sources)

