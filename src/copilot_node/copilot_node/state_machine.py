"""The copilot's state machine: it follows the knowledge graph, driven by sensors, events or the label model.

Inputs arrive in sample order (EEG sample index at 500 Hz, shared by /eeg/raw, /sensors/grasp and
/trial/events):

* ``on_event(name, sample_index)``: a task event (trial_start, led_on, led_off, trial_end);
* ``on_sensor_sample(sample_index, values)`` / ``on_sensor_chunk``: grip force (N), load force (N) and
  object height (m);
* ``on_label(sample_index, probabilities)``: the label model's state probabilities for one decoded point.

Two modes:

* **sensors** (``use_sensors=True`` and the sensors are live): after each sensor sample or event, the
  allowed moves out of the current state are checked in the graph's order, and the first whose evidence
  holds is taken (several in one step when the next one's evidence holds already). When the evidence of
  a move *into* another state becomes true (a rising edge) while the graph has no move from the current
  state to that state, the move is refused, counted and logged.
* **label_model** (sensors off, or silent: ``set_sensors_live(False)``): the machine follows the label
  model alone, through the graph taken as a hidden Markov model: a causal forward filter whose
  transitions are the allowed moves (a state is left with probability ``1 - exp(-dt / mean
  duration)`` between two points ``dt`` apart; the durations are the graph's) and whose evidence is the
  classifier's state probabilities (trained class-balanced, so they serve as likelihoods). The
  machine's state is the most probable state of the filter; it moves along allowed moves only. A
  state the classifier reports with ``min_probability`` or more while the filter's prior gives it
  less than ``unreachable_below`` (the graph makes it unreachable from where the machine is) is an
  impossible move: refused and counted, once per run of such reports.

In both modes the graph's reset event (trial_start: a new lift) returns the machine to its reset state (RETURNING: at rest) from
any state. ROS-free.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np

from .knowledge_graph import Evidence, KnowledgeGraph, Transition, load_knowledge_graph
from .states import N_STATES, STATE_NAMES

__all__ = ["StateMachine", "MoveRecord", "MODE_SENSORS", "MODE_LABEL_MODEL"]

MODE_SENSORS = "sensors"
MODE_LABEL_MODEL = "label_model"


@dataclass(frozen=True)
class MoveRecord:
    """One move of the machine (taken or refused).

    Attributes
    ----------
    sample_index : int
        EEG sample index (500 Hz) at which it happened.
    src, dst : int
        From and to state ids.
    cause : str
        The evidence names that drove it, 'label_model', or the reset event.
    """

    sample_index: int
    src: int
    dst: int
    cause: str

    def text(self) -> str:
        return f"{STATE_NAMES[self.src]} -> {STATE_NAMES[self.dst]} at sample {self.sample_index} ({self.cause})"


class _SensorFact:
    """Debounced state of one sensor evidence."""

    __slots__ = ("ev", "n_required", "run", "slope_n", "history", "holds")

    def __init__(self, ev: Evidence, rate_hz: float):
        self.ev = ev
        self.n_required = max(1, int(math.ceil(ev.min_duration_s * rate_hz - 1e-9)))
        self.slope_n = max(1, int(round(ev.slope_window_s * rate_hz)))
        self.history: collections.deque = collections.deque(maxlen=self.slope_n + 1)
        self.run = 0
        self.holds = False

    def reset(self) -> None:
        self.history.clear()
        self.run = 0
        self.holds = False


@dataclass
class _Counters:
    transitions: int = 0
    refused_transitions: int = 0
    resets: int = 0
    label_moves: int = 0
    skipped_states: int = 0
    sensor_samples: int = 0
    sensor_nan_samples: int = 0
    sensor_gaps: int = 0
    events: int = 0
    mode_switches: int = 0


class StateMachine:
    """Motion-state machine following a knowledge graph.

    Parameters
    ----------
    graph : KnowledgeGraph, optional
        Default: the packaged graph.
    rate_hz : float
        Sample rate of the sample indices (Hz; the EEG rate, 500).
    use_sensors : bool
        False: follow the label model alone from the start.
    log : callable(level: str, message: str), optional
        Receives 'info' / 'warn' messages (moves refused, mode changes, resets).
    keep_history : bool or int
        Keep every move and refusal in ``history`` / ``refused`` (lists of MoveRecord); an int N keeps
        the last N of each (deques: a machine that runs for hours holds bounded memory).
    """

    def __init__(self, graph: KnowledgeGraph | None = None, *, rate_hz: float = 500.0, use_sensors: bool = True,
                 log: Callable[[str, str], None] | None = None, keep_history: bool | int = True):
        if graph is None:
            graph = load_knowledge_graph()
        if not isinstance(graph, KnowledgeGraph):
            raise TypeError(f"graph must be a KnowledgeGraph, got {type(graph).__name__}")
        if not (isinstance(rate_hz, (int, float)) and rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0 (Hz), got {rate_hz!r}")
        self.graph = graph
        self.rate_hz = float(rate_hz)
        self.use_sensors = bool(use_sensors)
        self._log = log or (lambda level, msg: None)
        self.keep_history = bool(keep_history)
        self.counters = _Counters()
        if keep_history is True or keep_history is False:
            self.history: list[MoveRecord] | collections.deque = []
            self.refused: list[MoveRecord] | collections.deque = []
        else:
            if int(keep_history) < 1:
                raise ValueError(f"keep_history must be True, False or a count >= 1, got {keep_history!r}")
            self.history = collections.deque(maxlen=int(keep_history))
            self.refused = collections.deque(maxlen=int(keep_history))
        self._sensor_facts = {n: _SensorFact(e, self.rate_hz) for n, e in graph.evidence.items() if e.is_sensor}
        self._event_facts = {n: e for n, e in graph.evidence.items() if not e.is_sensor}
        self._sensor_channels = graph.sensor_channels()
        self._succ = [[t.dst for t in graph.transitions_from(i)] for i in range(N_STATES)]
        self._rate_per_s = 1.0 / np.asarray(graph.state_mean_duration_s, np.float64)
        self._transitions: dict[float, np.ndarray] = {}
        self._evidence_exponent = float(graph.label_evidence_exponent)
        self._table_alpha = min(1.0, 1.0 / (graph.table_time_constant_s * self.rate_hz))
        # samples every sensor fact needs after a (re)start before its value means something
        self._warmup_samples = max([max(f.n_required, f.slope_n + 1) for f in self._sensor_facts.values()] or [0])
        self.reset_all()

    # ------------------------------------------------------------------ state
    def reset_all(self) -> None:
        """Back to the initial state with no evidence, no table estimate and live sensors (counters kept)."""
        self.state = self.graph.initial_state
        self.sensors_live = True
        self.table_height_m: float | None = None
        self.last_sensor_sample: int | None = None
        self.last_sample: int = -1
        self._latched = {n: False for n in self._event_facts}
        self._pulses: set[str] = set()
        for f in self._sensor_facts.values():
            f.reset()
        self._prev_cond: dict[tuple[int, int], bool] | None = None
        self._since_restart = 0
        self._belief = np.eye(N_STATES)[self.state]
        self._last_label_sample: int | None = None
        self._refusing: int | None = None
        self.classifier_state: int | None = None

    @property
    def mode(self) -> str:
        """'sensors' when sensors drive the machine now, else 'label_model'."""
        return MODE_SENSORS if (self.use_sensors and self.sensors_live) else MODE_LABEL_MODEL

    @property
    def state_name(self) -> str:
        return STATE_NAMES[self.state]

    def facts(self) -> dict[str, bool]:
        """Which evidence holds now."""
        out = {n: f.holds for n, f in self._sensor_facts.items()}
        for n, e in self._event_facts.items():
            out[n] = self._event_holds(n, e)
        return out

    def counters_dict(self) -> dict[str, int]:
        return dict(self.counters.__dict__)

    # ------------------------------------------------------------------ mode
    def set_sensors_live(self, live: bool, reason: str = "", sample_index: int | None = None) -> None:
        """Tell the machine whether the sensors are live; silent sensors switch it to the label model."""
        live = bool(live)
        if live == self.sensors_live:
            return
        self.sensors_live = live
        where = f" at sample {sample_index}" if sample_index is not None else ""
        if self.use_sensors:
            self.counters.mode_switches += 1
            if live:
                self._log("info", f"sensors back{where}: the state machine follows the sensors again"
                          + (f" ({reason})" if reason else ""))
            else:
                self._log("warn", f"sensors silent{where}: the state machine follows the label model alone"
                          + (f" ({reason})" if reason else ""))
        if live:
            # evidence starts afresh: no rising edge is counted from the first new sample
            for f in self._sensor_facts.values():
                f.reset()
            self._prev_cond = None
            self._since_restart = 0

    # ------------------------------------------------------------------ inputs
    def on_event(self, name: str, sample_index: int) -> None:
        """A task event at a sample index (events at a sample are applied before that sample's sensors)."""
        if name not in self.graph.events:
            raise ValueError(f"event must be one of {list(self.graph.events)}, got {name!r}")
        sample_index = int(sample_index)
        self.counters.events += 1
        self.last_sample = max(self.last_sample, sample_index)
        for n, e in self._event_facts.items():
            if name in e.events:
                if e.pulse:
                    self._pulses.add(n)
                else:
                    self._latched[n] = True
            elif e.until == name:
                self._latched[n] = False
        if self.mode == MODE_SENSORS:
            self._step(sample_index)
        self._pulses.clear()
        if name == self.graph.reset_event and self.state != self.graph.reset_to:
            rec = MoveRecord(sample_index, self.state, self.graph.reset_to, name)
            self.counters.resets += 1
            if not self.graph.allowed(self.state, self.graph.reset_to):
                self._log("warn", f"new lift while {STATE_NAMES[self.state]}: reset to "
                          f"{STATE_NAMES[self.graph.reset_to]} at sample {sample_index}")
            self._move(rec, count=False)
        if name == self.graph.reset_event:
            self._belief = np.eye(N_STATES)[self.state]
            self._refusing = None
        if self._prev_cond is not None:
            self._prev_cond = self._conditions()

    def on_sensor_sample(self, sample_index: int, values: Mapping[str, float]) -> None:
        """One sensor sample: ``values`` maps channel name (grip_force_n, ...) to its value (N, m)."""
        sample_index = int(sample_index)
        if self.last_sensor_sample is not None and sample_index != self.last_sensor_sample + 1:
            if sample_index <= self.last_sensor_sample:
                raise ValueError(f"sensor sample {sample_index} is not after the last one "
                                 f"({self.last_sensor_sample}): samples must arrive in order")
            self.counters.sensor_gaps += 1
            for f in self._sensor_facts.values():
                f.reset()
            self._prev_cond = None
            self._since_restart = 0
        self.last_sensor_sample = sample_index
        self.last_sample = max(self.last_sample, sample_index)
        self.counters.sensor_samples += 1
        self._since_restart += 1
        if not self.sensors_live:
            self.set_sensors_live(True, "sensor samples arrive", sample_index)
        finite = True
        for n, f in self._sensor_facts.items():
            v = values.get(f.ev.sensor)
            if v is None:
                raise KeyError(f"sensor sample lacks channel {f.ev.sensor!r} (evidence {n!r}); "
                               f"got {sorted(values)}")
            v = float(v)
            if not math.isfinite(v):
                finite = False
                continue
            self._update_fact(f, v)
        if not finite:
            self.counters.sensor_nan_samples += 1
        h = values.get("object_height_m")
        if h is not None and math.isfinite(float(h)) and self.state in self.graph.table_learn_in:
            h = float(h)
            self.table_height_m = h if self.table_height_m is None else (
                self.table_height_m + self._table_alpha * (h - self.table_height_m))
        if self.mode == MODE_SENSORS:
            self._step(sample_index)

    def on_sensor_chunk(self, first_sample: int, data: np.ndarray, channel_names: Sequence[str]) -> None:
        """A chunk of sensor samples (n x channels) starting at ``first_sample``.

        The same as :meth:`on_sensor_sample` for each row in turn (same moves, refusals, counters), with
        the per-sample work cut to the evidence updates: a sample that changes no sensor fact, after a
        step that left no allowed move holding, cannot move or refuse anything, so the step is skipped.
        """
        data = np.asarray(data, dtype=np.float64)
        names = list(channel_names)
        if data.ndim != 2 or data.shape[1] != len(names):
            raise ValueError(f"sensor data has shape {data.shape}, expected (n_samples, {len(names)}) "
                             f"for channels {names}")
        missing = [c for c in self._sensor_channels if c not in names]
        if missing:
            raise KeyError(f"sensor chunk lacks channels {missing}; it has {names}")
        n = data.shape[0]
        if n == 0:
            return
        first = int(first_sample)
        cols = {c: names.index(c) for c in set(self._sensor_channels) | ({"object_height_m"} & set(names))}
        rows = data.tolist()
        # the first sample the general way: order, gaps, sensors coming back, a step from whatever the
        # events or the label model left
        self.on_sensor_sample(first, {c: rows[0][j] for c, j in cols.items()})
        facts = [(f, cols[f.ev.sensor]) for f in self._sensor_facts.values()]
        hcol = cols.get("object_height_m")
        learn = self.graph.table_learn_in
        counters = self.counters
        isfinite = math.isfinite
        update = self._update_fact
        settled = self._settled()
        for i in range(1, n):
            row = rows[i]
            idx = first + i
            self.last_sensor_sample = idx
            if idx > self.last_sample:
                self.last_sample = idx
            counters.sensor_samples += 1
            self._since_restart += 1
            changed, finite = False, True
            for f, j in facts:
                v = row[j]
                if not isfinite(v):
                    finite = False
                    continue
                before = f.holds
                update(f, v)
                if f.holds != before:
                    changed = True
            if not finite:
                counters.sensor_nan_samples += 1
            if hcol is not None:
                h = row[hcol]
                if isfinite(h) and self.state in learn:
                    self.table_height_m = h if self.table_height_m is None else (
                        self.table_height_m + self._table_alpha * (h - self.table_height_m))
            if self.mode == MODE_SENSORS and (changed or not settled or self._prev_cond is None):
                self._step(idx)
                settled = self._settled()

    def _settled(self) -> bool:
        """No allowed move out of the current state holds (a step now would not move)."""
        return not any(self._condition(t) for t in self.graph.transitions_from(self.state))

    def on_label(self, sample_index: int, probabilities: Sequence[float]) -> int:
        """The label model's probabilities (one per state) for the decoded point at ``sample_index``.

        In label-model mode this may move the machine. Returns the classifier's state (argmax).
        """
        p = np.asarray(probabilities, dtype=np.float64).ravel()
        if p.shape != (N_STATES,) or not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValueError(f"probabilities must be {N_STATES} finite values >= 0 (one per state), got {p!r}")
        c = int(np.argmax(p))
        self.classifier_state = c
        sample_index = int(sample_index)
        self.last_sample = max(self.last_sample, sample_index)
        first = self._last_label_sample is None
        # the first point after a (re)start has no predecessor: a nominal 0.1 s (the decoder's hop)
        dt_s = 0.1 if first else max(0, sample_index - self._last_label_sample) / self.rate_hz
        self._last_label_sample = sample_index
        if self.mode != MODE_LABEL_MODEL:
            self._belief = np.eye(N_STATES)[self.state]  # the filter starts from the machine's state
            self._refusing = None
            return c
        g = self.graph
        prior = self._predict(dt_s)
        post = prior * np.maximum(p, 1e-6) ** self._evidence_exponent
        post /= post.sum()
        if not first and c != self.state and p[c] >= g.label_min_probability and prior[c] < g.label_unreachable_below:
            if self._refusing != c:
                self._refuse(MoveRecord(sample_index, self.state, c, "label_model"))
                self._refusing = c
        else:
            self._refusing = None
        best = int(np.argmax(post))
        if best != self.state:
            path = g.path(self.state, best)
            if path is not None:  # the filter only puts mass on reachable states
                self.counters.label_moves += 1
                self.counters.skipped_states += len(path) - 2
                for a, b in zip(path[:-1], path[1:]):
                    self._move(MoveRecord(sample_index, a, b, "label_model"))
        self._belief = post
        return c

    def _predict(self, dt_s: float) -> np.ndarray:
        """The filter's prior dt_s after the last point: the belief through the graph's transition matrix."""
        prior = self._belief @ self._transition(dt_s)
        return prior / prior.sum()

    def _transition(self, dt_s: float) -> np.ndarray:
        """P(state j at t + dt | state i at t) of the continuous-time chain: expm(Q dt), Q from the graph.

        Q leaves state i at rate 1 / mean duration, split evenly over its allowed moves, so mass can
        pass a short state (LIFTING) between two points, but only along allowed moves.
        """
        key = round(dt_s, 6)
        m = self._transitions.get(key)
        if m is None:
            from scipy.linalg import expm

            q = np.zeros((N_STATES, N_STATES))
            for i in range(N_STATES):
                if self._succ[i]:
                    q[i, i] = -self._rate_per_s[i]
                    q[i, self._succ[i]] += self._rate_per_s[i] / len(self._succ[i])
            m = np.clip(expm(q * max(dt_s, 0.0)), 0.0, None)
            if len(self._transitions) > 64:
                self._transitions.clear()
            self._transitions[key] = m
        return m

    # ------------------------------------------------------------------ internals
    def _update_fact(self, f: _SensorFact, v: float) -> None:
        ev = f.ev
        if ev.test == "above":
            raw = v > ev.level
        elif ev.test == "below":
            raw = v < ev.level
        elif ev.test == "slope_above":
            f.history.append(v)
            raw = (len(f.history) == f.slope_n + 1 and
                   (f.history[-1] - f.history[0]) * self.rate_hz / f.slope_n > ev.level)
        else:  # above_table
            raw = self.table_height_m is not None and (v - self.table_height_m) > ev.level
        f.run = f.run + 1 if raw else 0
        f.holds = f.run >= f.n_required

    def _event_holds(self, name: str, ev: Evidence) -> bool:
        return name in self._pulses if ev.pulse else self._latched[name]

    def _holds(self, name: str) -> bool:
        f = self._sensor_facts.get(name)
        if f is not None:
            return f.holds
        return self._event_holds(name, self._event_facts[name])

    def _condition(self, t: Transition) -> bool:
        if not all(self._holds(n) for n in t.all_of):
            return False
        return (not t.any_of) or any(self._holds(n) for n in t.any_of)

    def _conditions(self) -> dict[tuple[int, int], bool]:
        return {(t.src, t.dst): self._condition(t) for t in self.graph.transitions}

    def _step(self, sample_index: int) -> None:
        # allowed moves out of the current state; chain while the next one's evidence already holds
        for _ in range(N_STATES):
            for t in self.graph.transitions_from(self.state):
                if self._condition(t):
                    self._move(MoveRecord(sample_index, t.src, t.dst, t.condition_text()))
                    break
            else:
                break
        cond = self._conditions()
        # a rising edge counts only once every sensor fact has had its samples since the last (re)start
        if self._prev_cond is not None and self._since_restart > self._warmup_samples:
            for t in self.graph.transitions:
                key = (t.src, t.dst)
                if cond[key] and not self._prev_cond[key] and t.dst != self.state \
                        and not self.graph.allowed(self.state, t.dst):
                    self._refuse(MoveRecord(sample_index, self.state, t.dst, t.condition_text()))
        self._prev_cond = cond

    def _move(self, rec: MoveRecord, count: bool = True) -> None:
        self.state = rec.dst
        if count:
            self.counters.transitions += 1
        if self.keep_history:
            self.history.append(rec)

    def _refuse(self, rec: MoveRecord) -> None:
        self.counters.refused_transitions += 1
        if self.keep_history:
            self.refused.append(rec)
        self._log("warn", f"refused {rec.text()}: the knowledge graph has no such move; "
                  f"staying in {STATE_NAMES[rec.src]}")
