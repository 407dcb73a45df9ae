"""The knowledge graph of the grasp-and-lift task: loaded from data, validated, printed and drawn.

The graph lives in ``knowledge_graph.yaml`` next to this module (a user may pass another file): the
states, the sensor and event evidence, and the allowed transitions. ``copilot_node.state_machine``
follows it. Print it, write it as DOT or draw it as PNG from the command line::

    python -m copilot_node.knowledge_graph                 # readable summary
    python -m copilot_node.knowledge_graph --dot kg.dot --png kg.png

ROS-free.
"""
from __future__ import annotations

import argparse
import collections
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import yaml

from bci_common.graph import EVENT_NAMES

from .states import STATE_NAMES

__all__ = ["Evidence", "Transition", "KnowledgeGraph", "KnowledgeGraphError", "DEFAULT_GRAPH_PATH",
           "load_knowledge_graph"]

#: The graph shipped with the package.
DEFAULT_GRAPH_PATH = Path(__file__).with_name("knowledge_graph.yaml")

SENSOR_TESTS = ("above", "below", "slope_above", "above_table")
KNOWN_EVENTS = tuple(EVENT_NAMES.values())  # trial_start, led_on, led_off, trial_end


class KnowledgeGraphError(ValueError):
    """A knowledge-graph file that does not hold a valid graph; the message names the file and the field."""


@dataclass(frozen=True)
class Evidence:
    """One named fact the machine reads from a sensor or from the task's events.

    Attributes
    ----------
    name, description : str
    sensor : str or None
        Sensor channel (e.g. 'grip_force_n') for a sensor fact; None for an event fact.
    test : str or None
        'above' / 'below' (value vs level), 'slope_above' (rate of change vs level, per second over
        ``slope_window_s``), 'above_table' (object height minus the learned table height vs level).
    level : float
        Level in the sensor's unit (N, N/s, m).
    min_duration_s : float
        The test must hold this long (s) before the fact holds.
    slope_window_s : float
        Span (s) over which a slope is measured.
    events : tuple of str
        For an event fact: the events that make it hold.
    until : str or None
        For a latched event fact: the event that clears it.
    pulse : bool
        For an event fact: it holds only at the step of its event.
    """

    name: str
    description: str
    sensor: str | None = None
    test: str | None = None
    level: float = 0.0
    min_duration_s: float = 0.0
    slope_window_s: float = 0.02
    events: tuple[str, ...] = ()
    until: str | None = None
    pulse: bool = False

    @property
    def is_sensor(self) -> bool:
        return self.sensor is not None

    def short(self) -> str:
        """A one-line rule, e.g. 'grip_force_n > 0.25 N for 10 ms'."""
        if not self.is_sensor:
            ev = " or ".join(self.events)
            if self.pulse:
                return f"event {ev}"
            return f"after {ev}" + (f" (until {self.until})" if self.until else "")
        unit = {"grip_force_n": "N", "load_force_n": "N", "object_height_m": "m"}.get(self.sensor, "")
        op = {"above": f"{self.sensor} > {self.level:g} {unit}",
              "below": f"{self.sensor} < {self.level:g} {unit}",
              "slope_above": f"d{self.sensor}/dt > {self.level:g} {unit}/s",
              "above_table": f"{self.sensor} - table > {self.level:g} {unit}"}[self.test]
        return op + (f" for {self.min_duration_s * 1000:g} ms" if self.min_duration_s > 0 else "")


@dataclass(frozen=True)
class Transition:
    """An allowed move: ``src`` -> ``dst`` when every fact of ``all_of`` and one of ``any_of`` hold."""

    src: int
    dst: int
    all_of: tuple[str, ...] = ()
    any_of: tuple[str, ...] = ()

    def condition_text(self) -> str:
        parts = list(self.all_of)
        if self.any_of:
            parts.append("(" + " or ".join(self.any_of) + ")" if len(self.any_of) > 1 else self.any_of[0])
        return " and ".join(parts)


@dataclass
class KnowledgeGraph:
    """States, evidence and allowed transitions of the task (see ``knowledge_graph.yaml``)."""

    name: str
    version: int
    states: tuple[str, ...]
    state_descriptions: tuple[str, ...]
    initial_state: int
    sensors: dict[str, dict]
    events: tuple[str, ...]
    evidence: dict[str, Evidence]
    transitions: tuple[Transition, ...]
    reset_event: str
    reset_to: int
    table_learn_in: tuple[int, ...]
    table_time_constant_s: float
    state_mean_duration_s: tuple[float, ...]
    label_min_probability: float
    label_unreachable_below: float
    label_evidence_exponent: float
    source: str = ""
    raw: dict = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ queries
    def allowed(self, src: int, dst: int) -> bool:
        """True when the graph lists the move ``src`` -> ``dst``."""
        return any(t.src == src and t.dst == dst for t in self.transitions)

    def transitions_from(self, src: int) -> list[Transition]:
        """The allowed moves out of ``src``, in file order."""
        return [t for t in self.transitions if t.src == src]

    def transitions_into(self, dst: int) -> list[Transition]:
        """The allowed moves into ``dst``, in file order."""
        return [t for t in self.transitions if t.dst == dst]

    def path(self, src: int, dst: int) -> list[int] | None:
        """Shortest sequence of states from ``src`` to ``dst`` along allowed moves (both ends included)."""
        if src == dst:
            return [src]
        prev = {src: None}
        queue = collections.deque([src])
        while queue:
            s = queue.popleft()
            for t in self.transitions_from(s):
                if t.dst not in prev:
                    prev[t.dst] = s
                    if t.dst == dst:
                        out = [dst]
                        while prev[out[-1]] is not None:
                            out.append(prev[out[-1]])
                        return out[::-1]
                    queue.append(t.dst)
        return None

    def sensor_channels(self) -> tuple[str, ...]:
        """Sensor channels some evidence reads."""
        return tuple(sorted({e.sensor for e in self.evidence.values() if e.is_sensor}))

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """The graph as JSON-able data (as read, validated)."""
        return json.loads(json.dumps(self.raw))

    def describe(self) -> str:
        """A readable summary: states, evidence, transitions."""
        lines = [f"knowledge graph {self.name} v{self.version} ({self.source})",
                 f"initial state: {self.states[self.initial_state]}", "states:"]
        for i, (s, d) in enumerate(zip(self.states, self.state_descriptions)):
            lines.append(f"  {i} {s:<10} {d}")
        lines.append("evidence:")
        for e in self.evidence.values():
            lines.append(f"  {e.name:<19} {e.short():<44} {e.description}")
        lines.append("transitions (any other move is refused):")
        for t in self.transitions:
            lines.append(f"  {self.states[t.src]:>9} -> {self.states[t.dst]:<10} when {t.condition_text()}")
        lines.append(f"reset: on {self.reset_event} -> {self.states[self.reset_to]} from any state")
        lines.append("label model alone: forward filter (hidden Markov model) over the allowed moves; mean "
                     "durations " + ", ".join(f"{n} {d:g} s" for n, d in zip(self.states, self.state_mean_duration_s))
                     + f"; refused when p >= {self.label_min_probability:g} and prior < "
                       f"{self.label_unreachable_below:g}")
        return "\n".join(lines)

    def to_dot(self) -> str:
        """The graph in Graphviz DOT: states as nodes, allowed transitions as edges labelled with evidence."""
        out = [f'digraph "{self.name}" {{', "  rankdir=LR;",
               '  node [shape=ellipse, style=filled, fillcolor="#e8f0fe", fontname="Helvetica"];',
               '  edge [fontname="Helvetica", fontsize=10];']
        for i, s in enumerate(self.states):
            extra = ", peripheries=2" if i == self.initial_state else ""
            out.append(f'  {s} [label="{s}\\n{i}"{extra}];')
        for t in self.transitions:
            rules = [self.evidence[n].short() for n in t.all_of]
            if t.any_of:
                rules.append(" or ".join(self.evidence[n].short() for n in t.any_of))
            label = "\\n".join([t.condition_text()] + rules).replace('"', "'")
            out.append(f'  {self.states[t.src]} -> {self.states[t.dst]} [label="{label}"];')
        out.append(f'  reset [shape=plaintext, label="{self.reset_event}: reset", fillcolor=white];')
        out.append(f"  reset -> {self.states[self.reset_to]} [style=dashed];")
        out.append("}")
        return "\n".join(out) + "\n"

    def draw(self, path: str | Path, *, title: str | None = None) -> Path:
        """Draw the graph as PNG with matplotlib (states on a circle, evidence on the edges)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import FancyArrowPatch

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        n = len(self.states)
        pos = {i: (math.cos(math.pi / 2 - 2 * math.pi * i / n) * 3.0,
                   math.sin(math.pi / 2 - 2 * math.pi * i / n) * 2.2) for i in range(n)}
        fig, ax = plt.subplots(figsize=(11, 8))
        for t in self.transitions:
            (x0, y0), (x1, y1) = pos[t.src], pos[t.dst]
            arr = FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=22,
                                  connectionstyle="arc3,rad=-0.18", shrinkA=38, shrinkB=38,
                                  color="#1a4d8f", lw=1.8)
            ax.add_patch(arr)
            mx, my = (x0 + x1) / 2, (y0 + y1) / 2
            # push the label outwards from the centre
            r = math.hypot(mx, my) or 1.0
            lx, ly = mx * (1 + 0.55 / r), my * (1 + 0.55 / r)
            rules = [f"{k}: {self.evidence[k].short()}" for k in t.all_of]
            if t.any_of:
                rules.append(" or\n".join(f"{k}: {self.evidence[k].short()}" for k in t.any_of))
            ax.text(lx, ly, "\n".join(rules), fontsize=8, ha="center", va="center",
                    bbox=dict(boxstyle="round,pad=0.3", fc="#fff8e1", ec="#c9a227", lw=0.8))
        for i, s in enumerate(self.states):
            x, y = pos[i]
            ax.text(x, y, f"{s}\n({i})", ha="center", va="center", fontsize=12, fontweight="bold",
                    bbox=dict(boxstyle="round,pad=0.6", fc="#e8f0fe",
                              ec="#1a4d8f", lw=2.5 if i == self.initial_state else 1.2))
        ax.text(0, 0, f"{self.reset_event}:\nreset to {self.states[self.reset_to]}\n\n"
                f"any move not drawn\nis refused and counted", ha="center", va="center", fontsize=9,
                color="#555555")
        ax.set_xlim(-5.4, 5.4)
        ax.set_ylim(-3.6, 3.6)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_title(title or f"Knowledge graph: {self.name} (v{self.version})")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def _err(source, field_name, found, expected) -> KnowledgeGraphError:
    return KnowledgeGraphError(f"{source}: field {field_name!r} is {found!r}, expected {expected}")


def _state_id(source, field_name, name, states) -> int:
    if name not in states:
        raise _err(source, field_name, name, f"one of the states {list(states)}")
    return states.index(name)


def _as_tuple(v) -> tuple:
    if v is None:
        return ()
    if isinstance(v, (list, tuple)):
        return tuple(v)
    return (v,)


def load_knowledge_graph(path: str | Path | None = None) -> KnowledgeGraph:
    """Read and validate a knowledge-graph YAML (or JSON) file.

    Parameters
    ----------
    path : str or Path, optional
        The file; default the graph shipped with the package (``DEFAULT_GRAPH_PATH``).

    Returns
    -------
    KnowledgeGraph

    Raises
    ------
    KnowledgeGraphError
        When a field is missing or wrong; the message names the file, the field and what was expected.
    """
    path = Path(DEFAULT_GRAPH_PATH if path is None else path)
    if not path.is_file():
        raise KnowledgeGraphError(f"{path}: no such knowledge-graph file")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise KnowledgeGraphError(f"{path}: not valid YAML/JSON: {e}") from e
    if not isinstance(raw, dict):
        raise _err(path, "<top level>", type(raw).__name__, "a mapping")
    return graph_from_dict(raw, source=str(path))


@dataclass
class _StateSpecs:
    """The states' descriptions and mean durations (s), in :data:`STATE_NAMES` order."""

    descriptions: tuple
    mean_duration_s: tuple


@dataclass
class _ResetAndTable:
    """Initial state, the reset (event and state), and the confidence table's learning states and
    time constant (s)."""

    initial_state: int
    reset_event: str
    reset_to: int
    table_learn_in: tuple
    table_time_constant_s: float


@dataclass
class _LabelModelSettings:
    """How the machine reads the label model's probabilities."""

    min_probability: float
    unreachable_below: float
    evidence_exponent: float


def _parse_states(raw: dict, source: str) -> _StateSpecs:
    """The ``states`` list: exactly the motion states, in order, with positive mean durations."""
    st = raw["states"]
    if not isinstance(st, list) or not st:
        raise _err(source, "states", st, "a non-empty list of {name, id, description}")
    names = tuple(s.get("name") for s in st)
    ids = [s.get("id") for s in st]
    if names != STATE_NAMES or ids != list(range(len(STATE_NAMES))):
        raise _err(source, "states", list(zip(names, ids)),
                   f"the motion states {list(enumerate(STATE_NAMES))} (ids as in CopilotVerdict)")
    descriptions = tuple(str(s.get("description", "")) for s in st)
    try:
        durations = tuple(float(s.get("mean_duration_s", 1.0)) for s in st)
    except (TypeError, ValueError) as e:
        raise _err(source, "states[].mean_duration_s", [s.get("mean_duration_s") for s in st], "numbers (s)") from e
    if not all(math.isfinite(d) and d > 0 for d in durations):
        raise _err(source, "states[].mean_duration_s", durations, "> 0 s for every state")
    return _StateSpecs(descriptions, durations)


def _parse_events(raw: dict, source: str) -> tuple:
    """The ``events`` the graph uses (default: every known event), each a known one."""
    events = tuple(raw.get("events") or KNOWN_EVENTS)
    for e in events:
        if e not in KNOWN_EVENTS:
            raise _err(source, "events", e, f"one of {list(KNOWN_EVENTS)}")
    return events


def _sensor_evidence(name: str, spec: dict, sensors: dict, source: str) -> Evidence:
    """A fact read from a sensor: its test, level, minimum duration and slope window checked."""
    f = f"evidence.{name}"
    sensor = spec["sensor"]
    if sensors and sensor not in sensors:
        raise _err(source, f + ".sensor", sensor, f"one of the sensors {list(sensors)}")
    test = spec.get("test")
    if test not in SENSOR_TESTS:
        raise _err(source, f + ".test", test, f"one of {list(SENSOR_TESTS)}")
    try:
        level = float(spec["level"])
        dur = float(spec.get("min_duration_s", 0.0))
        slope_w = float(spec.get("slope_window_s", 0.02))
    except (KeyError, TypeError, ValueError) as e:
        raise _err(source, f + ".level", spec.get("level"), "a number (the sensor's unit)") from e
    if not (math.isfinite(level) and dur >= 0 and slope_w > 0):
        raise _err(source, f, spec, "finite level, min_duration_s >= 0, slope_window_s > 0")
    return Evidence(name, str(spec.get("description", name)), sensor=sensor, test=test,
                    level=level, min_duration_s=dur, slope_window_s=slope_w)


def _event_evidence(name: str, spec: dict, events: tuple, source: str) -> Evidence:
    """A fact set by events (until another event, or as a pulse)."""
    f = f"evidence.{name}"
    evs = _as_tuple(spec["event"])
    for e in evs:
        if e not in events:
            raise _err(source, f + ".event", e, f"one of the events {list(events)}")
    until = spec.get("until")
    if until is not None and until not in events:
        raise _err(source, f + ".until", until, f"one of the events {list(events)}")
    return Evidence(name, str(spec.get("description", name)), events=evs, until=until,
                    pulse=bool(spec.get("pulse", False)))


def _parse_evidence(raw: dict, sensors: dict, events: tuple, source: str) -> dict[str, Evidence]:
    """The ``evidence`` mapping: each fact from exactly one sensor or from events."""
    evidence: dict[str, Evidence] = {}
    for name, spec in (raw["evidence"] or {}).items():
        f = f"evidence.{name}"
        if not isinstance(spec, dict):
            raise _err(source, f, spec, "a mapping")
        if ("sensor" in spec) == ("event" in spec):
            raise _err(source, f, sorted(spec), "exactly one of 'sensor' or 'event'")
        if "sensor" in spec:
            evidence[name] = _sensor_evidence(name, spec, sensors, source)
        else:
            evidence[name] = _event_evidence(name, spec, events, source)
    return evidence


def _parse_transitions(raw: dict, evidence: dict, source: str) -> tuple[Transition, ...]:
    """The ``transitions``: moves between two different states, each listed once, on known facts."""
    transitions = []
    seen = set()
    for i, t in enumerate(raw["transitions"] or []):
        f = f"transitions[{i}]"
        if not isinstance(t, dict) or "from" not in t or "to" not in t:
            raise _err(source, f, t, "a mapping with 'from', 'to' and 'all_of' and/or 'any_of'")
        src = _state_id(source, f + ".from", t["from"], STATE_NAMES)
        dst = _state_id(source, f + ".to", t["to"], STATE_NAMES)
        if src == dst:
            raise _err(source, f, t, "a move between two different states")
        if (src, dst) in seen:
            raise _err(source, f, t, "each move listed once")
        seen.add((src, dst))
        all_of, any_of = _as_tuple(t.get("all_of")), _as_tuple(t.get("any_of"))
        if not all_of and not any_of:
            raise _err(source, f, t, "at least one fact in 'all_of' or 'any_of'")
        for k in all_of + any_of:
            if k not in evidence:
                raise _err(source, f, k, f"one of the evidence names {list(evidence)}")
        transitions.append(Transition(src, dst, all_of, any_of))
    return tuple(transitions)


def _parse_reset_and_table(raw: dict, events: tuple, source: str) -> _ResetAndTable:
    """``initial_state``, ``reset`` (default: SEARCHING at trial start) and ``table``."""
    init = _state_id(source, "initial_state", raw.get("initial_state", STATE_NAMES[0]), STATE_NAMES)
    reset = raw.get("reset") or {"event": "trial_start", "to": STATE_NAMES[0]}
    if reset.get("event") not in events:
        raise _err(source, "reset.event", reset.get("event"), f"one of the events {list(events)}")
    reset_to = _state_id(source, "reset.to", reset.get("to"), STATE_NAMES)
    table = raw.get("table") or {}
    learn_in = tuple(_state_id(source, "table.learn_in", s, STATE_NAMES)
                     for s in _as_tuple(table.get("learn_in", ["SEARCHING", "RETURNING"])))
    tau = float(table.get("time_constant_s", 0.5))
    if not tau > 0:
        raise _err(source, "table.time_constant_s", tau, "> 0 (s)")
    return _ResetAndTable(init, reset["event"], reset_to, learn_in, tau)


def _parse_label_model(raw: dict, source: str) -> _LabelModelSettings:
    """``label_model``: probability floor, unreachable level and evidence exponent, in range."""
    lm = raw.get("label_model") or {}
    p_min = float(lm.get("min_probability", 0.5))
    unreach = float(lm.get("unreachable_below", 1e-3))
    expo = float(lm.get("evidence_exponent", 1.0))
    if not 0.0 <= p_min <= 1.0 or not 0.0 < unreach < 1.0 or not 0.0 < expo <= 1.0:
        raise _err(source, "label_model", lm, "0 <= min_probability <= 1, 0 < unreachable_below < 1 and "
                                              "0 < evidence_exponent <= 1")
    return _LabelModelSettings(p_min, unreach, expo)


def graph_from_dict(raw: dict, source: str = "<dict>") -> KnowledgeGraph:
    """Build and validate a ``KnowledgeGraph`` from its data (as in the YAML file).

    Its parts are checked in this order (the first bad one raises KnowledgeGraphError naming it):
    states, events, evidence, transitions, initial state, reset and table, label model.
    """
    for key in ("states", "evidence", "transitions"):
        if key not in raw:
            raise _err(source, key, None, "present")
    states = _parse_states(raw, source)
    sensors = dict(raw.get("sensors") or {})
    events = _parse_events(raw, source)
    evidence = _parse_evidence(raw, sensors, events, source)
    transitions = _parse_transitions(raw, evidence, source)
    rt = _parse_reset_and_table(raw, events, source)
    lm = _parse_label_model(raw, source)
    return KnowledgeGraph(name=str(raw.get("name", "knowledge_graph")), version=int(raw.get("version", 1)),
                          states=STATE_NAMES, state_descriptions=states.descriptions,
                          initial_state=rt.initial_state, sensors=sensors, events=events, evidence=evidence,
                          transitions=transitions, reset_event=rt.reset_event, reset_to=rt.reset_to,
                          table_learn_in=rt.table_learn_in, table_time_constant_s=rt.table_time_constant_s,
                          state_mean_duration_s=states.mean_duration_s,
                          label_min_probability=lm.min_probability, label_unreachable_below=lm.unreachable_below,
                          label_evidence_exponent=lm.evidence_exponent,
                          source=source, raw=raw)


def main(argv: Iterable[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m copilot_node.knowledge_graph",
                                description="Print the copilot's knowledge graph; write it as DOT and PNG.")
    p.add_argument("--graph", type=Path, default=None, help="graph file (default: the packaged one)")
    p.add_argument("--dot", type=Path, default=None, help="write the graph in Graphviz DOT here")
    p.add_argument("--png", type=Path, default=None, help="draw the graph as PNG here")
    args = p.parse_args(argv)
    g = load_knowledge_graph(args.graph)
    print(g.describe())
    if args.dot:
        args.dot.parent.mkdir(parents=True, exist_ok=True)
        args.dot.write_text(g.to_dot())
        print(f"wrote {args.dot}")
    if args.png:
        g.draw(args.png)
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
