"""The replay's clock (ROS-free): lateness correction, no drift, speed factors, pause, catch-up.

A fake clock stands in for the wall clock: each sleep lasts what was asked plus an oversleep (as an
operating system's sleeps do), and work between chunks takes time, so the tests are exact and fast.
"""
from __future__ import annotations

import random

import pytest

from eeg_source_node.pacing import PlayerClock, validate_speed

DT_S = 0.020  # a 20 ms chunk


class FakeTime:
    """A clock whose sleeps overshoot by `oversleep_s()`; `work(s)` advances it without sleeping."""

    def __init__(self, oversleep_s=lambda: 0.0):
        self.now = 1000.0
        self.oversleep_s = oversleep_s
        self.sleeps = []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float):
        assert seconds > 0
        self.sleeps.append(seconds)
        self.now += seconds + self.oversleep_s()

    def work(self, seconds: float):
        self.now += seconds


def run_chunks(pc: PlayerClock, ft: FakeTime, n: int, *, work_s=lambda k: 0.0, dt_s=DT_S, first=1):
    """Pace n chunks; returns (lateness list, wall time of each return)."""
    late, walls = [], []
    for k in range(first, first + n):
        ft.work(work_s(k))
        late.append(pc.wait_until(k * dt_s))
        walls.append(ft.now)
    return late, walls


def test_sleep_is_corrected_by_the_last_wake_ups_lateness():
    # every sleep overshoots by 0.8 ms: uncorrected, each chunk would leave 0.8 ms late
    ft = FakeTime(oversleep_s=lambda: 0.0008)
    pc = PlayerClock(1.0, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    late, _ = run_chunks(pc, ft, 300, work_s=lambda k: 0.002)
    assert late[0] == pytest.approx(0.0008, abs=1e-9)  # the first wake-up is late: nothing learnt yet
    assert late[1] < late[0]  # the next sleep is shortened by what the first one overslept
    assert all(b <= a for a, b in zip(late, late[1:]))  # and so on, never overshooting to early
    assert min(late) >= 0.0
    assert max(abs(x) for x in late[150:]) < 1e-6  # then chunks leave on time
    assert pc.correction_s == pytest.approx(0.0008, abs=1e-6)
    # each sleep ends early by the learnt oversleep: 20 ms - 2 ms of work - 0.8 ms
    assert ft.sleeps[-1] == pytest.approx(DT_S - 0.002 - 0.0008, abs=1e-6)


def test_no_drift_with_jittery_sleeps_and_work():
    rng = random.Random(0)
    ft = FakeTime(oversleep_s=lambda: rng.uniform(0.0, 0.002))
    pc = PlayerClock(1.0, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    t0 = ft.now
    n = 30_000  # 10 minutes of 20 ms chunks
    late, walls = run_chunks(pc, ft, n, work_s=lambda k: rng.uniform(0.0, 0.010))
    # the k-th chunk leaves at t0 + k * dt: the error is the last wake-up's jitter, never a sum of them
    assert walls[-1] - t0 == pytest.approx(n * DT_S, abs=0.003)
    first_min = [abs(x) for x in late[:3000]]
    last_min = [abs(x) for x in late[-3000:]]
    assert max(last_min) < 0.003 and max(first_min) < 0.003
    mean_first = sum(late[100:3000]) / 2900
    mean_last = sum(late[-3000:]) / 3000
    assert abs(mean_last - mean_first) < 2e-4  # lateness does not grow over the run
    assert abs(pc.stats.mean_s) < 7e-4  # on average on time (the correction absorbs the mean oversleep)
    assert pc.correction_s == pytest.approx(0.001, abs=3e-4)  # the mean of the oversleeps


@pytest.mark.parametrize("speed", [0.5, 1.0, 10.0])
def test_speed_factor_scales_wall_time(speed):
    ft = FakeTime(oversleep_s=lambda: 0.0003)
    pc = PlayerClock(speed, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    t0 = ft.now
    n = 500  # 10 s of replay time
    _, walls = run_chunks(pc, ft, n, work_s=lambda k: 0.0001)
    assert walls[-1] - t0 == pytest.approx(n * DT_S / speed, abs=0.001)
    assert pc.target_wall_s(n * DT_S) - t0 == pytest.approx(n * DT_S / speed, rel=1e-12)


def test_as_fast_as_possible_never_sleeps():
    ft = FakeTime()
    pc = PlayerClock(0.0, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    late, _ = run_chunks(pc, ft, 1000)
    assert ft.sleeps == [] and set(late) == {0.0}
    with pytest.raises(RuntimeError, match="speed 0"):
        pc.target_wall_s(1.0)


def test_a_stall_is_caught_up_without_skipping_and_schedule_resumes():
    ft = FakeTime()
    pc = PlayerClock(1.0, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    t0 = ft.now
    late, walls = run_chunks(pc, ft, 50, work_s=lambda k: 0.105 if k == 10 else 0.0)
    # a 105 ms stall before chunk 10 (due 20 ms after chunk 9): it leaves 85 ms late, then the next
    # ones leave at once, each one 20 ms less late...
    assert late[9] == pytest.approx(0.085, abs=1e-9)
    assert late[10] == pytest.approx(0.065, abs=1e-9)
    assert late[13] == pytest.approx(0.005, abs=1e-9)
    # ...until caught up: back on the original schedule (no drift from the stall)
    assert all(abs(x) < 1e-9 for x in late[14:])
    assert walls[-1] - t0 == pytest.approx(50 * DT_S, abs=1e-9)
    assert pc.stats.worst_s == pytest.approx(0.085, abs=1e-9)


def test_one_long_oversleep_does_not_teach_the_clock_to_wake_early():
    # a sleep that lasted 50 ms too long (the thread was descheduled) is learnt as at most 2 ms
    sleeps = iter([0.0] * 5 + [0.050] + [0.0] * 300)
    ft = FakeTime(oversleep_s=lambda: next(sleeps))
    pc = PlayerClock(1.0, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    late, _ = run_chunks(pc, ft, 250)
    assert late[5] == pytest.approx(0.050, abs=1e-9)
    assert pc.stats.worst_s == pytest.approx(0.050, abs=1e-9)
    assert min(late) >= -0.0002  # the next chunks leave at most 0.2 ms early
    assert all(abs(x) < 1e-6 for x in late[200:])


def test_pause_is_not_made_up_for_and_resume_continues():
    ft = FakeTime()
    pc = PlayerClock(1.0, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    t0 = ft.now
    run_chunks(pc, ft, 10)
    pc.pause()
    assert pc.paused
    with pytest.raises(RuntimeError, match="paused"):
        pc.wait_until(11 * DT_S)
    ft.work(3.0)  # paused for 3 s
    pc.resume()
    late, walls = run_chunks(pc, ft, 10, first=11)
    assert max(abs(x) for x in late) < 1e-9  # no burst to make up the pause
    assert walls[-1] - t0 == pytest.approx(20 * DT_S + 3.0, abs=1e-9)


def test_speed_change_keeps_replay_time_continuous():
    ft = FakeTime()
    pc = PlayerClock(1.0, clock=ft.clock, sleep=ft.sleep)
    pc.start(0.0)
    run_chunks(pc, ft, 10)
    t_switch = ft.now
    pc.set_speed(10.0)
    _, walls = run_chunks(pc, ft, 100, first=11)
    # 100 chunks of 20 ms at 10x: 0.2 s after the switch, counted from the last chunk (no jump)
    assert walls[-1] - t_switch == pytest.approx(100 * DT_S / 10.0, abs=1e-9)


def test_interrupted_sleep_returns_none_and_is_not_counted():
    ft = FakeTime()

    def sleep(s):
        ft.work(s / 2)
        return True  # woken early (a service call)

    pc = PlayerClock(1.0, clock=ft.clock, sleep=sleep)
    pc.start(0.0)
    assert pc.wait_until(DT_S) is None
    assert pc.stats.n_chunks == 0


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), "fast", None])
def test_bad_speed_is_refused_with_its_value(bad):
    with pytest.raises(ValueError, match="speed must be"):
        validate_speed(bad)
    with pytest.raises(ValueError, match="speed must be"):
        PlayerClock(bad)


# ------------------------------------------------------------------------------------------ the player
class _Plan:
    """A plan of `n` steps of 10 EEG samples (80 EMG), as ReplayPlan.iter_steps yields them."""

    eeg_rate_hz = 500.0

    def __init__(self, n):
        self.n = n

    def iter_steps(self, start_samples=None):
        from eeg_source_node.replay_plan import Chunk, Step

        import numpy as np

        s = dict(start_samples or {"eeg": 0, "emg": 0})
        for k in range(self.n):
            e0, m0 = s["eeg"] + 10 * k, s["emg"] + 80 * k
            yield Step(e0, 10, e0 / 500.0, (e0 + 10) / 500.0,
                       {"eeg": Chunk("eeg", e0, np.zeros((10, 1), np.float32)),
                        "emg": Chunk("emg", m0, np.zeros((80, 1), np.float32))})


def _wait(cond, timeout_s=5.0):
    import time

    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        time.sleep(0.002)
    return cond()


def test_player_start_pause_stop_and_start_again_continue_the_counters():
    from eeg_source_node.player import Player

    published, done = [], []
    player = Player(_Plan(40), speed=0.0, publish=lambda st: published.append(st.eeg_first_sample),
                    start_paused=True, exit_when_done=False, on_done=done.append)
    player.run_in_thread()
    try:
        assert _wait(lambda: player.state == "waiting for ~/start")
        assert published == []  # start_paused: nothing until start
        assert player.start() == (True, "started")
        assert _wait(lambda: done == ["done"])
        assert published == [10 * k for k in range(40)]
        assert player.next_sample == {"eeg": 400, "emg": 3200}
        assert player.start() == (True, "started")  # a second pass continues the sample counters
        assert _wait(lambda: done == ["done", "done"])
        assert published[40] == 400 and published[-1] == 790
        assert player.stop() == (True, "not streaming")
    finally:
        player.close()
    assert not player.failed


def test_player_pauses_at_real_time_and_a_failure_is_reported():
    import time

    from eeg_source_node.player import Player

    published, done = [], []
    player = Player(_Plan(1000), speed=1.0, publish=lambda st: published.append(st.eeg_first_sample),
                    exit_when_done=False, on_done=done.append)
    player.run_in_thread()
    try:
        assert _wait(lambda: len(published) >= 3)
        player.set_paused(True)
        assert _wait(lambda: player.state == "paused")
        n = len(published)
        time.sleep(0.1)
        assert len(published) == n  # paused: nothing more
        player.set_paused(False)
        assert _wait(lambda: len(published) > n + 2)
        assert player.start() == (False, "already streaming")
        assert player.stop() == (True, "stopping")
        assert _wait(lambda: done == ["stopped"]) and len(published) < 1000
    finally:
        player.close()

    errors, exits = [], []

    def boom(step):
        raise RuntimeError("publisher gone")

    failing = Player(_Plan(5), speed=0.0, publish=boom, on_error=errors.append, on_exit=lambda: exits.append(1))
    failing.run_in_thread()
    assert _wait(lambda: exits == [1])
    assert failing.failed and errors == ["replay failed: RuntimeError: publisher gone"]
