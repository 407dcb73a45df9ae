"""The simulator core: tracking a recorded lift, bad targets, gripper, rendering (no ROS)."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from mujoco_sim_node.lift_path import lift_path_from_dataset, synthetic_lift
from mujoco_sim_node.render_targets import replay
from mujoco_sim_node.robot import FINGER_OPENING_MAX_M, JOINT_VELOCITY_LIMIT_RAD_S
from mujoco_sim_node.simulation import PandaSimulation
from mujoco_sim_node.workspace import WorkspaceMap


@pytest.fixture(scope="module")
def standin_lifts(standin_root):
    from bci_data.dataset import WayEegGal

    return WayEegGal(standin_root).lifts(1, 1)


def _drive(sim, wm, path, lead_s):
    """Deliver the path's midpoints every 50 samples (a decoder's 10 Hz), lead_s before their time; returns
    the RMS and largest tracking error (m), each joint's peak speed, and the largest joint displacement from
    the start posture seen at the control ticks."""
    t_shift = 1.0 - path.t_s[0]
    sub = path.subsample(50)
    q0 = sim.arm_q_rad
    sim.submit_target(sub.midpoint_m[0], stamp_s=0.8)
    speeds, displacement = [], 0.0
    for t, p, ap in zip(sub.t_s + t_shift, sub.midpoint_m, sub.aperture_m):
        while sim.time_s < t - lead_s - 1e-9:
            sim.step(10)
            speeds.append(np.abs(sim.arm_qdot_rad_s))
            displacement = max(displacement, float(np.max(np.abs(sim.arm_q_rad - q0))))
        out = sim.submit_target(p, stamp_s=t)
        assert out.accepted, out.message
        sim.set_true_hand(p)
        sim.set_aperture(ap)
    sim.advance_to(path.t_s[-1] + t_shift)
    displacement = max(displacement, float(np.max(np.abs(sim.arm_q_rad - q0))))
    ee = sim.path("ee")
    ref = wm.apply(path.midpoint_m)[0]
    sel = ee[:, 0] >= path.t_s[0] + t_shift
    refi = np.column_stack([np.interp(ee[sel, 0] - t_shift, path.t_s, ref[:, k]) for k in range(3)])
    err = np.linalg.norm(ee[sel, 1:] - refi, axis=1)
    return float(np.sqrt(np.mean(err ** 2))), float(err.max()), np.max(speeds, axis=0), displacement


@pytest.mark.parametrize("lead_s, rms_max_m", [(0.2, 0.01), (0.0, 0.05)], ids=["decoder_lead_200ms", "no_lead"])
def test_tracks_a_recorded_lift_at_1x_within_joint_limits(standin_lifts, lead_s, rms_max_m):
    wm = WorkspaceMap.fit_lifts(standin_lifts)
    lift = standin_lifts[2]
    sim = PandaSimulation(wm)
    rms, worst, peak_speed, seen = _drive(sim, wm, lift_path_from_dataset(lift), lead_s)
    print(f"lift {lift.lift}: lead {lead_s} s, RMS {rms * 100:.2f} cm, max {worst * 100:.2f} cm, "
          f"peak joint speed ratio {np.max(peak_speed / JOINT_VELOCITY_LIMIT_RAD_S):.2f}")
    # targets that arrive 200 ms ahead (as the decoder's do) are followed within about a centimetre; arriving
    # at their own time, the arm trails by one target period (100 ms) and the error is a few centimetres
    assert rms < rms_max_m, f"RMS tracking error {rms * 100:.2f} cm"
    assert np.all(peak_speed <= JOINT_VELOCITY_LIMIT_RAD_S), peak_speed / JOINT_VELOCITY_LIMIT_RAD_S
    assert sim.max_speed_ratio <= 1.0
    assert sim.counters["unreachable"] == 0
    # the largest joint displacement from the start posture (what the run report says of the arm's motion),
    # against the joint positions the lift went through (sampled at the control rate, as the figure is)
    assert sim.diagnostics()["max_joint_displacement_rad"] == pytest.approx(seen, abs=1e-6)
    assert seen > 0.1  # the lift moves the arm


def test_bad_targets_are_counted_and_the_arm_holds_or_goes_closest():
    wm = WorkspaceMap(source_min_m=(-0.1, 0.0, 0.0), source_max_m=(0.1, 0.4, 0.15))
    sim = PandaSimulation(wm)
    good = sim.submit_target([0.0, 0.2, 0.05], "way_eeg_gal")
    assert good.accepted
    sim.advance_to(1.0)
    held = sim.ee_position_m
    assert np.linalg.norm(held - good.target_base_m) < 0.005

    nan = sim.submit_target([np.nan, 0.2, 0.05], "way_eeg_gal")
    assert nan.status == "nan" and "not finite" in nan.message
    wrong = sim.submit_target([0.0, 0.2, 0.05], "map")
    assert wrong.status == "wrong_frame" and "'map'" in wrong.message and "way_eeg_gal" in wrong.message
    sim.advance_to(2.0)
    assert np.linalg.norm(sim.ee_position_m - held) < 0.002, "the arm moved on a rejected target"

    far = np.array([1.5, 0.3, 0.4])  # base frame, out of reach, not clamped
    out = sim.submit_target(far, "panda_link0")
    assert out.status == "unreachable" and "closest point" in out.message
    sim.advance_to(4.0)
    d_closest = np.linalg.norm(sim.ee_position_m - far)
    assert abs(d_closest - out.ik_error_m) < 0.01  # it went to the closest point it found
    assert d_closest < np.linalg.norm(held - far) - 0.2
    c = sim.diagnostics()
    assert (c["rejected_nan"], c["rejected_wrong_frame"], c["unreachable"], c["targets_accepted"]) == (1, 1, 1, 1)
    # and it still follows good targets afterwards
    again = sim.submit_target([0.0, 0.1, 0.05], "way_eeg_gal")
    sim.advance_to(6.0)
    assert again.accepted and np.linalg.norm(sim.ee_position_m - again.target_base_m) < 0.005


@pytest.mark.parametrize("wait_s", [0.0, 0.05, 0.1, 0.2, 0.4])
def test_a_goal_sent_once_the_arm_got_to_the_last_is_where_it_stops(wait_s):
    """Two lone goals (each sent once the arm is within 1 cm of the last, as a user at a prompt would):
    the arm stops on the second, not past it (a pass-through velocity guessed from the two goals'
    due times once carried it 5-14 cm beyond)."""
    wm = WorkspaceMap(source_min_m=(-0.1, 0.0, 0.0), source_max_m=(0.1, 0.4, 0.15))
    sim = PandaSimulation(wm)
    for tgt in ([0.0, 0.15, 0.05], [-0.03, 0.35, 0.09]):
        out = sim.submit_target(tgt)
        assert out.accepted, out.message
        while np.linalg.norm(sim.ee_position_m - out.goal_position_m) >= 0.01:
            sim.step(20)
        sim.step(int(round(wait_s / sim.dt_s)))
    sim.step(int(round(1.5 / sim.dt_s)))
    assert sim.tracking_error_m < 0.005, f"the arm stopped {sim.tracking_error_m * 100:.1f} cm from its last goal"


def test_gripper_follows_aperture_and_stays_open_without_one():
    wm = WorkspaceMap(source_min_m=(-0.1, 0.0, 0.0), source_max_m=(0.1, 0.4, 0.15))
    sim = PandaSimulation(wm)
    sim.advance_to(0.5)
    assert np.allclose(sim.finger_q_m, FINGER_OPENING_MAX_M, atol=1e-3)
    assert sim.diagnostics()["aperture_source"] == "none (open)"
    sim.set_aperture(0.02)  # index and thumb together: closed
    sim.advance_to(1.5)
    assert np.all(sim.finger_q_m < 0.002), sim.finger_q_m
    sim.set_aperture(0.07)  # half-way between closed (0.04) and open (0.10)
    sim.advance_to(2.5)
    assert np.allclose(sim.finger_q_m, 0.02, atol=0.002), sim.finger_q_m


def test_rendered_lift_clip_has_expected_frames_and_is_not_blank(tmp_path):
    import imageio.v3 as iio

    lp = synthetic_lift(rate_hz=500.0, duration_s=8.0).subsample(50)
    wm = WorkspaceMap.fit(np.concatenate([lp.index_m, lp.thumb_m, lp.midpoint_m]))
    targets = {"t_s": lp.t_s[15:], "xyz": lp.midpoint_m[15:], "true": lp.midpoint_m[15:], "aperture": lp.aperture_m[15:]}
    out = tmp_path / "lift.mp4"
    fps = 8.0
    s = replay(targets, wm, out=out, fps=fps, width=320, height=240, lead_s=0.2, stills=2,
               grasp_point_m=lp.object_m[0], progress=False)
    # frames from the start of the replay (settle_s = 1 s) to 0.5 s after the last target, at fps
    expected = int(np.floor((s["duration_s"] + 0.5) * fps)) + 1
    assert abs(s["frames"] - expected) <= 1, (s["frames"], expected)
    meta = _ffprobe_frames(out)
    assert meta == s["frames"], (meta, s["frames"])
    still = iio.imread(s["stills"][-1])
    assert still.shape == (240, 320, 3)
    assert still.std() > 20, "still is blank"
    # the paths are drawn: pure-ish red (end effector) pixels exist
    red = (still[..., 0] > 200) & (still[..., 1] < 80) & (still[..., 2] < 80)
    assert red.sum() > 20, red.sum()
    assert s["tracking_rms_m"] < 0.02


def _ffprobe_frames(path) -> int:
    """Number of video frames in a clip, counted by decoding it with imageio-ffmpeg's ffmpeg."""
    import imageio_ffmpeg

    n, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    return int(n)


def test_render_targets_command_replays_a_csv(tmp_path, python_exe):
    lp = synthetic_lift().subsample(100)
    csv_path = tmp_path / "targets.csv"
    rows = ["t_s,x,y,z,true_x,true_y,true_z,aperture_m"] + [
        f"{t},{p[0]},{p[1]},{p[2]},{p[0]},{p[1]},{p[2]},{a}" for t, p, a in zip(lp.t_s[25:60], lp.midpoint_m[25:60],
                                                                                lp.aperture_m[25:60])]
    csv_path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "clip.gif"
    r = subprocess.run([python_exe, "-m", "mujoco_sim_node.render_targets", "--targets", str(csv_path), "--out", str(out),
                        "--fps", "5", "--width", "160", "--height", "120", "--stills", "1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout[: r.stdout.rindex("}") + 1])
    assert out.is_file() and summary["frames"] >= 5 * 3
    assert (tmp_path / "clip_tracking.png").is_file() and summary["tracking_plot"].endswith("clip_tracking.png")
    assert summary["max_joint_speed_ratio"] <= 1.0
    bad = subprocess.run([python_exe, "-m", "mujoco_sim_node.render_targets", "--targets", str(tmp_path / "none.csv"),
                          "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "none.csv does not exist" in bad.stderr


def test_drawn_paths_keep_the_last_samples_in_order_in_fixed_memory():
    from mujoco_sim_node.simulation import PathRing

    ring = PathRing(4)
    assert ring.array().shape == (0, 4)
    for i in range(10):
        ring.append((float(i), i + 0.1, i + 0.2, i + 0.3))
    got = ring.array()
    assert len(ring) == 4 and got.shape == (4, 4)
    assert got[:, 0].tolist() == [6.0, 7.0, 8.0, 9.0]  # the newest four, oldest first
    assert got[-1].tolist() == [9.0, 9.1, 9.2, 9.3]
    assert ring._a.nbytes == 4 * 4 * 8  # one array, allocated at start, whatever was appended


def test_a_target_taken_between_two_physics_steps_moves_the_arm_as_one_taken_after_a_shorter_step():
    """The node takes a target that comes during a tick between two of its physics steps (its
    ``between_steps`` hook): the steps after it follow the new plan, exactly as a tick that ended there and a
    new one after the target would."""
    path = synthetic_lift()
    wm = WorkspaceMap.fit(np.concatenate([path.index_m, path.thumb_m, path.midpoint_m]))
    first, second = path.midpoint_m[0], path.midpoint_m[len(path.midpoint_m) // 2]

    def make():
        sim = PandaSimulation(wm)
        sim.submit_target(first, stamp_s=0.3)
        sim.step(200)
        return sim

    split = make()
    split.step(3)
    split.submit_target(second)
    split.step(197)

    hooked, calls = make(), []

    def take():
        calls.append(hooked.counters["physics_steps"])
        if len(calls) == 3:  # the target arrives after the third step
            hooked.submit_target(second)

    hooked.between_steps, hooked.between_steps_period_s = take, 0.0
    hooked.step(200)
    assert calls[:3] == [201, 202, 203] and len(calls) == 199  # after every step but the last
    np.testing.assert_array_equal(hooked.arm_q_rad, split.arm_q_rad)
    np.testing.assert_array_equal(hooked.q_goal_rad, split.q_goal_rad)
    assert hooked.counters["physics_steps"] == split.counters["physics_steps"] == 400

    idle = make()
    idle.between_steps, idle.between_steps_period_s = lambda: None, 0.0
    idle.step(200)
    plain = make()
    plain.step(200)
    np.testing.assert_array_equal(idle.arm_q_rad, plain.arm_q_rad)  # a hook that takes nothing changes nothing
