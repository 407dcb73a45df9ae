"""Hand paths of a grasp-and-lift, for driving and testing the simulator.

:func:`synthetic_lift` writes one lift's index, thumb and midpoint path in ``way_eeg_gal`` (m) from the
WAY-EEG-GAL event timing of a real participant (docs/way-eeg-gal.md: hand start 2.34 s, first touch
3.07 s, lift-off 3.35 s, LED off 5.61 s, replace 6.38 s, released 6.60 s, hand stop 7.12 s): a minimum-jerk
reach with a small arc, the grip aperture opening to 12.8 cm and closing on the object, a lift of a few
centimetres, hold, replace, release and a minimum-jerk return. :func:`lift_path_from_dataset` takes the
same from a recorded lift (``bci_data.dataset.Lift``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bci_data.kinematics import midpoint, min_jerk


@dataclass
class LiftPath:
    """One lift's hand path in ``way_eeg_gal``.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Window time, s.
    index_m, thumb_m, midpoint_m, object_m : ndarray, shape (n, 3)
        Index tip, thumb tip, their midpoint and the object's sensor, m.
    source : str
    """

    t_s: np.ndarray
    index_m: np.ndarray
    thumb_m: np.ndarray
    midpoint_m: np.ndarray
    object_m: np.ndarray
    source: str = "synthetic"

    @property
    def aperture_m(self) -> np.ndarray:
        """Index-thumb distance, m."""
        return np.linalg.norm(self.index_m - self.thumb_m, axis=1)

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t_s)))

    def subsample(self, step: int) -> "LiftPath":
        """Every ``step``-th sample (e.g. 50 at 500 Hz: a decoder's 10 Hz output)."""
        if int(step) < 1:
            raise ValueError(f"step must be >= 1, got {step}")
        s = slice(None, None, int(step))
        return LiftPath(self.t_s[s], self.index_m[s], self.thumb_m[s], self.midpoint_m[s], self.object_m[s],
                        self.source)


def synthetic_lift(rate_hz: float = 500.0, duration_s: float = 8.0, *, rest_m=(0.0, 0.0, 0.02),
                   object_m=(0.30, 0.10, 0.04), lift_height_m: float = 0.05, arc_height_m: float = 0.06,
                   max_aperture_m: float = 0.128, object_width_m: float = 0.045, seed: int | None = None) -> LiftPath:
    """A minimum-jerk grasp-and-lift (see the module docstring).

    Parameters
    ----------
    rate_hz : float
        Sample rate, Hz (the dataset's 500 Hz by default).
    duration_s : float
        Window length, s (>= 7.5 so that the return ends inside it).
    rest_m, object_m : sequence of 3 float
        Where the hand rests and where the grasp midpoint on the object is, m in ``way_eeg_gal``.
    lift_height_m, arc_height_m : float
        How high the object is lifted, and the reach's arc above the straight line, m.
    max_aperture_m, object_width_m : float
        Largest index-thumb aperture during the reach, and the aperture holding the object, m.
    seed : int, optional
        Jitters the event times by their spread in the real data (SD 0.1-0.3 s); None: the means.
    """
    if rate_hz <= 0 or duration_s < 7.5:
        raise ValueError(f"need rate_hz > 0 and duration_s >= 7.5 s, got {rate_hz}, {duration_s}")
    ev = dict(hand_start=2.34, ap_max=2.88, touch=3.07, lift_off=3.35, led_off=5.61, replace=6.38,
              released=6.60, hand_stop=7.12)
    if seed is not None:
        rng = np.random.default_rng(seed)
        shift = rng.normal(0.0, 0.08)
        ev = {k: v + shift + (rng.normal(0, 0.05) if k not in ("hand_start",) else 0.0) for k, v in ev.items()}
        order = sorted(ev, key=lambda k: dict(hand_start=0, ap_max=1, touch=2, lift_off=3, led_off=4, replace=5,
                                                released=6, hand_stop=7)[k])
        for a, b in zip(order, order[1:]):  # keep the events in order, 50 ms apart at least
            ev[b] = max(ev[b], ev[a] + 0.05)
    t = np.arange(int(round(duration_s * rate_hz))) / rate_hz
    rest, obj = np.asarray(rest_m, float), np.asarray(object_m, float)
    lift_top = ev["lift_off"] + 0.35
    replace_start = ev["replace"] - 0.35
    # midpoint: reach (with an arc), lift, hold, replace, return (with an arc)
    s_reach = min_jerk(t, ev["hand_start"], ev["touch"])
    s_ret = min_jerk(t, ev["released"], ev["hand_stop"])
    mid = rest + np.outer(s_reach, obj - rest) + np.outer(s_ret, rest - obj)
    arc = arc_height_m * (np.sin(np.pi * np.clip(s_reach, 0, 1)) + np.sin(np.pi * np.clip(s_ret, 0, 1)))
    lift = lift_height_m * (min_jerk(t, ev["lift_off"], lift_top) - min_jerk(t, replace_start, ev["replace"]))
    mid[:, 2] += arc + lift
    # the object: on the table, lifted with the hand
    obj_path = np.tile(obj, (t.size, 1))
    obj_path[:, 2] += lift
    # aperture: open to the maximum, close on the object, hold, open at release, close at rest
    rest_ap = 0.02
    ap = (rest_ap + (max_aperture_m - rest_ap) * min_jerk(t, ev["hand_start"], ev["ap_max"])
          - (max_aperture_m - object_width_m) * min_jerk(t, ev["ap_max"], ev["touch"])
          + (0.08 - object_width_m) * min_jerk(t, ev["replace"], ev["released"])
          - (0.08 - rest_ap) * min_jerk(t, ev["released"], ev["hand_stop"]))
    # index and thumb either side of the midpoint, across the object (tracker y)
    across = np.array([0.0, 1.0, 0.0])
    index = mid + 0.5 * ap[:, None] * across
    thumb = mid - 0.5 * ap[:, None] * across
    return LiftPath(t, index, thumb, midpoint(index=index, thumb=thumb), obj_path, source="synthetic minimum-jerk lift")


def lift_path_from_dataset(lift) -> LiftPath:
    """The hand path of a recorded lift (an ``bci_data.dataset.Lift``), m in ``way_eeg_gal``."""
    for attr in ("eeg_t_s", "index_m", "thumb_m", "object_m"):
        if not hasattr(lift, attr):
            raise TypeError(f"lift has no attribute {attr!r}: expected an bci_data.dataset.Lift")
    index, thumb = np.asarray(lift.index_m, float), np.asarray(lift.thumb_m, float)
    return LiftPath(np.asarray(lift.eeg_t_s, float), index, thumb, midpoint(index=index, thumb=thumb),
                    np.asarray(lift.object_m, float),
                    source=f"P{lift.participant} S{lift.series} lift {lift.lift} ({getattr(lift, 'source', '')})")
