"""diagnostic_msgs/DiagnosticArray of a node's counters, and the recent samples its percentiles come from."""
from __future__ import annotations

from typing import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["diagnostic_array", "RecentSamples"]


class RecentSamples:
    """The newest ``capacity`` values of a measurement (a latency per window), for percentiles.

    A preallocated float64 ring: appending costs the same however many are held, and a summary is one
    partial sort of the array, with no conversion of Python floats (percentiles of a deque of 20,000
    took a node's executor some 5 ms on each diagnostics tick, in which its messages waited).
    """

    def __init__(self, capacity: int):
        if int(capacity) < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity!r}")
        self._a = np.empty(int(capacity), np.float64)
        self._n = 0  # values appended in all

    def append(self, value: float) -> None:
        self._a[self._n % self._a.shape[0]] = value
        self._n += 1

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
