"""The task scored: did the simulated robot reach, grasp, lift and replace the object? (no ROS)

A :class:`LiftMonitor` watches one lift of the simulation with physics, fed at the control rate
(:meth:`LiftMonitor.observe`: the tool centre point, the object, the robot's touch, whether that stretch
was simulated), and :meth:`LiftMonitor.finish` gives its :class:`LiftOutcome`:

- **reached**: the tool centre point came within ``reach_distance_m`` of the grasp point on the object
  (where the tool centre point is when the hand holds it);
- **grasped**: both fingers in contact with the object and the grip force (mean normal force of the two
  fingers, :mod:`mujoco_sim_node.touch`) at ``grip_force_n`` or more, for ``grasp_hold_s``;
- **lifted**: grasped, with the object ``lift_height_m`` or more above its home, for ``lift_hold_s``;
- **dropped**: after being grasped, the grasp was lost (a finger off the object or the grip force under
  ``release_force_n``) while the object was more than ``drop_height_m`` above the table;
- **replaced**: after the lift, the object back on the table (within ``replace_height_m`` of its home
  height, upright) within ``replace_distance_m`` of its home, then released there (no longer held: a
  finger off it or the grip force under ``release_force_n``), without a drop.

Each has its time (s since the lift's LED-on) and, where the participant's recorded events are given
(:func:`recorded_event_times`), the difference to the recorded event (first digit touch, both digits
touching, lift-off, replace, both released). The tool centre point's path length (m) and RMS jerk
(m/s^3, third differences of the control-rate samples) are over the lift. A lift whose stretch was not
all simulated with physics (the node places the arm on its path where the replay outruns the physics)
is marked ``simulated = False`` and its outcomes are "not simulated".
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .touch import TouchSample

#: Outcomes scored per lift, in order.
OUTCOMES = ("reached", "grasped", "lifted", "replaced", "dropped")
#: Recorded event (bci_data.dataset.LiftEvents attribute) each outcome's time is compared with.
RECORDED_EVENT_OF = {"reached": "first_digit_touch_s", "grasped": "both_digit_touch_s", "lifted": "lift_off_s",
                     "replaced": "replace_s", "released": "both_released_s"}


@dataclass
class TaskThresholds:
    """Thresholds of the task outcome (see the module docstring); the defaults are the node's and the
    evaluator's.

    Attributes
    ----------
    reach_distance_m : float
        Tool centre point to grasp point, m.
    grip_force_n : float
        Grip force (mean of the fingers' normal forces) of a grasp, N.
    grasp_hold_s : float
        How long a grasp must last, s.
    lift_height_m : float
        Object above its home, m.
    lift_hold_s : float
        How long the lifted object must stay up (grasped), s.
    drop_height_m : float
        A grasp lost with the object higher than this above the table is a drop, m.
    replace_height_m : float
        The object is on the table when within this of its home height, m.
    replace_distance_m : float
        ... and within this of its home horizontally, m.
    release_force_n : float
        Grip force under which the object is released, N.
    """

    reach_distance_m: float = 0.03
    grip_force_n: float = 1.0
    grasp_hold_s: float = 0.05
    lift_height_m: float = 0.015
    lift_hold_s: float = 0.5
    drop_height_m: float = 0.01
    replace_height_m: float = 0.005
    replace_distance_m: float = 0.03
    release_force_n: float = 0.2

    def validate(self) -> "TaskThresholds":
        for name, v in asdict(self).items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TaskThresholds.{name} must be a finite number >= 0, got {v!r}")
        if self.release_force_n >= self.grip_force_n:
            raise ValueError(f"release_force_n ({self.release_force_n} N) must be below grip_force_n "
                             f"({self.grip_force_n} N)")
        return self


#: Node parameters (name -> (default, description)) of the thresholds, for the node's PARAMS.
THRESHOLD_PARAMS = {
    "task_reach_distance_m": (TaskThresholds.reach_distance_m, "m, reached: tool centre point within this of the "
                              "grasp point on the object"),
    "task_grip_force_n": (TaskThresholds.grip_force_n, "N, grasped: both fingers on the object with a grip force "
                          "(mean finger normal force) of at least this"),
    "task_grasp_hold_s": (TaskThresholds.grasp_hold_s, "s, grasped: for at least this long"),
    "task_lift_height_m": (TaskThresholds.lift_height_m, "m, lifted: grasped object at least this above its home"),
    "task_lift_hold_s": (TaskThresholds.lift_hold_s, "s, lifted: for at least this long"),
    "task_drop_height_m": (TaskThresholds.drop_height_m, "m, dropped: grasp lost with the object higher than this"),
    "task_replace_height_m": (TaskThresholds.replace_height_m, "m, replaced: object within this of its home height"),
    "task_replace_distance_m": (TaskThresholds.replace_distance_m, "m, replaced: object within this of its home "
                                "horizontally"),
    "task_release_force_n": (TaskThresholds.release_force_n, "N, released (and a grasp lost): grip force under "
                             "this, or a finger off the object"),
}


def thresholds_from_params(values: Mapping[str, float]) -> TaskThresholds:
    """TaskThresholds from the node's ``task_*`` parameter values."""
    return TaskThresholds(**{k[len("task_"):]: float(values[k]) for k in THRESHOLD_PARAMS}).validate()


def recorded_event_times(events) -> dict[str, float]:
    """The participant's event times (s since LED-on) that the outcomes' times are compared with.

    Parameters
    ----------
    events : bci_data.dataset.LiftEvents or mapping of its fields

    Returns
    -------
    dict
        outcome name -> s since LED-on (NaN where not recorded).
    """
    ev = events.as_dict() if hasattr(events, "as_dict") else dict(events)
    led = float(ev.get("led_on_s", math.nan))
    return {k: float(ev.get(name, math.nan)) - led for k, name in RECORDED_EVENT_OF.items()}


@dataclass
class LiftOutcome:
    """The task outcome of one lift (see the module docstring); times in s since the lift's LED-on."""

    key: tuple = ()
    source: str = ""
    simulated: bool = True
    physics_fraction: float = 1.0
    reached: bool = False
    grasped: bool = False
    lifted: bool = False
    replaced: bool = False
    dropped: bool = False
    times_s: dict = field(default_factory=dict)  # outcome (and 'released') -> s since LED-on
    recorded_s: dict = field(default_factory=dict)  # the participant's events, s since LED-on
    delay_s: dict = field(default_factory=dict)  # times_s - recorded_s
    path_length_m: float = math.nan
    jerk_rms_m_s3: float = math.nan
    max_height_m: float = math.nan
    max_grip_force_n: float = 0.0
    closest_approach_m: float = math.nan  # smallest distance of the tool centre point to the grasp point, m
    physics_step_ms: float = math.nan  # wall time of one physics step (the evaluator's measurement), ms
    accepted_fraction: float = math.nan  # with the copilot gating in lockstep: share of points that moved the arm

    def flag(self, name: str):
        """An outcome as True/False, or None when the lift was not simulated."""
        return bool(getattr(self, name)) if self.simulated else None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["key"] = list(self.key)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> "LiftOutcome":
        d = dict(d)
        d["key"] = tuple(d.get("key", ()))
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


class LiftMonitor:
    """Watches one lift (see the module docstring).

    Parameters
    ----------
    thresholds : TaskThresholds
    grasp_offset_m : array-like (3,)
        Grasp point relative to the object's centre, m (``scene.grasp_offset_m``).
    home_m : array-like (3,)
        The object's centre at home, m.
    led_on_s : float
        Simulation time of the lift's LED-on, s (times are given from it); NaN until known (set the
        attribute when it is: the node learns it from /trial/events), else 2 s after the first tick.
    key : tuple, source : str
        What the lift is and what drove the arm (carried into the outcome).
    """

    def __init__(self, thresholds: TaskThresholds, grasp_offset_m, home_m, led_on_s: float, *, key: tuple = (),
                 source: str = ""):
        self.th = thresholds.validate()
        self.grasp_offset_m = np.asarray(grasp_offset_m, float).reshape(3)
        self.home_m = np.asarray(home_m, float).reshape(3)
        self.led_on_s = float(led_on_s)
        self.key, self.source = tuple(key), str(source)
        self._t: list[float] = []
        self._tcp: list[np.ndarray] = []
        self._physics_s = self._placed_s = 0.0
        self.times: dict[str, float] = {}
        self._grasp_since = self._lift_since = None
        self._max_h, self._max_gf = -math.inf, 0.0
        self._closest = math.inf

    def observe(self, t_s: float, tcp_m, object_m, touch: TouchSample, physics_s: float, placed_s: float = 0.0) -> None:
        """One control tick: the state at simulation time ``t_s`` after a stretch of ``physics_s`` (s)
        simulated with physics and ``placed_s`` (s) where the arm was placed on its path."""
        th, t = self.th, float(t_s)
        tcp, obj = np.asarray(tcp_m, float), np.asarray(object_m, float)
        self._physics_s += float(physics_s)
        self._placed_s += float(placed_s)
        if self._t and t <= self._t[-1]:
            return  # no time passed (a tick while the clock holds): nothing new
        self._t.append(t)
        self._tcp.append(tcp.copy())
        h = float(touch.object_height_m)
        self._max_h, self._max_gf = max(self._max_h, h), max(self._max_gf, float(touch.grip_force_n))
        first = self.times.setdefault
        dist = float(np.linalg.norm(tcp - (obj + self.grasp_offset_m)))
        self._closest = min(self._closest, dist)
        if dist <= th.reach_distance_m:
            first("reached", t)
        holding = touch.both_fingers and touch.grip_force_n >= th.grip_force_n
        self._grasp_since = (self._grasp_since if self._grasp_since is not None else t) if holding else None
        if holding and t - self._grasp_since >= th.grasp_hold_s - 1e-9:
            first("grasped", self._grasp_since)
        up = holding and h >= th.lift_height_m
        self._lift_since = (self._lift_since if self._lift_since is not None else t) if up else None
        if up and t - self._lift_since >= th.lift_hold_s - 1e-9:
            first("lifted", self._lift_since)
        # not held: a finger off the object, or the grip under the release level
        lost = not touch.both_fingers or touch.grip_force_n < th.release_force_n
        if "grasped" in self.times and "replaced" not in self.times and "dropped" not in self.times:
            if lost and h > th.drop_height_m:
                first("dropped", t)
        if "lifted" in self.times and "dropped" not in self.times and "released" not in self.times:
            on_table = (abs(h) <= th.replace_height_m
                        and np.linalg.norm(obj[:2] - self.home_m[:2]) <= th.replace_distance_m)
            if on_table:
                first("replaced_on_table", t)
                if lost:
                    first("released", t)
                    first("replaced", self.times["replaced_on_table"])
            elif "replaced_on_table" in self.times and not lost:
                del self.times["replaced_on_table"]  # lifted again before it was let go

    def finish(self, recorded_events=None) -> LiftOutcome:
        """The lift's outcome.

        Parameters
        ----------
        recorded_events : bci_data.dataset.LiftEvents or mapping, optional
            The participant's events of this lift (window time), for the delays.
        """
        total = self._physics_s + self._placed_s
        frac = self._physics_s / total if total > 0 else math.nan
        led = self.led_on_s if math.isfinite(self.led_on_s) else (self._t[0] + 2.0 if self._t else 0.0)
        rel = {k: v - led for k, v in self.times.items() if k != "replaced_on_table"}
        rec = recorded_event_times(recorded_events) if recorded_events is not None else {}
        delay = {k: rel[k] - rec[k] for k in rel if k in rec and math.isfinite(rec[k])}
        length, jerk = path_figures(np.asarray(self._t), np.asarray(self._tcp).reshape(-1, 3))
        return LiftOutcome(key=self.key, source=self.source, simulated=bool(total > 0 and frac >= 0.999),
                           physics_fraction=frac, reached="reached" in rel, grasped="grasped" in rel,
                           lifted="lifted" in rel, replaced="replaced" in rel, dropped="dropped" in rel,
                           times_s=rel, recorded_s=rec, delay_s=delay, path_length_m=length, jerk_rms_m_s3=jerk,
                           max_height_m=self._max_h if math.isfinite(self._max_h) else math.nan,
                           max_grip_force_n=self._max_gf,
                           closest_approach_m=self._closest if math.isfinite(self._closest) else math.nan)


def path_figures(t_s: np.ndarray, p_m: np.ndarray) -> tuple[float, float]:
    """Path length (m) and RMS jerk (m/s^3, third differences over the samples' median spacing)."""
    if len(t_s) < 2:
        return math.nan, math.nan
    length = float(np.sum(np.linalg.norm(np.diff(p_m, axis=0), axis=1)))
    if len(t_s) < 5:
        return length, math.nan
    dt = float(np.median(np.diff(t_s)))
    j = np.diff(p_m, n=3, axis=0) / dt ** 3
    return length, float(np.sqrt(np.mean(np.sum(j ** 2, axis=1))))


# ---------------------------------------------------------------------------------------------------
# Rates over lifts
# ---------------------------------------------------------------------------------------------------
def outcome_rates(outcomes: Sequence[LiftOutcome], *, n_boot: int = 2000, seed: int = 0) -> dict:
    """Rate of each outcome over the simulated lifts, with a 95 % bootstrap interval over lifts.

    Returns
    -------
    dict
        ``n_lifts``, ``n_simulated``, and per outcome ``{rate, lo, hi}`` (NaN without simulated lifts);
        ``median_delay_s`` per outcome over the lifts that reached it.
    """
    sim = [o for o in outcomes if o.simulated]
    out = {"n_lifts": len(outcomes), "n_simulated": len(sim)}
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(sim), size=(n_boot, len(sim))) if sim else None
    for name in OUTCOMES:
        x = np.array([bool(getattr(o, name)) for o in sim], float)
        if not len(x):
            out[name] = {"rate": math.nan, "lo": math.nan, "hi": math.nan}
            continue
        boots = x[idx].mean(axis=1)
        out[name] = {"rate": float(x.mean()), "lo": float(np.percentile(boots, 2.5)),
                     "hi": float(np.percentile(boots, 97.5))}
    out["median_delay_s"] = {k: (float(np.median(v)) if v else math.nan) for k, v in
                             ((k, [o.delay_s[k] for o in sim if k in o.delay_s]) for k in RECORDED_EVENT_OF)}
    return out


def format_rates_table(rates_by_source: Mapping[str, dict]) -> str:
    """A plain-text table: one row per source, each outcome's rate with its 95 % interval."""
    head = f"{'source':<22} {'lifts':>5} " + " ".join(f"{n:>17}" for n in OUTCOMES)
    lines = [head, "-" * len(head)]
    for src, r in rates_by_source.items():
        cells = []
        for n in OUTCOMES:
            v = r.get(n, {})
            rate = v.get("rate", math.nan)
            cells.append(f"{'not simulated':>17}" if not math.isfinite(rate) else
                         f"{rate * 100:5.0f}% [{v['lo'] * 100:3.0f}-{v['hi'] * 100:3.0f}]".rjust(17))
        n = f"{r.get('n_simulated', 0)}/{r.get('n_lifts', 0)}"
        lines.append(f"{src:<22} {n:>5} " + " ".join(cells))
    return "\n".join(lines)


def format_lift_rows(outcomes: Sequence[LiftOutcome]) -> str:
    """A plain-text table: one row per lift (outcomes as y/n, '-' where not simulated, times s since LED-on)."""
    head = (f"{'source':<22} {'lift':<10} " + " ".join(f"{n[:7]:>7}" for n in OUTCOMES)
            + f" {'t_grasp':>7} {'d_grasp':>7} {'t_lift':>6} {'d_lift':>6} {'path_m':>6} {'closest_cm':>10}")
    lines = [head, "-" * len(head)]
    for o in outcomes:
        flags = " ".join(f"{'-' if o.flag(n) is None else ('y' if o.flag(n) else 'n'):>7}" for n in OUTCOMES)
        f = lambda d, k, w: f"{d[k]:{w}.2f}" if k in d else " " * (w - 1) + "-"  # noqa: E731
        lines.append(f"{o.source:<22} {'/'.join(str(k) for k in o.key):<10} {flags} {f(o.times_s, 'grasped', 7)} "
                     f"{f(o.delay_s, 'grasped', 7)} {f(o.times_s, 'lifted', 6)} {f(o.delay_s, 'lifted', 6)} "
                     f"{o.path_length_m:6.2f} {100 * o.closest_approach_m:10.1f}")
    return "\n".join(lines)
