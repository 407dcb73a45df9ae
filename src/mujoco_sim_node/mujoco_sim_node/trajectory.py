"""Joint-space trajectories between targets: quintic (minimum-jerk) segments re-planned on the fly.

Each new goal configuration starts a quintic segment from the *current* position, velocity and
acceleration of the trajectory (so a goal that arrives early never makes the command jump: position,
velocity and acceleration stay continuous) to the goal at the time it is due. A segment from rest to
rest is exactly the minimum-jerk profile (Flash & Hogan 1985); with a non-zero end velocity (the goal
stream's own velocity, estimated from the last two goals) the arm passes through the goals instead of
stopping at each, which a decoder's 10-20 Hz stream would otherwise cause. When no further goal comes,
a stopping segment brings the arm to rest smoothly at the last goal (passing it by about a fifth of
v T and coming back, where v is the pass-through velocity and T the stopping duration).

A segment keeps to the Panda's joint velocity and acceleration limits: when the requested duration
would not, it is stretched (the goal is then reached later than due) until every joint is within them.
The simulator adds a velocity rate limiter on the command as a last safety net.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import JOINT_ACCELERATION_LIMIT_RAD_S2, JOINT_VELOCITY_LIMIT_RAD_S

_SAMPLES = np.linspace(0.0, 1.0, 41)
_GRID = 1.15 ** np.arange(21)  # the stretch search's durations, in multiples of the one asked for
_GRID_CHUNKS = ((0, 1), (1, 21))  # checked a chunk at a time: most segments fit as asked


def _quintic_coeffs(T, p0, v0, a0, p1, v1, a1=None) -> np.ndarray:
    """Coefficients c0..c5 (k, 6, n) of the quintics of durations ``T`` (k,) matching position, velocity
    and acceleration at both ends (``a1`` zero when omitted); the ends are (n,) arrays."""
    T = np.asarray(T, float)[:, None]
    T2, T3, T4, T5 = T * T, T ** 3, T ** 4, T ** 5
    da = -a0 if a1 is None else a1 - a0
    dp = p1 - p0 - v0 * T - 0.5 * a0 * T2
    dv = v1 - v0 - a0 * T
    c3 = (10 * dp - 4 * dv * T + 0.5 * da * T2) / T3
    c4 = (-15 * dp + 7 * dv * T - da * T2) / T4
    c5 = (6 * dp - 3 * dv * T + 0.5 * da * T2) / T5
    return np.stack([np.broadcast_to(p0, c3.shape), np.broadcast_to(v0, c3.shape),
                     np.broadcast_to(0.5 * a0, c3.shape), c3, c4, c5], axis=1)


def _peaks(c: np.ndarray, T) -> tuple[np.ndarray, np.ndarray]:
    """Largest |velocity| and |acceleration| per joint (k, n) of the quintics ``c`` (k, 6, n) of durations
    ``T`` (k,), over 41 points of each."""
    t = (np.asarray(T, float)[:, None] * _SAMPLES)[:, :, None]  # (k, 41, 1)
    c1, c2, c3, c4, c5 = (c[:, i, None, :] for i in range(1, 6))
    vel = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
    acc = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
    return np.abs(vel).max(axis=1), np.abs(acc).max(axis=1)


@dataclass
class QuinticSegment:
    """p(t) = sum c_k (t - t0)^k for t in [t0, t0 + duration], per joint; constant afterwards."""

    t0_s: float
    duration_s: float
    coeffs: np.ndarray  # (6, n_joints), c0..c5

    @classmethod
    def plan(cls, t0_s: float, duration_s: float, p0, v0, a0, p1, v1, a1) -> "QuinticSegment":
        """The quintic matching position, velocity and acceleration at both ends."""
        p0, v0, a0, p1, v1, a1 = (np.asarray(x, float) for x in (p0, v0, a0, p1, v1, a1))
        return cls(float(t0_s), float(duration_s), _quintic_coeffs([duration_s], p0, v0, a0, p1, v1, a1)[0])

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.duration_s

    def sample(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at time ``t_s`` (clamped to the segment)."""
        tau = min(max(float(t_s) - self.t0_s, 0.0), self.duration_s)
        c = self.coeffs
        p = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        v = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        a = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
        return p, v, a

    def sample_many(self, ts) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at each of the times ``ts`` (k,), as (k, n) arrays (clamped to the segment)."""
        tau = np.clip(np.asarray(ts, float) - self.t0_s, 0.0, self.duration_s)[:, None]
        c = self.coeffs
        p = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        v = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        return p, v

    def peaks(self) -> tuple[np.ndarray, np.ndarray]:
        """Largest |velocity| and |acceleration| per joint over the segment."""
        vpk, apk = _peaks(self.coeffs[None], [self.duration_s])
        return vpk[0], apk[0]


class JointTrajectory:
    """The commanded joint trajectory of the arm (see the module docstring).

    Parameters
    ----------
    q0_rad : array-like, shape (n,)
        Initial (resting) configuration.
    velocity_limit_rad_s, acceleration_limit_rad_s2 : array-like, shape (n,)
        Limits the segments keep to (Franka's by default).
    limit_fraction : float
        Fraction of the limits planned with (headroom for the servo's tracking), in (0, 1].
    min_duration_s : float
        Shortest segment.
    stop_duration_s : float
        Duration of the stopping segment when the goal stream ends with the arm moving.
    """

    def __init__(self, q0_rad, *, velocity_limit_rad_s=JOINT_VELOCITY_LIMIT_RAD_S,
                 acceleration_limit_rad_s2=JOINT_ACCELERATION_LIMIT_RAD_S2, limit_fraction: float = 0.9,
                 min_duration_s: float = 0.02, stop_duration_s: float = 0.2):
        q0 = np.asarray(q0_rad, float).reshape(-1)
        if not np.all(np.isfinite(q0)):
            raise ValueError(f"q0_rad must be finite, got {q0_rad!r}")
        if not 0 < limit_fraction <= 1:
            raise ValueError(f"limit_fraction must be in (0, 1], got {limit_fraction}")
        if min_duration_s <= 0 or stop_duration_s <= 0:
            raise ValueError("min_duration_s and stop_duration_s must be positive, got "
                             f"{min_duration_s}, {stop_duration_s}")
        self.n = q0.size
        self.vmax = np.asarray(velocity_limit_rad_s, float).reshape(self.n) * limit_fraction
        self.amax = np.asarray(acceleration_limit_rad_s2, float).reshape(self.n) * limit_fraction
        self.min_duration_s = float(min_duration_s)
        self.stop_duration_s = float(stop_duration_s)
        z = np.zeros(self.n)
        self.segment = QuinticSegment.plan(0.0, 1.0, q0, z, z, q0, z, z)
        self._stopping = True
        self.stretched_count = 0  # segments made longer than asked to respect the limits

    def sample(self, t_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Commanded position, velocity and acceleration at ``t_s``.

        Past the end of a segment that ends moving, a stopping segment is planned from its end state
        back to its end position: the arm comes to rest at the last goal, not beyond it.
        """
        seg = self.segment
        if t_s > seg.t_end_s:
            p, v, a = seg.sample(seg.t_end_s)
            if not self._stopping and (np.any(np.abs(v) > 1e-9) or np.any(np.abs(a) > 1e-9)):
                # the stream ended with the arm moving: brake and come back to rest on the last goal
                self._plan_limited(seg.t_end_s, self.stop_duration_s, p, v, a, p, np.zeros(self.n))
                self._stopping = True
                return self.segment.sample(t_s)
            return p, np.zeros(self.n), np.zeros(self.n)
        return seg.sample(t_s)

    def sample_many(self, ts) -> tuple[np.ndarray, np.ndarray]:
        """Commanded positions and velocities at the increasing times ``ts`` (k,): (k, n) arrays.

        The same as :meth:`sample` at each time (a stopping segment is planned as the times pass the end of
        a segment that ends moving), in one vectorised evaluation per segment.
        """
        ts = np.asarray(ts, float).reshape(-1)
        seg = self.segment
        if ts.size == 0:
            return np.zeros((0, self.n)), np.zeros((0, self.n))
        if ts[-1] > seg.t_end_s:
            self.sample(ts[-1])  # plans the stopping segment if one is due
        p, v = seg.sample_many(ts)
        late = ts > seg.t_end_s
        if np.any(late):
            if self.segment is not seg:  # the stopping segment, from seg's end on
                p[late], v[late] = self.segment.sample_many(ts[late])
                after = ts > self.segment.t_end_s
                v[after] = 0.0
            else:
                v[late] = 0.0
        return p, v

    def retarget(self, t_now_s: float, q_goal_rad, t_due_s: float, v_goal_rad_s=None) -> QuinticSegment:
        """Plan from the trajectory's state at ``t_now_s`` to ``q_goal_rad`` at ``t_due_s``.

        Parameters
        ----------
        t_now_s : float
            Now, s (the time base of :meth:`sample`).
        q_goal_rad : array-like, shape (n,)
        t_due_s : float
            When the goal should be reached, s; at least ``min_duration_s`` after now.
        v_goal_rad_s : array-like, shape (n,), optional
            Velocity to pass through the goal with (zero: stop there).

        Returns
        -------
        QuinticSegment
            The new segment (longer than asked when the limits required it).
        """
        qg = np.asarray(q_goal_rad, float).reshape(self.n)
        if not np.all(np.isfinite(qg)):
            raise ValueError(f"q_goal_rad must be finite, got {q_goal_rad!r}")
        vg = np.zeros(self.n) if v_goal_rad_s is None else np.clip(
            np.asarray(v_goal_rad_s, float).reshape(self.n), -self.vmax, self.vmax)
        p, v, a = self.sample(t_now_s)
        T = max(float(t_due_s) - float(t_now_s), self.min_duration_s)
        self._stopping = not np.any(vg)
        return self._plan_limited(t_now_s, T, p, v, a, qg, vg)

    def _plan_limited(self, t0, T, p, v, a, qg, vg) -> QuinticSegment:
        """The shortest segment of at least ``T`` (on a 15 % geometric grid up to 16 T) within the limits.

        The start state is given, so a longer segment is not always slower (an initial acceleration
        keeps acting); when no duration on the grid fits, the pass-through velocity is dropped and the
        duration with the smallest excess is taken. A limit the start state already exceeds (it never
        should) is taken as the start's own value. The grid's durations are planned and checked a chunk at a
        time (the duration asked for, then the other 20), each chunk in one vectorised pass: a loop over
        them cost a stretched segment 1-4 ms of the simulator's time.
        """
        z = np.zeros(self.n)
        p, v, a = (np.asarray(x, float) for x in (p, v, a))
        vlim = np.maximum(self.vmax, np.abs(v) * 1.001)
        alim = np.maximum(self.amax, np.abs(a) * 1.001)
        best = None
        for v_end in (vg, z) if np.any(vg) else (z,):
            for first, end in _GRID_CHUNKS:
                Tk = float(T) * _GRID[first:end]
                c = _quintic_coeffs(Tk, p, v, a, qg, v_end)  # (k, 6, n)
                vpk, apk = _peaks(c, Tk)
                ratio = np.maximum((vpk / vlim).max(axis=1), (apk / alim).max(axis=1))
                fits = np.flatnonzero(ratio <= 1.0)
                if fits.size:
                    k = int(fits[0])
                    self.stretched_count += int(first + k > 0)
                    self.segment = QuinticSegment(float(t0), float(Tk[k]), c[k].copy())
                    return self.segment
                k = int(np.argmin(ratio))
                if best is None or ratio[k] < best[0]:
                    best = (float(ratio[k]), QuinticSegment(float(t0), float(Tk[k]), c[k].copy()))
        self.stretched_count += 1
        self.segment = best[1]
        return best[1]

    @property
    def goal_rad(self) -> np.ndarray:
        """Where the current segment ends."""
        return self.segment.sample(self.segment.t_end_s)[0]
