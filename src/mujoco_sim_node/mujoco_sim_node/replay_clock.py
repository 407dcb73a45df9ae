"""The replay's clock as the simulator follows it (``clock:=replay``).

The replay publishes its time on /clock once per chunk (every 20 ms of signal at 1x, larger chunks at high
speed). :class:`FollowedClock` turns those messages into a clock the simulator can read at any moment:

- between two messages (and for ``run_on_s`` of wall time after the last) it runs on at the replay's
  measured speed (over at least a quarter of ``speed_window_s`` of messages; 1 before that), so the physics advances smoothly
  rather than in chunk-sized jumps, and the last targets
  of a replay are carried out after its last message;
- it never goes backwards: a message behind the run-on estimate (the replay paused, or ran a little late)
  holds it where it is until the replay's time passes it;
- a message more than ``restart_s`` of replay time before the last one received is a new replay (a
  restart): the clock starts afresh from it, and the caller sees its time go backwards once.

Time is in nanoseconds, replay time on the replay's own timeline, wall time from ``time.monotonic_ns``.
No ROS here: the node feeds it /clock messages.
"""
from __future__ import annotations

import collections

__all__ = ["FollowedClock"]


class FollowedClock:
    """Replay time from the /clock messages, run on between them at the replay's speed.

    Parameters
    ----------
    run_on_s : float
        Wall seconds the clock runs on past the last message before it holds (the end of a replay, a pause).
    speed_window_s : float
        Wall seconds of messages the speed is measured over.
    restart_s : float
        A message this many replay seconds before the last one received is taken as a new replay.
    """

    def __init__(self, run_on_s: float = 3.0, speed_window_s: float = 1.0, restart_s: float = 1.0):
        if run_on_s < 0 or speed_window_s <= 0 or restart_s <= 0:
            raise ValueError(f"FollowedClock needs run_on_s >= 0, speed_window_s > 0 and restart_s > 0; got "
                             f"{run_on_s}, {speed_window_s}, {restart_s}")
        self.run_on_ns = int(run_on_s * 1e9)
        self.window_ns = int(speed_window_s * 1e9)
        self.restart_ns = int(restart_s * 1e9)
        self.restarts = 0
        self.messages = 0
        self._reset()

    def _reset(self) -> None:
        self._msgs: collections.deque[tuple[int, int]] = collections.deque()  # (wall_ns, clock_ns)
        self._last_out: int | None = None
        self.speed = 1.0

    def on_clock(self, clock_ns: int, wall_ns: int) -> None:
        """A /clock message with replay time ``clock_ns``, received at wall time ``wall_ns``."""
        clock_ns, wall_ns = int(clock_ns), int(wall_ns)
        self.messages += 1
        if self._msgs and clock_ns < self._msgs[-1][1] - self.restart_ns:
            self.restarts += 1
            self._reset()
        if self._msgs and clock_ns < self._msgs[-1][1]:
            return  # a little behind the last (reordered): the last stands
        self._msgs.append((wall_ns, clock_ns))
        while len(self._msgs) > 2 and wall_ns - self._msgs[1][0] >= self.window_ns:
            self._msgs.popleft()
        (w0, c0), (w1, c1) = self._msgs[0], self._msgs[-1]
        # measured over a quarter of the window at least: messages taken in a burst (a subscriber busy at
        # start-up reads the first few within a millisecond) would give a speed of thousands
        if w1 - w0 >= self.window_ns // 4 and c1 > c0:
            self.speed = (c1 - c0) / (w1 - w0)

    @property
    def started(self) -> bool:
        """Whether a message has come (the clock reads 0 before)."""
        return bool(self._msgs)

    def now_ns(self, wall_ns: int) -> int:
        """Replay time now (0 before the first message)."""
        if not self._msgs:
            return 0
        w1, c1 = self._msgs[-1]
        run = min(max(int(wall_ns) - w1, 0), self.run_on_ns)
        t = c1 + int(self.speed * run)
        if self._last_out is not None and t < self._last_out:
            t = self._last_out
        self._last_out = t
        return t
