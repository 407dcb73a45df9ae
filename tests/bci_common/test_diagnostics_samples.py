"""RecentSamples, what the nodes' latency percentiles on /diagnostics come from: the newest values only,
in order, and numpy's percentiles of them; RunHistogram, the whole run's percentiles beside them; and
DiagnosticsCadence, when a node sends its /diagnostics (after its work on a window, or idle on a timer)."""
from __future__ import annotations

import numpy as np
import pytest

from bci_common.diagnostics import DiagnosticsCadence, RecentSamples, RunHistogram


def test_recent_samples_keep_the_newest_values_and_give_their_percentiles():
    r = RecentSamples(100)
    assert len(r) == 0 and r.percentiles() is None
    for v in range(30):
        r.append(float(v))
    np.testing.assert_array_equal(r.values(), np.arange(30.0))
    assert r.percentiles((50, 99, 100)) == pytest.approx(tuple(np.percentile(np.arange(30.0), [50, 99, 100])))
    for v in range(30, 250):  # past the capacity: the oldest go
        r.append(float(v))
    assert len(r) == 100
    np.testing.assert_array_equal(r.values(), np.arange(150.0, 250.0))
    assert r.percentiles((0, 50, 100)) == pytest.approx((150.0, 199.5, 249.0))
    with pytest.raises(ValueError, match="capacity must be >= 1"):
        RecentSamples(0)


def test_run_histogram_gives_the_whole_runs_percentiles_to_its_resolution():
    rng = np.random.default_rng(3)
    x = rng.lognormal(np.log(0.012), 0.25, 36000)  # an hour of joint-command latencies at 1x, s
    h = RunHistogram()
    assert h.percentiles() is None
    for v in x:
        h.append(v)
    h.append(float("nan"))
    got = h.percentiles((50, 99, 100))
    exact = np.percentile(x, [50, 99, 100])
    assert got[2] == exact[2]  # the maximum is kept exactly
    np.testing.assert_allclose(got[:2], exact[:2], rtol=0.011)
    assert h.n == 36000 and h.non_finite == 1
    with pytest.raises(ValueError, match="low < high"):
        RunHistogram(low=1.0, high=0.5)


def test_recent_samples_with_the_whole_run_keep_what_the_ring_forgot():
    r = RecentSamples(100, whole_run=True)
    for v in range(1, 1001):  # 1..1000 ms; the ring keeps 901..1000
        r.append(v * 1e-3)
    assert r.percentiles((50,))[0] == pytest.approx(0.9505)
    run50, run99, run_max = r.run_percentiles((50, 99, 100))
    assert run50 == pytest.approx(0.5005, rel=0.011) and run99 == pytest.approx(0.990, rel=0.011)
    assert run_max == pytest.approx(1.0)
    assert RecentSamples(10).run_percentiles() is None  # without whole_run: none


def test_diagnostics_cadence_sends_after_work_once_a_period_and_on_the_timer_only_when_idle():
    c = DiagnosticsCadence(1.0)
    # windows every 0.1 s: one message per period, right after a window's work, none from the timer
    sent_work, sent_timer = [], []
    for k in range(1, 31):
        t = 100.0 + 0.1 * k
        if c.after_work(t):
            sent_work.append(round(t, 1))
        if k % 10 == 5 and c.on_timer(t + 0.05):
            sent_timer.append(t)
    assert sent_work == [100.1, 101.1, 102.1] and sent_timer == []
    # the windows stop: the timer takes over once the node has been idle for half a period
    assert not c.on_timer(103.3)  # 0.3 s since the last window
    assert c.on_timer(103.6) and not c.on_timer(103.7)
    assert c.on_timer(104.55)  # a timer a little early (within a tenth of the period) still sends
    with pytest.raises(ValueError, match="must be > 0"):
        DiagnosticsCadence(0)
