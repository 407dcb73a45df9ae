"""mujoco_sim_node as a separate process over DDS: it follows targets, reports bad ones, keeps running; one
lift scores the same through the node and the offline evaluator, and robot/touch is on the EEG's sample clock."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def _spin_until(node, cond, timeout_s):
    import rclpy

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if cond():
            return True
    return cond()


def _start_sim(procs, python_exe, *args):
    """The simulator node under test, as "sim", with `args` after ``--ros-args``."""
    return procs.start("sim", [python_exe, "-m", "mujoco_sim_node.mujoco_sim_node", "--ros-args", *args])


def _stop(procs, timeout_s: float) -> tuple[int, str]:
    """SIGINT the node under test (it finishes its clip, if any), killing it after timeout_s: its exit code
    and output."""
    return procs.stop("sim", timeout_s=timeout_s)["sim"], procs.text("sim")


def _diag_values(msg) -> dict:
    for st in msg.status:
        if st.name == "mujoco_sim_node":
            return {kv.key: kv.value for kv in st.values}
    return {}


def test_node_follows_targets_and_counts_bad_ones(node_processes, python_exe):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from sensor_msgs.msg import JointState

    from bci_common.ros_common import RESULT_QOS, STATE_QOS, wait_for_subscribers
    from mujoco_sim_node.mujoco_sim_node import DEFAULT_SOURCE_MAX_M, DEFAULT_SOURCE_MIN_M, DEFAULT_YAW_DEG
    from mujoco_sim_node.workspace import WorkspaceMap

    proc = _start_sim(node_processes, python_exe,
                      "-p", "diagnostics_period_s:=0.5", "-p", "publish_rate_hz:=50.0")
    rclpy.init()
    node = rclpy.create_node("sim_node_test")
    try:
        pub = node.create_publisher(PointStamped, "/copilot/target", RESULT_QOS)
        got = {"js": [], "pose": [], "diag": []}
        node.create_subscription(JointState, "/joint_states", lambda m: got["js"].append(m), STATE_QOS)
        node.create_subscription(PoseStamped, "/arm/ee_pose", lambda m: got["pose"].append(m), STATE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got["diag"].append(m), STATE_QOS)
        assert wait_for_subscribers(node, [pub], timeout_s=60.0), "the node never subscribed to /copilot/target"
        assert _spin_until(node, lambda: len(got["js"]) > 5 and len(got["pose"]) > 5, 30.0), "no state published"
        js0 = np.array(got["js"][-1].position)
        assert list(got["js"][-1].name[:7]) == [f"panda_joint{i}" for i in range(1, 8)]
        assert got["pose"][-1].header.frame_id == "panda_link0"

        wm = WorkspaceMap(source_min_m=DEFAULT_SOURCE_MIN_M, source_max_m=DEFAULT_SOURCE_MAX_M,
                          yaw_rad=np.radians(DEFAULT_YAW_DEG))

        def send(xyz, frame="way_eeg_gal"):
            msg = PointStamped()
            msg.header.frame_id = frame
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.point.x, msg.point.y, msg.point.z = (float(v) for v in xyz)
            pub.publish(msg)

        def ee():
            p = got["pose"][-1].pose.position
            return np.array([p.x, p.y, p.z])

        targets = [np.array([0.0, 0.15, 0.05]), np.array([-0.03, 0.35, 0.09])]
        for tgt in targets:
            goal = wm.apply(tgt)[0]
            start_err = np.linalg.norm(ee() - goal)
            send(tgt)
            ok = _spin_until(node, lambda: np.linalg.norm(ee() - goal) < 0.01, 20.0)
            assert ok, f"end effector {ee()} did not reach {goal} (started {start_err:.3f} m away)"
        assert np.max(np.abs(np.array(got["js"][-1].position) - js0)) > 0.05, "joints did not move"

        _spin_until(node, lambda: False, 1.5)  # let it settle on the last goal
        held = ee()
        send([float("nan"), 0.2, 0.05])
        send([0.0, 0.2, 0.05], frame="map")
        ok = _spin_until(node, lambda: got["diag"] and _diag_values(got["diag"][-1]).get("rejected_nan") == "1"
                         and _diag_values(got["diag"][-1]).get("rejected_wrong_frame") == "1", 20.0)
        assert ok, f"rejects not counted: {_diag_values(got['diag'][-1]) if got['diag'] else 'no diagnostics'}"
        d = _diag_values(got["diag"][-1])
        assert float(d["real_time_factor"]) == pytest.approx(1.0, abs=0.25), d["real_time_factor"]
        assert float(d["tracking_error_m"]) < 0.01
        assert proc.poll() is None, "the node died on a bad target"
        assert np.linalg.norm(ee() - held) < 0.003, "the arm moved on rejected targets"
        # and it keeps following
        goal = wm.apply(targets[0])[0]
        send(targets[0])
        assert _spin_until(node, lambda: np.linalg.norm(ee() - goal) < 0.01, 20.0)
        # a burst (a backlog, a fast replay): the newest target is planned, the ones it replaced are counted
        n_before = 5  # two targets, the NaN, the one in 'map' and the last
        assert _spin_until(node, lambda: _diag_values(got["diag"][-1])["targets_received"] == str(n_before), 5.0)
        burst = np.linspace(targets[0], targets[1], 40)
        for tgt in burst:
            send(tgt)
        goal = wm.apply(burst[-1])[0]
        assert _spin_until(node, lambda: np.linalg.norm(ee() - goal) < 0.01, 20.0), "the arm did not go to the newest"

        def burst_counted():
            d = _diag_values(got["diag"][-1])
            return int(d["targets_received"]) - n_before + int(d["targets_superseded"]) == len(burst)
        assert _spin_until(node, burst_counted, 10.0), _diag_values(got["diag"][-1])
        d = _diag_values(got["diag"][-1])
        assert int(d["targets_superseded"]) > 0, d
        assert 0 <= int(d["targets_taken_in_tick"]) <= int(d["targets_received"]) + int(d["targets_superseded"])
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        code, out = _stop(node_processes, 20)
    assert "not finite" in out and "'map'" in out, out[-2000:]
    assert code == 0, out[-2000:]


def test_node_follows_kinematics_midpoint_and_renders(node_processes, python_exe, tmp_path):
    """target_type neuroframe_midpoint on /kinematics/true; the clip and its still are written at exit."""
    import imageio_ffmpeg
    import rclpy
    from geometry_msgs.msg import PoseStamped

    from bci_interfaces.msg import NeuroFrame
    from bci_common.ros_common import SIGNAL_QOS, STATE_QOS, array_to_neuroframe, wait_for_subscribers
    from mujoco_sim_node.mujoco_sim_node import DEFAULT_SOURCE_MAX_M, DEFAULT_SOURCE_MIN_M, DEFAULT_YAW_DEG
    from mujoco_sim_node.workspace import WorkspaceMap

    clip = tmp_path / "node.mp4"
    _start_sim(node_processes, python_exe,
               "-r", "copilot/target:=kinematics/true", "-p", "target_type:=neuroframe_midpoint",
               "-p", f"render_path:={clip}", "-p", "render_fps:=4.0", "-p", "render_width:=160",
               "-p", "render_height:=120")
    rclpy.init()
    node = rclpy.create_node("sim_node_kin_test")
    try:
        pub = node.create_publisher(NeuroFrame, "/kinematics/true", SIGNAL_QOS)
        poses = []
        node.create_subscription(PoseStamped, "/arm/ee_pose", lambda m: poses.append(m), STATE_QOS)
        # the node subscribes twice (target and true-hand marker)
        assert wait_for_subscribers(node, [pub], timeout_s=60.0, min_count=2)
        assert _spin_until(node, lambda: len(poses) > 2, 30.0)
        names = ["Px1", "Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3"]
        index, thumb = np.array([0.0, 0.30, 0.07]), np.array([-0.02, 0.32, 0.05])
        row = np.concatenate([[0.5], index, thumb])
        data = np.tile(row, (10, 1)).astype(np.float32)
        data[:5, 1:] = np.nan  # only the last sample counts; earlier NaN rows must not matter
        msg = array_to_neuroframe(data, first_sample=0, sampling_rate=500.0, channel_names=names, unit="m",
                                  stamp_ns=node.get_clock().now().nanoseconds, frame_id="way_eeg_gal")
        pub.publish(msg)
        wm = WorkspaceMap(source_min_m=DEFAULT_SOURCE_MIN_M, source_max_m=DEFAULT_SOURCE_MAX_M,
                          yaw_rad=np.radians(DEFAULT_YAW_DEG))
        goal = wm.apply(0.5 * (index + thumb))[0]

        def ee():
            p = poses[-1].pose.position
            return np.array([p.x, p.y, p.z])

        assert _spin_until(node, lambda: np.linalg.norm(ee() - goal) < 0.01, 20.0), (ee(), goal)
        _spin_until(node, lambda: False, 1.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        code, out = _stop(node_processes, 30)
    assert code == 0, out[-2000:]
    assert clip.is_file() and clip.with_suffix(".png").is_file(), out[-2000:]
    n_frames, _ = imageio_ffmpeg.count_frames_and_secs(str(clip))
    assert n_frames >= 8, n_frames  # at least 2 s of simulation at 4 fps


def test_on_the_replays_clock_the_arm_keeps_the_replays_time_at_6x(node_processes, python_exe):
    """clock:=replay: the physics follows /clock (the replay's time, here 6x the wall clock), the target is
    carried out on the replay's timeline, what physics could not cover (max_physics_rtf 3) is said, and the
    arm holds once the clock stops."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rosgraph_msgs.msg import Clock

    from bci_common.qos import CLOCK_QOS
    from bci_common.ros_common import RESULT_QOS, STATE_QOS, ns_to_time_msg, wait_for_subscribers
    from mujoco_sim_node.mujoco_sim_node import DEFAULT_SOURCE_MAX_M, DEFAULT_SOURCE_MIN_M, DEFAULT_YAW_DEG
    from mujoco_sim_node.workspace import WorkspaceMap

    speed, origin_ns = 6.0, 1_000_000_000_000
    _start_sim(node_processes, python_exe,
               "-p", "clock:=replay", "-p", "max_physics_rtf:=3.0", "-p", "clock_run_on_s:=0.5",
               "-p", "diagnostics_period_s:=0.5")
    rclpy.init()
    node = rclpy.create_node("sim_clock_test")
    try:
        pub = node.create_publisher(PointStamped, "/copilot/target", RESULT_QOS)
        clock_pub = node.create_publisher(Clock, "/clock", CLOCK_QOS)
        got = {"pose": [], "diag": [], "diag_mono": []}

        def on_diag(m):
            got["diag"].append(m)
            got["diag_mono"].append(time.monotonic())
        node.create_subscription(PoseStamped, "/arm/ee_pose", lambda m: got["pose"].append(m), STATE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, STATE_QOS)
        assert wait_for_subscribers(node, [pub, clock_pub], timeout_s=60.0), "the node did not subscribe"
        clock = {"on": False, "m0": None}

        def replay_ns():
            return origin_ns + int(speed * (time.monotonic_ns() - clock["m0"]))

        def tick():
            if clock["on"]:
                clock_pub.publish(Clock(clock=ns_to_time_msg(replay_ns())))
        node.create_timer(0.02, tick)

        def diag():
            return _diag_values(got["diag"][-1]) if got["diag"] else {}
        assert _spin_until(node, lambda: diag().get("clock", "").startswith("replay"), 30.0), diag()
        assert float(diag()["sim_time_s"]) == 0.0, "the physics ran before the replay's clock came"
        clock["m0"], clock["on"] = time.monotonic_ns(), True
        _spin_until(node, lambda: False, 2.0)
        k0 = len(got["diag"]) - 1  # two diagnostics 2 s apart, each timed when it came (not when it was read:
        _spin_until(node, lambda: False, 2.0)  # a message up to a period old would be off by up to 25 %)
        k1 = len(got["diag"]) - 1
        sim0, sim1 = (float(_diag_values(got["diag"][k])["sim_time_s"]) for k in (k0, k1))
        rate = (sim1 - sim0) / (got["diag_mono"][k1] - got["diag_mono"][k0])
        assert rate == pytest.approx(speed, rel=0.35), f"simulation time ran at {rate:.2f}x, the replay at {speed}x"
        assert float(diag()["replay_speed"]) == pytest.approx(speed, rel=0.2), diag()

        wm = WorkspaceMap(source_min_m=DEFAULT_SOURCE_MIN_M, source_max_m=DEFAULT_SOURCE_MAX_M,
                          yaw_rad=np.radians(DEFAULT_YAW_DEG))
        tgt = np.array([-0.03, 0.35, 0.09])
        goal = wm.apply(tgt)[0]
        msg = PointStamped()
        msg.header.frame_id = "way_eeg_gal"
        msg.header.stamp = ns_to_time_msg(replay_ns() + 200_000_000)  # due 0.2 s of replay time from now
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in tgt)
        pub.publish(msg)

        def ee():
            p = got["pose"][-1].pose.position
            return np.array([p.x, p.y, p.z])
        t_sent = time.monotonic()
        assert _spin_until(node, lambda: np.linalg.norm(ee() - goal) < 0.01, 10.0), f"{ee()} did not reach {goal}"
        # the move takes its planned time on the replay's timeline: well under a wall second at 6x
        assert time.monotonic() - t_sent < 3.0
        _spin_until(node, lambda: False, 1.2)
        d = diag()
        assert int(d["skipped_ahead"]) > 0 and 0.2 < float(d["physics_fraction"]) < 0.8, d
        assert "faster than the physics" in got["diag"][-1].status[0].message, got["diag"][-1].status[0].message

        clock["on"] = False  # the replay ends: the clock runs on 0.5 s, then the arm holds
        _spin_until(node, lambda: False, 1.5)
        held = float(diag()["sim_time_s"])
        _spin_until(node, lambda: False, 1.5)
        assert float(diag()["sim_time_s"]) == pytest.approx(held, abs=1e-6), "the physics ran on without a clock"
        assert np.linalg.norm(ee() - goal) < 0.01
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        code, out = _stop(node_processes, 20)
    assert code == 0, out[-2000:]


# --- the task outcome and the robot's touch -------------------------------------------------------

from mujoco_sim_node.task_eval import (EvalSetup, grasp_point_from_lifts, lift_task,  # noqa: E402
                                       recorded_stream, simulate_lift)
from mujoco_sim_node.workspace import WorkspaceMap  # noqa: E402

ORIGIN_NS = 1_000_000_000_000  # the replay clock of EEG sample 0
SPEED = 1.0  # replay speed: physics all the way (the node may fall up to max_lag_s behind on a busy machine)


def _publish_lift(node, lift, stream, pubs, got):
    """Play one lift on the replay's clock as the replay and the decoder would: /clock, /trial/events, the
    targets and apertures (each when it arrives, stamped with the time it refers to)."""
    from bci_interfaces.msg import HandEstimate, TrialEvent
    from geometry_msgs.msg import PointStamped
    import rclpy
    from rosgraph_msgs.msg import Clock

    from bci_common.ros_common import ns_to_time_msg

    rate = 500.0
    n = lift.n_samples
    led = int(round(lift.events.led_on_s * rate))
    led_off = int(round(lift.events.led_off_s * rate))
    events = [(0, 0, "trial_start"), (led, 1, "led_on"), (led_off, 2, "led_off"), (n - 1, 3, "trial_end")]
    m0 = time.monotonic_ns()
    i_t = i_e = 0
    end_s = n / rate + 0.5
    next_clock_s = 0.0
    while True:
        replay_s = SPEED * (time.monotonic_ns() - m0) * 1e-9
        if replay_s >= next_clock_s:  # one /clock a chunk (20 ms of signal), as the replay sends it
            pubs["clock"].publish(Clock(clock=ns_to_time_msg(ORIGIN_NS + int(replay_s * 1e9))))
            next_clock_s = replay_s + 0.02 * SPEED
        while i_e < len(events) and events[i_e][0] / rate <= replay_s + 0.1:  # events go out with their chunk
            k, code, name = events[i_e]
            ev = TrialEvent()
            ev.header.stamp = ns_to_time_msg(ORIGIN_NS + int(round(k * 1e9 / rate)))
            ev.event, ev.event_name, ev.sample_index = code, name, k
            ev.participant, ev.series, ev.lift = lift.participant, lift.series, lift.lift
            pubs["events"].publish(ev)
            i_e += 1
        while i_t < len(stream.arrival_s) and stream.arrival_s[i_t] <= replay_s:
            stamp = ns_to_time_msg(ORIGIN_NS + int(round(stream.refers_s[i_t] * 1e9)))
            mid, ap = stream.midpoint_m[i_t], float(stream.aperture_m[i_t])
            h = HandEstimate()
            h.header.stamp, h.header.frame_id = stamp, "way_eeg_gal"
            h.index.x, h.index.y, h.index.z = float(mid[0] + ap / 2), float(mid[1]), float(mid[2])
            h.thumb.x, h.thumb.y, h.thumb.z = float(mid[0] - ap / 2), float(mid[1]), float(mid[2])
            h.midpoint.x, h.midpoint.y, h.midpoint.z = (float(v) for v in mid)
            h.window_first_sample, h.window_last_sample = 50 * i_t, 50 * i_t + 249  # one window each, as decoded
            pubs["hand"].publish(h)
            p = PointStamped()
            p.header.stamp, p.header.frame_id = stamp, "way_eeg_gal"
            p.point.x, p.point.y, p.point.z = (float(v) for v in mid)
            pubs["target"].publish(p)
            i_t += 1
        if replay_s > end_s:
            return
        rclpy.spin_once(node, timeout_sec=0.002)


def test_one_lift_scores_the_same_through_the_node_and_the_evaluator(node_processes, python_exe, standin_root):
    import rclpy
    from bci_interfaces.msg import HandEstimate, NeuroFrame, TrialEvent
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock

    from bci_common.qos import CLOCK_QOS
    from bci_common.ros_common import (EVENT_QOS, RESULT_QOS, SIGNAL_QOS, STATE_QOS, neuroframe_to_array,
                                       time_msg_to_ns, wait_for_subscribers)
    from bci_data.dataset import WayEegGal

    lifts = WayEegGal(standin_root).lifts(1)
    lift = lifts[2]
    stream = recorded_stream(lift)
    offline = simulate_lift(EvalSetup(WorkspaceMap.fit_lifts(lifts), grasp_point_from_lifts(lifts)),
                            lift_task(lift), stream)
    _start_sim(node_processes, python_exe,
               "-p", "clock:=replay", "-p", f"map_fit_dataset:={standin_root}",
               "-p", "use_true_hand:=false", "-p", "diagnostics_period_s:=0.5",
               "-p", "max_lag_s:=3.0", "-p", "max_physics_rtf:=4.0")
    rclpy.init()
    node = rclpy.create_node("task_node_test")
    try:
        pubs = {"clock": node.create_publisher(Clock, "/clock", CLOCK_QOS),
                "events": node.create_publisher(TrialEvent, "/trial/events", EVENT_QOS),
                "hand": node.create_publisher(HandEstimate, "/decoder/hand", RESULT_QOS),
                "target": node.create_publisher(PointStamped, "/copilot/target", RESULT_QOS)}
        got = {"diag": [], "touch": []}
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got["diag"].append(m), STATE_QOS)
        node.create_subscription(NeuroFrame, "/robot/touch", lambda m: got["touch"].append(m), SIGNAL_QOS)
        assert wait_for_subscribers(node, list(pubs.values()), timeout_s=60.0), "the node did not subscribe"
        _publish_lift(node, lift, stream, pubs, got)

        def diag():
            return _diag_values(got["diag"][-1]) if got["diag"] else {}
        assert _spin_until(node, lambda: int(diag().get("task_lifts_scored", 0)) >= 1, 20.0), json.dumps(diag())
        row = json.loads(diag()["task_lifts"])[0]
        assert row[:3] == [1, 1, lift.lift]
        assert row[3] == 1, f"the node did not simulate the whole lift (physics fraction {row[11]})"
        online = dict(zip(("reached", "grasped", "lifted", "replaced", "dropped"), (bool(v) for v in row[4:9])))
        assert online == {n: getattr(offline, n) for n in online}, (online, offline.to_dict())
        assert online["grasped"] and online["lifted"]
        assert row[9] == pytest.approx(offline.times_s["grasped"], abs=0.15)  # s since LED-on
        assert row[12] == pytest.approx(offline.delay_s["grasped"], abs=0.15)  # from the participant's grasp
        # robot/touch: the copilot's sensor channels at 500 Hz, on the EEG's sample clock, contiguous
        frames = got["touch"]
        assert frames, "no robot/touch"
        assert list(frames[0].channel_names) == ["grip_force_n", "load_force_n", "object_height_m"]
        assert all(f.sampling_rate == 500.0 for f in frames)
        for a, b in zip(frames, frames[1:]):
            assert b.first_sample == a.first_sample + a.n_samples
        for f in frames:
            assert time_msg_to_ns(f.header.stamp) == ORIGIN_NS + int(round(f.first_sample * 2e6))
        data = np.concatenate([neuroframe_to_array(f) for f in frames])
        assert data[:, 0].max() > 2.0 and data[:, 2].max() > 0.015
    finally:
        node.destroy_node()
        rclpy.shutdown()
        _, out = _stop(node_processes, 10.0)
        print(out[-3000:])
