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


def test_diagnostics_cadence_sends_once_a_period_in_the_quiet_time_between_windows():
    c = DiagnosticsCadence(1.0, quiet_s=0.03)
    # windows every 0.1 s (work at k * 0.1), a frame every 0.02 s: a message at the first quiet frame
    # once a period has passed, never within 30 ms of the node's work
    sent, frames = [], []
    for k in range(0, 1500):
        t = 100.0 + 0.02 * k
        if k % 5 == 0:
            c.work(t)
        elif c.due(t):
            sent.append(t)
            frames.append(k % 5)
    assert len(sent) == 30
    gaps = np.diff(sent)
    assert gaps.min() >= 0.98 and gaps.max() <= 1.101
    assert set(frames) <= {2, 3, 4}  # 40 ms or more after the window's work, never the frame after it
    # a node that is never quiet still sends, every 1.5 periods
    busy = DiagnosticsCadence(1.0)
    sent = []
    for k in range(400):
        t = 200.0 + 0.01 * k
        busy.work(t)
        if busy.due(t):
            sent.append(t)
    assert len(sent) == 3 and np.allclose(np.diff(sent), 1.5, atol=0.011)
    # an idle node (a timer): a period apart, a timer a little early still sends
    idle = DiagnosticsCadence(1.0)
    assert idle.due(300.0) and not idle.due(300.5) and idle.due(300.99) and not idle.due(301.5)
    with pytest.raises(ValueError, match="must be > 0"):
        DiagnosticsCadence(0)
