"""The online copilot (the node's code path) alone, without ROS: windows matched by sample index across a gap,
a restart, NaN samples, frames that do not fit and points of another decoder."""
from __future__ import annotations

import numpy as np
import pytest

from copilot_node.online_copilot import (REASON_FOREIGN_DECODER, REASON_NAN_WINDOW, REASON_OK, REASON_UNMATCHED,
                                         CopilotStream, DecodedPoint)


@pytest.fixture(scope="module")
def cop(bundle):
    return bundle.copilot


def _eeg(cop, n, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 15, (n, len(cop.eeg_channels))) + 40).astype(np.float32)


def _push(core, cop, eeg, first, chunk=10):
    """EEG rows from sample `first` on; for a copilot of an EEG+EMG decoder, the EMG of the same samples
    (one fixed EMG recording, indexed by absolute sample)."""
    factor = int(round(cop.emg_rate_hz / cop.eeg_rate_hz)) if cop.uses_emg else 1
    n = max(3000, first + eeg.shape[0])  # (a longer draw starts with the same rows)
    emg = np.random.default_rng(1).normal(0, 30, (factor * n, len(cop.emg_channels) or 1)).astype(np.float32)
    for a in range(0, eeg.shape[0], chunk):
        if cop.uses_emg:
            b = min(a + chunk, eeg.shape[0])
            core.push_emg(emg[factor * (first + a):factor * (first + b)], factor * (first + a))
        core.push_eeg(eeg[a:a + chunk], first + a, cop.eeg_channels, cop.eeg_rate_hz)


def _point(cop, last, model_id=None):
    return DecodedPoint(last - cop.window + 1, last, np.array([0.0, 0.3, 0.05, -0.02, 0.3, 0.05]),
                        model_id or cop.decoder_id)


def test_a_gap_leaves_the_windows_across_it_unmatched_and_the_stream_goes_on(cop):
    core = CopilotStream(cop, use_sensors=False)
    _push(core, cop, _eeg(cop, 1000), 0)
    _push(core, cop, _eeg(cop, 900, 2), 1100)  # samples 1000..1099 never arrive
    assert core.counters.eeg_gaps == 1 and core.counters.eeg_samples_missing == 100
    across = core.judge(_point(cop, 1199))  # starts before the gap
    assert across.reason == REASON_UNMATCHED and not across.accepted
    after = core.judge(_point(cop, 1100 + cop.window - 1))  # the first window after it
    assert after.reason == REASON_OK and np.isfinite(after.confidence)
    assert core.counters.unmatched_windows == 1 and core.counters.points == 2


def test_a_stream_that_starts_over_resets_the_copilot(cop):
    core = CopilotStream(cop, use_sensors=False)
    _push(core, cop, _eeg(cop, 800), 0)
    assert core.judge(_point(cop, 499)).reason == REASON_OK
    machine = core.machine
    eeg = _eeg(cop, 400, 3)
    _push(core, cop, eeg, 0)  # first_sample goes back to 0
    assert core.counters.stream_restarts >= 1 and core.counters.eeg_gaps == 0
    assert core.machine is not machine  # the state machine starts afresh
    v = core.judge(_point(cop, 299))
    assert v.reason == REASON_OK  # matched against the new stream's samples
    fresh = CopilotStream(cop, use_sensors=False)
    _push(fresh, cop, eeg, 0)
    assert v.confidence == pytest.approx(fresh.judge(_point(cop, 299)).confidence, abs=1e-6)


def test_nan_windows_unmatched_windows_and_foreign_points_are_counted_not_accepted(cop):
    core = CopilotStream(cop, use_sensors=False)
    eeg = _eeg(cop, 1000)
    eeg[600, 3] = np.nan
    _push(core, cop, eeg, 0)
    assert core.judge(_point(cop, 649)).reason == REASON_NAN_WINDOW
    assert core.judge(_point(cop, 5000)).reason == REASON_UNMATCHED  # never received
    short = DecodedPoint(100, 199, np.zeros(6), cop.decoder_id)  # not the copilot's window length
    assert core.judge(short).reason == REASON_UNMATCHED
    assert core.judge(_point(cop, 899, model_id="cnn_attention-000000000000")).reason == REASON_FOREIGN_DECODER
    c = core.counters
    assert (c.nan_windows, c.unmatched_windows, c.foreign_decoder_points, c.accepted) == (1, 2, 1, 0)
    assert c.rejected == c.points == 4


def test_frames_that_do_not_fit_are_refused_and_leave_the_stream_as_it_was(cop):
    logged = []
    core = CopilotStream(cop, use_sensors=False, log=lambda level, msg: logged.append((level, msg)))
    eeg = _eeg(cop, 600)
    _push(core, cop, eeg[:300], 0)
    core.push_eeg(eeg[300:310, :-1], 300, cop.eeg_channels[:-1], cop.eeg_rate_hz)
    core.push_eeg(eeg[300:310], 300, cop.eeg_channels, 512.0)
    assert core.counters.rejected_frames == 2
    assert any(level == "error" and "sampling rate: stream has 512.0 Hz, copilot expects" in m for level, m in logged)
    _push(core, cop, eeg[300:], 300)
    assert core.counters.eeg_gaps == 0
    fresh = CopilotStream(cop, use_sensors=False)
    _push(fresh, cop, eeg, 0)
    assert core.judge(_point(cop, 549)).confidence == pytest.approx(fresh.judge(_point(cop, 549)).confidence, abs=1e-6)


def _lasts(cop, lo, hi):
    """The scheduled windows' last samples in [lo, hi) (the decoder's schedule: (last + 1) % step == 0)."""
    first = lo + (-(lo + 1)) % cop.step
    return list(range(first, hi, cop.step))


def test_windows_prescored_ahead_of_their_points_give_the_same_verdicts(cop):
    eeg = _eeg(cop, 3000, 5)
    plain, ahead = CopilotStream(cop, use_sensors=False), CopilotStream(cop, use_sensors=False)
    lasts = _lasts(cop, cop.window - 1, 3000)
    rng = np.random.default_rng(7)
    ys = rng.normal([0.0, 0.3, 0.05, -0.02, 0.3, 0.05], 0.02, (len(lasts), 6))
    want, got = [], []
    nxt = 0
    for a in range(0, 3000, 10):
        for core in (plain, ahead):
            _push(core, cop, eeg[a:a + 10], a)
        ahead.prescore()
        # the points come a chunk after their window's last sample, as from a decoder
        while nxt < len(lasts) and lasts[nxt] < a:
            pt = DecodedPoint(lasts[nxt] - cop.window + 1, lasts[nxt], ys[nxt], cop.decoder_id)
            want.append(plain.judge(pt))
            got.append(ahead.judge(pt))
            nxt += 1
    assert len(got) == len(lasts) - 1
    # every point after the first found its window already scored (the last window scored has no point
    # yet), and its verdict is the one computed then
    assert ahead.counters.prescored_used == len(got) - 1 and ahead.counters.windows_prescored == len(got)
    assert plain.counters.prescored_used == 0 == plain.counters.windows_prescored
    assert [v.state for v in got] == [v.state for v in want]
    assert [v.classifier_state for v in got] == [v.classifier_state for v in want]
    assert [v.accepted for v in got] == [v.accepted for v in want]
    assert np.allclose([v.confidence for v in got], [v.confidence for v in want], atol=1e-5)
    assert np.allclose(np.stack([v.probabilities for v in got]), np.stack([v.probabilities for v in want]), atol=1e-5)


def test_prescoring_stops_ahead_of_a_decoder_that_stopped_and_restarts_with_the_stream(cop):
    core = CopilotStream(cop, use_sensors=False, max_buffer_s=60.0)
    eeg = _eeg(cop, 12_000, 6)
    _push(core, cop, eeg[:500], 0)
    assert core.prescore() == 0  # no point judged yet: the decoder's schedule is not known
    assert core.judge(_point(cop, 499)).reason == REASON_OK
    _push(core, cop, eeg[500:], 500)  # 23 s of EEG, no point: the decoder stopped
    scored = sum(core.prescore() for _ in range(10))
    assert scored == 64 and len(core._features) == 64  # max_ahead windows past the newest judged point
    _push(core, cop, eeg[:300], 0)  # the stream starts over: what was scored belongs to the old one
    assert len(core._features) == 0 and core.prescore() == 0
    v = core.judge(_point(cop, 299))
    fresh = CopilotStream(cop, use_sensors=False)
    _push(fresh, cop, eeg[:300], 0)
    assert v.confidence == pytest.approx(fresh.judge(_point(cop, 299)).confidence, abs=1e-6)


@pytest.mark.parametrize("runtime", ["onnx", "torchscript"])
def test_prepared_networks_give_the_eager_features_and_confidence(bundle, runtime):
    # what the node runs (runtime:=onnx, the default, or torchscript): the label model's probabilities and
    # the critic's window embedding and confidence as the eager networks give them, for any batch size
    from copilot_node.copilot_checkpoint import load_copilot

    cop = load_copilot(bundle.copilot_path)
    rng = np.random.default_rng(3)
    n = 6
    eeg = rng.normal(0, 15, (n, len(cop.eeg_channels), cop.window)).astype(np.float32)
    emg = rng.normal(0, 30, (n, len(cop.emg_channels), cop.window)).astype(np.float32) if cop.uses_emg else None
    y = np.tile([0.0, 0.3, 0.05, -0.02, 0.3, 0.05], (n, 1))
    states = np.arange(n) % 5
    probs, emb = cop.window_features(eeg, emg)
    conf = cop.confidence(eeg, emg, y, states)
    assert cop.runtime == "eager"
    told = []
    cop.prepare_inference(log=told.append, runtime=runtime)
    assert cop.runtimes == {"label": runtime, "critic": runtime} and told == []
    for k in (1, n):
        p2, e2 = cop.window_features(eeg[:k], None if emg is None else emg[:k])
        np.testing.assert_allclose(p2, probs[:k], rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(e2, emb[:k], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(cop.label_probabilities(eeg, emg), probs, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(cop.confidence(eeg, emg, y, states), conf, rtol=1e-4, atol=1e-6)


def test_a_point_that_comes_after_its_window_left_the_buffer_is_judged_with_its_window(cop):
    """A decoder far behind (a fast replay): every window about to leave a 2 s buffer is scored before it goes,
    and its point, 10 s late, gets the verdict it would have got on time; past max_backlog_s it is unmatched."""
    eeg = _eeg(cop, 6000, 8)
    lasts = _lasts(cop, cop.window - 1, 6000)
    ys = np.random.default_rng(9).normal([0.0, 0.3, 0.05, -0.02, 0.3, 0.05], 0.02, (len(lasts), 6))
    points = [DecodedPoint(last - cop.window + 1, last, ys[i], cop.decoder_id) for i, last in enumerate(lasts)]
    on_time = CopilotStream(cop, use_sensors=False, max_buffer_s=60.0)
    _push(on_time, cop, eeg, 0)
    want = [on_time.judge(pt) for pt in points]
    late, short = (CopilotStream(cop, use_sensors=False, max_buffer_s=2.0, max_backlog_s=s) for s in (3600.0, 4.0))
    for core in (late, short):
        _push(core, cop, eeg[:lasts[0] + 1], 0)
        assert core.judge(points[0]).reason == REASON_OK  # the schedule is known from here on
        _push(core, cop, eeg[lasts[0] + 1:], lasts[0] + 1)  # 11.5 s of EEG before the next point comes
        assert core.ingest.buffered_start > lasts[len(lasts) // 2]  # most windows have left the buffer
    got = [want[0]] + [late.judge(pt) for pt in points[1:]]
    assert late.counters.unmatched_windows == 0 and late.counters.scored_before_eviction > len(lasts) // 2
    assert [v.reason for v in got] == [REASON_OK] * len(points)
    assert [v.state for v in got] == [v.state for v in want]
    assert [v.accepted for v in got] == [v.accepted for v in want]
    assert np.allclose([v.confidence for v in got], [v.confidence for v in want], atol=1e-5)
    # a backlog of 4 s: the windows more than 4 s of signal behind the newest scored one were forgotten
    cut = [short.judge(pt) for pt in points[1:]]
    kept = int(4.0 * cop.eeg_rate_hz) // cop.step
    assert short.counters.backlog_dropped > 0 and short.counters.unmatched_windows == short.counters.backlog_dropped
    assert all(v.reason == REASON_UNMATCHED for v in cut[:short.counters.backlog_dropped])
    assert all(v.reason == REASON_OK for v in cut[short.counters.backlog_dropped:])
    assert len(cut) - short.counters.backlog_dropped >= kept
