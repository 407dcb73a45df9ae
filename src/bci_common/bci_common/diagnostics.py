"""diagnostic_msgs/DiagnosticArray of a node's counters, the samples its percentiles come from, and when
to publish them."""
from __future__ import annotations

import math
import time
from typing import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["diagnostic_array", "DiagnosticsCadence", "RecentSamples", "RunHistogram"]


class RunHistogram:
    """Every value of a run, in logarithmic bins of ``resolution`` relative width: percentiles over a whole
    run (an hour's soak is 36,000 windows) at a fixed cost, to within ``resolution`` of the exact ones.

    Positive values from ``low`` to ``high`` are binned; smaller ones count in the first bin, larger in
    the last (the maximum is kept exactly, as are the number of values and the non-finite ones, which
    are not binned).
    """

    def __init__(self, low: float = 1e-5, high: float = 1e3, resolution: float = 0.01):
        if not (0 < low < high) or not (0 < resolution < 1):
            raise ValueError(f"need 0 < low < high and 0 < resolution < 1, got {low}, {high}, {resolution}")
        self._low, self._log_step = float(low), math.log1p(resolution)
        self._counts = np.zeros(int(math.ceil(math.log(high / low) / self._log_step)) + 1, np.int64)
        self.n = 0
        self.non_finite = 0
        self.max = float("-inf")

    def append(self, value: float) -> None:
        v = float(value)
        if not math.isfinite(v):
            self.non_finite += 1
            return
        k = int(math.log(v / self._low) / self._log_step) if v > self._low else 0
        self._counts[min(k, self._counts.shape[0] - 1)] += 1
        self.n += 1
        if v > self.max:
            self.max = v

    def percentiles(self, qs=(50, 99, 100)) -> tuple[float, ...] | None:
        """The percentiles ``qs`` of every finite value appended (100 is the exact maximum; the others are
        the geometric centres of their bins), or None before the first."""
        if not self.n:
            return None
        cum = np.cumsum(self._counts)
        out = []
        for q in qs:
            if q >= 100:
                out.append(self.max)
                continue
            k = int(np.searchsorted(cum, max(1.0, q / 100.0 * self.n), side="left"))
            out.append(min(self.max, self._low * math.exp((k + 0.5) * self._log_step)))
        return tuple(out)


class DiagnosticsCadence:
    """When a node sends its /diagnostics: once a period, in the graph's quiet time between windows.

    The node calls :meth:`work` when it finishes its part of a window (a decoded estimate, a verdict, a
    joint command) and :meth:`due` at moments that are on no window's path (a frame that completed no
    window, a control tick, its diagnostics timer); a message is due once a period has passed and the
    node's last work is ``quiet_s`` behind it, when the nodes after it on the path are done with that
    window too. At 1 Hz on a timer of its own a node built its message while a window passed about one
    time in a hundred (its p99), and right after its own work while the next node worked on the window.
    A node that never gets quiet (a fast replay) still sends one every ``1.5`` periods. Times are
    ``time.monotonic()`` seconds.
    """

    def __init__(self, period_s: float, quiet_s: float = 0.03):
        if not float(period_s) > 0:
            raise ValueError(f"diagnostics period must be > 0 s, got {period_s!r}")
        self.period_s = float(period_s)
        self.quiet_s = float(quiet_s)
        self._last_publish = -math.inf
        self._last_work = -math.inf

    def work(self, now: float | None = None) -> None:
        """The node just finished its part of a window."""
        self._last_work = time.monotonic() if now is None else now

    def due(self, now: float | None = None) -> bool:
        """True when a message is due now (the caller sends it): a period since the last one (less 2 %,
        for a timer that fires early) and the node quiet, or one and a half periods in any case."""
        now = time.monotonic() if now is None else now
        if self._last_publish == -math.inf:  # the first look: one is due, at the first quiet moment
            self._last_publish = now - self.period_s
        since = now - self._last_publish
        if since < 0.98 * self.period_s:
            return False
        if now - self._last_work >= self.quiet_s or since >= 1.5 * self.period_s:
            self._last_publish = now
            return True
        return False


class RecentSamples:
    """The newest ``capacity`` values of a measurement (a latency per window), for percentiles.

    A preallocated float64 ring: appending costs the same however many are held, and a summary is one
    partial sort of the array, with no conversion of Python floats (percentiles of a deque of 20,000
    took a node's executor some 5 ms on each diagnostics tick, in which its messages waited).
    """

    def __init__(self, capacity: int, whole_run: bool = False):
        if int(capacity) < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity!r}")
        self._a = np.empty(int(capacity), np.float64)
        self._n = 0  # values appended in all
        #: with ``whole_run``: every value since the start, binned (:class:`RunHistogram`), for
        #: percentiles over the whole run (:meth:`run_percentiles`) beside those of the newest values
        self.run = RunHistogram() if whole_run else None

    def append(self, value: float) -> None:
        self._a[self._n % self._a.shape[0]] = value
        self._n += 1
        if self.run is not None:
            self.run.append(value)

    def run_percentiles(self, qs=(50, 99, 100)) -> tuple[float, ...] | None:
        """Percentiles over every value appended since the start (needs ``whole_run``), or None."""
        return None if self.run is None else self.run.percentiles(qs)

    def __len__(self) -> int:
        return min(self._n, self._a.shape[0])

    def values(self) -> np.ndarray:
        """The values held (oldest first)."""
        n, cap = self._n, self._a.shape[0]
        if n <= cap:
            return self._a[:n].copy()
        k = n % cap
        return np.concatenate([self._a[k:], self._a[:k]])

    def percentiles(self, qs=(50, 99, 100)) -> tuple[float, ...] | None:
        """The percentiles ``qs`` of the values held (100 is the maximum), or None when there are none."""
        n = len(self)
        if not n:
            return None
        return tuple(float(v) for v in np.percentile(self._a[:n], qs))


def diagnostic_array(node, name: str, values: Mapping[str, object], *, level=DiagnosticStatus.OK,
                     message: str = "ok", hardware_id: str = "") -> DiagnosticArray:
    """A DiagnosticArray with one status named `name` holding `values` as key/value strings."""
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus()
    # DiagnosticStatus.level is a byte: OK, WARN, ERROR, STALE are b'\x00'..b'\x03'
    st.level = level if isinstance(level, bytes) else bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id or name
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
