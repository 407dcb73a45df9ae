"""The node's task scoring and touch stream, ROS-free: lifts from the trial events, the touch on the EEG's
sample clock.

:class:`TaskTracker` sits beside a running :class:`~mujoco_sim_node.simulation.PandaSimulation`:

- **sample clock**: a trial event at EEG sample ``i`` stamped ``T`` (ns, the replay's clock) gives the
  clock of sample 0, ``origin = T - i / rate``; with the simulation's time origin on the same clock
  (``t0``: the clock time of simulation time 0) sample ``k`` lies at simulation time
  ``z + k / rate``, ``z = (origin - t0) * 1e-9``. The robot's touch is recorded on that grid
  (:meth:`PandaSimulation.enable_touch_stream`): so ``first_sample`` of ``robot/touch`` counts EEG samples
  as ``/sensors/grasp``'s does, and its stamp is ``origin + first_sample / rate``, as the replay stamps
  its streams;
- **lifts**: ``trial_start`` opens a :class:`~mujoco_sim_node.task_outcome.LiftMonitor`, ``led_on`` sets its
  cue (and puts the object back home unless a finger touches it), ``trial_end`` closes it into a
  :class:`~mujoco_sim_node.task_outcome.LiftOutcome`. Events are applied when the simulation reaches
  their time (the replay publishes them ahead of the arm).
"""
from __future__ import annotations

import collections
import math

from .simulation import PandaSimulation
from .task_outcome import LiftMonitor, LiftOutcome, TaskThresholds, outcome_rates

#: Lifts kept (their outcomes on /diagnostics): a run of the whole dataset stays bounded.
MAX_LIFTS_KEPT = 2000


class TaskTracker:
    """See the module docstring.

    Parameters
    ----------
    sim : PandaSimulation
    thresholds : TaskThresholds
    rate_hz : float
        The EEG's sample rate (the events' sample indices), Hz.
    score : bool
        Score lifts.
    touch : bool
        Record the touch stream.
    reset_object_at_cue : bool
    source : str
        What drives the arm (named in the outcomes).
    """

    def __init__(self, sim: PandaSimulation, thresholds: TaskThresholds, *, rate_hz: float = 500.0, score: bool = True,
                 touch: bool = True, reset_object_at_cue: bool = True, source: str = ""):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0 (Hz), got {rate_hz!r}")
        self.sim, self.th = sim, thresholds.validate()
        self.rate_hz = float(rate_hz)
        self.score, self.touch, self.reset_at_cue = bool(score), bool(touch), bool(reset_object_at_cue)
        self.source = str(source)
        self.origin_ns: int | None = None  # replay clock of EEG sample 0
        self.sample_zero_s: float | None = None  # simulation time of EEG sample 0
        self._events: collections.deque = collections.deque()  # (sim time, name, key), in order
        self.monitor: LiftMonitor | None = None
        self.outcomes: collections.deque[LiftOutcome] = collections.deque(maxlen=MAX_LIFTS_KEPT)
        self.recorded_events: dict = {}  # key -> LiftEvents (window time), when the node has the dataset
        self.counters = collections.Counter(lifts_scored=0, lifts_not_simulated=0, objects_reset=0,
                                            lifts_unfinished=0, touch_samples=0, sample_clock_changes=0)

    # --- clock ----------------------------------------------------------------------------------
    def on_sample_clock(self, stamp_ns: int, sample_index: int, t0_ns: int | None) -> None:
        """A trial event's stamp and sample index: (re)derive the sample clock; ``t0_ns`` is the clock time
        of simulation time 0 (None before the simulation has a clock)."""
        origin = int(stamp_ns) - int(round(int(sample_index) * 1e9 / self.rate_hz))
        if self.origin_ns is None or abs(origin - self.origin_ns) > 0.5e9 / self.rate_hz:
            if self.origin_ns is not None:
                self.counters["sample_clock_changes"] += 1
            self.origin_ns = origin
            self.sample_zero_s = None
        self.rebase(t0_ns)

    def rebase(self, t0_ns: int | None) -> None:
        """The simulation's time origin on the clock (set, or moved by a clock reset): the touch grid follows."""
        if self.origin_ns is None or t0_ns is None:
            return
        z = (self.origin_ns - int(t0_ns)) * 1e-9
        if self.sample_zero_s is not None and abs(z - self.sample_zero_s) < 0.5 / self.rate_hz:
            return
        self.sample_zero_s = z
        if self.touch:
            k0 = max(0, math.ceil((self.sim.time_s - z) * self.rate_hz - 1e-6))
            self.sim.enable_touch_stream(1.0 / self.rate_hz, z + k0 / self.rate_hz, k0)

    def stamp_ns_of_sample(self, k: int) -> int:
        """The replay-clock stamp (ns) of EEG sample ``k``."""
        return int(self.origin_ns + round(int(k) * 1e9 / self.rate_hz))

    def take_touch(self) -> list:
        """[(first_sample, stamp_ns, (n, 3) array)] recorded since the last call."""
        if not self.touch or self.origin_ns is None:
            return []
        out = [(k, self.stamp_ns_of_sample(k), a) for k, a in self.sim.take_touch_samples()]
        self.counters["touch_samples"] += sum(len(a) for _, _, a in out)
        return out

    # --- lifts ----------------------------------------------------------------------------------
    def on_event(self, name: str, sim_time_s: float, key: tuple = ()) -> None:
        """A trial event at simulation time ``sim_time_s`` (applied once the simulation gets there)."""
        self._events.append((float(sim_time_s), str(name), tuple(key)))

    def after_tick(self, physics_s: float, placed_s: float) -> list[LiftOutcome]:
        """After a control tick that stepped ``physics_s`` and placed ``placed_s`` of simulated time: apply
        the events now due, observe the open lift; returns the lifts closed."""
        closed = []
        now = self.sim.time_s
        while self._events and self._events[0][0] <= now + 1e-9:
            _, name, key = self._events.popleft()
            done = self._apply(name, key)
            if done is not None:
                closed.append(done)
        if self.monitor is not None:
            s = self.sim
            self.monitor.observe(now, s.ee_position_m, s.object_position_m, s.touch.read(s.data), physics_s, placed_s)
        return closed

    def _apply(self, name: str, key: tuple) -> LiftOutcome | None:
        if not self.score and name != "led_on":
            return None
        closed = None
        if name == "trial_start":
            if self.monitor is not None:  # no trial_end came: scored as far as it went
                self.counters["lifts_unfinished"] += 1
                closed = self._close()
            sc = self.sim.scene
            self.monitor = LiftMonitor(self.th, sc.grasp_offset_m, sc.object_home_m, math.nan, key=key,
                                       source=self.source)
        elif name == "led_on":
            if self.monitor is not None:
                self.monitor.led_on_s = self.sim.time_s
            if self.reset_at_cue:
                t = self.sim.touch.read(self.sim.data)
                if t.left_contact_n <= 0.0 and t.right_contact_n <= 0.0:
                    self.sim.reset_object()
                    self.counters["objects_reset"] += 1
        elif name == "trial_end" and self.monitor is not None:
            closed = self._close()
        return closed

    def _close(self) -> LiftOutcome:
        mon, self.monitor = self.monitor, None
        out = mon.finish(self.recorded_events.get(mon.key))
        self.outcomes.append(out)
        self.counters["lifts_scored"] += 1
        self.counters["lifts_not_simulated"] += int(not out.simulated)
        return out

    def diagnostics(self) -> dict:
        """``task_*`` keys for /diagnostics: counts, rates over the simulated lifts, the last lift and
        every lift's outcome as compact JSON (``task_lifts``: [p, s, l, simulated, reached, grasped, lifted,
        replaced, dropped, t_grasp_s, t_lift_s, physics_fraction, grasp_delay_s, lift_delay_s]: times since
        LED-on, delays against the participant's both-digit touch and lift-off where the node has them)."""
        import json

        d = {f"task_{k}": v for k, v in self.counters.items()}
        outs = list(self.outcomes)
        if outs:
            r = outcome_rates(outs, n_boot=200)
            for name in ("reached", "grasped", "lifted", "replaced", "dropped"):
                d[f"task_{name}_rate"] = r[name]["rate"]
            last = outs[-1]
            d["task_last_lift"] = "/".join(str(k) for k in last.key)
            d["task_last_outcome"] = (" ".join(n for n in ("reached", "grasped", "lifted", "replaced", "dropped")
                                               if getattr(last, n)) or "none") if last.simulated else "not simulated"
            rows = [[*o.key, int(o.simulated), *(int(getattr(o, n)) for n in
                                                  ("reached", "grasped", "lifted", "replaced", "dropped")),
                     round(o.times_s.get("grasped", math.nan), 3), round(o.times_s.get("lifted", math.nan), 3),
                     round(o.physics_fraction, 4), round(o.delay_s.get("grasped", math.nan), 3),
                     round(o.delay_s.get("lifted", math.nan), 3)] for o in outs]
            d["task_lifts"] = json.dumps(rows, allow_nan=True).replace("NaN", "null")
        d["task_source"] = self.source
        return d
