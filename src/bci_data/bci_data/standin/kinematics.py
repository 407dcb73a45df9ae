"""Hand, object and sensor kinematics of a whole series, and the forces on the plates."""
from __future__ import annotations

from dataclasses import dataclass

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




@dataclass
class HandTrack:
    """The hand's course over a series, before the sensors are placed on it.

    Attributes
    ----------
    midpoint_cm : (n, 3) grip midpoint on the table (without the lift), cm
    aperture_cm : (n,) index-thumb distance, cm
    posture : (n,) 0 in the rest posture, 1 in the grasp posture
    lift_cm : (n, 3) displacement of the object and the hand while lifted, cm
    """

    midpoint_cm: np.ndarray
    aperture_cm: np.ndarray
    posture: np.ndarray
    lift_cm: np.ndarray


def _lift_events(plan: LiftPlan) -> dict:
    """The lift's event times on the series' clock (s), with the reach's and the retraction's ends."""
    return {k: v + plan.start_sample / FS for k, v in plan.t.items() if not k.startswith("_") or
            k in ("_reach0", "_retract0", "_retract1")}


def _transport(track: HandTrack, t: np.ndarray, t0: float, t1: float, start_cm: np.ndarray,
               end_cm: np.ndarray, arc_cm: np.ndarray, to_grasp: bool) -> None:
    """Move the midpoint from ``start_cm`` to ``end_cm`` over [t0, t1] (minimum jerk, bowed by
    ``arc_cm``), turning the posture to the grasp's (``to_grasp``) or back to the rest's."""
    sl = _segment(t, t0, t1)
    tt = t[sl]
    s = min_jerk(tt, t0, t1)[:, None]
    track.midpoint_cm[sl] = start_cm + (end_cm - start_cm) * s + _bump(tt, t0, t1)[:, None] * arc_cm
    track.posture[sl] = s[:, 0] if to_grasp else 1.0 - s[:, 0]


def _lift_displacement(pm: ParticipantModel, plan: LiftPlan, events: dict, t: np.ndarray,
                       rng: np.random.Generator, track: HandTrack) -> None:
    """Raise, hold (with a little sway) and replace the object between lift-off and replacement."""
    lo, rp = events["tLiftOff"], events["tReplace"]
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
    track.lift_cm[sl_l] = prof[:, None] * hvec + sway * sway_w[:, None]


def _aperture(pm: ParticipantModel, events: dict, t: np.ndarray, rng: np.random.Generator, track: HandTrack,
              rest_before_cm: float, rest_after_cm: float) -> None:
    """The grip aperture of one lift: opening to its maximum, closing on the object, opening at the
    release and back to the rest aperture after the retraction."""
    r0, q1 = events["_reach0"], events["_retract1"]
    rp = events["tReplace"]
    a_max = pm.aperture_max_cm + rng.normal(0.0, 0.3)
    a_obj = pm.aperture_object_cm + rng.normal(0.0, 0.05)
    tap, tb = events["tGripAparture_Max"], events["tBothDigitTouch"]
    rel_end = events["tBothReleased"] + 0.05
    a_open = a_obj + pm.aperture_release_open_cm * _lognormal(rng, 0.2)
    sl = _segment(t, r0, q1 + 0.1)
    tt = t[sl]
    a = np.where(tt < tap, rest_before_cm + (a_max - rest_before_cm) * min_jerk(tt, r0, tap),
                 a_max + (a_obj - a_max) * min_jerk(tt, tap, tb))
    a = np.where(tt >= rp, a_obj + (a_open - a_obj) * min_jerk(tt, rp, rel_end), a)
    a = np.where(tt >= rel_end, a_open + (rest_after_cm - a_open) * min_jerk(tt, rel_end, q1 + 0.1), a)
    track.aperture_cm[sl] = a
    track.aperture_cm[q1 + 0.1 <= t] = rest_after_cm


def _hand_track(pm: ParticipantModel, plans: list[LiftPlan], t: np.ndarray, rng: np.random.Generator) -> HandTrack:
    """The hand over the series: each lift's reach, grasp and lift, retraction and aperture, from a
    rest position (drawn around the participant's) to the next."""
    n = t.size
    track = HandTrack(np.empty((n, 3)), np.empty(n), np.zeros(n), np.zeros((n, 3)))
    rests = [pm.rest_cm + rng.normal(0.0, 0.8, 3) for _ in range(len(plans) + 1)]
    ap_rests = [pm.aperture_rest_cm + rng.normal(0.0, 0.3) for _ in range(len(plans) + 1)]
    track.midpoint_cm[:] = rests[0]
    track.aperture_cm[:] = ap_rests[0]
    for i, plan in enumerate(plans):
        events = _lift_events(plan)
        grasp = pm.grasp_cm + rng.normal(0.0, 0.25, 3)
        r0, r1 = events["_reach0"], events["tFirstDigitTouch"]
        q0, q1 = events["_retract0"], events["_retract1"]
        _transport(track, t, r0, r1, rests[i], grasp, pm.reach_arc_cm * _lognormal(rng, 0.2), to_grasp=True)
        sl = _segment(t, r1, q0)  # grasp, lift, hold, replace
        track.midpoint_cm[sl] = grasp
        track.posture[sl] = 1.0
        _lift_displacement(pm, plan, events, t, rng, track)
        _transport(track, t, q0, q1, grasp, rests[i + 1], pm.retract_arc_cm * _lognormal(rng, 0.2),
                   to_grasp=False)
        track.midpoint_cm[q1 <= t] = rests[i + 1]
        _aperture(pm, events, t, rng, track, ap_rests[i], ap_rests[i + 1])
    return track


def _sensor_positions(pm: ParticipantModel, track: HandTrack, rng: np.random.Generator, kin: np.ndarray) -> None:
    """Write the positions of the four sensors (object, index, thumb, wrist; cm) into ``kin``, with
    measurement noise and a slow drift of the hand's three."""
    n = kin.shape[0]
    orient = track.posture
    axis = (pm.grip_axis_rest[None, :] * (1.0 - orient[:, None]) +
            pm.grip_axis_grasp[None, :] * orient[:, None])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    hand = track.midpoint_cm + track.lift_cm
    index = hand + 0.5 * track.aperture_cm[:, None] * axis
    thumb = hand - 0.5 * track.aperture_cm[:, None] * axis
    wrist = hand + (pm.wrist_rest_cm[None, :] * (1.0 - orient[:, None]) +
                    pm.wrist_grasp_cm[None, :] * orient[:, None])
    obj = pm.object_sensor_cm[None, :] + track.lift_cm
    drift = _lowpass_noise(rng, n, 3, FS, 0.1) * 0.08
    for k, p in enumerate((obj, index, thumb, wrist), start=1):
        noise = rng.normal(0.0, 0.012, (n, 3))
        pk = p + noise + (drift if k > 1 else 0.0)
        kin[:, _K[f"Px{k}"]] = pk[:, 0]
        kin[:, _K[f"Py{k}"]] = pk[:, 1]
        kin[:, _K[f"Pz{k}"]] = pk[:, 2]


def _sensor_angles(pm: ParticipantModel, track: HandTrack, rng: np.random.Generator, kin: np.ndarray) -> None:
    """Write the sensors' angles (degrees) into ``kin``: the rest posture turning to the grasp posture
    with the hand, the object tilting a little while lifted."""
    orient = track.posture
    ang = pm.angle_rest_deg[None, :] + (pm.angle_grasp_deg - pm.angle_rest_deg)[None, :] * orient[:, None]
    ang += rng.normal(0.0, 0.15, ang.shape)
    ang[:, [0, 4, 8]] += (track.lift_cm[:, 2:3] / max(pm.lift_height_cm, 1.0)) * 1.5  # object tilts a little
    for j, name in enumerate([f"A{a}{k}" for a in "erz" for k in range(1, 5)]):
        kin[:, _K[name]] = ang[:, j]


def simulate_kinematics(pm: ParticipantModel, plans: list[LiftPlan], n: int,
                        rng: np.random.Generator, grip_sign: int = -1
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, angles and forces of a series (45 columns, file units), aperture and hand state.

    Returns
    -------
    kin_cm : (n, 45); aperture_cm : (n,); engaged : (n,) 1 while a lift is in progress
    """
    t = np.arange(n) / FS
    track = _hand_track(pm, plans, t, rng)
    kin = np.zeros((n, len(KIN_COLUMNS)))
    _sensor_positions(pm, track, rng, kin)
    _sensor_angles(pm, track, rng, kin)
    write_plate_forces(kin, pm, plans, t, track.lift_cm, rng, grip_sign)
    engaged = np.zeros(n)
    for plan in plans:
        off = plan.start_sample / FS
        engaged[_segment(t, off + plan.t["LEDOn"], off + plan.t["tHandStop"])] = 1.0
    return kin, track.aperture_cm, engaged
