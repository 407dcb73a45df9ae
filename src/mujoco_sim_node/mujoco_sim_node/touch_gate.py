"""The copilot gating the arm from the robot's own touch, in lockstep with the simulation (no ROS).

In the ``decoder+copilot(robot)`` source of the task evaluator the loop closes through the robot: what the
copilot accepts moves the arm, what the arm touches moves the copilot's state machine. At each decoded
point, when it arrives, the machine (the copilot's own, ``Copilot.new_machine``) is fed the lift's events
and the simulated touch recorded so far (grip_force_n, load_force_n, object_height_m on the lift's sample
index, as the node's ``robot/touch`` feeds the copilot in the graph), through the offline gating's own
``copilot_node.offline_gating.feed_machine_until``, then the label model's probabilities for the point;
its state and mode then pick the copilot's decision for that point.

What does not depend on the simulation is computed once per lift beforehand with the copilot's own
functions (:func:`gate_tables`): the label model's probabilities, and for every state and mode the
critic's confidence and the copilot's decision (``Copilot.confidence`` and ``Copilot.decide``), so the
gate in the worker process needs only the knowledge graph and these tables.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RobotTouchGate:
    """Per-lift tables for gating in lockstep (see the module docstring; ``accept`` from :func:`gate_tables`).

    Attributes
    ----------
    graph : copilot_node.knowledge_graph.KnowledgeGraph
    rate_hz : float  the sample rate of the lift's rows (the EEG's)
    last_rows : (N,) each point's window's last row in the lift record
    probabilities : (N, 5) the label model's;  accept : (N, 5, 2) bool, accepted given (state, mode index)
    modes : tuple of the copilot's mode names, in ``accept``'s last axis order
    events : [(row, name)] the lift's events on its rows
    """

    graph: object
    rate_hz: float
    last_rows: np.ndarray
    probabilities: np.ndarray
    accept: np.ndarray
    modes: tuple
    events: list
    _machine: object = field(default=None, repr=False)
    _cursor: dict = field(default_factory=dict, repr=False)
    _rows: list = field(default_factory=list, repr=False)
    decisions: list = field(default_factory=list, repr=False)  # (state, mode, accepted) per point

    def start(self) -> None:
        """A fresh machine for the lift."""
        from copilot_node.state_machine import StateMachine

        self._machine = StateMachine(self.graph, rate_hz=self.rate_hz, keep_history=False)
        self._cursor, self._rows, self.decisions = {}, [], []

    def add_touch(self, chunks) -> None:
        """Touch samples recorded by the simulation: [(first_row, (n, 3))], consecutive from row 0."""
        for k, a in chunks:
            if k != len(self._rows):
                raise ValueError(f"touch sample {k} is not the next row ({len(self._rows)}): the stream must be "
                                 "contiguous from row 0")
            self._rows.extend(np.asarray(a, float))

    def decide(self, i: int) -> bool:
        """Whether point ``i`` (in arrival order) moves the arm, from the machine fed everything up to its
        window's last row."""
        from copilot_node.offline_gating import feed_machine_until

        m = self._machine
        last = int(self.last_rows[i])
        sensors = np.asarray(self._rows, float).reshape(-1, 3)
        feed_machine_until(m, last, sensors, self.events, self._cursor)
        m.on_label(last, self.probabilities[i])
        ok = bool(self.accept[i, m.state, self.modes.index(m.mode)])
        self.decisions.append((m.state_name, m.mode, ok))
        return ok


def gate_tables(copilot, eeg_windows, emg_windows, pred_m, probabilities) -> np.ndarray:
    """accept (N, 5, 2): the copilot's decision for each point had the machine been in each state and mode."""
    from copilot_node.copilot import MODES
    from copilot_node.states import N_STATES

    n = len(pred_m)
    cls = np.argmax(probabilities, axis=1) if n else np.zeros(0, np.int64)
    out = np.zeros((n, N_STATES, len(MODES)), bool)
    for s in range(N_STATES):
        st = np.full(n, s, np.int64)
        conf = copilot.confidence(eeg_windows, emg_windows, pred_m, st) if n else np.zeros(0)
        for j, mode in enumerate(MODES):
            out[:, s, j] = copilot.decide(conf, st, cls, [mode] * n)[2]
    return out
