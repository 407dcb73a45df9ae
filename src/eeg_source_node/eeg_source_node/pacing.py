"""The replay's clock: publishes chunks at the pace of the recording, without drift (ROS-free).

A recording is replayed at a speed factor (1 = real time, 10 = ten times faster, 0.5 = half speed):
the chunk that ends at replay time ``t`` (seconds since the stream began) is due at the wall time
``anchor_wall_s + (t - anchor_replay_s) / speed``. The target is computed from the anchor for every
chunk, never by adding up sleeps, so errors cannot accumulate (this is how MNE-LSL's player keeps its
own target clock). Each sleep is shortened by an estimate of how late the operating system wakes the
thread up, learnt from the previous wake-ups; so chunks leave on time on average instead of a fraction
of a millisecond late every time. A chunk that is late (the process was descheduled) is published at
once: the stream catches up and no sample is dropped.

Speed 0 means as fast as possible: :meth:`PlayerClock.wait_until` never sleeps; the caller bounds
what is in flight by other means (the replay node waits for its subscribers' acknowledgements).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["PlayerClock", "LatenessStats", "validate_speed"]


def validate_speed(speed: float) -> float:
    """Check a speed factor: a finite number >= 0 (0 = as fast as possible).

    Parameters
    ----------
    speed : float
        Replay speed factor (1 = real time).

    Returns
    -------
    float
        The speed as a float.

    Raises
    ------
    ValueError
        When ``speed`` is negative, NaN or infinite.
    """
    try:
        speed = float(speed)
    except (TypeError, ValueError):
        raise ValueError(f"speed must be a number >= 0 (0 = as fast as possible), got {speed!r}") from None
    if not math.isfinite(speed) or speed < 0:
        raise ValueError(f"speed must be a finite number >= 0 (0 = as fast as possible), got {speed!r}")
    return speed


@dataclass
class LatenessStats:
    """Running statistics of how late chunks left, in seconds (negative = early).

    Attributes
    ----------
    n_chunks : int
        Number of paced chunks measured.
    mean_s, worst_s, last_s : float
        Mean, largest and most recent lateness, s.
    """

    n_chunks: int = 0
    sum_s: float = 0.0
    sum_abs_s: float = 0.0
    worst_s: float = -math.inf
    last_s: float = 0.0
    history_s: list = field(default_factory=list)
    keep_history: bool = False

    def add(self, lateness_s: float) -> None:
        """Record the lateness of one chunk (s)."""
        self.n_chunks += 1
        self.sum_s += lateness_s
        self.sum_abs_s += abs(lateness_s)
        self.worst_s = max(self.worst_s, lateness_s)
        self.last_s = lateness_s
        if self.keep_history:
            self.history_s.append(lateness_s)

    @property
    def mean_s(self) -> float:
        """Mean lateness, s (0 before any chunk)."""
        return self.sum_s / self.n_chunks if self.n_chunks else 0.0

    @property
    def mean_abs_s(self) -> float:
        """Mean absolute lateness, s (0 before any chunk)."""
        return self.sum_abs_s / self.n_chunks if self.n_chunks else 0.0

    def as_dict(self) -> dict:
        """The statistics in milliseconds, for diagnostics and reports."""
        return {"paced_chunks": self.n_chunks,
                "lateness_mean_ms": 1e3 * self.mean_s,
                "lateness_mean_abs_ms": 1e3 * self.mean_abs_s,
                "lateness_worst_ms": 1e3 * self.worst_s if self.n_chunks else 0.0,
                "lateness_last_ms": 1e3 * self.last_s}


class PlayerClock:
    """Maps replay time to wall time at a speed factor and sleeps until each chunk is due.

    Parameters
    ----------
    speed : float
        Speed factor: 1 = real time, 10 = ten times faster, 0 = as fast as possible (no sleeping).
    clock : callable
        Monotonic clock returning seconds (default :func:`time.monotonic`); injectable for tests.
    sleep : callable
        Sleeps for the given number of seconds (default :func:`time.sleep`); injectable for tests, or
        an interruptible wait such as ``threading.Event().wait``: a sleep that returns ``True`` was
        interrupted, and :meth:`wait_until` then returns ``None`` without publishing being due.
    correction_gain : float
        Fraction (0..1] of each measured oversleep folded into the wake-up correction (an exponential
        average; 1 = use the last wake-up's lateness as it is).
    max_correction_s : float
        Upper bound of the wake-up correction, s, and of each oversleep it learns from: a thread that
        was descheduled for long is not a sleep that overshoots, and must not teach the clock to wake
        early (a chunk leaves at most this much before it is due).
    keep_history : bool
        Keep every chunk's lateness in :attr:`stats` ``.history_s`` (for benchmarks).

    Notes
    -----
    Lateness of a chunk = wall time at which :meth:`wait_until` returned minus the chunk's target.
    """

    def __init__(self, speed: float = 1.0, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], object] = time.sleep, correction_gain: float = 0.1,
                 max_correction_s: float = 0.002, keep_history: bool = False):
        self._speed = validate_speed(speed)
        if not callable(clock) or not callable(sleep):
            raise TypeError("clock and sleep must be callables")
        if not 0.0 < float(correction_gain) <= 1.0:
            raise ValueError(f"correction_gain must be in (0, 1], got {correction_gain!r}")
        if not float(max_correction_s) >= 0.0:
            raise ValueError(f"max_correction_s must be >= 0, got {max_correction_s!r}")
        self._clock = clock
        self._sleep = sleep
        self._gain = float(correction_gain)
        self._max_correction_s = float(max_correction_s)
        self._correction_s = 0.0
        self._anchor_wall_s: float | None = None
        self._anchor_replay_s = 0.0
        self._paused_at_wall_s: float | None = None
        self._last_replay_s = 0.0
        self.stats = LatenessStats(keep_history=keep_history)

    # ------------------------------------------------------------------ state
    @property
    def speed(self) -> float:
        """The speed factor (0 = as fast as possible)."""
        return self._speed

    @property
    def started(self) -> bool:
        """True once :meth:`start` was called."""
        return self._anchor_wall_s is not None

    @property
    def paused(self) -> bool:
        """True between :meth:`pause` and :meth:`resume`."""
        return self._paused_at_wall_s is not None

    @property
    def correction_s(self) -> float:
        """The current wake-up correction: how much earlier than the target each sleep ends, s."""
        return self._correction_s

    def start(self, replay_time_s: float = 0.0) -> None:
        """Anchor the clock: replay time ``replay_time_s`` (s) is now.

        Parameters
        ----------
        replay_time_s : float
            Replay time at the anchor, s since the stream began.
        """
        self._anchor_wall_s = self._clock()
        self._anchor_replay_s = float(replay_time_s)
        self._last_replay_s = float(replay_time_s)
        self._paused_at_wall_s = None

    def target_wall_s(self, replay_time_s: float) -> float:
        """Wall time (s, on ``clock``) at which replay time ``replay_time_s`` is due.

        Raises
        ------
        RuntimeError
            Before :meth:`start`, or at speed 0 (nothing is ever due).
        """
        if self._anchor_wall_s is None:
            raise RuntimeError("PlayerClock.start() must be called first")
        if self._speed == 0.0:
            raise RuntimeError("at speed 0 (as fast as possible) no chunk has a target time")
        return self._anchor_wall_s + (float(replay_time_s) - self._anchor_replay_s) / self._speed

    def set_speed(self, speed: float) -> None:
        """Change the speed factor from the last chunk on, without a jump in replay time."""
        speed = validate_speed(speed)
        if self.started:
            self._anchor_wall_s = self._clock()
            self._anchor_replay_s = self._last_replay_s
        self._speed = speed

    def pause(self) -> None:
        """Stop the replay clock; :meth:`resume` continues where it stopped."""
        if self._paused_at_wall_s is None:
            self._paused_at_wall_s = self._clock()

    def resume(self) -> None:
        """Continue after :meth:`pause`: the time spent paused is not made up for."""
        if self._paused_at_wall_s is None:
            return
        paused_for_s = self._clock() - self._paused_at_wall_s
        self._paused_at_wall_s = None
        if self._anchor_wall_s is not None:
            self._anchor_wall_s += paused_for_s

    # ------------------------------------------------------------------ pacing
    def wait_until(self, replay_time_s: float) -> float | None:
        """Sleep until replay time ``replay_time_s`` is due, then return how late it was (s).

        At speed 0 it returns 0.0 at once. A chunk already late is not slept for (the stream
        catches up). Raises RuntimeError while paused (the caller waits for :meth:`resume`).
        Returns ``None`` when the sleep was interrupted (``sleep`` returned ``True``): the chunk is
        not due yet and the caller decides what to do (stop, pause, or wait again).

        Parameters
        ----------
        replay_time_s : float
            Replay time (s since the stream began) at which the next chunk is due: the time just
            after its last sample.

        Returns
        -------
        float or None
            Lateness, s: wall time on return minus the target (negative when early); ``None`` when
            interrupted.
        """
        if self._anchor_wall_s is None:
            self.start(0.0)
        if self._paused_at_wall_s is not None:
            raise RuntimeError("PlayerClock is paused; call resume() first")
        replay_time_s = float(replay_time_s)
        self._last_replay_s = replay_time_s
        if self._speed == 0.0:
            return 0.0
        target = self.target_wall_s(replay_time_s)
        now = self._clock()
        request_s = target - now - self._correction_s
        if request_s > 0.0:
            interrupted = self._sleep(request_s) is True
            woke = self._clock()
            if interrupted:
                return None
            # learn from this wake-up: how much later than asked the thread came back
            oversleep_s = min(max((woke - now) - request_s, 0.0), self._max_correction_s)
            self._correction_s += self._gain * (oversleep_s - self._correction_s)
            self._correction_s = min(max(self._correction_s, 0.0), self._max_correction_s)
        else:
            woke = now
        lateness_s = woke - target
        self.stats.add(lateness_s)
        return lateness_s
