"""A source's recent history, to send again to a node that restarted. ROS-free (duck-typed messages).

A node killed mid-run loses what it held (a partly filled window, the points waiting for their EEG) and
what was sent while it was down. A source keeps the frames it published over the last ``hold_s`` of
signal (:class:`FrameHistory`), so when the restarted node is back the runner asks for everything from
the node's last complete window on (``~/resend``, bci_interfaces/Resend) and the source publishes it
again; the subscribers that already have it skip it (:mod:`bci_common.stream_lock`: a frame wholly before
the expected next sample is a resend). What is older than the history is counted as not held.

The decoder keeps its recent estimates the same way (:class:`EstimateHistory`), for a restarted copilot.
"""
from __future__ import annotations

import collections
import time
from typing import Callable

__all__ = ["FrameHistory", "EstimateHistory", "Resent", "fill_resend_response"]


class Resent(tuple):
    """(messages sent again, first EEG sample index sent, EEG samples from the request on not held)."""

    __slots__ = ()

    def __new__(cls, messages: int, first: int, not_held: int):
        return super().__new__(cls, (int(messages), int(first), int(not_held)))

    @property
    def messages(self) -> int:
        return self[0]

    @property
    def first(self) -> int:
        return self[1]

    @property
    def not_held(self) -> int:
        return self[2]


class FrameHistory:
    """The NeuroFrames a source published over the last ``hold_s`` of the EEG stream, in publication order.

    Parameters
    ----------
    eeg_rate_hz : float
        The EEG rate: every stream's frames are placed on the EEG sample clock by their own rate.
    hold_s : float
        Seconds of signal held (at 32 EEG channels, 64 kB per second of EEG).
    """

    def __init__(self, eeg_rate_hz: float, hold_s: float = 30.0):
        if not (eeg_rate_hz > 0 and hold_s > 0):
            raise ValueError(f"eeg_rate_hz and hold_s must be > 0, got {eeg_rate_hz!r}, {hold_s!r}")
        self.eeg_rate_hz, self.hold_s = float(eeg_rate_hz), float(hold_s)
        self._held: collections.deque = collections.deque()  # (stream, first EEG index, end EEG index, msg)
        self.newest = 0

    def add(self, stream: str, msg) -> None:
        """Keep a frame just published (its samples placed on the EEG clock by its rate)."""
        f = self.eeg_rate_hz / float(msg.sampling_rate)
        first = int(int(msg.first_sample) * f)
        end = int(-(-(int(msg.first_sample) + int(msg.n_samples)) * f // 1))
        self._held.append((stream, first, end, msg))
        self.newest = max(self.newest, end)
        horizon = self.newest - int(self.hold_s * self.eeg_rate_hz)
        while self._held and self._held[0][2] <= horizon:
            self._held.popleft()

    def clear(self) -> None:
        """Forget everything (a replay that starts over)."""
        self._held.clear()
        self.newest = 0

    def resend(self, from_sample: int, publish: Callable[[str, object], None]) -> Resent:
        """Publish again (``publish(stream, msg)``, in the original order, ``source_wall_time`` now) every
        frame held whose samples reach `from_sample` (EEG index) or later."""
        from_sample = int(from_sample)
        sent, first = 0, None
        oldest = self._held[0][1] if self._held else self.newest
        for stream, a, b, msg in list(self._held):
            if b <= from_sample:
                continue
            now = time.time_ns()
            msg.source_wall_time.sec, msg.source_wall_time.nanosec = now // 1_000_000_000, now % 1_000_000_000
            publish(stream, msg)
            sent += 1
            first = a if first is None else min(first, a)
        not_held = max(0, min(oldest, self.newest) - from_sample)
        return Resent(sent, from_sample if first is None else max(first, from_sample), not_held)


class EstimateHistory:
    """The last ``max_items`` estimates a decoder published (bci_interfaces/HandEstimate and the paired
    midpoint), to publish again for a restarted copilot."""

    def __init__(self, max_items: int = 600):
        self._held: collections.deque = collections.deque(maxlen=int(max_items))

    def add(self, last_sample: int, *msgs) -> None:
        self._held.append((int(last_sample), msgs))

    def resend(self, after_sample: int, publish: Callable[..., None]) -> Resent:
        """Publish again (``publish(*msgs)``) every estimate held whose window ends after `after_sample`."""
        sent, first = 0, None
        oldest = self._held[0][0] if self._held else None
        for last, msgs in list(self._held):
            if last <= int(after_sample):
                continue
            publish(*msgs)
            sent += 1
            first = last if first is None else first
        not_held = 0 if oldest is None or oldest <= int(after_sample) + 1 else oldest - int(after_sample) - 1
        return Resent(sent, int(after_sample) + 1 if first is None else first, not_held)


def fill_resend_response(response, result) -> str:
    """A ``bci_interfaces/srv/Resend`` response from what :meth:`FrameHistory.resend` did; its message."""
    response.success = result.not_held == 0
    response.resent_from, response.samples_not_held, response.messages_resent = (result.first, result.not_held,
                                                                                 result.messages)
    response.message = (f"{result.messages} frames sent again from EEG sample {result.first}"
                        + (f"; {result.not_held} samples before it no longer held (history_s)" if result.not_held
                           else ""))
    return response.message
