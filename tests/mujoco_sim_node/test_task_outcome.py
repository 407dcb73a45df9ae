"""The task scored with physics: the recorded hand grasps and lifts, a far target never grasps, the robot's
touch drives the copilot's state machine (no ROS)."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from mujoco_sim_node.task_eval import (EvalSetup, TargetStream, evaluate_lifts, grasp_point_from_lifts, lift_task,
                                       recorded_stream, simulate_lift)
from mujoco_sim_node.task_outcome import LiftMonitor, TaskThresholds, outcome_rates
from mujoco_sim_node.touch import TouchSample
from mujoco_sim_node.workspace import WorkspaceMap


@pytest.fixture(scope="module")
def lifts(standin_root):
    from bci_data.dataset import WayEegGal

    return WayEegGal(standin_root).lifts(1, 1)


@pytest.fixture(scope="module")
def setup(lifts):
    return EvalSetup(WorkspaceMap.fit_lifts(lifts), grasp_point_from_lifts(lifts))


@pytest.fixture(scope="module")
def recorded_touch(setup, lifts):
    """Lift 1 replayed from the recorded hand, with the robot's touch at 500 Hz."""
    chunks: list = []
    out = simulate_lift(setup, lift_task(lifts[0]), recorded_stream(lifts[0]), touch_out=chunks)
    return out, chunks


def test_recorded_hand_grasps_lifts_and_replaces_in_90_percent_of_lifts(setup, lifts):
    jobs = [(lift_task(L), recorded_stream(L)) for L in lifts[1:5]]
    outs = evaluate_lifts(setup, jobs, workers=2)
    rates = outcome_rates(outs)
    print({k: rates[k]["rate"] for k in ("reached", "grasped", "lifted", "replaced", "dropped")})
    assert rates["n_simulated"] == 4
    for name in ("reached", "grasped", "lifted", "replaced"):
        assert rates[name]["rate"] >= 0.9, (name, [o.to_dict() for o in outs])
    assert rates["dropped"]["rate"] == 0.0
    for o in outs:  # the robot grasps within a few hundred ms of the participant's both-digit touch
        assert abs(o.delay_s["grasped"]) < 0.5, o.delay_s
        assert o.path_length_m > 0.3 and np.isfinite(o.jerk_rms_m_s3)


def test_a_target_held_20_cm_above_the_grasp_point_never_grasps(setup, lifts):
    L = lifts[0]
    n = 80
    t = np.arange(n) * 0.1
    far = np.tile(setup.grasp_point_m + np.array([0.0, 0.0, 0.2]), (n, 1))
    closing = np.linspace(0.12, 0.0, n)  # the gripper opens and closes there
    out = simulate_lift(setup, lift_task(L), TargetStream("held 20 cm above", t, t + 0.2, far, closing))
    assert not out.reached and not out.grasped and not out.lifted and not out.replaced
    assert out.max_grip_force_n == 0.0
    assert abs(out.max_height_m) < 0.002


def test_robot_touch_grip_force_rises_when_the_fingers_close(recorded_touch):
    out, chunks = recorded_touch
    assert out.grasped and out.lifted
    first = [k for k, _ in chunks]
    data = np.concatenate([a for _, a in chunks])
    assert first[0] == 0 and all(b == a + len(c) for (a, c), b in zip(chunks, first[1:])), "samples not contiguous"
    rate = 500.0
    grasp_k = int(round((out.times_s["grasped"] + 2.0) * rate))  # LED-on is at 2 s of window time
    assert np.max(data[:grasp_k - 250, 0]) == 0.0  # no grip before the fingers reach the object
    held = data[grasp_k + 50:grasp_k + 500]
    assert np.median(held[:, 0]) > 2.0, "grip force (N) while held"
    lifted = data[int(round((out.times_s["lifted"] + 2.0 + 0.3) * rate))]
    assert lifted[2] > 0.015  # object height above its home, m
    assert 2.0 < lifted[1] < 5.0  # the object's weight (0.33 kg: 3.2 N) carried by the fingers


def test_the_copilot_state_machine_fed_the_robot_touch_leaves_searching(recorded_touch, lifts):
    from copilot_node.offline_gating import feed_machine_until
    from copilot_node.state_machine import StateMachine
    from copilot_node.states import STATE_NAMES

    out, chunks = recorded_touch
    sensors = np.concatenate([a for _, a in chunks])
    ev = lifts[0].events
    events = [(0, "trial_start"), (int(round(ev.led_on_s * 500)), "led_on"),
              (int(round(ev.led_off_s * 500)), "led_off")]
    machine = StateMachine()
    cursor: dict = {}
    visited = []
    for k in range(0, sensors.shape[0], 50):  # read as a decoded point would, at 10 Hz
        feed_machine_until(machine, k, sensors, events, cursor)
        visited.append(machine.state_name)
    feed_machine_until(machine, sensors.shape[0] - 1, sensors, events, cursor)
    assert "SEARCHING" in visited and "HOLDING" in visited, visited
    leave = [m for m in machine.history if STATE_NAMES[m.src] == "SEARCHING"]
    assert leave and STATE_NAMES[leave[0].dst] == "LIFTING", [m.text() for m in machine.history]
    # it leaves SEARCHING when a finger first presses on the object (the grip_contact evidence: 0.1 N for
    # 10 ms, the first contacts chatter), at or before the robot's grasp (both fingers at 1 N), which follows it
    touch_k = int(np.flatnonzero(sensors[:, 0] > 0.1)[0])
    assert 0 <= leave[0].sample_index - touch_k <= 25, (leave[0].sample_index, touch_k)  # within 50 ms
    assert leave[0].sample_index / 500.0 - ev.led_on_s <= out.times_s["grasped"] + 0.01
    assert machine.counters.sensor_samples == sensors.shape[0]
    assert set(visited) <= set(STATE_NAMES)


def test_monitor_counts_a_drop_and_marks_placed_lifts_not_simulated():
    th = TaskThresholds()
    mon = LiftMonitor(th, (0, 0, 0.025), (0.5, 0.1, 0.3), led_on_s=0.0)
    obj = np.array([0.5, 0.1, 0.3])
    for i in range(100):  # held and lifted 3 cm for 1 s, then let go in the air
        t = 0.01 * i
        mon.observe(t, obj + (0, 0, 0.055), obj + (0, 0, 0.03), TouchSample(5.0, 3.2, 0.03, 5.0, 5.0), 0.01)
    mon.observe(1.01, obj + (0, 0, 0.055), obj + (0, 0, 0.03), TouchSample(0.0, 0.0, 0.03, 0.0, 0.0), 0.01)
    out = mon.finish()
    assert out.grasped and out.lifted and out.dropped and not out.replaced
    mon = LiftMonitor(th, (0, 0, 0.025), (0.5, 0.1, 0.3), led_on_s=0.0)
    mon.observe(0.01, obj, obj, TouchSample(5.0, 0.0, 0.0, 5.0, 5.0), physics_s=0.004, placed_s=0.006)
    out = mon.finish()
    assert not out.simulated and out.flag("reached") is None and out.physics_fraction == pytest.approx(0.4)
    with pytest.raises(ValueError, match="release_force_n"):
        TaskThresholds(grip_force_n=0.1, release_force_n=0.2).validate()


def test_task_eval_cli_writes_the_table_json_and_png(standin_root, tmp_path, python_exe):
    r = subprocess.run([python_exe, "-m", "mujoco_sim_node.task_eval", "--dataset", str(standin_root), "--lifts", "1-2",
                        "--sources", "recorded,random", "--workers", "2", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "recorded" in r.stdout and "random" in r.stdout and "replaced" in r.stdout
    res = json.loads((tmp_path / "task_eval.json").read_text())
    assert set(res["rates"]) == {"recorded", "random"}
    assert len(res["lifts"]) == 4 and res["rates"]["recorded"]["grasped"]["rate"] == 1.0
    assert (tmp_path / "task_eval.png").stat().st_size > 5000
    bad = subprocess.run([python_exe, "-m", "mujoco_sim_node.task_eval", "--dataset", str(standin_root),
                          "--sources", "recorded,telepathy"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "telepathy" in bad.stderr and "recorded" in bad.stderr


def test_the_nodes_task_diagnostics_make_the_run_reports_task_table(setup):
    from pipeline.report import format_task_table, task_table

    from mujoco_sim_node.simulation import PandaSimulation
    from mujoco_sim_node.task_online import TaskTracker
    from mujoco_sim_node.task_outcome import LiftOutcome

    tracker = TaskTracker(PandaSimulation(setup.map, setup.sim_config()), TaskThresholds(), source="decoder/midpoint")
    tracker.outcomes.extend([
        LiftOutcome(key=(1, 1, 1), reached=True, grasped=True, lifted=True, replaced=True, times_s={"grasped": 1.1},
                    delay_s={"grasped": 0.12}),
        LiftOutcome(key=(1, 1, 2), reached=True),
        LiftOutcome(key=(1, 1, 3), simulated=False, physics_fraction=0.04, reached=True)])
    task = task_table(tracker.diagnostics())
    assert task["rates"]["n_lifts"] == 3 and task["rates"]["n_simulated"] == 2
    assert task["rates"]["grasped"]["rate"] == 0.5 and task["rates"]["reached"]["rate"] == 1.0
    text = "\n".join(format_task_table(task))
    assert "2 of 3 lifts simulated" in text and "1 not simulated" in text and "decoder/midpoint" in text
    assert "lift 1/1/1     reached grasped lifted replaced (grasp 1.10 s after LED-on, +0.12 s from the " \
           "participant's)" in text
    assert "lift 1/1/3     not simulated (physics 4 %)" in text


def test_the_clip_names_the_target_source_in_the_frame(setup):
    from mujoco_sim_node.render import SceneRenderer
    from mujoco_sim_node.simulation import PandaSimulation

    sim = PandaSimulation(setup.map, setup.sim_config())
    with SceneRenderer(sim.model, 320, 240, legend=False) as r:
        plain = r.render(sim.data)
        r.label = "target: decoder (EEG) + copilot"
        named = r.render(sim.data)
    corner = (slice(0, 30), slice(160, 320))  # the label's place: the frame's top right
    def label_px(frame):
        return int(np.sum(np.all(np.abs(frame[corner].astype(int) - (255, 235, 120)) < 40, axis=-1)))
    assert label_px(plain) == 0 and label_px(named) > 40
    assert np.array_equal(plain[60:], named[60:])  # nothing else changes


def test_the_copilot_gating_in_lockstep_closes_the_loop_through_the_robots_touch(setup, lifts):
    """The machine that gates the points is fed the simulated touch as the arm moves: with every state
    accepted it follows the robot's grasp (SEARCHING, HOLDING, PUTTING); a copilot that rejects every
    SEARCHING point never moves the arm to the object, so the touch never comes and it stays there."""
    from copilot_node.copilot import MODES
    from copilot_node.copilot_lifts import window_event_samples
    from copilot_node.knowledge_graph import load_knowledge_graph
    from copilot_node.states import N_STATES, STATE_NAMES

    from mujoco_sim_node.touch_gate import RobotTouchGate

    L = lifts[0]
    rec = recorded_stream(L)
    last = np.rint(rec.arrival_s * 500).astype(int)
    outs = {}
    for name, accept_searching in (("all", True), ("no SEARCHING", False)):
        accept = np.ones((len(last), N_STATES, len(MODES)), bool)
        accept[:, STATE_NAMES.index("SEARCHING"), :] = accept_searching
        gate = RobotTouchGate(load_knowledge_graph(), 500.0, last, np.full((len(last), N_STATES), 0.2), accept,
                              tuple(MODES), window_event_samples(L))
        st = TargetStream(name, rec.arrival_s, rec.refers_s, rec.midpoint_m, rec.aperture_m, gate=gate)
        outs[name] = (simulate_lift(setup, lift_task(L), st), [d[0] for d in gate.decisions])
    out, states = outs["all"]
    assert out.grasped and out.lifted and out.accepted_fraction == 1.0
    seen = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    # read at the points (10 Hz): LIFTING (about 0.3 s between touch and lift-off) may fall between two
    after = [s for s in seen[seen.index("SEARCHING"):] if s != "LIFTING"]
    assert after[:3] == ["SEARCHING", "HOLDING", "PUTTING"], seen
    out, states = outs["no SEARCHING"]
    assert not out.reached and not out.grasped and out.max_grip_force_n == 0.0
    assert "LIFTING" not in states and out.accepted_fraction < 0.6
