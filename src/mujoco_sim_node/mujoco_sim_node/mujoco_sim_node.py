"""ROS 2 node: the Panda in MuJoCo following targets (ROS glue only; the core is simulation.py).

Subscribes  copilot/target (geometry_msgs/PointStamped, or with target_type 'neuroframe_midpoint' a
            bci_interfaces/NeuroFrame whose Px2..Pz3 channels give the index-thumb midpoint: remap it, e.g.
            ``-r copilot/target:=kinematics/true``), decoder/hand (bci_interfaces/HandEstimate: gripper
            aperture, and the source wall time for latency), copilot/verdict (bci_interfaces/CopilotVerdict:
            its publication time, for the copilot -> simulator hop of the latency breakdown),
            kinematics/true (recorded hand marker).
            Publishes joint_states (sensor_msgs/JointState), arm/ee_pose (geometry_msgs/PoseStamped,
            panda_link0) and diagnostics. Every name is relative (a namespace applies) and moved by
            remapping. See src/mujoco_sim_node/README.md.
"""
from __future__ import annotations

import array
import collections
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from bci_common.diagnostics import DiagnosticsCadence, RecentSamples
from bci_common.graph import DATASET_FRAME, ROBOT_BASE_FRAME, TOPICS
from bci_common.matching import EndpointMatches
from bci_common.stream_lock import GateSet, HandGate, StreamGate, draw_stream_id, graph_publishers
from bci_data.kinematics import midpoint
from bci_common.qos import CLOCK_QOS
from bci_common.ros_common import (RESULT_SUB_QOS, SIGNAL_QOS, STATE_QOS, declare_parameters, diagnostic_array,
                                   neuroframe_to_array, ns_to_time_msg, run_node, time_msg_to_ns)
from rosgraph_msgs.msg import Clock

from .ik import IKConfig
from .replay_clock import FollowedClock
from .robot import ARM_JOINTS, BASE_FRAME, FINGER_JOINTS
from .scene import SceneConfig
from .simulation import ACCEPTED, PandaSimulation, SimConfig
from .task_outcome import THRESHOLD_PARAMS, thresholds_from_params
from .touch import TOUCH_CHANNELS
from .workspace import DEFAULT_BOX_MAX_M, DEFAULT_BOX_MIN_M, WorkspaceMap

#: Default source range and yaw: fitted on the embedded stand-in's participant 1 (series 1 lifts).
DEFAULT_SOURCE_MIN_M = [-0.076, 0.059, 0.013]
DEFAULT_SOURCE_MAX_M = [0.025, 0.408, 0.123]
DEFAULT_YAW_DEG = 4.4
#: The stand-in participant 1's mean grasp midpoint (first digit touch), way_eeg_gal, m.
DEFAULT_GRASP_POINT_M = [0.0, 0.388, 0.045]
MIDPOINT_CHANNELS = ("Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3")

PARAMS = {
    "target_type": ("point", "type of copilot/target (the topic the arm follows; remap it to follow another): "
                    "'point' (geometry_msgs/PointStamped) or 'neuroframe_midpoint' (bci_interfaces/NeuroFrame "
                    "with Px2..Pz3: the index-thumb midpoint of its last sample)", {"choices": ("point", "neuroframe_midpoint")}),
    "use_hand": (True, "subscribe decoder/hand (bci_interfaces/HandEstimate): gripper aperture and source wall "
                 "time"),
    "use_true_hand": (True, "subscribe kinematics/true (bci_interfaces/NeuroFrame of recorded kinematics) for the "
                      "true-hand marker and path"),
    "map_file": ("", "JSON workspace map (WorkspaceMap.save); overrides the source_* parameters"),
    "map_fit_dataset": ("", "WAY-EEG-GAL folder to fit the map on (its map_fit_participant's lifts); '' = off"),
    "map_fit_participant": (1, "participant whose lifts the map is fitted on", {"range": (1, 1000)}),
    "source_min_m": (DEFAULT_SOURCE_MIN_M, "m, way_eeg_gal range mapped into the box (after axes and yaw)"),
    "source_max_m": (DEFAULT_SOURCE_MAX_M, "m, upper end of that range"),
    "axes": (["x", "y", "z"], "signed source axis for base x, y, z (e.g. ['-y', 'x', 'z'])"),
    "yaw_deg": (DEFAULT_YAW_DEG, "deg, rotation of the source about z after axes"),
    "box_min_m": (list(DEFAULT_BOX_MIN_M), "m, workspace box in panda_link0 (lower corner)"),
    "box_max_m": (list(DEFAULT_BOX_MAX_M), "m, workspace box in panda_link0 (upper corner)"),
    "uniform_scale": (True, "one scale for all axes (keeps shapes)"),
    "max_scale": (1.0, "largest map scale (base m per source m)", {"positive": True}),
    "clamp": (True, "clamp mapped targets into the box"),
    "grasp_point_m": (DEFAULT_GRASP_POINT_M, "m, way_eeg_gal: where the object is grasped (placed on the table)"),
    "physics_timestep_s": (0.001, "s, MuJoCo step (1 kHz or finer)", {"positive": True, "range": (None, 0.01)}),
    "control_period_s": (0.01, "s, period of the timer that steps the physics up to now (the physics itself runs at "
                         "physics_timestep_s; a shorter period costs the node more CPU)",
                         {"positive": True, "range": (None, 1.0)}),
    "max_lag_s": (0.5, "s, a simulation further behind the clock than this skips ahead (counted)", {"positive": True}),
    "clock": ("wall", "what the physics follows: 'wall' (the wall clock, or the ROS clock with use_sim_time) or "
              "'replay' (the replay's /clock, run on between its messages at the replay's measured speed: the arm "
              "on the replay's timeline at any replay speed, its physics within max_physics_rtf)",
              {"choices": ("wall", "replay")}),
    "max_physics_rtf": (2.0, "with clock 'replay': simulated seconds of physics per wall second at most; where the "
                        "replay runs faster the arm is placed on its planned path for the rest (no dynamics there; "
                        "counted in time_skipped_s and physics_fraction)", {"positive": True}),
    "clock_run_on_s": (3.0, "with clock 'replay': wall seconds the clock runs on past the replay's last /clock "
                       "message (the last targets of a replay are carried out) before it holds", {"range": (0.0, None)}),
    "min_plan_interval_s": (0.02, "s, targets that come sooner than this after the last plan ended (a backlog, a "
                            "fast replay) are not each planned: the newest is, on the next control tick, and the "
                            "others are counted as superseded", {"range": (0.0, 10.0)}),
    "publish_rate_hz": (100.0, "Hz, /joint_states and /arm/ee_pose (sent by every k-th control tick, so at "
                        "most 1 / control_period_s: the state changes only there)",
                        {"positive": True, "range": (None, 10_000.0)}),
    "diagnostics_period_s": (1.0, "s, /diagnostics", {"range": (0.01, 3600.0)}),
    "ik_tolerance_m": (1e-4, "m, IK convergence", {"positive": True}),
    "ik_reach_tolerance_m": (1e-3, "m, IK error above which a target is unreachable", {"positive": True}),
    "ik_max_iterations": (200, "IK iteration budget", {"range": (1, 100_000)}),
    "ik_damping": (1e-3, "damped least squares damping", {"positive": True}),
    "ik_orientation_gain": (0.5, "hand-pointing-down secondary task gain (0 = off)", {"range": (0.0, None)}),
    "ik_posture_gain": (0.1, "null-space pull toward the posture", {"range": (0.0, None)}),
    "target_period_s": (0.1, "s, expected time between targets (a target not stamped in the future is due then)",
                        {"positive": True}),
    "waypoint_velocity_gain": (1.0, "0 = stop at each target, 1 = pass through with the stream's velocity",
                               {"range": (0.0, 1.0)}),
    "limit_fraction": (0.9, "fraction of the joint velocity/acceleration limits planned with",
                       {"positive": True, "range": (None, 1.0)}),
    "aperture_closed_m": (0.04, "m, index-thumb aperture that closes the gripper", {"range": (0.0, None)}),
    "aperture_open_m": (0.10, "m, aperture that opens it fully", {"positive": True}),
    "grasp_point_from_dataset": (True, "with map_fit_dataset: the object is placed where its lifts grasp it (the "
                                 "mean index-thumb midpoint at first digit touch), not at grasp_point_m"),
    "publish_touch": (True, "publish robot/touch (bci_interfaces/NeuroFrame: grip_force_n, load_force_n, "
                      "object_height_m from the simulated finger contacts) on the EEG's sample clock, once "
                      "/trial/events has given it"),
    "touch_rate_hz": (500.0, "Hz, robot/touch sample rate: the EEG's, whose sample indices it shares", {"positive": True}),
    "task_outcome": (True, "score each lift (reached, grasped, lifted, replaced, dropped) from the /trial/events "
                     "lift boundaries, on /diagnostics"),
    "reset_object_at_cue": (True, "at each lift's LED-on, put the object back home unless a finger touches it"),
    **THRESHOLD_PARAMS,
    "render_path": ("", "clip written while running (.mp4 or .gif), with a PNG still beside it; '' = off"),
    "render_label": ("", "text drawn in the clip's frames (the target source, e.g. 'decoder + copilot'); '' = none"),
    "render_fps": (10.0, "frames per second of simulation time", {"positive": True, "range": (None, 1000.0)}),
    "render_width": (480, "pixels", {"range": (16, 8192)}),
    "render_height": (360, "pixels", {"range": (16, 8192)}),
}


class MujocoSimNode(Node):
    """The simulator node (see the module docstring)."""

    def __init__(self):
        super().__init__("mujoco_sim_node")
        values = declare_parameters(self, PARAMS)  # types, ranges and choices checked there, naming what was given
        P = values.__getitem__
        target_type = str(P("target_type"))
        self._make_simulation(P)
        self._init_state(P)
        self._init_endpoints(P, target_type)
        self._setup_task(P)
        self._init_timer(P)
        self._init_render(P)
        topic = TOPICS["target"]
        self.get_logger().info(
            f"following {topic} ({target_type}); map {self.map.fitted_on or 'from parameters'}: scale "
            f"{np.round(self.map.scale, 3).tolist()}, box {self.map.box_min_m.tolist()}..{self.map.box_max_m.tolist()} m "
            f"in {BASE_FRAME}; physics {1.0 / self.sim.dt_s:.0f} Hz" + (f"; rendering to {self.render_path}"
                                                                        if self.render_path else ""))

    def _make_simulation(self, P) -> None:
        """The workspace map, the scene, the IK and the simulation the parameters describe."""
        self.map, self.grasp_point_m = self._make_map(P)
        grasp, _ = self.map.apply(self.grasp_point_m)
        scene = SceneConfig(timestep_s=float(P("physics_timestep_s")), box_min_m=tuple(self.map.box_min_m),
                            box_max_m=tuple(self.map.box_max_m), object_position_m=tuple(grasp))
        ik = IKConfig(tolerance_m=float(P("ik_tolerance_m")), reach_tolerance_m=float(P("ik_reach_tolerance_m")),
                      max_iterations=int(P("ik_max_iterations")), damping=float(P("ik_damping")),
                      orientation_gain=float(P("ik_orientation_gain")), posture_gain=float(P("ik_posture_gain")))
        cfg = SimConfig(scene=scene, ik=ik, target_period_s=float(P("target_period_s")),
                        waypoint_velocity_gain=float(P("waypoint_velocity_gain")),
                        limit_fraction=float(P("limit_fraction")), aperture_closed_m=float(P("aperture_closed_m")),
                        aperture_open_m=float(P("aperture_open_m")))
        self.sim = PandaSimulation(self.map, cfg)

    def _init_state(self, P) -> None:
        """The clock, planning and latency state the node keeps between messages."""
        self.max_lag_s = float(P("max_lag_s"))
        self.clock_mode = str(P("clock"))
        self.max_physics_rtf = float(P("max_physics_rtf"))
        self.followed = FollowedClock(run_on_s=float(P("clock_run_on_s"))) if self.clock_mode == "replay" else None
        self._last_follow_mono: float | None = None
        self._physics_budget_s = self.max_lag_s  # simulated s of physics the replay clock may use now
        self._physics_s = 0.0  # simulated time stepped with physics (the rest, with clock 'replay', jumped)
        self.min_plan_interval_s = float(P("min_plan_interval_s"))
        self._pending = None  # (point, frame_id, stamp_ns, receipt_wall_ns) of a target not planned yet
        self._last_plan_mono = -1e9
        #: hook: maps a target's stamp (ns) to the wall time (ns) its source published the data; filled
        #: from /decoder/hand, replaceable by a user's own lookup
        self.source_wall_lookup = lambda stamp_ns: self._source_wall.get(stamp_ns)
        self._source_wall: collections.OrderedDict[int, int] = collections.OrderedDict()
        self._t0_ns: int | None = None
        self._last_clock_ns: int | None = None
        self._stats = collections.Counter(skipped_ahead=0, bad_messages=0, clock_resets=0, targets_superseded=0,
                                          targets_taken_in_tick=0)
        self._skipped_s = 0.0  # simulated time given up to stay with the clock
        # the newest 20,000 (p50/p99/max on /diagnostics) and the whole run's (run_p50/run_p99/run_max)
        self._cmd_latency_s = RecentSamples(20000, whole_run=True)
        self._e2e_latency_s = RecentSamples(20000, whole_run=True)
        self._hop_rx_s = RecentSamples(20000, whole_run=True)  # copilot's publication -> this node took the target
        self._verdict_pub: collections.OrderedDict[int, int] = collections.OrderedDict()  # stamp -> publish ns
        self._target_rx: collections.OrderedDict[int, int] = collections.OrderedDict()  # stamp -> receipt ns
        self._lead_s = RecentSamples(500)
        self._rtf_mark = (time.monotonic(), self.sim.time_s)
        self.rtf = float("nan")
        self._run_mark: tuple[float, float] | None = None
        self._run_wall_s = self._run_sim_s = 0.0
        self._aperture_warned = False
        self._last_warn_s: dict[str, float] = {}
        self._have_aperture = False

    def _init_endpoints(self, P, target_type: str) -> None:
        """Publishers, the stream gates and the subscriptions the target type and the options ask for."""
        self.matches = EndpointMatches()  # its endpoints' own matches, on /diagnostics (bci_common.matching)
        self.js_pub = self.matches.publisher(self, JointState, TOPICS["joint_states"], STATE_QOS)
        self._js_msg = None
        self.pose_pub = self.matches.publisher(self, PoseStamped, TOPICS["ee_pose"], STATE_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], STATE_QOS)
        topic = TOPICS["target"]
        # one source per stream, every message checked before it moves the arm (bci_common.stream_lock)
        self.gates = GateSet(log=lambda _level, line: self.get_logger().error(line))
        if target_type != "point":
            self.gates.add("target", StreamGate(topic, publishers=graph_publishers(self)))
        if bool(P("use_hand")):
            self.gates.add("hand", HandGate(TOPICS["hand"], (DATASET_FRAME, ROBOT_BASE_FRAME),
                                            publishers=graph_publishers(self)))
        if bool(P("use_true_hand")):
            self.gates.add("kinematics", StreamGate(TOPICS["kinematics"], publishers=graph_publishers(self)))
        if target_type == "point":
            self._target_sub = self.matches.subscription(self, PointStamped, topic, self._on_point, RESULT_SUB_QOS)
        else:
            from bci_interfaces.msg import NeuroFrame
            self._target_sub = self.matches.subscription(self, NeuroFrame, topic, self._on_target_frame, SIGNAL_QOS)
        # a target that comes while the control tick steps the physics (about 1 ms of a 10 ms tick) is taken
        # between two steps, not after the tick: the command leaves up to a millisecond sooner
        self.sim.between_steps = self._take_waiting_target
        if bool(P("use_hand")):
            from bci_interfaces.msg import HandEstimate
            self.matches.subscription(self, HandEstimate, TOPICS["hand"], self._on_hand, RESULT_SUB_QOS)
        if bool(P("use_hand")) and target_type == "point":
            from bci_interfaces.msg import CopilotVerdict
            self.matches.subscription(self, CopilotVerdict, TOPICS["verdict"], self._on_verdict, RESULT_SUB_QOS)
        if bool(P("use_true_hand")):
            from bci_interfaces.msg import NeuroFrame
            self.matches.subscription(self, NeuroFrame, TOPICS["kinematics"], self._on_true_frame, SIGNAL_QOS)
        if self.followed is not None:
            self.create_subscription(Clock, "/clock", self._on_clock, CLOCK_QOS)

    def _init_timer(self, P) -> None:
        """One control timer: it steps the physics, then sends the state every k-th tick."""
        control_period_s, rate_hz = float(P("control_period_s")), float(P("publish_rate_hz"))
        # one timer: the tick steps the physics and then sends the state it left, every k-th tick (a timer
        # of its own cost the node a second wake-up per period for the same state); on the node's clock as
        # the tick is (the replay's time with use_sim_time)
        self._publish_every_ticks = max(1, round(1.0 / (rate_hz * control_period_s)))
        self._ticks = 0
        self.create_timer(control_period_s, self._on_control)
        # /diagnostics from the control tick, in the graph's quiet time (no timer of their own)
        self._diag = DiagnosticsCadence(float(P("diagnostics_period_s")))

    def _init_render(self, P) -> None:
        """The clip writer, when render_path asks for one."""
        self.renderer = self.writer = None
        self.render_path = str(P("render_path"))
        if self.render_path:
            from .render import ClipWriter, SceneRenderer
            self._render_label = f"target: {P('render_label')}" if str(P("render_label")) else "target: copilot/target"
            self.renderer = SceneRenderer(self.sim.model, int(P("render_width")), int(P("render_height")),
                                          label=self._render_label)
            self.writer = ClipWriter(self.render_path, fps=float(P("render_fps")))
            self._render_dt_s = 1.0 / float(P("render_fps"))
            self._next_frame_s = 0.0

    # --- set-up -------------------------------------------------------------------------------
    def _setup_task(self, P) -> None:
        """The task scoring and the robot's touch (task_online.TaskTracker), fed by /trial/events."""
        from bci_common.ros_common import EVENT_QOS, SIGNAL_PUB_QOS
        from bci_interfaces.msg import NeuroFrame, TrialEvent

        from .task_online import TaskTracker
        rate = float(P("touch_rate_hz"))
        if not rate > 0:
            raise ValueError(f"parameter touch_rate_hz is {rate}; expected the EEG's rate (Hz, 500)")
        self.task = TaskTracker(self.sim, thresholds_from_params({k: P(k) for k in THRESHOLD_PARAMS}), rate_hz=rate,
                                score=bool(P("task_outcome")), touch=bool(P("publish_touch")),
                                reset_object_at_cue=bool(P("reset_object_at_cue")),
                                source=str(P("render_label")) or "copilot/target")
        self.task.recorded_events = self._recorded_events  # the delays to the participant's events
        self.touch_pub = None
        self._raw_events: collections.deque = collections.deque()  # (stamp ns, name, key) not yet on the time line
        if self.task.touch:
            self.touch_pub = self.matches.publisher(self, NeuroFrame, TOPICS["robot_touch"], SIGNAL_PUB_QOS)
            self._touch_stream_id = draw_stream_id()  # the touch stream's source identity (bci_common.stream_lock)
        if self.task.touch or self.task.score or self.task.reset_at_cue:
            self.matches.subscription(self, TrialEvent, TOPICS["events"], self._on_trial_event, EVENT_QOS)

    def _make_map(self, P) -> tuple[WorkspaceMap, np.ndarray]:
        wmap, grasp, self._recorded_events = workspace_map_from_params(P)
        return wmap, grasp

    # --- time ---------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        if self.followed is not None:
            return self.followed.now_ns(time.monotonic_ns())
        return self.get_clock().now().nanoseconds

    def _on_clock(self, msg) -> None:
        self.followed.on_clock(time_msg_to_ns(msg.clock), time.monotonic_ns())

    def _follow(self, target_s: float) -> None:
        """With clock 'replay': bring the simulation to ``target_s``, with physics from a budget that fills
        at max_physics_rtf simulated s per wall s (up to max_lag_s) and empties by what is stepped; the part
        of the way the budget does not cover is jumped first (so at up to max_physics_rtf x nothing is
        jumped, however the clock's messages bunch up)."""
        mono = time.monotonic()
        last, self._last_follow_mono = self._last_follow_mono, mono
        if last is not None:
            self._physics_budget_s = min(self._physics_budget_s + self.max_physics_rtf * (mono - last),
                                         self.max_lag_s)
        lag = target_s - self.sim.time_s
        if lag <= 0:
            return
        if lag > self._physics_budget_s + self.sim.dt_s:
            jumped = self.sim.jump_to(target_s - self._physics_budget_s)
            self._stats["skipped_ahead"] += 1
            self._skipped_s += jumped
        stepped = self._step_to(target_s)
        self._physics_budget_s = max(0.0, self._physics_budget_s - stepped)

    def _step_to(self, t_s: float, max_steps: int | None = None) -> float:
        """Step the physics toward ``t_s``; returns (and counts in the physics share) the time stepped."""
        t0 = self.sim.time_s
        self.sim.advance_to(t_s, max_steps=max_steps)
        stepped = self.sim.time_s - t0
        self._physics_s += stepped
        return stepped

    def _sim_time_of(self, t_ns: int) -> float | None:
        if self._t0_ns is None or t_ns <= 0:
            return None
        return (t_ns - self._t0_ns) * 1e-9

    # --- callbacks ----------------------------------------------------------------------------
    def _on_control(self) -> None:
        """The control tick: physics up to now, a pending plan, a frame; then the state, when due (also
        while there is no clock yet: the arm's resting state)."""
        self._control()
        if self._ticks % self._publish_every_ticks == 0:
            self._publish_state()
        self._ticks += 1
        if self._diag.due():  # a tick in the graph's quiet time (DiagnosticsCadence)
            self._publish_diagnostics()

    def _control(self) -> None:
        now = self._now_ns()
        if now <= 0:
            return  # use_sim_time and no /clock yet
        if self._t0_ns is None or (self._last_clock_ns is not None and now < self._last_clock_ns):
            if self._t0_ns is not None:
                self._stats["clock_resets"] += 1
                self.get_logger().warning("the clock went backwards (a replay restarted?): re-basing the "
                                          "simulation time; the arm keeps its state")
            self._t0_ns = now - int(self.sim.time_s * 1e9)
            self.task.rebase(self._t0_ns)
        self._last_clock_ns = now
        physics0, skipped0 = self._physics_s, self._skipped_s
        target = (now - self._t0_ns) * 1e-9
        if self.followed is not None:
            self._follow(target)
        else:
            lag = target - self.sim.time_s
            if lag > self.max_lag_s:  # cannot keep up: skip ahead rather than fall further behind
                self._stats["skipped_ahead"] += 1
                self._skipped_s += lag - self.sim.dt_s
                self._t0_ns += int((lag - self.sim.dt_s) * 1e9)
                self.task.rebase(self._t0_ns)
                target = self.sim.time_s + self.sim.dt_s
            self._step_to(target)
        self._after_physics(self._physics_s - physics0, self._skipped_s - skipped0)
        if self._pending is not None and time.monotonic() - self._last_plan_mono >= self.min_plan_interval_s:
            self._plan_pending()
        if self.writer is not None and self.sim.time_s >= self._next_frame_s:
            self._render_frame()
            self._next_frame_s = self.sim.time_s + self._render_dt_s
        mono = time.monotonic()  # the real-time factor over the ticks in which the clock moved
        if self._run_mark is not None and self.sim.time_s > self._run_mark[1]:
            self._run_wall_s += mono - self._run_mark[0]
            self._run_sim_s += self.sim.time_s - self._run_mark[1]
        self._run_mark = (mono, self.sim.time_s)

    def _take_target(self, point, frame_id: str, stamp_ns: int, receipt_wall_ns: int) -> None:
        """A new target: planned now, or (when the last plan ended under min_plan_interval_s ago: targets
        are coming faster than the arm needs them, or queued up behind a busy executor) kept as the pending
        one, which the first control tick min_plan_interval_s after that plan plans; a pending target a
        newer one replaces is counted. At most one plan per min_plan_interval_s (and the plan's own time)."""
        if self.sim.to_base(point, frame_id)[0] is None:  # not finite, or an unknown frame: counted at once
            self._submit(point, frame_id, stamp_ns, receipt_wall_ns)  # (it never replaces a good pending one)
            return
        if self._pending is not None:
            self._stats["targets_superseded"] += 1
        self._pending = (point, frame_id, stamp_ns, receipt_wall_ns)
        if time.monotonic() - self._last_plan_mono >= self.min_plan_interval_s:
            self._plan_pending()

    def _plan_pending(self) -> None:
        pending, self._pending = self._pending, None
        self._submit(*pending)
        self._last_plan_mono = time.monotonic()  # from the plan's end: a plan slower than the interval still
        # leaves the targets queued meanwhile to the next tick

    def _submit(self, point, frame_id: str, stamp_ns: int, receipt_wall_ns: int) -> None:
        # planned at the simulation's time, up to one control period behind the clock: the plan starts
        # from the trajectory (not the physics) at that time, and the next control tick steps the physics
        # along the new plan up to the clock. Stepping the physics first (up to control_period_s of it)
        # would only delay the command; the arm moves on the same tick either way
        out = self.sim.submit_target(point, frame_id, self._sim_time_of(stamp_ns))
        issued_wall_ns = time.time_ns()
        if out.status in (ACCEPTED, "unreachable"):
            self._cmd_latency_s.append((issued_wall_ns - receipt_wall_ns) * 1e-9)
            src = self.source_wall_lookup(stamp_ns)
            if src is not None:
                self._e2e_latency_s.append((issued_wall_ns - src) * 1e-9)
            if np.isfinite(out.due_s):
                self._lead_s.append(out.due_s - self.sim.time_s)
            if not self._have_aperture and not self._aperture_warned:
                self._aperture_warned = True
                self.get_logger().info("no aperture received on the hand topic yet: the gripper stays open")
        if out.status != ACCEPTED:  # one warning per kind of problem per second at most (all are counted)
            now_s = time.monotonic()
            if now_s - self._last_warn_s.get(out.status, -1e9) >= 1.0:
                self._last_warn_s[out.status] = now_s
                self.get_logger().warning(f"{out.message} [{self.sim.counters[out.status]} so far]")

    def _on_trial_event(self, msg) -> None:
        stamp = time_msg_to_ns(msg.header.stamp)
        self.task.on_sample_clock(stamp, int(msg.sample_index), self._t0_ns)
        self._raw_events.append((stamp, str(msg.event_name), (int(msg.participant), int(msg.series), int(msg.lift))))
        self._diag.work()

    def _queue_events(self) -> None:
        """The trial events received, on the simulation's time line once it has one (an event may come
        before the first /clock)."""
        while self._raw_events and self._t0_ns is not None:
            stamp, name, key = self._raw_events.popleft()
            self.task.on_event(name, (stamp - self._t0_ns) * 1e-9, key)

    def _after_physics(self, physics_s: float, placed_s: float) -> None:
        """After the tick's physics: the lifts' events and scoring, then the touch recorded meanwhile."""
        self._queue_events()
        for out in self.task.after_tick(physics_s, placed_s):
            what = ("not simulated (the arm placed on its path for "
                    f"{100 * (1 - out.physics_fraction):.0f} % of it)" if not out.simulated else
                    " ".join(n for n in ("reached", "grasped", "lifted", "replaced", "dropped") if getattr(out, n))
                    or "nothing reached")
            self.get_logger().info(f"lift {'/'.join(str(k) for k in out.key)}: {what}")
            if self.renderer is not None:
                self.renderer.label = f"{self._render_label}\nlift {'/'.join(str(k) for k in out.key)}: {what}"
        if self.touch_pub is None:
            return
        from bci_common.ros_common import array_to_neuroframe
        for k, stamp_ns, data in self.task.take_touch():
            self.touch_pub.publish(array_to_neuroframe(data, first_sample=k, sampling_rate=self.task.rate_hz,
                                                       channel_names=TOUCH_CHANNELS, unit="SI", stamp_ns=stamp_ns,
                                                       frame_id=BASE_FRAME, stream_id=self._touch_stream_id))

    def _take_waiting_target(self) -> None:
        """Take the targets waiting on the target topic, as the executor would (from inside the control
        tick, between two physics steps); the executor's next wake-up then finds them taken."""
        sub = self._target_sub
        for _ in range(8):  # as many as the executor takes per wake-up
            info = sub.handle.take_message(sub.msg_type, sub.raw)
            if info is None:
                return
            self._stats["targets_taken_in_tick"] += 1
            sub.callback(info[0])

    def _on_point(self, msg: PointStamped) -> None:
        receipt = time.time_ns()
        p = (msg.point.x, msg.point.y, msg.point.z)
        stamp = time_msg_to_ns(msg.header.stamp)
        self._take_target(p, msg.header.frame_id, stamp, receipt)
        published = self._verdict_pub.pop(stamp, None)
        if published is not None:
            self._hop_rx_s.append((receipt - published) * 1e-9)
        else:  # the verdict (another topic) may come after its target
            self._target_rx[stamp] = receipt
            while len(self._target_rx) > 2000:
                self._target_rx.popitem(last=False)
        self._diag.work()

    def _on_verdict(self, msg) -> None:
        if not msg.accepted:
            return
        stamp, published = time_msg_to_ns(msg.header.stamp), time_msg_to_ns(msg.publish_time)
        if published <= 0:
            return
        receipt = self._target_rx.pop(stamp, None)
        if receipt is not None:
            self._hop_rx_s.append((receipt - published) * 1e-9)
        else:
            self._verdict_pub[stamp] = published
            while len(self._verdict_pub) > 2000:
                self._verdict_pub.popitem(last=False)

    def _frame_midpoint(self, msg):
        """(midpoint (3,), stamp_ns of that sample) of a NeuroFrame's last finite sample, or None."""
        names = list(msg.channel_names)
        missing = [c for c in MIDPOINT_CHANNELS if c not in names]
        if missing:
            self._stats["bad_messages"] += 1
            self.get_logger().warning(f"NeuroFrame lacks channels {missing}; need {list(MIDPOINT_CHANNELS)} (m) "
                                      "for the index-thumb midpoint", throttle_duration_sec=5.0)
            return None
        try:
            data = neuroframe_to_array(msg)
        except ValueError as e:
            self._stats["bad_messages"] += 1
            self.get_logger().warning(f"bad NeuroFrame: {e}", throttle_duration_sec=5.0)
            return None
        cols = [names.index(c) for c in MIDPOINT_CHANNELS]
        six = data[:, cols].astype(float)
        mid = midpoint(six)
        i = len(mid) - 1
        stamp = time_msg_to_ns(msg.header.stamp) + int(round(i / max(msg.sampling_rate, 1e-9) * 1e9))
        return mid[i], stamp, six[i]

    def _on_target_frame(self, msg) -> None:
        receipt = time.time_ns()
        if self.gates["target"].admit(msg) is None:  # refused or a resend: counted by the gate
            return
        r = self._frame_midpoint(msg)
        if r is not None:
            self._take_target(r[0], msg.header.frame_id, r[1], receipt)
        self._diag.work()

    def _on_true_frame(self, msg) -> None:
        if self.gates["kinematics"].admit(msg) is None:
            return
        r = self._frame_midpoint(msg)
        if r is not None:
            self.sim.set_true_hand(r[0], msg.header.frame_id)

    def _on_hand(self, msg) -> None:
        if not self.gates["hand"].admit(msg):
            return
        idx = np.array([msg.index.x, msg.index.y, msg.index.z])
        thb = np.array([msg.thumb.x, msg.thumb.y, msg.thumb.z])
        ap = float(np.linalg.norm(idx - thb))
        if np.isfinite(ap):
            self.sim.set_aperture(ap)
            self._have_aperture = True
        src = time_msg_to_ns(msg.source_wall_time)
        if src > 0:
            self._source_wall[time_msg_to_ns(msg.header.stamp)] = src
            while len(self._source_wall) > 2000:
                self._source_wall.popitem(last=False)

    # --- outputs ------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        stamp = ns_to_time_msg(self._now_ns()) if self.followed is not None else self.get_clock().now().to_msg()
        sim = self.sim
        js = self._js_msg  # one message, filled anew each time (publish serialises it at once)
        if js is None:
            js = self._js_msg = JointState()
            js.name = list(ARM_JOINTS) + list(FINGER_JOINTS)
        js.header.stamp = stamp
        # array('d') fields are taken as they are (a list would be checked element by element)
        js.position = array.array("d", np.concatenate([sim.arm_q_rad, sim.finger_q_m]).tobytes())
        js.velocity = array.array("d", np.concatenate([sim.arm_qdot_rad_s, sim.finger_qdot_m_s]).tobytes())
        f = sim.data.actuator_force
        js.effort = array.array("d", np.concatenate([f[sim.scene.arm_actuator_ids],
                                                     np.full(2, 0.5 * f[sim.scene.gripper_actuator_id])]).tobytes())
        self.js_pub.publish(js)
        ps = PoseStamped()
        ps.header.stamp = stamp
        ps.header.frame_id = BASE_FRAME
        p, q = sim.ee_position_m, sim.ee_quaternion_wxyz
        ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in p)
        ps.pose.orientation.w, ps.pose.orientation.x, ps.pose.orientation.y, ps.pose.orientation.z = (float(v) for v in q)
        self.pose_pub.publish(ps)

    def _publish_diagnostics(self) -> None:
        wall, simt = time.monotonic(), self.sim.time_s
        w0, s0 = self._rtf_mark
        if wall - w0 > 0:
            self.rtf = (simt - s0) / (wall - w0)
        self._rtf_mark = (wall, simt)
        d = self.sim.diagnostics()
        d["real_time_factor"] = self.rtf
        d["real_time_factor_run"] = self._run_sim_s / self._run_wall_s if self._run_wall_s > 0 else float("nan")
        if self.followed is not None:
            d["clock"] = "replay (/clock, run on at the replay's speed between messages)"
            d["replay_speed"] = self.followed.speed if self.followed.started else float("nan")
            d["clock_messages"] = self.followed.messages
        else:
            d["clock"] = ("ros (use_sim_time: the replay's /clock)" if self.get_parameter("use_sim_time").value
                          else "wall")
        d["time_skipped_s"] = self._skipped_s
        d["physics_fraction"] = (self._physics_s / (self._physics_s + self._skipped_s)
                                 if self._physics_s + self._skipped_s > 0 else float("nan"))
        d.update(self.matches.diagnostics())
        d.update(self._stats)
        for name, q in (("command_latency_s", self._cmd_latency_s), ("end_to_end_latency_s", self._e2e_latency_s),
                        ("target_lead_s", self._lead_s), ("copilot_to_sim_latency_s", self._hop_rx_s)):
            pc = q.percentiles((50, 99, 100))
            if pc is not None:
                d[f"{name}_p50"], d[f"{name}_p99"], d[f"{name}_max"] = pc
            pc = q.run_percentiles((50, 99, 100))
            if pc is not None:
                d[f"{name}_run_p50"], d[f"{name}_run_p99"], d[f"{name}_run_max"] = pc
        d.update(self.task.diagnostics())
        if self.writer is not None:
            d["frames_rendered"] = self.writer.frames_written
        gate_values, gate_error = self.gates.diagnostics()
        d.update(gate_values)
        rejected = d["rejected_nan"] + d["rejected_wrong_frame"] + d["unreachable"]
        level = DiagnosticStatus.WARN if rejected or self._stats["skipped_ahead"] else DiagnosticStatus.OK
        msg = "ok" if level == DiagnosticStatus.OK else f"{rejected} targets rejected or unreachable"
        if self._stats["skipped_ahead"] and self.followed is not None:
            msg = (f"the replay runs faster than the physics (max_physics_rtf {self.max_physics_rtf:g}): the arm "
                   f"placed on its planned path for {self._skipped_s:.2f} s of replay time in "
                   f"{self._stats['skipped_ahead']} jumps, physics for {100 * d['physics_fraction']:.0f} % "
                   f"(real-time factor {self.rtf:.2f})" + ("" if not rejected else f"; {msg}"))
        elif self._stats["skipped_ahead"]:
            msg = (f"behind the clock: {self._skipped_s:.2f} s of physics skipped in {self._stats['skipped_ahead']} "
                   f"jumps (real-time factor {self.rtf:.2f})" + ("" if not rejected else f"; {msg}"))
        if gate_error is not None:
            level, msg = DiagnosticStatus.ERROR, f"{gate_error}; {msg}"
        self.diag_pub.publish(diagnostic_array(self, "mujoco_sim_node", d, level=level, message=msg))

    def _render_frame(self) -> None:
        paths = {k: self.sim.path(k) for k in ("target", "true", "ee")}
        self._last_frame = self.renderer.render(self.sim.data, paths, self.sim.time_s)
        self.writer.append(self._last_frame)

    def close(self) -> None:
        """Finish the clip and its PNG still, release the renderer."""
        if self.writer is not None:
            from .render import save_png
            try:
                self._render_frame()
                save_png(Path(self.render_path).with_suffix(".png"), self._last_frame)
            finally:
                self.writer.close()
                self.renderer.close()
                self.writer = self.renderer = None



def workspace_map_from_params(P) -> tuple[WorkspaceMap, np.ndarray, dict]:
    """The workspace map and the grasp point (m) the simulator's parameters give (``P(name)`` reads one),
    and the fitted dataset's lift events by (participant, series, lift) ({} without a fitted dataset)."""
    box = dict(box_min_m=P("box_min_m"), box_max_m=P("box_max_m"))
    opts = dict(uniform_scale=bool(P("uniform_scale")), max_scale=float(P("max_scale")), clamp=bool(P("clamp")))
    grasp = np.asarray(P("grasp_point_m"), float)
    if str(P("map_file")):
        return WorkspaceMap.load(str(P("map_file"))), grasp, {}
    if str(P("map_fit_dataset")):
        from bci_data.dataset import WayEegGal

        from .task_eval import grasp_point_from_lifts
        lifts = WayEegGal(str(P("map_fit_dataset"))).lifts(int(P("map_fit_participant")))
        events = {(L.participant, L.series, L.lift): L.events for L in lifts}
        if bool(P("grasp_point_from_dataset")):
            grasp = grasp_point_from_lifts(lifts)
        return WorkspaceMap.fit_lifts(lifts, axes=tuple(P("axes")), **box, **opts), grasp, events
    return WorkspaceMap(source_min_m=P("source_min_m"), source_max_m=P("source_max_m"), axes=tuple(P("axes")),
                        yaw_rad=np.radians(float(P("yaw_deg"))), **box, **opts,
                        fitted_on="parameters source_min_m/source_max_m"), grasp, {}


def main(args=None) -> int:
    return run_node(MujocoSimNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
