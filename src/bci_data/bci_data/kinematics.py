"""Kinematic profiles shared by the stand-in and the simulator's hand paths (no ROS)."""
from __future__ import annotations

import numpy as np

__all__ = ["min_jerk"]


def min_jerk(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Minimum-jerk profile rising from 0 at ``t0`` to 1 at ``t1`` (Flash & Hogan 1985).

    ``10 tau^3 - 15 tau^4 + 6 tau^5`` with ``tau = (t - t0) / (t1 - t0)`` clipped to [0, 1]: zero
    velocity and acceleration at both ends; 0 before ``t0``, 1 after ``t1``.

    Parameters
    ----------
    t : ndarray
        Times, s.
    t0, t1 : float
        Start and end of the movement, s (``t1 <= t0`` gives a step at ``t0``).
    """
    tau = np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0)
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)

