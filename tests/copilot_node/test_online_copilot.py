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
    emg = np.random.default_rng(1).normal(0, 30, (factor * 3000, len(cop.emg_channels) or 1)).astype(np.float32)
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
