"""RecentSamples, what the nodes' latency percentiles on /diagnostics come from: the newest values only,
in order, and numpy's percentiles of them."""
from __future__ import annotations

import numpy as np
import pytest

from bci_common.diagnostics import RecentSamples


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
