"""The state machine following the knowledge graph (copilot_node.state_machine)."""
from __future__ import annotations

import numpy as np
import pytest

from copilot_node.copilot import SENSOR_CHANNELS
from copilot_node.copilot_lifts import window_event_samples as lift_event_samples
from copilot_node.state_machine import MODE_LABEL_MODEL, MODE_SENSORS, StateMachine
from copilot_node.states import MotionState as S, lift_state_labels, state_boundaries_s

RATE = 500.0
#: how far (s) a sensor-driven move may sit from the labelled boundary (sensor thresholds and debounce:
#: contact after the first touch, the object 2 mm up after lift-off, release before "both released")
TOLERANCE_S = 0.15


@pytest.fixture(scope="module")
def lifts(standin_root):
    from bci_data.dataset import WayEegGal

    return WayEegGal(standin_root).lifts(1, 1)


def _sensors(lift):
    return np.column_stack([lift.grip_force_n, lift.load_force_n, lift.object_height_m])


def _play(machine, lift, offset, sensors=None, start=0):
    """Feed one lift's events and sensors sample by sample from window sample ``start`` on.

    Sample indices are ``offset`` + the window's own; events before ``start`` are fed at ``start``.
    """
    sensors = _sensors(lift) if sensors is None else sensors
    events = lift_event_samples(lift)
    ei = 0
    for i in range(int(start), lift.n_samples):
        while ei < len(events) and events[ei][0] <= i:
            machine.on_event(events[ei][1], offset + events[ei][0])
            ei += 1
        machine.on_sensor_sample(offset + i, dict(zip(SENSOR_CHANNELS, sensors[i])))
    return offset + lift.n_samples


def test_five_states_in_order_at_the_documented_times(lifts):
    logs = []
    m = StateMachine(log=lambda level, msg: logs.append((level, msg)))
    assert m.state == S.RETURNING and m.mode == MODE_SENSORS
    offset = 0
    checked = 0
    for lift in lifts:
        start = len(m.history)
        offset0 = offset
        # from the first sample the lift owns (0.8 s before LED on): weight-series windows overlap, and the
        # first seconds of a window hold the previous lift's release and return
        owned = int(round((lift.events.led_on_s - 0.8) * RATE))
        offset = _play(m, lift, offset, start=owned)
        moves = m.history[start:]
        assert [(r.src, r.dst) for r in moves] == [(S.RETURNING, S.SEARCHING), (S.SEARCHING, S.LIFTING),
                                                   (S.LIFTING, S.HOLDING), (S.HOLDING, S.PUTTING),
                                                   (S.PUTTING, S.RETURNING)], (lift.lift, [r.text() for r in moves])
        b = state_boundaries_s(lift.events)  # LED on, first touch, lift-off, LED off, both released
        t_move = np.array([(r.sample_index - offset0) / RATE for r in moves])
        assert np.all(np.abs(t_move - b) <= TOLERANCE_S), (lift.lift, t_move - b)
        # the LED cues are events: exact to the sample
        assert abs(t_move[0] - b[0]) <= 1.0 / RATE and abs(t_move[3] - b[3]) <= 1.0 / RATE
        # agreement with the per-sample labels
        lab = lift_state_labels(lift)
        assert lab[-1] == S.RETURNING
        checked += 1
    assert checked == len(lifts) == 34
    assert m.counters.refused_transitions == 0 and m.counters.resets == 0
    assert m.counters.transitions == 5 * len(lifts)
    assert not [msg for level, msg in logs if level == "warn"]
    assert m.table_height_m == pytest.approx(float(np.median(lifts[-1].object_height_m[:500])), abs=0.002)


def test_impossible_transition_is_refused_and_counted(lifts):
    logs = []
    m = StateMachine(log=lambda level, msg: logs.append((level, msg)))
    lift = lifts[0]
    sens = _sensors(lift).copy()
    b = state_boundaries_s(lift.events)
    # the grip sensor reads zero for 40 ms in the middle of the hold
    i0 = int(round(0.5 * (b[2] + b[3]) * RATE))
    sens[i0:i0 + 20, 0] = 0.0
    _play(m, lift, 0, sens)
    refused = [(r.src, r.dst, r.sample_index) for r in m.refused]
    # release while HOLDING (-> RETURNING), then contact again while HOLDING (-> LIFTING): both impossible
    assert [(a, c) for a, c, _ in refused] == [(S.HOLDING, S.RETURNING), (S.HOLDING, S.LIFTING)]
    assert i0 + 9 <= refused[0][2] <= i0 + 11  # release needs 20 ms below 0.05 N
    assert m.counters.refused_transitions == 2
    warns = [msg for level, msg in logs if level == "warn"]
    assert len(warns) == 2 and "refused HOLDING -> RETURNING" in warns[0] and "staying in HOLDING" in warns[0]
    # the machine stayed in HOLDING and then went on through the lift as usual
    assert [(r.src, r.dst) for r in m.history][-2:] == [(S.HOLDING, S.PUTTING), (S.PUTTING, S.RETURNING)]
    assert abs(m.history[-2].sample_index / RATE - b[3]) <= 1.0 / RATE


def test_label_model_alone_follows_the_classifier_and_refuses_impossible_moves(lifts):
    logs = []
    m = StateMachine(use_sensors=False, log=lambda level, msg: logs.append((level, msg)))
    assert m.mode == MODE_LABEL_MODEL
    lift = lifts[1]
    lab = lift_state_labels(lift)
    eye = np.eye(5) * 0.9 + 0.02
    states = []
    for last in range(249, lift.n_samples, 50):  # one decoded point every 50 samples
        m.on_label(last, eye[lab[last]])
        states.append(m.state)
    truth = lab[249::50]
    # the forward filter follows the classifier through every state in order, at most a point late
    assert list(dict.fromkeys(states)) == [S.RETURNING, S.SEARCHING, S.LIFTING, S.HOLDING, S.PUTTING]
    assert states[-1] == S.RETURNING
    change_true = np.flatnonzero(np.diff(truth) != 0) + 1
    change_machine = np.flatnonzero(np.diff(states) != 0) + 1
    assert np.all((change_machine - change_true >= 0) & (change_machine - change_true <= 1))
    assert np.mean(np.array(states) == truth) > 0.95
    assert m.counters.refused_transitions == 0
    # a classifier that jumps back from PUTTING to HOLDING: the graph has no such move, refused
    m2 = StateMachine(use_sensors=False)
    k = 0
    for s in (S.SEARCHING, S.LIFTING, S.HOLDING, S.PUTTING):
        for _ in range(3):
            m2.on_label(50 * k, eye[s])
            k += 1
    assert m2.state == S.PUTTING and m2.counters.refused_transitions == 0
    m2.on_label(50 * k, eye[S.HOLDING])
    assert m2.state == S.PUTTING and m2.counters.refused_transitions == 1
    assert (m2.refused[0].src, m2.refused[0].dst) == (S.PUTTING, S.HOLDING)
    m2.on_label(50 * (k + 1), eye[S.HOLDING])
    assert m2.counters.refused_transitions == 1  # once per run of such reports
    # passing a short state between two points is allowed (LIFTING is 0.28 s on average)
    m3 = StateMachine(use_sensors=False)
    for k in range(3):
        m3.on_label(50 * k, eye[S.SEARCHING])
    for k in range(3, 5):
        m3.on_label(50 * k, eye[S.HOLDING])
    assert m3.state == S.HOLDING and m3.counters.skipped_states == 1 and m3.counters.refused_transitions == 0
    assert [(r.src, r.dst) for r in m3.history][-2:] == [(S.SEARCHING, S.LIFTING), (S.LIFTING, S.HOLDING)]
    # events still mark the lifts: trial_start resets to rest
    m3.on_event("trial_start", 400)
    assert m3.state == S.RETURNING and m3.counters.resets == 1


def test_silent_sensors_fall_back_to_the_label_model_and_say_so(lifts):
    logs = []
    m = StateMachine(log=lambda level, msg: logs.append((level, msg)))
    lift = lifts[2]
    sens = _sensors(lift)
    events = lift_event_samples(lift)
    b = state_boundaries_s(lift.events)
    stop = int(round((b[1] - 0.3) * RATE))  # sensors stop 0.3 s before the first touch
    for s, name in events:
        if s <= stop:
            m.on_event(name, s)
    for i in range(stop):
        m.on_sensor_sample(i, dict(zip(SENSOR_CHANNELS, sens[i])))
    assert m.state == S.SEARCHING
    m.set_sensors_live(False, "no sensor sample for 0.5 s", stop + 250)
    assert m.mode == MODE_LABEL_MODEL
    assert any(level == "warn" and "sensors silent" in msg and "label model alone" in msg for level, msg in logs)
    eye = np.eye(5) * 0.9 + 0.02
    for k in range(3):
        m.on_label(stop + 250 + 50 * k, eye[S.LIFTING])
    assert m.state == S.LIFTING  # the label model moved it
    # sensors come back (after a gap) mid-hold: the machine follows them again, without false refusals
    resume = int(round((b[2] + 0.5) * RATE))
    for i in range(resume, resume + 200):
        m.on_sensor_sample(i, dict(zip(SENSOR_CHANNELS, sens[i])))
    assert m.mode == MODE_SENSORS and m.counters.sensor_gaps == 1
    assert any("sensors back" in msg for _, msg in logs)
    assert m.state == S.HOLDING and m.counters.refused_transitions == 0


def test_bad_inputs_are_named():
    m = StateMachine()
    with pytest.raises(ValueError, match="event must be one of"):
        m.on_event("lights_out", 0)
    with pytest.raises(KeyError, match="lacks channel 'object_height_m'"):
        m.on_sensor_sample(0, {"grip_force_n": 0.0, "load_force_n": 0.0})
    m.on_sensor_sample(5, dict(zip(SENSOR_CHANNELS, (0.0, 0.0, 0.1))))
    with pytest.raises(ValueError, match="not after the last one"):
        m.on_sensor_sample(5, dict(zip(SENSOR_CHANNELS, (0.0, 0.0, 0.1))))
    with pytest.raises(ValueError, match="5 finite values >= 0"):
        m.on_label(10, [0.5, 0.5])
    # a NaN sample is counted and does not move the machine
    m.on_sensor_sample(6, dict(zip(SENSOR_CHANNELS, (np.nan, 0.0, 0.1))))
    assert m.counters.sensor_nan_samples == 1 and m.state == S.RETURNING


def test_a_bounded_history_keeps_the_last_moves_only(lifts):
    """The online copilot's machine runs for hours: keep_history=N holds the last N moves, not all."""
    full, bounded = StateMachine(), StateMachine(keep_history=4)
    offset = 0
    for lift in lifts[:3]:
        _play(full, lift, offset)
        offset = _play(bounded, lift, offset)
    assert len(full.history) > 4
    assert len(bounded.history) == 4
    assert [r.text() for r in bounded.history] == [r.text() for r in full.history[-4:]]
    with pytest.raises(ValueError, match="keep_history"):
        StateMachine(keep_history=0)


def _play_chunked(machine, lift, offset, sensors, rng, gap_at=None):
    """As _play, the sensors in chunks of random length (1-120 samples, cut at events), optionally with
    the samples from ``gap_at`` to ``gap_at + 30`` missing (a gap in the stream). Returns the machine's
    (state, counters) after every chunk."""
    events = lift_event_samples(lift)
    seen = []
    ei, i = 0, 0
    while i < lift.n_samples:
        while ei < len(events) and events[ei][0] <= i:
            machine.on_event(events[ei][1], offset + events[ei][0])
            ei += 1
        stop = lift.n_samples if ei >= len(events) else events[ei][0]
        n = int(min(rng.integers(1, 121), stop - i))
        rows = np.arange(i, i + n)
        if gap_at is not None:
            rows = rows[(rows < gap_at) | (rows >= gap_at + 30)]
        if rows.size and np.all(np.diff(rows) == 1):
            machine.on_sensor_chunk(offset + rows[0], sensors[rows], SENSOR_CHANNELS)
        elif rows.size:  # the chunk straddles the gap: its two sides
            cut = int(np.flatnonzero(np.diff(rows) > 1)[0]) + 1
            for part in (rows[:cut], rows[cut:]):
                machine.on_sensor_chunk(offset + part[0], sensors[part], SENSOR_CHANNELS)
        seen.append((i + n, machine.state, machine.counters.sensor_samples))
        i += n
    return seen


@pytest.mark.parametrize("damage", ["clean", "dropout_nan_and_gap"])
def test_chunks_give_the_same_moves_refusals_and_counts_as_samples_one_by_one(lifts, damage):
    rng = np.random.default_rng(3)
    one, chunked = StateMachine(), StateMachine()
    offset = 0
    for k, lift in enumerate(lifts[:6]):
        sens = _sensors(lift).copy()
        gap_at = None
        if damage != "clean":
            b = state_boundaries_s(lift.events)
            i0 = int(round(0.5 * (b[2] + b[3]) * RATE))
            sens[i0:i0 + 20, 0] = 0.0  # a dropout mid-hold: refused moves
            sens[i0 + 200:i0 + 260, 1] = np.nan  # a stretch of NaN load force
            gap_at = i0 + 400 if k % 2 else None
        events = lift_event_samples(lift)
        ei = 0
        for i in range(lift.n_samples):
            while ei < len(events) and events[ei][0] <= i:
                one.on_event(events[ei][1], offset + events[ei][0])
                ei += 1
            if gap_at is not None and gap_at <= i < gap_at + 30:
                continue
            one.on_sensor_sample(offset + i, dict(zip(SENSOR_CHANNELS, sens[i])))
        _play_chunked(chunked, lift, offset, sens, rng, gap_at)
        offset += lift.n_samples
        assert [(r.sample_index, r.src, r.dst, r.cause) for r in chunked.history] == \
            [(r.sample_index, r.src, r.dst, r.cause) for r in one.history]
        assert [(r.sample_index, r.src, r.dst) for r in chunked.refused] == \
            [(r.sample_index, r.src, r.dst) for r in one.refused]
        assert chunked.counters == one.counters and chunked.state == one.state
        assert chunked.table_height_m == pytest.approx(one.table_height_m, rel=0, abs=0)
    assert len(one.history) >= 6 * 5
    if damage != "clean":
        assert one.counters.refused_transitions > 0 and one.counters.sensor_gaps > 0 \
            and one.counters.sensor_nan_samples > 0
