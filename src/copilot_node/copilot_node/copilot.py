"""The copilot as one object: label model, critic, knowledge graph and thresholds, bound to one decoder.

* :class:`Copilot` holds the two networks and the metadata (the decoder it belongs to, window, step,
  normalisation, knowledge graph, calibration curves and thresholds). It scores windows in batches
  (:meth:`Copilot.label_probabilities`, :meth:`Copilot.confidence`) and decides (:meth:`Copilot.decide`).
* :func:`save_copilot` / :func:`load_copilot`: a checkpoint is ``name.pt`` (a dict of two state_dicts,
  loaded with ``torch.load(weights_only=True)``) plus ``name.json`` (everything else).
* :class:`CopilotLift` is one lift as the copilot needs it (preprocessed EEG, targets, per-sample
  motion-state labels, external sensors, events at sample indices), and :func:`gate_lift` is the
  offline gating of one lift: the same decisions, in the same order, as the streaming core
  (``copilot_node.stream``) that the node runs.

Two thresholds sets are kept, one per machine mode: ``sensors`` (calibrated with the machine driven by
the sensors) and ``label_model`` (calibrated with the machine following the label model alone), so a
copilot whose sensors stop switches to thresholds calibrated for that case.

ROS-free.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from .gating import CalibrationCurve, Thresholds, point_thresholds
from .knowledge_graph import KnowledgeGraph, graph_from_dict
from .networks import build_critic, build_label_model
from .state_machine import MODE_LABEL_MODEL, MODE_SENSORS, StateMachine
from .states import N_STATES, motion_state_labels

__all__ = ["COPILOT_FORMAT_VERSION", "CopilotError", "DecoderMismatch", "Copilot", "CopilotLift", "copilot_lift",
           "load_copilot_lifts", "recording_of_lifts", "lift_event_samples", "lift_windows", "GatedLift",
           "gate_lift", "feed_machine_until", "run_machine", "save_copilot", "load_copilot", "copilot_meta_path",
           "SENSOR_CHANNELS", "MODES"]

COPILOT_FORMAT_VERSION = 1
#: Channels of /sensors/grasp the copilot reads, in the order CopilotLift.sensors holds them.
SENSOR_CHANNELS = ("grip_force_n", "load_force_n", "object_height_m")
MODES = (MODE_SENSORS, MODE_LABEL_MODEL)
_REQUIRED = ("format_version", "decoder_id", "window", "step", "delay_samples", "eeg_channels", "eeg_rate_hz",
             "normalisation", "label_model", "critic", "knowledge_graph", "curves", "thresholds",
             "target_retained_fraction", "retained_margin")


class CopilotError(ValueError):
    """A copilot checkpoint that is missing, unreadable or inconsistent; the message names the file."""


class DecoderMismatch(ValueError):
    """A copilot used with another decoder than the one it was calibrated for; the message names both."""


def copilot_meta_path(path) -> Path:
    """The JSON metadata file of copilot checkpoint ``path`` (as every checkpoint's: same name, ``.json``)."""
    from decoder_node.checkpoint import meta_path

    return meta_path(path)


# ---------------------------------------------------------------------------------------------------
# Lifts
# ---------------------------------------------------------------------------------------------------
@dataclass
class CopilotLift:
    """One preprocessed lift with what the copilot needs.

    Attributes
    ----------
    record : decoder_node.data.LiftRecord
        The decoder's view of the lift: preprocessed EEG (n, C) in uV, EMG (n, C_emg) or None,
        targets (n, 6) in m, channel names and rates.
    labels : int8 (n,) motion state per sample (``copilot_node.states``), -1 when unknown
    sensors : float32 (n, 3) grip force (N), load force (N), object height (m)
    events : list of (sample_index, name), in order (trial_start, led_on, led_off, trial_end)
    """

    record: object
    labels: np.ndarray
    sensors: np.ndarray
    events: list

    key = property(lambda self: self.record.key)
    eeg = property(lambda self: self.record.eeg)
    emg = property(lambda self: self.record.emg)
    targets_m = property(lambda self: self.record.targets_m)
    n_samples = property(lambda self: self.record.n_samples)


def lift_event_samples(lift) -> list[tuple[int, str]]:
    """The task events of one lift at EEG sample indices (0 = the lift's first sample).

    As the replay publishes them: trial_start at 0, LED on and off at their window times rounded to a
    sample (clipped into the lift), trial_end at the last sample; unknown (NaN) LED times are left out.
    """
    n = int(lift.n_samples)
    t0 = float(np.asarray(lift.eeg_t_s)[0]) if n else 0.0
    order = {"trial_start": 0, "led_on": 1, "led_off": 2, "trial_end": 3}
    ev = [(0, "trial_start")]
    for name, attr in (("led_on", "led_on_s"), ("led_off", "led_off_s")):
        t = float(getattr(lift.events, attr))
        if math.isfinite(t):
            ev.append((int(min(max(round((t - t0) * float(lift.eeg_rate_hz)), 0), n - 1)), name))
    ev.append((n - 1, "trial_end"))
    ev.sort(key=lambda e: (e[0], order[e[1]]))
    return ev


def copilot_lift(lift, *, use_emg: bool = False, settings=None) -> CopilotLift:
    """Preprocess one ``bci_data.dataset.Lift`` (the decoder's causal filters) for the copilot."""
    from decoder_node.data import lift_record

    sensors = np.column_stack([np.asarray(lift.grip_force_n, np.float32), np.asarray(lift.load_force_n, np.float32),
                               np.asarray(lift.object_height_m, np.float32)])
    return CopilotLift(record=lift_record(lift, use_emg=use_emg, settings=settings),
                       labels=motion_state_labels(lift.events, lift.eeg_t_s), sensors=sensors,
                       events=lift_event_samples(lift))


def recording_of_lifts(lifts: Sequence, *, use_emg: bool = False, settings=None) -> CopilotLift:
    """Lifts laid end to end as one recording, as a replay streams them (``eeg_source_node.streams``).

    The raw EEG (and EMG) of the lifts is concatenated and filtered in one pass, as a streaming node
    filters it; sample indices count from the first lift's first sample; each lift's events are
    shifted by the samples before it. The result is gated like one long lift (``gate_lift``), which
    is what the copilot node sees on a replay of these lifts.
    """
    from decoder_node.data import LiftRecord
    from bci_data.preprocessing import preprocess_arrays

    lifts = list(lifts)
    if not lifts:
        raise ValueError("recording_of_lifts needs at least one lift")
    first = lifts[0]
    eeg_raw = np.concatenate([np.asarray(l.eeg_uv) for l in lifts])
    emg_raw = np.concatenate([np.asarray(l.emg) for l in lifts]) if use_emg else None
    eeg, emg = preprocess_arrays(eeg_raw, first.eeg_rate_hz, emg_raw, first.emg_rate_hz, settings)
    events, offset = [], 0
    for l in lifts:
        events += [(s + offset, name) for s, name in lift_event_samples(l)]
        offset += int(l.n_samples)
    record = LiftRecord(int(first.participant), int(first.series), int(first.lift), eeg, emg,
                        np.concatenate([np.asarray(l.targets_m, np.float64) for l in lifts]),
                        tuple(first.eeg_names), tuple(first.emg_names), float(first.eeg_rate_hz),
                        float(first.emg_rate_hz))
    sensors = np.concatenate([np.column_stack([np.asarray(l.grip_force_n, np.float32),
                                               np.asarray(l.load_force_n, np.float32),
                                               np.asarray(l.object_height_m, np.float32)]) for l in lifts])
    labels = np.concatenate([motion_state_labels(l.events, l.eeg_t_s) for l in lifts])
    return CopilotLift(record=record, labels=labels, sensors=sensors, events=events)


def load_copilot_lifts(root, participants: Sequence[int], *, series: Sequence[int] | None = None,
                       keys: Sequence[tuple] | None = None, use_emg: bool = False, settings=None,
                       progress: bool = True) -> list[CopilotLift]:
    """Read and preprocess lifts for the copilot from a WAY-EEG-GAL folder (real or stand-in).

    Parameters
    ----------
    root : path
    participants : sequence of int
    series : sequence of int, optional (default: all)
    keys : sequence of (participant, series, lift), optional
        Only these lifts.
    use_emg : bool
        Also preprocess EMG (for an EEG+EMG decoder).
    settings : bci_data.preprocessing.FilterSettings, optional
    progress : bool
    """
    from bci_data.dataset import WayEegGal
    from tqdm.auto import tqdm

    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset folder {root} does not exist")
    ds = WayEegGal(root)
    want = None if keys is None else {tuple(int(v) for v in k) for k in keys}
    jobs = []
    for p in participants:
        for s in (list(series) if series is not None else ds.series(int(p))):
            if want is None or any(k[0] == int(p) and k[1] == int(s) for k in want):
                jobs.append((int(p), int(s)))
    out = []
    for p, s in tqdm(jobs, desc="load lifts", unit="series", disable=not progress, dynamic_ncols=True):
        for lift in ds.lifts(p, s):
            if want is not None and (p, s, int(lift.lift)) not in want:
                continue
            out.append(copilot_lift(lift, use_emg=use_emg, settings=settings))
    return out


# ---------------------------------------------------------------------------------------------------
# The copilot
# ---------------------------------------------------------------------------------------------------
class Copilot:
    """Label model + critic + knowledge graph + thresholds, for one decoder.

    Parameters
    ----------
    label_net : torch.nn.Module
        ``forward(eeg (B, C, T), None) -> (B, 5)`` logits.
    critic_net : copilot_node.networks.CriticNet
    meta : dict
        Checkpoint metadata (see the module docstring and :func:`save_copilot`).
    """

    def __init__(self, label_net: torch.nn.Module, critic_net: torch.nn.Module, meta: dict):
        missing = [k for k in _REQUIRED if k not in meta]
        if missing:
            raise CopilotError(f"copilot metadata lacks the fields {missing}")
        self.label_net = label_net.eval()
        self.critic_net = critic_net.eval()
        self.meta = meta
        norm = meta["normalisation"]
        self.eeg_scale_uv = np.asarray(norm["eeg_scale_uv"], np.float32)
        self.uses_emg = bool(meta.get("uses_emg", False))
        self.emg_scale = np.asarray(norm["emg_scale"], np.float32) if self.uses_emg else None
        if self.uses_emg and (self.emg_scale is None or self.emg_scale.ndim != 1):
            raise CopilotError("copilot uses EMG but its normalisation has no EMG scale")
        self.target_mean_m = np.asarray(norm["target_mean_m"], np.float64)
        self.target_std_m = np.asarray(norm["target_std_m"], np.float64)
        self.graph: KnowledgeGraph = graph_from_dict(meta["knowledge_graph"], source="copilot checkpoint")
        self.curves = {m: CalibrationCurve.from_dict(meta["curves"][m]) for m in MODES}
        self.thresholds = {m: Thresholds.from_dict(meta["thresholds"][m]) for m in MODES}

    decoder_id = property(lambda self: str(self.meta["decoder_id"]))
    copilot_id = property(lambda self: str(self.meta.get("copilot_id", "copilot")))
    window = property(lambda self: int(self.meta["window"]))
    step = property(lambda self: int(self.meta["step"]))
    delay_samples = property(lambda self: int(self.meta["delay_samples"]))
    eeg_rate_hz = property(lambda self: float(self.meta["eeg_rate_hz"]))
    eeg_channels = property(lambda self: tuple(self.meta["eeg_channels"]))
    emg_channels = property(lambda self: tuple(self.meta.get("emg_channels") or ()))
    emg_rate_hz = property(lambda self: float(self.meta["emg_rate_hz"]) if self.meta.get("emg_rate_hz") else None)
    target_retained_fraction = property(lambda self: float(self.meta["target_retained_fraction"]))
    retained_margin = property(lambda self: float(self.meta["retained_margin"]))
    retained_z = property(lambda self: float(self.meta.get("retained_z", 0.0)))

    # ------------------------------------------------------------------ decoder binding
    def check_decoder(self, decoder_id: str) -> None:
        """Raise :class:`DecoderMismatch` unless ``decoder_id`` is the decoder this copilot was calibrated for."""
        if str(decoder_id) != self.decoder_id:
            raise DecoderMismatch(
                f"copilot {self.copilot_id} was trained and calibrated for decoder {self.decoder_id}, "
                f"but the points come from decoder {decoder_id}; train a copilot for that decoder "
                f"(copilot_node.training) or use the decoder {self.decoder_id}")

    # ------------------------------------------------------------------ thresholds
    def set_target_retained_fraction(self, fraction: float, margin: float | None = None,
                                     z: float | None = None) -> dict:
        """Re-select both modes' thresholds from the stored curves for another retained fraction.

        ``margin`` and ``z`` (headroom, see ``CalibrationCurve.select``) default to the checkpoint's.

        Returns
        -------
        dict mode -> {'thresholds', 'val_retained', 'val_pcc'}
        """
        fraction = float(fraction)
        if not (0.0 < fraction <= 1.0):
            raise ValueError(f"target_retained_fraction must be in (0, 1], got {fraction!r}")
        margin = self.retained_margin if margin is None else float(margin)
        z = self.retained_z if z is None else float(z)
        out = {}
        for m in MODES:
            thr, r, p = self.curves[m].select(fraction, margin, z)
            self.thresholds[m] = thr
            out[m] = {"thresholds": thr.to_dict(), "val_retained": r, "val_pcc": p}
        self.meta["target_retained_fraction"] = fraction
        self.meta["retained_margin"] = margin
        self.meta["retained_z"] = z
        self.meta["thresholds"] = {m: self.thresholds[m].to_dict() for m in MODES}
        return out

    # ------------------------------------------------------------------ networks
    def _inputs(self, eeg_windows: np.ndarray, emg_windows: np.ndarray | None) -> tuple:
        """Normalised network inputs: (eeg (N, C, T), emg (N, C_emg, T) or None) as tensors."""
        x = np.asarray(eeg_windows, dtype=np.float32)
        c = self.eeg_scale_uv.shape[0]
        if x.ndim != 3 or x.shape[1] != c or x.shape[2] != self.window:
            raise ValueError(f"eeg_windows must be (N, {c}, {self.window}), got {x.shape}")
        xt = torch.from_numpy(np.ascontiguousarray(x / self.eeg_scale_uv[None, :, None]))
        if not self.uses_emg:
            return xt, None
        if emg_windows is None:
            raise ValueError("this copilot's networks read EMG (its decoder fuses EMG): emg_windows are required")
        e = np.asarray(emg_windows, dtype=np.float32)
        if e.shape != (x.shape[0], self.emg_scale.shape[0], self.window):
            raise ValueError(f"emg_windows must be ({x.shape[0]}, {self.emg_scale.shape[0]}, {self.window}), "
                             f"got {e.shape}")
        return xt, torch.from_numpy(np.ascontiguousarray(e / self.emg_scale[None, :, None]))

    @torch.no_grad()
    def label_probabilities(self, eeg_windows: np.ndarray, emg_windows: np.ndarray | None = None,
                            batch_size: int = 512) -> np.ndarray:
        """Label model's state probabilities (N, 5) for preprocessed windows (N, C, T) (EEG in uV)."""
        x, xe = self._inputs(eeg_windows, emg_windows)
        out = [torch.softmax(self.label_net(x[a:a + batch_size], None if xe is None else xe[a:a + batch_size]),
                             dim=1) for a in range(0, x.shape[0], batch_size)]
        return torch.cat(out).numpy().astype(np.float64) if out else np.zeros((0, N_STATES))

    def decoder_out_in(self, y_pred_m: np.ndarray) -> np.ndarray:
        """Decoder output (N, 6) in m -> the critic's input (normalised as the decoder's targets)."""
        y = np.asarray(y_pred_m, dtype=np.float64)
        if y.ndim != 2 or y.shape[1] != 6:
            raise ValueError(f"decoder outputs must be (N, 6) index then thumb in m, got {y.shape}")
        return ((y - self.target_mean_m) / self.target_std_m).astype(np.float32)

    @torch.no_grad()
    def confidence(self, eeg_windows: np.ndarray, emg_windows: np.ndarray | None, y_pred_m: np.ndarray,
                   state: np.ndarray, batch_size: int = 512) -> np.ndarray:
        """Critic's confidence (N,) in 0..1 for each decoded point.

        Parameters
        ----------
        eeg_windows : (N, C, T) preprocessed EEG, uV
        emg_windows : (N, C_emg, T) preprocessed EMG, or None for an EEG-only copilot
        y_pred_m : (N, 6) the decoder's output, m
        state : (N,) the machine's state per point
        """
        x, xe = self._inputs(eeg_windows, emg_windows)
        w = x if xe is None else torch.cat([x, xe], dim=1)
        d = torch.from_numpy(self.decoder_out_in(y_pred_m))
        st = np.asarray(state, dtype=np.int64).reshape(-1)
        if st.shape[0] != w.shape[0] or d.shape[0] != w.shape[0]:
            raise ValueError(f"confidence needs N of everything: windows {w.shape[0]}, outputs {d.shape[0]}, "
                             f"states {st.shape[0]}")
        oh = torch.nn.functional.one_hot(torch.from_numpy(st), N_STATES).float()
        out = [torch.sigmoid(self.critic_net(w[a:a + batch_size], d[a:a + batch_size], oh[a:a + batch_size]))
               for a in range(0, w.shape[0], batch_size)]
        return torch.cat(out).numpy().astype(np.float64) if out else np.zeros(0)

    def decide(self, confidence: np.ndarray, state: np.ndarray, classifier_state: np.ndarray,
               mode: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(unrely, threshold, accepted) per point from confidence, states and each point's machine mode."""
        conf = np.asarray(confidence, np.float64).reshape(-1)
        state = np.asarray(state, np.int64).reshape(-1)
        cls = np.asarray(classifier_state, np.int64).reshape(-1)
        mode = np.asarray(mode)
        unrely = cls != state
        thr = np.zeros(conf.shape[0])
        for m in MODES:
            sel = mode == m
            if sel.any():
                thr[sel] = point_thresholds(state[sel], unrely[sel], self.thresholds[m])
        return unrely, thr, conf >= thr

    def new_machine(self, *, use_sensors: bool = True, log=None, keep_history: bool = True) -> StateMachine:
        """A fresh state machine following this copilot's knowledge graph."""
        return StateMachine(self.graph, rate_hz=self.eeg_rate_hz, use_sensors=use_sensors, log=log,
                            keep_history=keep_history)

    def describe(self) -> dict:
        """Headline facts (for logs and /diagnostics)."""
        return {"copilot_id": self.copilot_id, "decoder_id": self.decoder_id, "uses_emg": self.uses_emg,
                "window": self.window,
                "step": self.step, "target_retained_fraction": self.target_retained_fraction,
                "thresholds": {m: self.thresholds[m].to_dict() for m in MODES}}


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
        else:
            row = sensors[si]
            machine.on_sensor_sample(si, {SENSOR_CHANNELS[0]: row[0], SENSOR_CHANNELS[1]: row[1],
                                          SENSOR_CHANNELS[2]: row[2]})
            si += 1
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
        from decoder_node.metrics import midpoint

        return midpoint(self.pred_m)

    @property
    def true_mid_m(self) -> np.ndarray:
        from decoder_node.metrics import midpoint

        return midpoint(self.true_m)


def lift_windows(lift: CopilotLift, window: int, delay_samples: int, step: int):
    """The decoder's scheduled windows of one lift (``bci_data.windows.make_windows``)."""
    from bci_data.windows import make_windows

    return make_windows(lift.eeg, lift.targets_m, window=window, delay_samples=delay_samples, step=step,
                        emg=lift.emg)


def gate_lift(copilot: Copilot, lift: CopilotLift, *, decoder=None, pred_m: np.ndarray | None = None,
              use_sensors: bool = True, confidence: bool = True, windows=None,
              probabilities: np.ndarray | None = None) -> GatedLift:
    """Offline gating of one lift: decoder output, label model, state machine, critic and thresholds.

    Parameters
    ----------
    copilot : Copilot
    lift : CopilotLift
    decoder : decoder_node.checkpoint.Decoder, optional
        Predicts the points when ``pred_m`` is not given (its id must be the copilot's).
    pred_m : (N, 6) array, optional
        The decoder's outputs for the lift's scheduled windows (m).
    use_sensors : bool
        Drive the machine with the sensors (True) or the label model alone (False).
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


# ---------------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------------
def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, Path):
        return str(o)
    return o


def save_copilot(path, copilot: Copilot) -> Path:
    """Write ``path`` (.pt: {'label_model': state_dict, 'critic': state_dict}) and ``path.json`` (metadata).

    A ``copilot_id`` (hash of the weights and thresholds) is added to the metadata.
    """
    path = Path(path)
    if path.suffix != ".pt":
        raise ValueError(f"copilot checkpoint path must end in .pt, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {"label_model": {k: v.detach().cpu().contiguous() for k, v in copilot.label_net.state_dict().items()},
             "critic": {k: v.detach().cpu().contiguous() for k, v in copilot.critic_net.state_dict().items()}}
    tmp = path.with_suffix(".pt.tmp")
    torch.save(state, tmp)
    h = hashlib.sha256(tmp.read_bytes())
    h.update(json.dumps(_jsonable(copilot.meta["curves"]), sort_keys=True).encode())
    meta = dict(copilot.meta)
    meta["format_version"] = COPILOT_FORMAT_VERSION
    meta["copilot_id"] = f"copilot-{h.hexdigest()[:12]}"
    meta["weights_file"] = path.name
    mtmp = copilot_meta_path(path).with_suffix(".json.tmp")
    mtmp.write_text(json.dumps(_jsonable(meta), indent=1, allow_nan=False))
    tmp.replace(path)
    mtmp.replace(copilot_meta_path(path))
    copilot.meta = meta
    return path


def load_copilot(path) -> Copilot:
    """Load a copilot checkpoint (weights with ``weights_only=True``).

    Raises
    ------
    CopilotError
        When a file is missing or malformed, or the weights do not fit the architectures described.
    """
    from decoder_node.checkpoint import read_metadata

    path = Path(path)
    mp, meta = read_metadata(path, required=_REQUIRED, format_version=COPILOT_FORMAT_VERSION, error=CopilotError,
                             label="copilot checkpoint", meta_label="copilot metadata",
                             missing_hint=" (is it a decoder checkpoint?)")
    try:
        label_net = build_label_model(meta["label_model"])
        critic = build_critic(**meta["critic"])
    except (TypeError, ValueError) as e:
        raise CopilotError(f"copilot metadata {mp}: cannot build its networks: {e}") from e
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        label_net.load_state_dict(state["label_model"])
        critic.load_state_dict(state["critic"])
    except Exception as e:  # noqa: BLE001 - torch raises several types for a bad file
        raise CopilotError(f"copilot checkpoint {path}: weights cannot be loaded into the networks in {mp.name}: "
                           f"{e}") from e
    try:
        return Copilot(label_net, critic, meta)
    except (KeyError, ValueError) as e:
        raise CopilotError(f"copilot metadata {mp}: {e}") from e
