"""Chunks that grow with the speed, and the sample-aligned trial marker channel (ROS-free).

The scaled replay must stream exactly what the fixed 20 ms replay streams (every sample, event and
``first_sample`` counter); only how the samples are grouped into steps may differ.
"""
from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from bci_common.graph import (EVENT_NAMES, MARKER_CHANNEL, SENSOR_CHANNELS, SENSOR_STREAM_CHANNELS, marker_events,
                              marker_value)
from bci_data.dataset import WayEegGal
from bci_data.series import RecordedEvent, Recording, recording
from eeg_source_node.replay_plan import (LED_OFF, LED_ON, TRIAL_END, TRIAL_START, ReplayPlan,
                                         scaled_chunk_samples)

BASE = 10  # 20 ms of EEG at 500 Hz
TOP = 500  # max_chunk_ms 1000 ms
SPEEDS = [1.0, 3.5, 10.0, 100.0, 0.0]
STREAMS = ("eeg", "emg", "kinematics", "sensors")


# ------------------------------------------------------------------------------------------ helpers
def _synthetic(n1=1234, gap=266, n2=2000, emg_tail=1) -> Recording:
    """Two stretches with a jump of `gap` samples between them, an EMG tail, and events at the edges:
    two events share a sample (LED off and trial end at the first stretch's last sample)."""
    rng = np.random.default_rng(7)
    n = n1 + n2
    e2 = n1 + gap  # stream index of the second stretch's first sample
    ev = [("trial_start", 0), ("led_on", 100), ("led_off", n1 - 1), ("trial_end", n1 - 1),
          ("trial_start", e2), ("led_on", e2 + 37), ("led_off", e2 + n2 - 2), ("trial_end", e2 + n2 - 1)]
    events = [RecordedEvent(name, smp, 1, 1, 1 + i // 4, 2, 0.4, 1) for i, (name, smp) in enumerate(ev)]
    return Recording(
        participant=1, eeg_uv=rng.normal(size=(n, 4)), emg=rng.normal(size=(8 * n + emg_tail, 2)),
        kin=rng.normal(size=(n, 3)), targets_m=np.zeros((n, 3)), sensors=rng.normal(size=(n, 3)),
        eeg_names=("C3", "Cz", "C4", "Pz"), emg_names=("e1", "e2"), kin_names=("Px1", "Py1", "Pz1"),
        eeg_rate_hz=500.0, emg_rate_hz=4000.0,
        pieces=[(1, 0, 0, n1, 0), (1, e2, n1, n2, e2)], events=events, lift_keys=[(1, 1, 1), (1, 1, 2)],
        sources=["synthetic"])


@pytest.fixture(scope="module")
def standin_rec(standin_root):
    return recording(WayEegGal(standin_root), 1, 1, [2, 3])


def _rule(speed):
    return lambda: scaled_chunk_samples(speed, BASE, TOP)


def _streamed(steps) -> dict:
    """Per stream: the concatenated samples and the stream index of each sample; and the events."""
    out = {}
    for s in STREAMS:
        chunks = [st.chunks[s] for st in steps if s in st.chunks]
        out[s] = (np.concatenate([c.data for c in chunks]),
                  np.concatenate([c.first_sample + np.arange(c.n_samples) for c in chunks]))
    out["events"] = [e for st in steps for e in st.events]
    return out


def _assert_same_stream(a: dict, b: dict) -> None:
    for s in STREAMS:
        np.testing.assert_array_equal(a[s][0], b[s][0], err_msg=s)
        np.testing.assert_array_equal(a[s][1], b[s][1], err_msg=s)
    assert a["events"] == b["events"]


# ------------------------------------------------------------------------------------------ the rule
def test_chunk_rule_grows_with_speed_up_to_the_cap():
    assert [scaled_chunk_samples(v, BASE, TOP) for v in (0.25, 0.5, 1.0)] == [BASE] * 3
    assert scaled_chunk_samples(1.0001, BASE, TOP) == 2 * BASE
    assert scaled_chunk_samples(3.5, BASE, TOP) == 4 * BASE
    assert scaled_chunk_samples(10.0, BASE, TOP) == 10 * BASE
    assert scaled_chunk_samples(50.0, BASE, TOP) == TOP
    assert scaled_chunk_samples(100.0, BASE, TOP) == TOP  # capped by max_chunk_ms
    assert scaled_chunk_samples(0.0, BASE, TOP) == TOP  # as fast as possible: the longest chunk
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="speed"):
            scaled_chunk_samples(bad, BASE, TOP)
    with pytest.raises(ValueError, match="max_samples"):
        scaled_chunk_samples(1.0, BASE, BASE - 1)


def test_node_refuses_chunk_lengths_out_of_range_naming_the_parameter():
    from eeg_source_node.replay_node import _PARAMS, _chunk_lengths_ms

    assert _PARAMS["max_chunk_ms"][0] == 1000.0 and _PARAMS["scale_chunks_with_speed"][0] is True
    assert _chunk_lengths_ms(20.0, 1000.0) == (20.0, 1000.0)
    assert _chunk_lengths_ms(20.0, 20) == (20.0, 20.0)
    for bad in (10.0, -1.0, math.nan, math.inf, "x", True):
        with pytest.raises(ValueError, match=r"'max_chunk_ms' must be a finite number of ms >= chunk_ms \(20 ms\)"):
            _chunk_lengths_ms(20.0, bad)
    with pytest.raises(ValueError, match=r"'chunk_ms' must be > 0"):
        _chunk_lengths_ms(0.0, 1000.0)


# ------------------------------------------------------------------------------------------ the plan
@pytest.mark.parametrize("speed", SPEEDS)
def test_scaled_replay_streams_exactly_what_the_fixed_replay_streams(speed, standin_rec):
    for rec, repeat in ((standin_rec, 2), (_synthetic(), 2)):
        plan = ReplayPlan(rec, chunk_samples=BASE, repeat=repeat)
        fixed = list(plan.iter_steps())
        scaled = list(plan.iter_steps(chunk_samples=_rule(speed)))
        _assert_same_stream(_streamed(scaled), _streamed(fixed))
        want = scaled_chunk_samples(speed, BASE, TOP)
        sizes = [st.eeg_n_samples for st in scaled]
        # every step has the speed's size but the last of each stretch, which takes what is left
        assert all(n == want for st, n in zip(scaled, sizes) if not st.last_of_segment)
        assert all(0 < n <= want for n in sizes)
        for st in scaled:
            assert st.chunks["emg"].first_sample == 8 * st.eeg_first_sample + (st.repeat_index * plan._emg_tail)
            n_emg = st.chunks["emg"].n_samples
            assert n_emg == 8 * st.eeg_n_samples + (plan._emg_tail if st.last_of_segment
                                                    and st.segment_index == len(plan._segments) - 1 else 0)
            # each event in the step whose EEG chunk holds its sample
            assert all(st.eeg_first_sample <= e.sample_index < st.eeg_first_sample + st.eeg_n_samples
                       for e in st.events)
            assert st.start_time_s == st.eeg_first_sample / 500.0
            assert st.end_time_s == (st.eeg_first_sample + st.eeg_n_samples) / 500.0
        # the same stretches, and a replay started again continues the counters the same way
        assert [st.segment_index for st in scaled if st.last_of_segment] == \
            [st.segment_index for st in fixed if st.last_of_segment]
        start = {"eeg": 12345, "emg": 98765}
        _assert_same_stream(_streamed(list(plan.iter_steps(start, chunk_samples=_rule(speed)))),
                            _streamed(list(plan.iter_steps(start))))


def test_at_speed_one_the_steps_are_the_fixed_ones(standin_rec):
    plan = ReplayPlan(standin_rec, chunk_samples=BASE)
    fixed = [(s.eeg_first_sample, s.eeg_n_samples) for s in plan.iter_steps()]
    assert [(s.eeg_first_sample, s.eeg_n_samples) for s in plan.iter_steps(chunk_samples=_rule(1.0))] == fixed
    assert [(s.eeg_first_sample, s.eeg_n_samples) for s in plan.iter_steps(chunk_samples=BASE)] == fixed
    assert len(fixed) == plan.steps_per_pass() and {n for _, n in fixed[:-1]} == {BASE}


@pytest.mark.parametrize("speed", SPEEDS)
def test_steps_per_second_stay_bounded(speed, standin_rec):
    plan = ReplayPlan(standin_rec, chunk_samples=BASE, repeat=3)
    steps = list(plan.iter_steps(chunk_samples=_rule(speed)))
    signal_s = 3 * plan.duration_per_pass_s()
    ends = 3 * len(plan._segments)  # short last chunks of each stretch
    per_signal_s = (len(steps) - ends) / signal_s
    chunk_s = scaled_chunk_samples(speed, BASE, TOP) / 500.0
    assert per_signal_s <= 1.0 / chunk_s + 1e-9  # 50 / ceil(speed) a second of signal, 1 as fast as possible
    if speed > 0:
        per_wall_s = len(steps) / (signal_s / speed)
        # about 50 a second of wall time at any speed until the cap (max_chunk_ms) is reached
        assert per_wall_s <= max(50.0, speed / (TOP / 500.0)) + ends / (signal_s / speed)
    else:
        assert len(steps) <= math.ceil(signal_s) + ends
    c = scaled_chunk_samples(speed, BASE, TOP)
    assert len(steps) == 3 * sum(-(-k // c) for _, k, _ in plan._segments)
    if speed > 1:  # fewer steps than the fixed replay, by the factor
        assert len(steps) < 3 * plan.steps_per_pass() / min(math.ceil(speed), TOP // BASE) + ends


def test_a_speed_change_mid_iteration_sizes_the_next_step(standin_rec):
    plan = ReplayPlan(standin_rec, chunk_samples=BASE)
    speed = {"now": 1.0}
    it = plan.iter_steps(chunk_samples=lambda: scaled_chunk_samples(speed["now"], BASE, TOP))
    sizes = [next(it).eeg_n_samples for _ in range(3)]
    speed["now"] = 10.0
    sizes += [next(it).eeg_n_samples for _ in range(2)]
    speed["now"] = 0.0
    sizes.append(next(it).eeg_n_samples)
    speed["now"] = 0.5
    sizes.append(next(it).eeg_n_samples)
    assert sizes == [10, 10, 10, 100, 100, 500, 10]
    rest = list(it)
    together = sum(sizes) + sum(s.eeg_n_samples for s in rest)
    assert together == plan.samples_per_pass()["eeg"]
    with pytest.raises(ValueError, match="chunk_samples"):
        next(plan.iter_steps(chunk_samples=lambda: 0))


def test_player_cuts_the_next_step_at_the_new_speed():
    from eeg_source_node.player import Player

    plan = ReplayPlan(_synthetic(n1=4000, gap=0, n2=1000), chunk_samples=BASE)
    sizes, done = [], threading.Event()
    player = None

    def publish(step):
        sizes.append(step.eeg_n_samples)
        if len(sizes) == 2:
            player.set_speed(0.0)  # the step after this one is cut at the new speed

    player = Player(plan, speed=50.0, publish=publish, exit_when_done=True, on_exit=done.set,
                    chunk_samples=lambda v: scaled_chunk_samples(v, BASE, 1000))
    player.run_in_thread()
    assert done.wait(10.0) and not player.failed
    assert sizes[:2] == [500, 500] and sizes[2:-1] == [1000] * (len(sizes) - 3)
    assert sum(sizes) == plan.samples_per_pass()["eeg"]
    assert player.next_sample == {"eeg": 5000, "emg": 8 * 5000 + 1}


# ------------------------------------------------------------------------------------------ the marker
def _marker_by_sample(steps):
    data, idx = _streamed(steps)["sensors"]
    return data, idx


def test_marker_channel_holds_each_event_at_its_sample_and_zero_elsewhere():
    rec = _synthetic()
    plan = ReplayPlan(rec, chunk_samples=7, repeat=2)
    assert plan.streams["sensors"].channel_names == SENSOR_STREAM_CHANNELS
    assert SENSOR_STREAM_CHANNELS[-1] == MARKER_CHANNEL and SENSOR_STREAM_CHANNELS[:3] == SENSOR_CHANNELS
    steps = list(plan.iter_steps())
    data, idx = _marker_by_sample(steps)
    assert data.shape == (2 * rec.n_samples, 4)
    np.testing.assert_array_equal(data[:, :3], np.concatenate([rec.sensors.astype(np.float32)] * 2))
    marker = data[:, 3]
    # the events of both passes, on the stream's sample indices (the second stretch after a jump)
    events = [e for s in steps for e in s.events]
    assert len(events) == 2 * len(rec.events)
    want: dict[int, list[int]] = {}
    for e in events:
        want.setdefault(e.sample_index, []).append(e.event)
    got = {int(i): float(v) for i, v in zip(idx, marker) if v != 0}
    assert got == {s: marker_value(codes) for s, codes in want.items()}
    # two events on one sample: LED off and trial end at the first stretch's last sample, on each pass
    n1, pass_len = 1234, 3500
    for k in range(2):
        v = marker[np.flatnonzero(idx == k * pass_len + n1 - 1)[0]]
        assert v == (1 << LED_OFF) + (1 << TRIAL_END)
        assert set(marker_events(v)) == {EVENT_NAMES[LED_OFF], EVENT_NAMES[TRIAL_END]}
    assert marker[np.flatnonzero(idx == pass_len + 1234 + 266)[0]] == 1 << TRIAL_START  # 2nd pass, 2nd stretch
    assert np.count_nonzero(marker) == 2 * 7  # 8 events a pass, two of them on one sample
    # the marker rides in the step that carries the event (published with it), at any chunk size
    for st in steps:
        m = st.chunks["sensors"].data[:, 3]
        first = st.chunks["sensors"].first_sample
        assert sorted({first + int(i) for i in np.flatnonzero(m)}) == sorted({e.sample_index for e in st.events})


def test_marker_channel_of_a_stand_in_span_played_twice_scaled_or_not(standin_rec):
    rec = standin_rec
    plan = ReplayPlan(rec, chunk_samples=BASE, repeat=2)
    n = rec.n_samples
    for chunking in (None, _rule(10.0), _rule(0.0)):
        steps = list(plan.iter_steps(chunk_samples=chunking))
        data, idx = _marker_by_sample(steps)
        np.testing.assert_array_equal(idx, np.arange(2 * n))
        marker = data[:, 3]
        nz = np.flatnonzero(marker)
        want = [e.sample_index for e in rec.events]
        assert nz.tolist() == sorted(set(want)) + [s + n for s in sorted(set(want))]
        for e in rec.events:
            for k in range(2):
                assert e.name in marker_events(marker[e.sample_index + k * n])
        codes = [e.event for s in steps for e in s.events]
        assert codes == [TRIAL_START, LED_ON, LED_OFF, TRIAL_END] * 4
