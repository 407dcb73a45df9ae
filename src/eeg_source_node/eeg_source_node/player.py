"""The replay's player: plays a :class:`~eeg_source_node.replay_plan.ReplayPlan` on its own thread, paced
by a :class:`~eeg_source_node.pacing.PlayerClock`, with start, stop, pause and resume (ROS-free).

The player owns the streaming state (what is playing, where the sample counters stand, why it
stopped); whoever runs it gives it callables for what it cannot know:

* ``publish(step)``: send one step's chunks and events (the node turns them into messages);
* ``wait_ready()``: block until streaming may start (the node waits for its subscribers);
* ``wait_acked(timeout_s)``: as fast as possible (speed 0), block until what was sent is acknowledged,
  every ``ack_every`` steps (None: never);
* ``on_pass_start(passes_started)``: just before a pass of the plan starts (the node anchors its stamps);
* ``on_done(state)``: after a pass of the plan ends (``state`` is 'done' or 'stopped');
* ``on_exit()``: when the thread ends for good (done with ``exit_when_done``, or failed);
* ``on_error(message)``: the thread failed (the message names the exception);
* ``chunk_samples(speed)``: the EEG samples of the next step at the current speed (None: the plan's
  fixed ``chunk_samples``); asked just before each step is cut, so after :meth:`set_speed` the next
  step has the new speed's size (the replay node's rule is ``replay_plan.scaled_chunk_samples``).

A stop followed by a start plays the plan again from its beginning, the sample counters continuing
(``next_sample``), as an amplifier that is restarted keeps counting.
"""
from __future__ import annotations

import threading
from typing import Callable

from eeg_source_node.pacing import PlayerClock

__all__ = ["Player"]


class Player:
    """Plays ``plan`` on a thread; see the module docstring.

    Parameters
    ----------
    plan : ReplayPlan
    speed : float
        Speed factor (validated by the caller with ``pacing.validate_speed``); 0 = as fast as possible.
    publish : callable(step)
    start_paused : bool
        Wait for :meth:`start` (or :meth:`set_paused` false) before streaming.
    exit_when_done : bool
        End the thread after the first pass (or stop); otherwise wait for another :meth:`start`.
    wait_ready, wait_acked, on_pass_start, on_done, on_exit, on_error, log : callables, optional
    ack_every : int
        Steps between acknowledgement waits at speed 0.
    chunk_samples : callable(speed) -> int, optional
        EEG samples of the next step at ``speed`` (None = the plan's fixed chunk).
    """

    def __init__(self, plan, *, speed: float, publish: Callable, start_paused: bool = False,
                 exit_when_done: bool = True, wait_ready: Callable | None = None,
                 wait_acked: Callable | None = None, on_done: Callable | None = None,
                 on_exit: Callable | None = None, on_error: Callable | None = None, log: Callable | None = None,
                 on_pass_start: Callable | None = None, ack_every: int = 100,
                 chunk_samples: Callable | None = None):
        self.plan = plan
        self._chunk_samples = chunk_samples
        self._publish = publish
        self._wait_ready = wait_ready
        self._wait_acked = wait_acked
        self._on_done = on_done
        self._on_pass_start = on_pass_start
        self._on_exit = on_exit
        self._on_error = on_error
        self._log = log or (lambda msg: None)
        self.exit_when_done = bool(exit_when_done)
        self.ack_every = max(1, int(ack_every))
        self._cond = threading.Condition()
        self._wake = threading.Event()  # interrupts a pacing sleep
        self._paused = bool(start_paused)
        self._stop_requested = False
        self._start_requested = not start_paused
        self._playing = False
        self.shutdown = False
        self.state = "ready"
        self.clock = PlayerClock(speed, sleep=self._interruptible_sleep)
        self.next_sample = {"eeg": 0, "emg": 0}
        self.passes_started = 0
        self.done = False
        self.failed = False
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ control (any thread)
    def run_in_thread(self) -> None:
        """Start the player's thread."""
        self._thread = threading.Thread(target=self._loop, name="replay", daemon=True)
        self._thread.start()

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested

    def start(self) -> tuple[bool, str]:
        """Start, or resume a paused replay; (success, message)."""
        with self._cond:
            if self.shutdown or (self.done and self.exit_when_done):
                result = (False, "the replay has finished")
            elif self._playing and not self._paused:
                result = (False, "already streaming")
            elif self._playing:
                self._paused = False
                result = (True, "resumed")
            else:
                self._start_requested, self._paused = True, False
                result = (True, "started")
            self._cond.notify_all()
        self._wake.set()
        return result

    def stop(self) -> tuple[bool, str]:
        """Stop streaming (a later :meth:`start` plays again, the counters continuing)."""
        with self._cond:
            if self._playing:
                self._stop_requested = True
                message = "stopping"
            else:
                self._start_requested = False
                message = "not streaming"
            self._cond.notify_all()
        self._wake.set()
        return True, message

    def set_paused(self, paused: bool) -> None:
        """Pause (True) or resume (False); resuming a replay that waits for a start starts it."""
        with self._cond:
            self._paused = bool(paused)
            if not paused and not self._playing:
                self._start_requested = True
            self._cond.notify_all()
        self._wake.set()

    def set_speed(self, speed: float) -> None:
        """Change the speed factor while playing (validated by the caller)."""
        with self._cond:
            self.clock.set_speed(speed)
        self._wake.set()

    def close(self, timeout_s: float = 5.0) -> None:
        """End the thread (from another thread)."""
        with self._cond:
            self.shutdown = True
            self._cond.notify_all()
        self._wake.set()
        t = self._thread
        if t is not None and t.is_alive() and threading.current_thread() is not t:
            t.join(timeout=timeout_s)

    # ------------------------------------------------------------------ the thread
    def _interruptible_sleep(self, seconds: float) -> bool:
        """Sleep for `seconds`; True when woken early by a control call."""
        return self._wake.wait(seconds)

    def _loop(self) -> None:
        try:
            if self._wait_ready is not None:
                self.state = "waiting for subscribers"
                self._wait_ready()
            self.state = "ready"
            while not self.shutdown:
                with self._cond:
                    self.state = "waiting for ~/start" if not self._start_requested else self.state
                    while not self._start_requested and not self.shutdown:
                        self._cond.wait(0.5)
                    if self.shutdown:
                        return
                    self._start_requested = False
                    self._stop_requested = False
                    self._playing = True
                try:
                    stopped = self.play_once()
                finally:
                    with self._cond:
                        self._playing = False
                self.state = "stopped" if stopped else "done"
                self.done = True
                if self._on_done is not None:
                    self._on_done(self.state)
                if self.exit_when_done or self.shutdown:
                    break
                self._log(f"replay {self.state}; ~/start plays it again")
        except Exception as e:
            if self.shutdown:
                return  # shutting down: whoever publishes may be gone, nothing failed
            self.failed = True
            if self._on_error is not None:
                self._on_error(f"replay failed: {type(e).__name__}: {e}")
        finally:
            if self.exit_when_done or self.failed:
                self.shutdown = True
                if self._on_exit is not None:
                    self._on_exit()

    def play_once(self) -> bool:
        """Publish the plan once (all its repeats); True when stopped early."""
        self.passes_started += 1
        if self._on_pass_start is not None:
            self._on_pass_start(self.passes_started)
        start_eeg = self.next_sample["eeg"]
        # replay time continues across ~/start; the clock anchors the next chunk to now
        self.clock.start(start_eeg / self.plan.eeg_rate_hz)
        self.state = "streaming"
        since_ack = 0
        sizing = {}
        if self._chunk_samples is not None:  # the step's size follows the speed at the time it is cut
            sizing["chunk_samples"] = lambda: self._chunk_samples(self.clock.speed)
        for step in self.plan.iter_steps(dict(self.next_sample), **sizing):
            while True:  # wait until this chunk is due, honouring pause and stop
                with self._cond:
                    if self._stop_requested or self.shutdown:
                        return True
                    if self._paused:
                        self.state = "paused"
                        self.clock.pause()
                        while self._paused and not (self._stop_requested or self.shutdown):
                            self._cond.wait(0.5)
                        self.clock.resume()
                        self.state = "streaming"
                        continue
                    self._wake.clear()
                lateness = self.clock.wait_until(step.end_time_s)
                if lateness is not None:
                    break
            self._publish(step)
            self.next_sample["eeg"] = step.eeg_first_sample + step.eeg_n_samples
            if "emg" in step.chunks:
                c = step.chunks["emg"]
                self.next_sample["emg"] = c.first_sample + c.n_samples
            if self.clock.speed == 0.0 and self._wait_acked is not None:
                since_ack += 1
                if since_ack >= self.ack_every:
                    since_ack = 0
                    self._wait_acked(None)
        return False
