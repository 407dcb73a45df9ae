"""Hand, object and sensor kinematics of a whole series, and the forces on the plates."""
from __future__ import annotations

import numpy as np

from ..dataset import KIN_COLUMNS
from ..kinematics import min_jerk
from .forces import write_plate_forces
from .participant import ParticipantModel
from .plan import LiftPlan
from .signals import FS, _lognormal, _lowpass_noise, _segment

_K = {n: i for i, n in enumerate(KIN_COLUMNS)}


def _bump(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Smooth bump, 0 at the ends and 1 in the middle: 64 tau^3 (1 - tau)^3."""
    tau = np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0)
    return 64.0 * tau ** 3 * (1.0 - tau) ** 3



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
    rests = [pm.rest_cm + rng.normal(0.0, 0.8, 3) for _ in range(len(plans) + 1)]
    ap_rests = [pm.aperture_rest_cm + rng.normal(0.0, 0.3) for _ in range(len(plans) + 1)]
    mid[:] = rests[0]
    ap[:] = ap_rests[0]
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
    write_plate_forces(kin, pm, plans, t, lift, rng, grip_sign)
    engaged = np.zeros(n)
    for plan in plans:
        off = plan.start_sample / FS
        engaged[_segment(t, off + plan.t["LEDOn"], off + plan.t["tHandStop"])] = 1.0
    return kin, ap, engaged

