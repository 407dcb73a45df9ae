"""Kinematics every package shares (no ROS): the index-thumb midpoint and the minimum-jerk profile."""
from __future__ import annotations

import numpy as np

__all__ = ["midpoint", "min_jerk"]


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


def midpoint(y6=None, *, index=None, thumb=None) -> np.ndarray:
    """The index-thumb midpoint: what the decoders are scored on and what the arm follows.

    Either ``y6`` (..., 6), index x,y,z then thumb x,y,z, as the decoders output them, or ``index`` and
    ``thumb`` (..., 3) apart. Returns float64 (..., 3).
    """
    if y6 is not None:
        if index is not None or thumb is not None:
            raise TypeError("give either y6 or index and thumb, not both")
        y6 = np.asarray(y6, dtype=np.float64)
        if y6.ndim not in (1, 2) or y6.shape[-1] != 6:
            raise ValueError(f"expected (n, 6) or (6,) index then thumb positions, got shape {y6.shape}")
        index, thumb = y6[..., :3], y6[..., 3:]
    elif index is None or thumb is None:
        raise TypeError("give y6, or both index and thumb")
    index, thumb = np.asarray(index, dtype=np.float64), np.asarray(thumb, dtype=np.float64)
    if index.shape != thumb.shape or index.shape[-1:] != (3,):
        raise ValueError(f"index {index.shape} and thumb {thumb.shape} must be (..., 3) of one shape")
    return 0.5 * (index + thumb)
