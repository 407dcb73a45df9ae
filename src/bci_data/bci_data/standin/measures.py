"""The AllLifts measures of one lift (peak and hold forces, peak speeds, grip aperture)."""
from __future__ import annotations

import numpy as np

from ..dataset import KIN_COLUMNS
from .plan import LiftPlan
from .signals import FS, _smooth

_K = {n: i for i, n in enumerate(KIN_COLUMNS)}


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

