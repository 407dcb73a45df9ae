"""The simulator's core: targets in, physics stepped, state out (no ROS).

:class:`PandaSimulation` takes targets (points in ``way_eeg_gal``, mapped through a
:class:`~mujoco_sim_node.workspace.WorkspaceMap`, or points already in ``panda_link0``), solves the IK
(warm-started from the previous goal), re-plans the joint trajectory from the arm's commanded state,
and steps MuJoCo at its physics rate, feeding the Panda's position servos the trajectory (with velocity
feed-forward: ``tau = kp (q_d - q) + kv (qdot_d - qdot)``, as a joint impedance controller does; the
servo's ``kv qdot_d`` term is passed through its command ``q_d + (kv/kp) qdot_d``). The gripper's
opening follows the decoded index-thumb aperture when one is given and stays open otherwise.

Bad targets never stop it: a non-finite point, a point in another frame, or a point the arm cannot
reach is counted; the first two leave the arm on its current goal (it holds), the third sends it to
the closest reachable point. Every outcome says what was wrong in words a user can act on.

Time is the simulation's own (``time_s``, starting at 0); callers convert their clock to it.
"""
from __future__ import annotations

import collections
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from bci_common.parameters import check_fields

from .ik import IKConfig, PandaIK
from .robot import (ARM_KP, ARM_KV, BASE_FRAME, FINGER_OPENING_MAX_M, GRASP_POSTURE_RAD,
                    JOINT_VELOCITY_LIMIT_RAD_S)
from .scene import PandaScene, SceneConfig, build_scene
from .touch import RobotTouch
from .trajectory import JointTrajectory
from .workspace import SOURCE_FRAME, WorkspaceMap


class PathRing:
    """The last ``capacity`` samples (t_s, x, y, z) of a drawn path, in one array allocated (and written)
    up front: the simulator's memory is the same after its first minute as after an hour."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._a = np.full((self.capacity, 4), np.nan)
        self._n = 0  # samples ever appended

    def append(self, row) -> None:
        self._a[self._n % self.capacity] = row
        self._n += 1

    def __len__(self) -> int:
        return min(self._n, self.capacity)

    def array(self) -> np.ndarray:
        """The samples held, oldest first, as an (N, 4) array (a copy)."""
        if self._n <= self.capacity:
            return self._a[:self._n].copy()
        i = self._n % self.capacity
        return np.concatenate([self._a[i:], self._a[:i]])


ACCEPTED, REJECTED_NAN, REJECTED_FRAME, UNREACHABLE = "accepted", "nan", "wrong_frame", "unreachable"


@dataclass
class SimConfig:
    """Parameters of :class:`PandaSimulation`.

    Attributes
    ----------
    scene : SceneConfig
    ik : IKConfig
    posture_rad : sequence of 7 float
        Where the arm starts and what the IK's null space pulls toward (default
        :data:`~mujoco_sim_node.robot.GRASP_POSTURE_RAD`).
    target_period_s : float
        Expected time between targets, s: a target whose stamp is not in the future is due this long
        after it arrives. Refined online from the arrivals (``adapt_period``).
    adapt_period : bool
        Track the targets' inter-arrival time (exponential average) instead of the fixed period.
    min_segment_s : float
        Shortest trajectory segment, s.
    waypoint_velocity_gain : float
        0: stop at each target (rest-to-rest minimum jerk); 1: pass through it with the target stream's
        velocity (estimated from the last two goals).
    limit_fraction : float
        Fraction of the joint velocity and acceleration limits the trajectory plans with.
    velocity_feedforward : bool
        Add the servo's ``kv qdot_d`` term (else a plain position servo, which lags ``kv/kp`` = 0.1 s).
    aperture_closed_m, aperture_open_m : float
        Index-thumb aperture mapped to a closed and a fully open gripper, m (linear in between).
    record_period_s : float
        Period of the recorded paths (target, true hand, end effector), s.
    history_s : float
        How much of the paths is kept, s.
    """

    scene: SceneConfig = field(default_factory=SceneConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    posture_rad: tuple = tuple(GRASP_POSTURE_RAD)
    target_period_s: float = 0.1
    adapt_period: bool = True
    min_segment_s: float = 0.05
    waypoint_velocity_gain: float = 1.0
    limit_fraction: float = 0.9
    velocity_feedforward: bool = True
    aperture_closed_m: float = 0.04
    aperture_open_m: float = 0.10
    record_period_s: float = 0.01
    history_s: float = 600.0

    def validate(self) -> "SimConfig":
        check_fields(self, positive=("target_period_s", "min_segment_s", "record_period_s", "history_s"))
        p = np.asarray(self.posture_rad, float)
        if p.shape != (7,) or not np.all(np.isfinite(p)):
            raise ValueError(f"posture_rad must be 7 finite joint angles (rad), got {self.posture_rad!r}")
        if not 0.0 <= self.waypoint_velocity_gain <= 1.0:
            raise ValueError(f"waypoint_velocity_gain must be in [0, 1], got {self.waypoint_velocity_gain}")
        if not self.aperture_open_m > self.aperture_closed_m >= 0:
            raise ValueError(f"need aperture_open_m > aperture_closed_m >= 0 (m), got "
                             f"{self.aperture_open_m}, {self.aperture_closed_m}")
        return self


@dataclass
class TargetOutcome:
    """What happened to one target."""

    status: str  # ACCEPTED, REJECTED_NAN, REJECTED_FRAME or UNREACHABLE
    message: str
    target_base_m: np.ndarray | None = None  # the point in panda_link0 (after mapping and clamping)
    clamped: bool = False  # the map clamped it into the box
    goal_position_m: np.ndarray | None = None  # where the arm is sent (closest point when unreachable)
    ik_error_m: float = float("nan")
    ik_time_s: float = float("nan")
    due_s: float = float("nan")  # simulation time the goal is due
    segment_s: float = float("nan")  # planned duration of the segment, s

    @property
    def accepted(self) -> bool:
        return self.status == ACCEPTED


class PandaSimulation:
    """The Panda in MuJoCo following targets (see the module docstring).

    Parameters
    ----------
    workspace_map : WorkspaceMap
        Maps ``way_eeg_gal`` points into ``panda_link0``.
    config : SimConfig, optional
    """

    def __init__(self, workspace_map: WorkspaceMap, config: SimConfig | None = None):
        if not isinstance(workspace_map, WorkspaceMap):
            raise TypeError(f"workspace_map must be a WorkspaceMap, got {type(workspace_map).__name__}")
        self.config = (config or SimConfig()).validate()
        self.map = workspace_map
        self.scene: PandaScene = build_scene(self.config.scene)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.ik = PandaIK(self.config.ik, ready_pose_rad=self.config.posture_rad)
        posture = self.ik.ready_pose_rad.copy()
        self.scene.reset(self.data, posture)
        self.dt_s = float(self.model.opt.timestep)
        self.traj = JointTrajectory(posture, limit_fraction=self.config.limit_fraction,
                                    min_duration_s=self.config.min_segment_s)
        self._ff = ARM_KV / ARM_KP if self.config.velocity_feedforward else np.zeros(7)
        self.period_s = float(self.config.target_period_s)
        self._last_arrival_s: float | None = None
        self._last_goal: tuple[float, np.ndarray] | None = None  # (due time, q) of the last accepted goal
        self.q_goal_rad = posture.copy()
        self.target_base_m: np.ndarray | None = None
        self.true_base_m: np.ndarray | None = None
        self.aperture_m: float | None = None
        self.finger_command_m = FINGER_OPENING_MAX_M
        self.counters = collections.Counter({k: 0 for k in (
            "targets_received", ACCEPTED, REJECTED_NAN, REJECTED_FRAME, UNREACHABLE, "clamped",
            "segments_stretched", "physics_steps", "rate_limited_steps")})
        self._q_cmd = posture.copy()
        self.max_speed_ratio = 0.0  # max over steps of |qdot| / velocity limit, any arm joint
        self._q_start = posture.copy()
        self.max_joint_displacement_rad = 0.0  # max over steps of |q - q at start|, any arm joint
        n_hist = int(self.config.history_s / self.config.record_period_s) + 1
        self.history = {k: PathRing(n_hist) for k in ("target", "true", "ee")}
        self._record_every = max(1, int(round(self.config.record_period_s / self.dt_s)))
        self.step_wall_s = 0.0  # wall time spent stepping physics
        #: called between two physics steps of :meth:`step` (at most every between_steps_period_s of wall
        #: time, about every step at 1x): the node takes a target there that came during the tick's physics
        self.between_steps: Callable[[], None] | None = None
        self.between_steps_period_s = 5e-5
        self.touch = RobotTouch(self.scene)
        self._touch_period_s: float | None = None  # the touch stream (enable_touch_stream), off by default
        self._touch_next_s = self._touch_next_index = 0
        self._touch_rows: list[tuple] = []
        self._record()

    # --- state ------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    @property
    def arm_q_rad(self) -> np.ndarray:
        return self.data.qpos[self.scene.arm_qpos_adr].copy()

    @property
    def arm_qdot_rad_s(self) -> np.ndarray:
        return self.data.qvel[self.scene.arm_dof_adr].copy()

    @property
    def finger_q_m(self) -> np.ndarray:
        return self.data.qpos[self.scene.finger_qpos_adr].copy()

    @property
    def finger_qdot_m_s(self) -> np.ndarray:
        return self.data.qvel[self.scene.finger_dof_adr].copy()

    @property
    def ee_position_m(self) -> np.ndarray:
        """Tool centre point in ``panda_link0``, m (MuJoCo's forward kinematics)."""
        return self.data.xpos[self.scene.ee_body_id].copy()

    @property
    def ee_quaternion_wxyz(self) -> np.ndarray:
        return self.data.xquat[self.scene.ee_body_id].copy()

    @property
    def object_position_m(self) -> np.ndarray:
        return self.data.xpos[self.scene.object_body_id].copy()

    @property
    def tracking_error_m(self) -> float:
        """Distance from the current target (in ``panda_link0``) to the end effector, m (NaN before any)."""
        if self.target_base_m is None:
            return float("nan")
        return float(np.linalg.norm(self.target_base_m - self.ee_position_m))

    # --- inputs -----------------------------------------------------------------------------------
    def to_base(self, point_m, frame_id: str) -> tuple[np.ndarray | None, bool, str]:
        """A point in ``frame_id`` as a point in ``panda_link0``: (point or None, clamped, problem)."""
        p = np.asarray(point_m, dtype=float).reshape(-1)
        if p.shape != (3,):
            return None, False, f"point has {p.size} coordinates, expected 3 (x, y, z in m)"
        if not np.all(np.isfinite(p)):
            return None, False, f"point {p.tolist()} is not finite (NaN or inf)"
        if frame_id == SOURCE_FRAME:
            q, clamped = self.map.apply(p)
            return q, bool(clamped), ""
        if frame_id == BASE_FRAME:
            return p, False, ""
        return None, False, (f"frame_id {frame_id!r} is neither {SOURCE_FRAME!r} (the dataset's tracker frame, "
                             f"mapped into the workspace box) nor {BASE_FRAME!r} (the robot's base frame)")

    def submit_target(self, point_m, frame_id: str = SOURCE_FRAME, stamp_s: float | None = None) -> TargetOutcome:
        """Send the arm toward a new target.

        Parameters
        ----------
        point_m : array-like, shape (3,)
            The target, m.
        frame_id : str
            ``way_eeg_gal`` (mapped and clamped into the box) or ``panda_link0`` (used as is).
        stamp_s : float, optional
            Simulation time the point refers to. A stamp in the future makes the goal due then (a
            decoder that predicts ahead is followed on time); otherwise the goal is due one target
            period after now.

        Returns
        -------
        TargetOutcome
        """
        now = self.time_s
        self.counters["targets_received"] += 1
        p = np.asarray(point_m, dtype=float).reshape(-1)
        if p.size == 3 and not np.all(np.isfinite(p)):
            self.counters[REJECTED_NAN] += 1
            return TargetOutcome(REJECTED_NAN, f"target {p.tolist()} is not finite (NaN or inf): ignored, "
                                 "the arm holds its current goal")
        base, clamped, problem = self.to_base(p, frame_id)
        if base is None:
            self.counters[REJECTED_FRAME if "frame_id" in problem else REJECTED_NAN] += 1
            status = REJECTED_FRAME if "frame_id" in problem else REJECTED_NAN
            return TargetOutcome(status, f"target rejected: {problem}; the arm holds its current goal")
        self.counters["clamped"] += int(clamped)
        q_start = self.q_goal_rad if self._last_goal is not None else self.arm_q_rad
        res = self.ik.solve(base, q_start)
        status = ACCEPTED if res.reachable else UNREACHABLE
        self.counters[status] += 1
        # when is it due, and how fast does the target stream move?
        period_before = self.period_s
        gap = None if self._last_arrival_s is None else now - self._last_arrival_s
        if gap is not None and self.config.adapt_period and 0.0 < gap < 1.0:
            self.period_s = float(np.clip(0.8 * self.period_s + 0.2 * gap, self.config.min_segment_s, 1.0))
        self._last_arrival_s = now
        # a stream: this target came about one period after the last one (not a lone goal sent once the
        # arm had got to the last: passing through that at speed would carry the arm past it)
        in_stream = gap is not None and 0.5 * period_before < gap < 2.5 * period_before
        due = now + self.period_s
        if stamp_s is not None and np.isfinite(stamp_s) and stamp_s > now + self.config.min_segment_s:
            due = float(stamp_s)
        v_goal = None
        if in_stream and self._last_goal is not None and self.config.waypoint_velocity_gain > 0:
            t_prev, q_prev = self._last_goal
            dt = due - t_prev
            if 0.5 * self.period_s < dt < 2.5 * self.period_s:
                v_goal = self.config.waypoint_velocity_gain * (res.q_rad - q_prev) / dt
        n_stretched = self.traj.stretched_count
        seg = self.traj.retarget(now, res.q_rad, due, v_goal)
        self.counters["segments_stretched"] += self.traj.stretched_count - n_stretched
        self._last_goal = (seg.t_end_s, res.q_rad.copy())
        self.q_goal_rad = res.q_rad.copy()
        self.target_base_m = base.copy()
        self.data.mocap_pos[self.scene.target_mocap_id] = base
        if status == ACCEPTED:
            msg = "target accepted" + (" (clamped into the workspace box)" if clamped else "")
        else:
            msg = (f"target {np.round(base, 4).tolist()} m in {BASE_FRAME} is out of the arm's reach "
                   f"(closest point {res.position_error_m * 1000:.1f} mm away): going to the closest point")
        return TargetOutcome(status, msg, target_base_m=base.copy(), clamped=clamped,
                             goal_position_m=res.position_m.copy(), ik_error_m=res.position_error_m,
                             ik_time_s=res.solve_time_s, due_s=seg.t_end_s, segment_s=seg.duration_s)

    def set_true_hand(self, point_m, frame_id: str = SOURCE_FRAME) -> bool:
        """Place the recorded-hand marker (mapped like the targets); False when the point is unusable."""
        base, _, problem = self.to_base(point_m, frame_id)
        if base is None:
            return False
        self.true_base_m = base
        self.data.mocap_pos[self.scene.true_mocap_id] = base
        return True

    def set_aperture(self, aperture_m: float | None) -> float:
        """Command the gripper from an index-thumb aperture (m); None opens it. Returns the finger opening (m)."""
        cfg = self.config
        if aperture_m is None or not np.isfinite(aperture_m):
            self.aperture_m = None
            opening = FINGER_OPENING_MAX_M
        else:
            self.aperture_m = float(aperture_m)
            frac = (aperture_m - cfg.aperture_closed_m) / (cfg.aperture_open_m - cfg.aperture_closed_m)
            opening = float(np.clip(frac, 0.0, 1.0)) * FINGER_OPENING_MAX_M
        self.finger_command_m = opening
        return opening

    def place_arm(self, point_m, frame_id: str = SOURCE_FRAME) -> bool:
        """Put the arm at rest with its tool centre point at ``point_m`` (IK from the posture), without
        moving through the scene: where a lift starts (a replayed lift's first hand position), so that the
        way there cannot knock the object over. The object stays where it is. False when the point is
        unusable (not finite, unknown frame)."""
        base, _, problem = self.to_base(point_m, frame_id)
        if base is None:
            return False
        q = self.ik.solve(base, self.ik.ready_pose_rad.copy()).q_rad
        sc, d = self.scene, self.data
        d.qpos[sc.arm_qpos_adr] = q
        d.qvel[sc.arm_dof_adr] = 0.0
        d.ctrl[sc.arm_actuator_ids] = q
        self.traj = JointTrajectory(q, limit_fraction=self.config.limit_fraction,
                                    min_duration_s=self.config.min_segment_s)
        self._q_cmd = q.copy()
        self.q_goal_rad = q.copy()
        self._last_goal = None
        self._last_arrival_s = None
        mujoco.mj_forward(self.model, d)
        return True

    def reset_object(self) -> None:
        """Put the object back at its home on the table, upright and at rest (a new lift)."""
        a, dof = self.scene.object_qpos_adr, self.model.jnt_dofadr[self.model.body_jntadr[self.scene.object_body_id]]
        self.data.qpos[a:a + 3] = self.scene.object_home_m
        self.data.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[dof:dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def enable_touch_stream(self, period_s: float, first_time_s: float, first_index: int) -> None:
        """Record the robot's touch (:class:`~mujoco_sim_node.touch.TouchSample` channels) on a sample grid:
        sample ``first_index + j`` at simulation time ``first_time_s + j * period_s``, each the reading after
        the last physics step at or before that time (at most one step old). Stretches the simulation
        jumps over (:meth:`jump_to`) get no samples: the indices skip them."""
        if not (np.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be > 0 s, got {period_s!r}")
        self._touch_period_s = float(period_s)
        self._touch_next_s, self._touch_next_index = float(first_time_s), int(first_index)

    def take_touch_samples(self) -> list[tuple[int, np.ndarray]]:
        """The touch samples recorded since the last call, as runs of consecutive indices:
        [(first_index, (n, 3) array of grip_force_n, load_force_n, object_height_m)]."""
        rows, self._touch_rows = self._touch_rows, []
        runs: list[tuple[int, list]] = []
        for k, *v in rows:
            if runs and k == runs[-1][0] + len(runs[-1][1]):
                runs[-1][1].append(v)
            else:
                runs.append((k, [v]))
        return [(k, np.asarray(v, float).reshape(-1, 3)) for k, v in runs]

    def _touch_due(self) -> None:
        """Record the touch samples due by now (the current reading for each)."""
        t = self.data.time + 1e-9
        if t < self._touch_next_s:
            return
        s = self.touch.read(self.data).channels()
        while self._touch_next_s <= t:
            self._touch_rows.append((self._touch_next_index, *s))
            self._touch_next_index += 1
            self._touch_next_s += self._touch_period_s

    def _touch_skip_to(self, t_s: float) -> None:
        """Move the touch grid past a jump to ``t_s`` without samples."""
        if self._touch_period_s is None or t_s < self._touch_next_s:
            return
        n = int(np.floor((t_s - self._touch_next_s) / self._touch_period_s + 1e-9)) + 1
        self._touch_next_index += n
        self._touch_next_s += n * self._touch_period_s

    # --- stepping ---------------------------------------------------------------------------------
    def _commands(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The next ``n`` steps' joint commands from the trajectory: (positions (n, 7), actuator controls
        (n, 7)). They are sampled at once (the trajectory does not change between targets); the velocity
        safety net then clips them one by one, from the last command sent, only where one would move a
        joint faster than its limit."""
        vlim = JOINT_VELOCITY_LIMIT_RAD_S
        step_max = vlim * self.dt_s
        q_d, qd_d = self.traj.sample_many(self.data.time + self.dt_s * np.arange(1, n + 1))
        dq = np.diff(np.vstack([self._q_cmd, q_d]), axis=0)
        if np.any(np.abs(dq) > step_max):  # safety net: the command never moves faster than the limits
            q_prev = self._q_cmd
            for k in range(n):
                step = q_d[k] - q_prev
                if np.any(np.abs(step) > step_max):
                    q_d[k] = q_prev + np.clip(step, -step_max, step_max)
                    qd_d[k] = np.clip(qd_d[k], -vlim, vlim)
                    self.counters["rate_limited_steps"] += 1
                q_prev = q_d[k]
        return q_d, q_d + self._ff * qd_d

    def step(self, n_steps: int = 1) -> None:
        """Advance the physics by ``n_steps`` steps of ``dt_s``.

        With a :attr:`between_steps` hook, it is called between two steps once at least
        :attr:`between_steps_period_s` of wall time has passed since the last call (or the start): a node
        takes a target that came meanwhile there, so the target does not wait for the rest of the tick.
        When the hook submitted a target, the remaining steps follow the new trajectory.
        """
        n = int(n_steps)
        if n <= 0:
            return
        m, d, sc = self.model, self.data, self.scene
        t0 = time.perf_counter()
        q_d, ctrl = self._commands(n)
        arm_ids, arm_dof = sc.arm_actuator_ids, sc.arm_dof_adr
        d.ctrl[sc.gripper_actuator_id] = self.finger_command_m
        speed = np.empty((n, arm_dof.size))
        steps = self.counters["physics_steps"]
        touch = self._touch_period_s is not None
        hook, next_call = self.between_steps, t0 + self.between_steps_period_s
        k = 0  # the step's row in q_d / ctrl (from 0 again after a new target)
        hooked_s = 0.0
        for done in range(n):
            d.ctrl[arm_ids] = ctrl[k]
            mujoco.mj_step(m, d)  # (without the GIL: another thread of the node runs meanwhile)
            speed[done] = d.qvel[arm_dof]
            k += 1
            if touch:
                self._touch_due()
            steps += 1
            if steps % self._record_every == 0:
                self._record()
            if hook is not None and done < n - 1 and time.perf_counter() >= next_call:
                submitted = self.counters["targets_received"]
                self.counters["physics_steps"] = steps
                called = time.perf_counter()
                hook()
                next_call = time.perf_counter()
                hooked_s += next_call - called  # (not physics: kept out of step_wall_s)
                next_call += self.between_steps_period_s
                if self.counters["targets_received"] != submitted:
                    self._q_cmd = q_d[k - 1].copy()
                    q_d, ctrl = self._commands(n - done - 1)
                    d.ctrl[sc.gripper_actuator_id] = self.finger_command_m
                    k = 0
        self._q_cmd = q_d[k - 1].copy()
        self.counters["physics_steps"] = steps
        r = float(np.max(np.abs(speed) / JOINT_VELOCITY_LIMIT_RAD_S))
        if r > self.max_speed_ratio:
            self.max_speed_ratio = r
        self._note_displacement()
        self.step_wall_s += time.perf_counter() - t0 - hooked_s

    def advance_to(self, t_s: float, max_steps: int | None = None) -> int:
        """Step until the simulation time reaches ``t_s`` (at most ``max_steps``); returns the steps taken."""
        n = int(np.floor((float(t_s) - self.time_s) / self.dt_s + 1e-9))
        if max_steps is not None:
            n = min(n, int(max_steps))
        if n > 0:
            self.step(n)
        return max(n, 0)

    def jump_to(self, t_s: float) -> float:
        """Move the simulation time to ``t_s`` without physics: the arm is placed where its planned
        trajectory is then (position and velocity), the rest of the scene left as it is (an object in the
        gripper may slip). For a clock the physics cannot keep up with; returns the time jumped, s."""
        jump = float(t_s) - self.time_s
        if not jump > 0:
            return 0.0
        m, d, sc = self.model, self.data, self.scene
        self._touch_skip_to(float(t_s))
        q, qd = self.traj.sample_many(np.array([float(t_s)]))
        d.qpos[sc.arm_qpos_adr] = q[0]
        d.qvel[sc.arm_dof_adr] = qd[0]
        d.time = float(t_s)
        self._q_cmd = q[0].copy()
        mujoco.mj_forward(m, d)
        self.counters["jumps"] += 1
        self._note_displacement()
        self._record()
        return jump

    def _note_displacement(self) -> None:
        """Keep the largest joint displacement from the start posture (checked where physics or a jump
        leaves the arm: at the control rate, which a joint's motion does not outrun)."""
        disp = float(np.max(np.abs(self.arm_q_rad - self._q_start)))
        if disp > self.max_joint_displacement_rad:
            self.max_joint_displacement_rad = disp

    def _record(self) -> None:
        t = self.time_s
        self.history["ee"].append((t, *self.ee_position_m))
        if self.target_base_m is not None:
            self.history["target"].append((t, *self.target_base_m))
        if self.true_base_m is not None:
            self.history["true"].append((t, *self.true_base_m))

    def path(self, name: str) -> np.ndarray:
        """Recorded path ``name`` ('target', 'true' or 'ee') as an (N, 4) array of t_s, x, y, z (m)."""
        if name not in self.history:
            raise KeyError(f"no path {name!r}; paths are {sorted(self.history)}")
        return self.history[name].array()

    def diagnostics(self) -> dict:
        """Counters and figures for /diagnostics."""
        c = self.counters
        return {"sim_time_s": self.time_s, "tracking_error_m": self.tracking_error_m,
                "targets_received": c["targets_received"], "targets_accepted": c[ACCEPTED],
                "rejected_nan": c[REJECTED_NAN], "rejected_wrong_frame": c[REJECTED_FRAME],
                "unreachable": c[UNREACHABLE], "clamped_to_box": c["clamped"],
                "segments_stretched_for_limits": c["segments_stretched"],
                "target_period_s": self.period_s, "max_joint_speed_ratio": self.max_speed_ratio,
                "max_joint_displacement_rad": self.max_joint_displacement_rad,
                "physics_steps": c["physics_steps"], "rate_limited_steps": c["rate_limited_steps"],
                "gripper_opening_m": float(np.mean(self.finger_q_m)),
                "aperture_source": "decoded" if self.aperture_m is not None else "none (open)"}
