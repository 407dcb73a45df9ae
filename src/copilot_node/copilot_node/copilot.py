"""The copilot as one object: label model, critic, knowledge graph and thresholds, bound to one decoder.

:class:`Copilot` holds the two networks and the metadata (the decoder it belongs to, window, step,
normalisation, knowledge graph, calibration curves and thresholds). It scores windows in batches
(:meth:`Copilot.label_probabilities`, :meth:`Copilot.confidence`) and decides (:meth:`Copilot.decide`).
Beside it: ``copilot_node.copilot_checkpoint`` (save and load), ``copilot_node.copilot_lifts`` (lifts
as the copilot needs them, from the shared data layer) and ``copilot_node.offline_gating`` (the
offline gating of a lift, the same decisions in the same order as the streaming core).

A copilot belongs to one sensor mode (``copilot_node.sensor_modes``: ``none``, ``recorded`` or
``robot``; ``meta['sensor_mode']``), for which its critic was trained and its thresholds calibrated.
It keeps one threshold set per machine mode that occurs in it: ``label_model`` (the machine following
the label model alone) always, and with sensors also ``sensors`` (calibrated with the machine driven
by the sensors), so a copilot whose sensors stop switches to thresholds calibrated for that case.

ROS-free.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from bci_common.graph import SENSOR_CHANNELS  # /sensors/grasp, in the order CopilotLift.sensors holds them

from .gating import CalibrationCurve, Thresholds, point_thresholds
from .knowledge_graph import KnowledgeGraph, graph_from_dict
from .sensor_modes import (LEGACY_SENSOR_MODE, SENSOR_MODE_LABELS, SensorModeMismatch, check_sensor_mode,
                           machine_modes, uses_sensors)
from .state_machine import MODE_LABEL_MODEL, MODE_SENSORS, StateMachine
from .states import N_STATES

__all__ = ["COPILOT_FORMAT_VERSION", "CopilotError", "DecoderMismatch", "SensorModeMismatch", "Copilot",
           "SENSOR_CHANNELS", "MODES"]

COPILOT_FORMAT_VERSION = 1
#: Every machine mode (a copilot holds those of its sensor mode: ``Copilot.machine_modes``).
MODES = (MODE_SENSORS, MODE_LABEL_MODEL)
_REQUIRED = ("format_version", "decoder_id", "window", "step", "delay_samples", "eeg_channels", "eeg_rate_hz",
             "normalisation", "label_model", "critic", "knowledge_graph", "curves", "thresholds",
             "target_retained_fraction", "retained_margin")


class CopilotError(ValueError):
    """A copilot checkpoint that is missing, unreadable or inconsistent; the message names the file."""


class DecoderMismatch(ValueError):
    """A copilot used with another decoder than the one it was calibrated for; the message names both."""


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
        self._label_fn = self.label_net  # (eeg, emg or None) -> logits; prepare_inference() traces it
        self._embed_fn = self.critic_net.embed  # window (EEG, then EMG channels) -> embedding
        self._score_np = None  # prepare_inference(): the critic's last layers as numpy arrays
        self.traced = False
        norm = meta["normalisation"]
        self.eeg_scale_uv = np.asarray(norm["eeg_scale_uv"], np.float32)
        self.uses_emg = bool(meta.get("uses_emg", False))
        self.emg_scale = np.asarray(norm["emg_scale"], np.float32) if self.uses_emg else None
        if self.uses_emg and (self.emg_scale is None or self.emg_scale.ndim != 1):
            raise CopilotError("copilot uses EMG but its normalisation has no EMG scale")
        self.target_mean_m = np.asarray(norm["target_mean_m"], np.float64)
        self.target_std_m = np.asarray(norm["target_std_m"], np.float64)
        self.graph: KnowledgeGraph = graph_from_dict(meta["knowledge_graph"], source="copilot checkpoint")
        try:
            self.sensor_mode = check_sensor_mode(meta.get("sensor_mode", LEGACY_SENSOR_MODE), "metadata sensor_mode")
        except ValueError as e:
            raise CopilotError(f"copilot metadata: {e}") from None
        self.machine_modes = machine_modes(self.sensor_mode)
        missing_modes = [m for m in self.machine_modes if m not in meta["curves"] or m not in meta["thresholds"]]
        if missing_modes:
            raise CopilotError(f"copilot metadata of sensor mode {self.sensor_mode!r} lacks the curves or thresholds "
                               f"of machine mode(s) {missing_modes}")
        self.curves = {m: CalibrationCurve.from_dict(meta["curves"][m]) for m in self.machine_modes}
        self.thresholds = {m: Thresholds.from_dict(meta["thresholds"][m]) for m in self.machine_modes}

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

    sensor_mode_label = property(lambda self: SENSOR_MODE_LABELS[self.sensor_mode])

    def check_sensor_mode(self, sensor_mode: str) -> None:
        """Raise :class:`SensorModeMismatch` unless ``sensor_mode`` is the one this copilot was trained and
        calibrated for (its critic learned that mode's machine states; its thresholds fit them)."""
        check_sensor_mode(sensor_mode)
        if sensor_mode != self.sensor_mode:
            raise SensorModeMismatch(
                f"copilot {self.copilot_id} was trained and calibrated for sensor mode {self.sensor_mode!r} "
                f"({self.sensor_mode_label}), but it is asked to run in sensor mode {sensor_mode!r} "
                f"({SENSOR_MODE_LABELS[sensor_mode]}); use a copilot of mode {sensor_mode!r} (an empty checkpoint "
                f"gives the default copilot of each mode) or run it in mode {self.sensor_mode!r}")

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
        for m in self.machine_modes:
            thr, r, p = self.curves[m].select(fraction, margin, z)
            self.thresholds[m] = thr
            out[m] = {"thresholds": thr.to_dict(), "val_retained": r, "val_pcc": p}
        self.meta["target_retained_fraction"] = fraction
        self.meta["retained_margin"] = margin
        self.meta["retained_z"] = z
        self.meta["thresholds"] = {m: self.thresholds[m].to_dict() for m in self.machine_modes}
        return out

    # ------------------------------------------------------------------ networks
    def prepare_inference(self, log=None) -> "Copilot":
        """Run the label model and the critic's window part traced and frozen with TorchScript (the
        same outputs to float precision, in less time per window; see :mod:`bci_learning.traced`): for
        a node, which judges a window at a time. ``log`` is told why, when a network stays eager."""
        from bci_learning.traced import traced_eeg_emg, traced_for_inference

        c, t = self.eeg_scale_uv.shape[0], self.window
        ce = self.emg_scale.shape[0] if self.uses_emg else 0
        label = traced_eeg_emg(self.label_net, c, ce, t, log=log)
        self._label_fn = label or self.label_net
        self._embed_fn = traced_for_inference(self.critic_net, self.critic_net.embed, [(2, c + ce, t)], log=log)
        self.traced = label is not None and self._embed_fn is not self.critic_net.embed
        self._score_np = _numpy_head(self.critic_net)
        if self._score_np is None and log is not None:
            log("the critic's head is not Linear-ELU-Dropout-Linear: it runs in torch")
        return self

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
        out = [torch.softmax(self._label_fn(x[a:a + batch_size], None if xe is None else xe[a:a + batch_size]),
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
        emb = torch.cat([self._embed_fn(w[a:a + batch_size]) for a in range(0, w.shape[0], batch_size)]) \
            if w.shape[0] else torch.zeros(0, self.critic_net.eeg_proj.out_features)
        return self.confidence_from_embedding(emb.numpy(), y_pred_m, state)

    @torch.no_grad()
    def window_features(self, eeg_windows: np.ndarray, emg_windows: np.ndarray | None = None,
                        batch_size: int = 512) -> tuple[np.ndarray, np.ndarray]:
        """What the networks compute from the windows alone, in one pass: the label model's state
        probabilities (N, 5) and the critic's window embedding (N, hidden) (see
        :meth:`confidence_from_embedding`). A streaming copilot computes them as soon as a window's
        samples are in, while the decoder decodes the same window."""
        x, xe = self._inputs(eeg_windows, emg_windows)
        w = x if xe is None else torch.cat([x, xe], dim=1)
        probs, emb = [], []
        for a in range(0, x.shape[0], batch_size):
            b = a + batch_size
            probs.append(torch.softmax(self._label_fn(x[a:b], None if xe is None else xe[a:b]), dim=1))
            emb.append(self._embed_fn(w[a:b]))
        if not probs:
            return np.zeros((0, N_STATES)), np.zeros((0, self.critic_net.eeg_proj.out_features), np.float32)
        return torch.cat(probs).numpy().astype(np.float64), torch.cat(emb).numpy()

    def confidence_from_embedding(self, embedding: np.ndarray, y_pred_m: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Critic's confidence (N,) from the windows' embeddings (N, hidden) (:meth:`window_features`), the
        decoder's outputs (N, 6, m) and the machine's states (N,); the same as :meth:`confidence`."""
        h = np.ascontiguousarray(embedding, dtype=np.float32)
        d = self.decoder_out_in(y_pred_m)
        st = np.asarray(state, dtype=np.int64).reshape(-1)
        if st.shape[0] != h.shape[0] or d.shape[0] != h.shape[0]:
            raise ValueError(f"confidence needs N of everything: windows {h.shape[0]}, outputs {d.shape[0]}, "
                             f"states {st.shape[0]}")
        if not h.shape[0]:
            return np.zeros(0)
        if st.min() < 0 or st.max() >= N_STATES:
            raise ValueError(f"states must be in 0..{N_STATES - 1}, got {sorted(set(st.tolist()))}")
        if self._score_np is not None:  # the same arithmetic in float32, without torch's per-op cost
            w_emb, w_out, w_state, b1, w2, b2 = self._score_np
            a = h @ w_emb + d @ w_out + w_state[st] + b1  # the one-hot state picks a row
            a = np.where(a > 0, a, np.expm1(np.minimum(a, 0)))  # ELU (alpha 1)
            z = (a @ w2 + b2)[:, 0].astype(np.float64)
            return 1.0 / (1.0 + np.exp(-z))
        with torch.no_grad():
            oh = torch.nn.functional.one_hot(torch.from_numpy(st), N_STATES).float()
            return torch.sigmoid(self.critic_net.score(torch.from_numpy(h), torch.from_numpy(d), oh)).numpy() \
                .astype(np.float64)

    def decide(self, confidence: np.ndarray, state: np.ndarray, classifier_state: np.ndarray,
               mode: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(unrely, threshold, accepted) per point from confidence, states and each point's machine mode."""
        conf = np.asarray(confidence, np.float64).reshape(-1)
        state = np.asarray(state, np.int64).reshape(-1)
        cls = np.asarray(classifier_state, np.int64).reshape(-1)
        mode = np.asarray(mode)
        unrely = cls != state
        thr = np.zeros(conf.shape[0])
        unknown = set(np.unique(mode).tolist()) - set(self.machine_modes)
        if unknown:
            raise ValueError(f"points in machine mode(s) {sorted(unknown)}, which a copilot of sensor mode "
                             f"{self.sensor_mode!r} has no thresholds for (it has {list(self.machine_modes)})")
        for m in self.machine_modes:
            sel = mode == m
            if sel.any():
                thr[sel] = point_thresholds(state[sel], unrely[sel], self.thresholds[m])
        return unrely, thr, conf >= thr

    def new_machine(self, *, use_sensors: bool | None = None, log=None,
                    keep_history: bool | int = True) -> StateMachine:
        """A fresh state machine following this copilot's knowledge graph; ``use_sensors`` defaults to
        the copilot's sensor mode (a copilot of mode ``none`` never takes sensors)."""
        if use_sensors is None:
            use_sensors = uses_sensors(self.sensor_mode)
        if use_sensors and not uses_sensors(self.sensor_mode):
            raise SensorModeMismatch(f"copilot {self.copilot_id} is of sensor mode 'none' (EEG only): it has no "
                                     f"thresholds for a sensor-driven machine")
        return StateMachine(self.graph, rate_hz=self.eeg_rate_hz, use_sensors=use_sensors, log=log,
                            keep_history=keep_history)

    def describe(self) -> dict:
        """Headline facts (for logs and /diagnostics)."""
        return {"copilot_id": self.copilot_id, "decoder_id": self.decoder_id, "uses_emg": self.uses_emg,
                "sensor_mode": self.sensor_mode, "window": self.window,
                "step": self.step, "target_retained_fraction": self.target_retained_fraction,
                "thresholds": {m: self.thresholds[m].to_dict() for m in self.machine_modes}}


def _numpy_head(critic_net) -> tuple | None:
    """The critic's head (Linear, ELU, Dropout, Linear: eval mode) as float32 numpy arrays (the first
    layer's weights for the embedding, the decoder's outputs and the state, transposed; its bias; the
    second layer's weights, transposed, and bias), for scoring one point at a time without torch's cost
    per operation (a few µs instead of about 0.2 ms); None for another head, which then runs in torch."""
    head = getattr(critic_net, "head", None)
    mods = list(head) if isinstance(head, torch.nn.Sequential) else []
    if len(mods) != 4 or not (isinstance(mods[0], torch.nn.Linear) and isinstance(mods[1], torch.nn.ELU)
                              and float(mods[1].alpha) == 1.0 and isinstance(mods[2], torch.nn.Dropout)
                              and isinstance(mods[3], torch.nn.Linear) and mods[3].out_features == 1):
        return None
    arr = lambda t: np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)  # noqa: E731
    n_emb, n_out = critic_net.eeg_proj.out_features, critic_net.n_decoder_outputs
    w1 = arr(mods[0].weight)
    if w1.shape[1] != n_emb + n_out + critic_net.n_states:
        return None
    return (np.ascontiguousarray(w1[:, :n_emb].T), np.ascontiguousarray(w1[:, n_emb:n_emb + n_out].T),
            np.ascontiguousarray(w1[:, n_emb + n_out:].T), arr(mods[0].bias), np.ascontiguousarray(arr(mods[3].weight).T),
            arr(mods[3].bias))
