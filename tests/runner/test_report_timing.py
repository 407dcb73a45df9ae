"""The run report sets the decoded points beside the cue-locked template on the same points."""
from __future__ import annotations

import numpy as np
import pytest

from bci_learning.timing_baselines import CueLockedTemplate, EventWarpedTemplate, TimingBaselines, _BinnedMean
from pipeline.report import timing_comparison

RATE = 500.0


def _template(f) -> TimingBaselines:
    t = np.arange(-400, 4000) / RATE
    mean = np.repeat(f(t)[:, None], 6, axis=1)  # index and thumb on one point: the midpoint is f(t) on every axis
    binned = _BinnedMean(RATE, -400, mean, np.full(t.size, 50.0))
    return TimingBaselines(CueLockedTemplate(binned, 50), EventWarpedTemplate(binned, np.zeros(8), 50), np.zeros(6))


def _run(pred_of):
    """Two lifts (LED-on at samples 1000 and 5000), a hand every 50 samples, the truth the template plus a
    per-lift deviation; ``pred_of(true, template)`` gives each decoded point."""
    f = lambda t: np.tanh(2 * t)  # noqa: E731
    led = [1000, 5000]
    events = [{"event": "led_on", "sample": s} for s in led] + [{"event": "trial_start", "sample": 0}]
    rng = np.random.default_rng(0)
    dev = np.cumsum(rng.normal(size=9000)) * 0.01
    true_mid, hands = {}, []
    for s in range(700, 8800):
        lift = 0 if s < led[1] - 400 else 1
        tm = f((s - led[lift]) / RATE)
        true_mid[s] = np.full(3, tm + dev[s])
    for last in range(699, 8600, 50):
        s = last + 100
        lift = 0 if s < led[1] - 400 else 1
        tm = np.full(3, f((s - led[lift]) / RATE))
        hands.append({"last": last, "delay_s": 0.2, "mid": pred_of(true_mid[s], tm)})
    return timing_comparison(hands, true_mid, events, _template(f))


def test_a_decoder_that_follows_the_hand_carries_what_timing_does_not():
    tc = _run(lambda true, tmpl: true)
    assert tc["residual_pcc_mean"] == pytest.approx(1.0)
    assert tc["rmse_ratio_template"] < 0.01
    assert tc["template"]["pcc_mean_axes"] > 0.5 and tc["n_lifts_fitted"] == 50


def test_the_template_itself_carries_nothing_beyond_timing():
    tc = _run(lambda true, tmpl: tmpl)
    assert tc["residual_pcc_mean"] == 0.0 and tc["rmse_ratio_template"] == pytest.approx(1.0)


def test_no_template_or_no_cue_gives_no_comparison():
    assert timing_comparison([], {}, [], None) is None
    assert timing_comparison([{"last": 10, "mid": [0, 0, 0]}], {110: np.zeros(3)}, [], _template(np.tanh)) is None
