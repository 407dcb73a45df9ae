"""The replay's clock as the simulator follows it, and the arm placed on its path where physics cannot keep up
(no ROS)."""
from __future__ import annotations

import numpy as np
import pytest

from mujoco_sim_node.replay_clock import FollowedClock
from mujoco_sim_node.simulation import PandaSimulation
from mujoco_sim_node.workspace import WorkspaceMap

MS = 1_000_000  # ns


def _feed(clock, speed, wall0_ms, n, every_ms=20, clock0_ms=0):
    """n /clock messages every ``every_ms`` of wall time, the replay at ``speed``; returns the last wall ms."""
    for k in range(n):
        w = wall0_ms + k * every_ms
        clock.on_clock((clock0_ms + speed * (w - wall0_ms)) * MS, w * MS)
    return wall0_ms + (n - 1) * every_ms


@pytest.mark.parametrize("speed", [1.0, 20.0, 50.0])
def test_between_messages_it_runs_on_at_the_replays_speed(speed):
    c = FollowedClock()
    assert c.now_ns(5 * MS) == 0 and not c.started
    w = _feed(c, speed, 1000, 60)
    assert c.speed == pytest.approx(speed, rel=1e-9)
    last = speed * (w - 1000)
    for dt in (0, 5, 10, 19):
        assert c.now_ns((w + dt) * MS) == pytest.approx((last + speed * dt) * MS, abs=2)


def test_after_the_last_message_it_runs_on_then_holds():
    c = FollowedClock(run_on_s=0.5)
    w = _feed(c, 10.0, 0, 30)
    end = 10.0 * w
    assert c.now_ns((w + 200) * MS) == pytest.approx((end + 2000) * MS, abs=2)
    held = c.now_ns((w + 500) * MS)
    assert held == pytest.approx((end + 5000) * MS, abs=2)
    assert c.now_ns((w + 5000) * MS) == held  # the replay ended or paused: the arm is not run on for ever


def test_it_never_goes_back_for_a_late_message_but_starts_afresh_on_a_restart():
    c = FollowedClock(run_on_s=1.0, restart_s=1.0)
    w = _feed(c, 1.0, 0, 10, clock0_ms=5000)  # replay time 5000..5180 ms
    ahead = c.now_ns((w + 300) * MS)  # run on to 5480 ms
    assert ahead == 5480 * MS
    c.on_clock(5300 * MS, (w + 300) * MS)  # the replay paused a while: its clock says 5300 ms
    assert c.now_ns((w + 301) * MS) == ahead  # held, not back
    c.on_clock(5600 * MS, (w + 600) * MS)
    assert c.now_ns((w + 600) * MS) == 5600 * MS and c.restarts == 0
    c.on_clock(50 * MS, (w + 700) * MS)  # replayed from the start again
    assert c.restarts == 1 and c.now_ns((w + 700) * MS) == 50 * MS  # back once: the caller re-bases on it
    c.on_clock(70 * MS, (w + 720) * MS)
    assert c.now_ns((w + 720) * MS) == 70 * MS


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="run_on_s"):
        FollowedClock(run_on_s=-1.0)


def test_a_jump_puts_the_arm_where_its_plan_is_and_physics_goes_on_from_there():
    wm = WorkspaceMap(source_min_m=(-0.1, 0.0, 0.0), source_max_m=(0.1, 0.4, 0.15))
    sim, ref = PandaSimulation(wm), PandaSimulation(wm)
    for s in (sim, ref):
        out = s.submit_target([0.0, 0.3, 0.08], stamp_s=1.0)
        assert out.accepted, out.message
    ref.advance_to(0.4)
    assert sim.jump_to(0.4) == pytest.approx(0.4)
    assert sim.time_s == pytest.approx(0.4) and sim.counters["jumps"] == 1 and sim.counters["physics_steps"] == 0
    q_plan, _ = sim.traj.sample_many(np.array([0.4]))
    assert np.allclose(sim.arm_q_rad, q_plan[0], atol=1e-9)
    # the servos track the plan closely, so the jumped arm is where the stepped one got to
    assert np.linalg.norm(sim.ee_position_m - ref.ee_position_m) < 0.01
    assert sim.jump_to(0.3) == 0.0 and sim.time_s == pytest.approx(0.4)  # never backwards
    sim.advance_to(1.6)
    ref.advance_to(1.6)
    assert sim.tracking_error_m < 0.005 and ref.tracking_error_m < 0.005
    assert np.linalg.norm(sim.ee_position_m - ref.ee_position_m) < 0.002
