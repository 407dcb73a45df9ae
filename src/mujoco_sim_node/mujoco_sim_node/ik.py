"""Inverse kinematics of the Panda's tool centre point with Pinocchio.

Damped least squares with three prioritised tasks (Siciliano & Slotine's task-priority scheme):

1. the end-effector (``panda_hand_tcp``) position, in ``panda_link0`` (3 rows, primary);
2. the hand pointing down: the hand's z axis onto ``-z`` of the base (rank 2, in the null space of 1);
3. a pull toward the ready pose (in the null space of 1 and 2), which keeps the elbow up and the
   redundancy resolved the same way from one target to the next.

Joint limits are enforced by clamping each iterate and by freezing, for that iteration, a joint that sits
at a limit and is pushed further out (an active set), so the solution stays inside the limits and the
remaining joints still converge. A solve starts from the given configuration (warm start: the current
or last commanded configuration) or from the ready pose. A target still farther than
``max_iterations`` (``reach_tolerance_m``, 1 mm by default) is reported as unreachable, and the closest configuration found is
returned.

The finger joints are locked (Pinocchio's reduced model): they do not move the tool centre point.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from bci_common.parameters import check_fields

from .robot import ARM_JOINTS, EE_FRAME, FINGER_JOINTS, READY_POSE_RAD, panda_urdf_path


@dataclass
class IKConfig:
    """Gains and tolerances of :class:`PandaIK`.

    Attributes
    ----------
    tolerance_m : float
        Position error at which the iteration stops refining the position, m.
    reach_tolerance_m : float
        Position error above which a target is reported unreachable, m.
    max_iterations : int
        Iteration budget per solve.
    damping : float
        Damping of the position task's least squares (m); larger is more robust near singularities.
    orientation_gain : float
        Fraction of the pointing error corrected per iteration (0 turns the secondary task off).
    posture_gain : float
        Fraction of the distance to the ready pose corrected per iteration (0 turns it off).
    max_step_rad : float
        Largest joint change per iteration, rad.
    joint_limit_margin_rad : float
        Solutions stay this far inside the joint limits, rad.
    """

    tolerance_m: float = 1e-4
    reach_tolerance_m: float = 1e-3
    max_iterations: int = 200
    damping: float = 1e-3
    orientation_gain: float = 0.5
    posture_gain: float = 0.1
    max_step_rad: float = 0.25
    joint_limit_margin_rad: float = 0.005

    def validate(self) -> "IKConfig":
        check_fields(self, positive=("tolerance_m", "reach_tolerance_m", "damping", "max_step_rad"),
                     non_negative=("orientation_gain", "posture_gain", "joint_limit_margin_rad"),
                     at_least_one=("max_iterations",))
        return self


@dataclass
class IKResult:
    """Outcome of one solve.

    Attributes
    ----------
    q_rad : ndarray, shape (7,)
        Arm configuration (the closest found when not reachable), inside the joint limits.
    position_m : ndarray, shape (3,)
        End-effector position at ``q_rad`` (Pinocchio forward kinematics), m.
    position_error_m : float
        Distance from the target, m.
    pointing_error_rad : float
        Angle between the hand's z axis and straight down, rad.
    iterations : int
    reachable : bool
        ``position_error_m <= reach_tolerance_m``.
    solve_time_s : float
    """

    q_rad: np.ndarray
    position_m: np.ndarray
    position_error_m: float
    pointing_error_rad: float
    iterations: int
    reachable: bool
    solve_time_s: float


# The iteration's small dense algebra calls LAPACK directly (scipy's wrappers): the same routines numpy's
# linalg calls (a Cholesky solve for the positive definite damped system, gesdd for the SVD), without
# numpy's per-call checks, which for 3 x 7 matrices cost more than the arithmetic.

def _damped_solve(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """(J J^T + damping^2 I)^-1 e: J^T times it is the damped least-squares step J^T (J J^T + d^2 I)^-1 e."""
    JJt = J @ J.T
    JJt.flat[::JJt.shape[0] + 1] += damping * damping
    _, x, info = lapack.dposv(JJt, e)  # J J^T + d^2 I is positive definite for d > 0
    return x if info == 0 else np.linalg.solve(JJt, e)


def _row_space_projector(J: np.ndarray, rcond: float) -> np.ndarray:
    """pinv(J, rcond) @ J (= V_r V_r^T over the singular values above rcond times the largest)."""
    _, s, vt, info = lapack.dgesdd(J, compute_uv=1, full_matrices=0)
    if info != 0:  # gesdd did not converge (it does for any finite J this size): numpy's own call
        _, s, vt = np.linalg.svd(J, full_matrices=False)
    v = vt[s > rcond * s[0]] if s.size and s[0] > 0 else vt[:0]
    return v.T @ v


class PandaIK:
    """Position IK of the Panda's tool centre point (see the module docstring).

    Parameters
    ----------
    config : IKConfig, optional
    urdf_path : path, optional
        Defaults to example-robot-data's ``panda_collision.urdf``.
    ee_frame : str
        The controlled frame.
    ready_pose_rad : array-like, shape (7,)
        The posture task's target and the cold-start configuration.
    """

    def __init__(self, config: IKConfig | None = None, *, urdf_path=None, ee_frame: str = EE_FRAME,
                 ready_pose_rad=READY_POSE_RAD):
        self.config = (config or IKConfig()).validate()
        full = pin.buildModelFromUrdf(str(urdf_path or panda_urdf_path()))
        lock = [full.getJointId(n) for n in FINGER_JOINTS if full.existJointName(n)]
        q_ref = pin.neutral(full)
        self.model = pin.buildReducedModel(full, lock, q_ref)
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        if tuple(names) != ARM_JOINTS:
            raise ValueError(f"URDF {urdf_path} has arm joints {names}, expected {list(ARM_JOINTS)}")
        if not self.model.existFrame(ee_frame):
            raise ValueError(f"URDF has no frame {ee_frame!r}")
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(ee_frame)
        self.ee_frame = ee_frame
        m = self.config.joint_limit_margin_rad
        self.lower_rad = self.model.lowerPositionLimit.copy() + m
        self.upper_rad = self.model.upperPositionLimit.copy() - m
        self.ready_pose_rad = np.clip(np.asarray(ready_pose_rad, float).reshape(7), self.lower_rad, self.upper_rad)
        self._down = np.array([0.0, 0.0, -1.0])

    def forward(self, q_rad) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (m) and rotation matrix in ``panda_link0`` at ``q_rad`` (7,)."""
        q = np.asarray(q_rad, float).reshape(7)
        pin.framesForwardKinematics(self.model, self.data, q)
        M = self.data.oMf[self.frame_id]
        return M.translation.copy(), M.rotation.copy()

    def solve(self, target_m, q_init_rad=None) -> IKResult:
        """Solve for the tool centre point at ``target_m``.

        Parameters
        ----------
        target_m : array-like, shape (3,)
            Target in ``panda_link0``, m.
        q_init_rad : array-like, shape (7,), optional
            Warm start; the ready pose when omitted.

        Returns
        -------
        IKResult
        """
        t0 = time.perf_counter()
        target = np.asarray(target_m, float).reshape(-1)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ValueError(f"target_m must be 3 finite numbers (m, panda_link0), got {target_m!r}")
        cfg = self.config
        q = self.ready_pose_rad.copy() if q_init_rad is None else np.asarray(q_init_rad, float).reshape(7).copy()
        if not np.all(np.isfinite(q)):
            raise ValueError(f"q_init_rad must be 7 finite joint angles, got {q_init_rad!r}")
        q = np.clip(q, self.lower_rad, self.upper_rad)
        q, best_err, it = self._iterate(target, q, cfg.orientation_gain, int(cfg.max_iterations))
        if best_err > cfg.tolerance_m and cfg.orientation_gain > 0:
            # the hand cannot point down there: drop the secondary task so the position (primary) is met
            q, best_err, it2 = self._iterate(target, q, 0.0, int(cfg.max_iterations))
            it += it2
        pos, R = self.forward(q)
        err = float(np.linalg.norm(target - pos))
        pointing = float(np.arccos(np.clip(-R[2, 2], -1.0, 1.0)))
        return IKResult(q_rad=q, position_m=pos, position_error_m=err, pointing_error_rad=pointing,
                        iterations=it, reachable=err <= cfg.reach_tolerance_m,
                        solve_time_s=time.perf_counter() - t0)

    def _iterate(self, target: np.ndarray, q: np.ndarray, orientation_gain: float,
                 max_iterations: int) -> tuple[np.ndarray, float, int]:
        """Run the task-priority iteration; returns the best configuration, its error (m), iterations."""
        cfg = self.config
        model, data, fid = self.model, self.data, self.frame_id
        eye = np.eye(7)
        lower, upper = self.lower_rad, self.upper_rad
        zx = np.zeros((3, 3))
        best_q, best_err = q.copy(), np.inf
        it = 0
        mark_it, mark_err = 0, np.inf  # for stagnation: the best error 20 iterations ago
        last_step = np.inf  # the largest joint change of the last iteration, rad
        for it in range(1, max_iterations + 1):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            M = data.oMf[fid]
            e_pos = target - M.translation
            err = math.sqrt(float(e_pos @ e_pos))
            if err < best_err or err <= cfg.tolerance_m:
                best_err, best_q = err, q.copy()
            if err <= cfg.tolerance_m and last_step < 1e-3:
                break  # position reached, and the last step settled the secondary tasks: no step to compute
            if orientation_gain > 0 and it - mark_it >= 20:
                if best_err > cfg.tolerance_m and best_err > 0.9 * mark_err:
                    break  # the secondary task holds the position back: let the caller drop it
                mark_it, mark_err = it, best_err
            J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            Jp, Jw = J[:3], J[3:]
            z = M.rotation[:, 2]
            # d(z)/dt = w x z = -[z]_x w: the pointing task's Jacobian and error
            z0, z1, z2 = (float(c) for c in z)
            zx[0, 1], zx[0, 2], zx[1, 0], zx[1, 2], zx[2, 0], zx[2, 1] = -z2, z1, z2, -z0, -z1, z0
            Jo = -zx @ Jw
            e_o = self._down - z
            # cap the position step so one iteration never asks for more than the linearisation holds
            if err > 0.1:
                e_pos = e_pos * (0.1 / err)
            dq = None
            active = None  # all joints free (the first pass; the scaling by it is then skipped)
            for _ in range(3):  # active set: freeze joints pushed past their limits
                # W = diag(active) is applied as column (or element) scaling; the projectors come from
                # one SVD each (I - pinv(J) J = I - V_r V_r^T, V_r the right singular vectors above
                # rcond of the largest, as numpy's pinv cuts), the damped least squares from one
                # solve with the error vector: the same arithmetic as the matrix forms, in a third of
                # the time per iteration
                Jpw = Jp if active is None else Jp * active
                dq1 = Jpw.T @ _damped_solve(Jpw, e_pos, cfg.damping)
                N1 = eye - _row_space_projector(Jpw, 1e-4)
                dq = dq1
                Jow = Jo if active is None else Jo * active
                if orientation_gain > 0:
                    Jon = Jow @ N1
                    r = orientation_gain * e_o - Jow @ dq
                    step_o = N1 @ (Jon.T @ _damped_solve(Jon, r, 0.05))
                    dq = dq + (step_o if active is None else active * step_o)
                if cfg.posture_gain > 0:
                    N12 = eye - _row_space_projector(np.vstack([Jpw, Jow]), 1e-3)
                    step_p = N12 @ (cfg.posture_gain * (self.ready_pose_rad - q))
                    dq = dq + (step_p if active is None else active * step_p)
                if active is not None:
                    dq = active * dq
                q_next = q + dq
                if not ((q_next < lower) | (q_next > upper)).any():
                    break  # inside the limits: no joint is pushed past one
                out = ((q_next < lower) & (dq < 0)) | ((q_next > upper) & (dq > 0))
                at_limit = out & ((q <= lower + 1e-9) | (q >= upper - 1e-9))
                if not at_limit.any():
                    break
                if active is None:
                    active = np.ones(7)
                active[at_limit] = 0.0
            step = float(np.max(np.abs(dq)))
            if step > cfg.max_step_rad:
                dq = dq * (cfg.max_step_rad / step)
                step = cfg.max_step_rad
            last_step = step
            q = np.clip(q + dq, self.lower_rad, self.upper_rad)
        return best_q, best_err, it
