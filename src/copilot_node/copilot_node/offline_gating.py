"""Offline gating of one lift: the same decisions, in the same order, as the streaming core
(``copilot_node.stream``) that the node runs. ROS-free.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .copilot import SENSOR_CHANNELS, Copilot
from .copilot_lifts import CopilotLift
from .state_machine import StateMachine
from .states import N_STATES

__all__ = ["feed_machine_until", "run_machine", "GatedLift", "lift_windows", "gate_lift"]


# ---------------------------------------------------------------------------------------------------
# Offline gating of one lift (same order of decisions as the streaming core)
# ---------------------------------------------------------------------------------------------------
def feed_machine_until(machine: StateMachine, sample_index: int, sensors: np.ndarray | None, events: Sequence,
                       cursor: dict) -> None:
    """Feed the machine every event and sensor sample with index <= ``sample_index`` not fed yet.

    Events at a sample go before that sample's sensor values. ``cursor`` ({'event': i, 'sensor': j})
    remembers what was fed; ``sensors`` is (n, 3) in SENSOR_CHANNELS order from sample 0, or None.
    """
    ei, si = cursor.get("event", 0), cursor.get("sensor", 0)
    n_sens = 0 if sensors is None else sensors.shape[0]
    stop = int(sample_index)
    while True:
        next_ev = events[ei][0] if ei < len(events) else math.inf
        next_s = si if si < n_sens else math.inf
        nxt = min(next_ev, next_s)
        if nxt > stop:
            break
        if next_ev <= next_s:
            machine.on_event(events[ei][1], events[ei][0])
            ei += 1
        else:  # the sensor samples up to the next event or the stop, as one chunk
            upto = int(min(stop, next_ev - 1, n_sens - 1))
            machine.on_sensor_chunk(si, sensors[si:upto + 1], SENSOR_CHANNELS)
            si = upto + 1
    cursor["event"], cursor["sensor"] = ei, si


def run_machine(machine: StateMachine, lift: CopilotLift, last_samples: np.ndarray,
                probabilities: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run a fresh state machine over one lift, reading its state at each decoded point.

    For each point in order: every event and sensor sample up to the window's last sample is fed
    (sensors only when the machine uses them), then the label model's probabilities (when given).

    Returns
    -------
    state : int64 (N,) machine state at each point
    classifier_state : int64 (N,) argmax of the probabilities (the machine's state when none given)
    mode : str (N,) the machine's mode at each point
    """
    n = len(last_samples)
    state = np.zeros(n, np.int64)
    cls = np.zeros(n, np.int64)
    modes = []
    cursor: dict = {}
    sensors = lift.sensors if machine.use_sensors else None
    for i in range(n):
        last = int(last_samples[i])
        feed_machine_until(machine, last, sensors, lift.events, cursor)
        if probabilities is not None:
            cls[i] = machine.on_label(last, probabilities[i])
        state[i] = machine.state
        if probabilities is None:
            cls[i] = machine.state
        modes.append(machine.mode)
    return state, cls, np.asarray(modes, dtype="<U16")


@dataclass
class GatedLift:
    """Per-point results of gating one lift (N decoded points).

    Attributes
    ----------
    key : (participant, series, lift)
    first_sample, last_sample : int64 (N,) window bounds (sample index within the lift)
    pred_m, true_m : float64 (N, 6) decoded and recorded index+thumb (m) at last_sample + delay
    true_state : int (N,) labelled state at the window's last sample (-1 unknown)
    probabilities : float (N, 5) label model;  classifier_state : int (N,)
    state : int (N,) machine state;  mode : str (N,) 'sensors' or 'label_model'
    unrely : bool (N,);  confidence, threshold : float (N,);  accepted : bool (N,)
    refused_transitions : int, machine counters at the end of the lift
    """

    key: tuple
    first_sample: np.ndarray
    last_sample: np.ndarray
    pred_m: np.ndarray
    true_m: np.ndarray
    true_state: np.ndarray
    probabilities: np.ndarray
    classifier_state: np.ndarray
    state: np.ndarray
    mode: np.ndarray
    unrely: np.ndarray
    confidence: np.ndarray
    threshold: np.ndarray
    accepted: np.ndarray
    machine_counters: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.last_sample.shape[0])

    @property
    def pred_mid_m(self) -> np.ndarray:
        from bci_learning.metrics import midpoint

        return midpoint(self.pred_m)

    @property
    def true_mid_m(self) -> np.ndarray:
        from bci_learning.metrics import midpoint

        return midpoint(self.true_m)


def lift_windows(lift: CopilotLift, window: int, delay_samples: int, step: int):
    """The decoder's scheduled windows of one lift (``bci_data.windows.make_windows``), inside the lift's
    samples, on the series' sample index (``record.series_start``), as the decoder's training cuts them."""
    from bci_data.windows import make_windows

    return make_windows(lift.eeg, lift.targets_m, window=window, delay_samples=delay_samples, step=step,
                        emg=lift.emg, first_sample=int(getattr(lift.record, "series_start", 0)))


def gate_lift(copilot: Copilot, lift: CopilotLift, *, decoder=None, pred_m: np.ndarray | None = None,
              use_sensors: bool | None = None, confidence: bool = True, windows=None,
              probabilities: np.ndarray | None = None) -> GatedLift:
    """Offline gating of one lift: decoder output, label model, state machine, critic and thresholds.

    Parameters
    ----------
    copilot : Copilot
    lift : CopilotLift
    decoder : bci_learning.checkpoint.Decoder, optional
        Predicts the points when ``pred_m`` is not given (its id must be the copilot's).
    pred_m : (N, 6) array, optional
        The decoder's outputs for the lift's scheduled windows (m).
    use_sensors : bool, optional
        Drive the machine with the sensors (True) or the label model alone (False); default: as the
        copilot's sensor mode (``none``: the label model alone).
    confidence : bool
        Run the critic (False: confidence 0 and nothing accepted; for calibration data of other parts).
    windows : bci_data.windows.WindowSet, optional
        Precomputed ``lift_windows`` of the lift.
    probabilities : (N, 5) array, optional
        Precomputed ``copilot.label_probabilities`` of those windows (the same in both modes).

    Returns
    -------
    GatedLift
    """
    if not isinstance(copilot, Copilot):
        raise TypeError(f"copilot must be a Copilot, got {type(copilot).__name__}")
    ws = windows if windows is not None else lift_windows(lift, copilot.window, copilot.delay_samples, copilot.step)
    if pred_m is None:
        if decoder is None:
            raise ValueError("gate_lift needs the decoder or its predictions pred_m")
        copilot.check_decoder(decoder.model_id)
        pred_m = decoder.predict_m(ws.eeg, ws.emg)
    pred_m = np.asarray(pred_m, np.float64)
    if pred_m.shape != (len(ws), 6):
        raise ValueError(f"pred_m must be ({len(ws)}, 6) for the lift's {len(ws)} windows, got {pred_m.shape}")
    n = len(ws)
    emg = ws.emg if copilot.uses_emg else None
    if probabilities is not None:
        probs = np.asarray(probabilities, np.float64)
        if probs.shape != (n, N_STATES):
            raise ValueError(f"probabilities must be ({n}, {N_STATES}) for the lift's windows, got {probs.shape}")
    else:
        probs = copilot.label_probabilities(ws.eeg, emg) if n else np.zeros((0, N_STATES))
    machine = copilot.new_machine(use_sensors=use_sensors, keep_history=False)
    state, cls, modes = run_machine(machine, lift, ws.last_sample, probs)
    conf = copilot.confidence(ws.eeg, emg, pred_m, state) if (confidence and n) else np.zeros(n)
    unrely, thr, acc = copilot.decide(conf, state, cls, modes)
    if not confidence:
        acc = np.zeros(n, bool)
    true_state = lift.labels[ws.last_sample] if n else np.zeros(0, np.int8)
    return GatedLift(key=lift.key, first_sample=ws.last_sample - copilot.window + 1, last_sample=ws.last_sample,
                     pred_m=pred_m, true_m=np.asarray(ws.y, np.float64), true_state=true_state.astype(np.int64),
                     probabilities=probs, classifier_state=cls, state=state, mode=modes,
                     unrely=unrely, confidence=conf, threshold=thr, accepted=acc,
                     machine_counters=machine.counters_dict())
