"""Grip and load forces by weight and surface (Johansson & Westling 1984), fitted to P1's figures."""
from __future__ import annotations

import numpy as np

from typing import TYPE_CHECKING

from ..dataset import KIN_COLUMNS
from ..kinematics import min_jerk
from .signals import FS, _lognormal, _lowpass_noise, _segment

if TYPE_CHECKING:
    from .participant import ParticipantModel
    from .plan import LiftPlan

_K = {n: i for i, n in enumerate(KIN_COLUMNS)}
G_MS2 = 9.81
#: hold load force by weight id (N), P1's figures: the object's effective mass times g
LF_HOLD_N = {1: 1.72, 2: 3.43, 4: 6.73}
#: hold grip force as GF = k_surface * LF + GF_OFFSET_N (Johansson & Westling 1984: the grip force
#: scales with the load by a factor set by the friction, plus a safety margin). Fitted to P1's figures:
#: the median GF/LF at hold by surface (silk 2.53, suede 2.32, sandpaper 1.29 at the median load of
#: 3.43 N) and the median GF_Hold of the heaviest weight (6.3 N at 6.73 N of load, sandpaper only).
GF_OFFSET_N = 2.48
SURFACE_GF_PER_LF = {1: 2.53 - GF_OFFSET_N / 3.43, 2: 2.32 - GF_OFFSET_N / 3.43, 3: 1.29 - GF_OFFSET_N / 3.43}


def write_plate_forces(kin: np.ndarray, pm: ParticipantModel, plans: list[LiftPlan], t: np.ndarray,
                       lift_cm: np.ndarray, rng: np.random.Generator, grip_sign: int = -1) -> None:
    """Forces and torques on the two plates (plate 1 index, plate 2 thumb) and the 9 derived force
    columns, in place in ``kin`` (file units).

    Per lift: the load force ramps to the object's weight in the load phase, follows m (g + a) while
    the object is lifted (``lift_cm``: its displacement) and declines at replace; the grip force is
    a surface factor times the load plus a safety margin (:data:`GF_OFFSET_N`), with an overshoot
    after lift-off that is larger after a heavier previous object. FZ is the normal force, stored
    with ``grip_sign`` (-1: compression negative, as the real files), FX the load, FY tangential.
    """
    n = t.size
    lf = np.zeros(n)
    gf = np.zeros(n)
    ind_gate = np.zeros(n)
    thu_gate = np.zeros(n)
    share = np.full(n, pm.index_lf_share)
    for plan in plans:
        e = {k: v + plan.start_sample / FS for k, v in plan.t.items() if not k.startswith("_")}
        lo, rp = e["tLiftOff"], e["tReplace"]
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
            z_m = lift_cm[sl][:, 2] * 0.01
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
    # forces on the plates: FZ normal (grip_sign x compression), FX load, FY tangential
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

