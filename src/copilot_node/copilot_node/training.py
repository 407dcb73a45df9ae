"""Training and calibration of a copilot for one trained decoder, on the decoder's own split.

:func:`train_copilot` runs four stages, none of which sees a test lift:

1. **Label model** (the decoder's architecture and inputs, 5 outputs): trained on the training lifts'
   windows, each labelled with the motion state at the window's last sample; class-weighted
   cross-entropy (weights inversely proportional to each state's share of the training windows, so
   the short LIFTING phase counts); early stopping and selection on the validation lifts' balanced
   accuracy (mean per-state recall).
2. **Decoder errors on unseen lifts**, two ways (``critic_data``):
   ``'crossfit'`` (default): the training lifts are dealt into ``n_folds`` folds; for each fold a
   decoder of the same recipe (``bci_learning.training.train_decoder``, early-stopped on the
   validation lifts) is trained on the other folds and predicts the held-out fold. Every training
   lift thus gets predictions from a decoder that never saw it, nor any of its samples (each lift
   is its own samples of the series, ``bci_data.series``; checked for every fold): errors of the
   kind the real decoder makes on new lifts, not its (much smaller) training-set errors. ``'validation'``: the real
   decoder's predictions on a seeded half of the validation lifts (it never trained on them); the
   other half then selects the critic and calibrates the thresholds. Cheaper (no fold decoders) and
   exactly the deployed decoder's errors, at the price of fewer lifts for each use.
3. **Critic**: inputs are the window, the (cross-fitted) decoder output and the state machine's state
   as the copilot's sensor mode has it (``cfg.sensor_mode``, :func:`machine_states`: ``none``, the
   machine following the label model alone; ``recorded`` and ``robot``, the machine driven by the
   recorded grasp, the only touch recorded offline); target: whether the point's midpoint error (Euclidean, m) is under the
   tolerance of its machine state, the ``tolerance_quantile`` (default median) of the cross-fitted
   errors of that state's points (``tolerance_by_state``, default; False: one tolerance for all
   points). The thresholds are set per state, so only the critic's ranking of points *within* a
   state can do more than dropping whole states; with one tolerance for all, the critic mostly
   learns which states err more (the state machine already knows that), and its confidence ranks
   few points within a state. Loss: binary cross-entropy on the logit. Early stopping and selection
   on validation lifts, scored with the real decoder's predictions there (ROC AUC of confidence
   against "error under the tolerance").
4. **Calibration** (:func:`calibrate_machine_mode`) on the validation lifts (with ``'validation'``: the
   half the critic did not learn from) with the real decoder, for each machine mode of the sensor mode
   (``none``: the label model alone; with sensors: driven by the sensors, and following the label model
   alone for when they go silent); for each, ``copilot_node.gating.calibrate``
   gives the PCC-against-retained-fraction curve (the headline PCC, mean of the axes, by default;
   ``calibration_objective``) and thresholds are selected for
   ``target_retained_fraction`` with headroom (``retained_z`` standard errors of the retained fraction
   across validation lifts, plus ``retained_margin``) so that unseen lifts keep the target. The
   report holds, per mode, the selected gating beside dropping the same fraction of validation points
   at random and within the same states (``copilot_node.evaluate.gating_baselines``), and the
   evidence on UNRELY points (their share, their median error against the agreeing points', and how
   many points UNRELY's threshold rejects that their state's would accept).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import torch

from .copilot import COPILOT_FORMAT_VERSION, Copilot
from .copilot_lifts import CopilotLift
from .offline_gating import gate_lift, lift_windows, run_machine
from .gating import CalibrationCurve, Thresholds, calibrate, point_thresholds
from .sensor_modes import SENSOR_NONE, SENSOR_MODE_LABELS, check_sensor_mode, machine_modes, uses_sensors
from .knowledge_graph import load_knowledge_graph
from .networks import build_critic, build_label_model, critic_config, label_model_config
from .state_machine import MODE_SENSORS, StateMachine
from .states import N_STATES, STATE_NAMES, UNLABELLED

__all__ = ["CopilotTrainConfig", "train_copilot", "machine_states", "calibrate_machine_mode", "ModeCalibration",
           "unrely_only_rejections", "roc_auc", "balanced_accuracy", "confusion_matrix", "describe_calibration"]


@dataclass
class CopilotTrainConfig:
    """Settings of one copilot training run (stored in the checkpoint's metadata).

    Attributes
    ----------
    sensor_mode : {'none', 'recorded', 'robot'}
        The copilot's sensor source (``copilot_node.sensor_modes``; default 'none', EEG only): which
        machine states the critic learns from and which machine modes are calibrated.
    critic_data : {'crossfit', 'validation'}
        Where the critic learns the decoder's errors: 'crossfit' (default) from fold decoders of the
        same recipe on the training lifts they did not see; 'validation' from the decoder itself on
        one half of the validation lifts, the other half selecting the critic and calibrating the
        thresholds (no fold decoders: much cheaper, fewer calibration lifts).
    n_folds : int
        Folds of the training lifts for the cross-fitted decoder errors (>= 2).
    fold_max_epochs, fold_max_time_s : int / float or None
        Budget of each fold decoder (None: the decoder's own recipe).
    fold_overrides : dict
        Other ``bci_learning.training.TrainConfig`` fields for the fold decoders.
    label_overrides : dict
        Architecture overrides for the label model (default: exactly the decoder's sizes).
    label_max_epochs, label_patience, label_batch_size : int
    label_lr, label_weight_decay : float
    label_max_time_s : float or None
    critic_overrides : dict
        ``copilot_node.networks.critic_config`` overrides.
    critic_max_epochs, critic_patience, critic_batch_size : int
    critic_lr, critic_weight_decay : float
    critic_max_time_s : float or None
    tolerance_quantile : float
        Quantile of the cross-fitted midpoint errors that defines a trustworthy point (0..1).
    tolerance_by_state : bool
        One tolerance per machine state (the quantile of that state's errors; default), or one for all.
    calibration_objective : {'pcc_mean', 'pcc_concat_paper'}
        What the threshold calibration maximises (``copilot_node.gating.calibrate``).
    target_retained_fraction : float
        Fraction of points to keep (0..1], default 0.8.
    retained_margin : float
        Fixed extra fraction kept on validation when selecting thresholds.
    retained_z : float
        Headroom in standard errors (across validation lifts) of the retained fraction: thresholds
        keep ``retained - retained_z * se >= target + retained_margin`` on validation.
    min_retained : float
        Lowest retained fraction the calibration curve explores.
    min_state_retained : float
        Each state keeps at least this fraction of its validation points (``gating.calibrate``).
    step_fraction : float
        Greedy calibration step (fraction of the points).
    seed : int
    graph_path : str or None
        Knowledge graph file (default: the packaged one).
    """

    sensor_mode: str = SENSOR_NONE
    critic_data: str = "crossfit"
    n_folds: int = 3
    fold_max_epochs: int | None = None
    fold_max_time_s: float | None = None
    fold_overrides: dict = field(default_factory=dict)
    label_overrides: dict = field(default_factory=dict)
    label_max_epochs: int = 15
    label_patience: int = 4
    label_batch_size: int = 64
    label_lr: float = 1e-3
    label_weight_decay: float = 1e-4
    label_max_time_s: float | None = None
    critic_overrides: dict = field(default_factory=dict)
    critic_max_epochs: int = 40
    critic_patience: int = 6
    critic_batch_size: int = 128
    critic_lr: float = 1e-3
    critic_weight_decay: float = 1e-4
    critic_max_time_s: float | None = None
    tolerance_quantile: float = 0.5
    tolerance_by_state: bool = True
    calibration_objective: str = "pcc_mean"
    target_retained_fraction: float = 0.8
    retained_margin: float = 0.0
    retained_z: float = 3.0
    min_retained: float = 0.2
    min_state_retained: float = 0.25
    step_fraction: float = 0.005
    seed: int = 0
    graph_path: str | None = None

    def __post_init__(self):
        check_sensor_mode(self.sensor_mode, "CopilotTrainConfig.sensor_mode")
        if self.critic_data not in ("crossfit", "validation"):
            raise ValueError(f"critic_data must be 'crossfit' or 'validation', got {self.critic_data!r}")
        if int(self.n_folds) < 2:
            raise ValueError(f"n_folds must be >= 2, got {self.n_folds!r}")
        if not 0.0 < float(self.tolerance_quantile) < 1.0:
            raise ValueError(f"tolerance_quantile must be in (0, 1), got {self.tolerance_quantile!r}")
        if not 0.0 < float(self.target_retained_fraction) <= 1.0:
            raise ValueError(f"target_retained_fraction must be in (0, 1], got {self.target_retained_fraction!r}")
        if not 0.0 <= float(self.retained_margin) < 0.5:
            raise ValueError(f"retained_margin must be in [0, 0.5), got {self.retained_margin!r}")
        from .gating import OBJECTIVES

        if self.calibration_objective not in OBJECTIVES:
            raise ValueError(f"calibration_objective must be one of {OBJECTIVES}, got {self.calibration_objective!r}")

    def to_dict(self) -> dict:
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.__dict__.items()}


# ---------------------------------------------------------------------------------------------------
# Scores
# ---------------------------------------------------------------------------------------------------
def roc_auc(score: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` for the boolean ``positive`` (ties get average ranks)."""
    from scipy.stats import rankdata

    score = np.asarray(score, np.float64).ravel()
    positive = np.asarray(positive, bool).ravel()
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    r = rankdata(score)
    return float((r[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def confusion_matrix(true: np.ndarray, pred: np.ndarray, n_classes: int = N_STATES) -> np.ndarray:
    """Counts (n_classes, n_classes): row = true state, column = predicted; unlabelled (-1) left out."""
    true = np.asarray(true, np.int64).ravel()
    pred = np.asarray(pred, np.int64).ravel()
    ok = (true >= 0) & (true < n_classes)
    cm = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(cm, (true[ok], pred[ok]), 1)
    return cm


def balanced_accuracy(true: np.ndarray, pred: np.ndarray, n_classes: int = N_STATES) -> float:
    """Mean per-class recall over the classes present."""
    cm = confusion_matrix(true, pred, n_classes)
    n = cm.sum(axis=1)
    rec = np.diag(cm)[n > 0] / n[n > 0]
    return float(rec.mean()) if rec.size else float("nan")


# ---------------------------------------------------------------------------------------------------
# Batches
# ---------------------------------------------------------------------------------------------------
class _Batches:
    """Re-iterable batches over rows of a decoder WindowIndex, as tensors.

    ``kind='label'``: ``((eeg, emg or None), target)``; ``kind='critic'``: ``((window, decoder_out,
    state_onehot), target)`` with the EMG channels appended to the EEG ones in ``window``.
    """

    def __init__(self, index, rows: np.ndarray, target: np.ndarray, extra: Sequence[np.ndarray] = (),
                 batch_size: int = 64, shuffle: bool = False, seed: int = 0, kind: str = "label"):
        if len(rows) == 0:
            raise ValueError("no windows to batch")
        if kind not in ("label", "critic"):
            raise ValueError(f"kind must be 'label' or 'critic', got {kind!r}")
        self.index, self.rows = index, np.asarray(rows, np.int64)
        self.target = torch.from_numpy(np.ascontiguousarray(target))
        self.extra = [torch.from_numpy(np.ascontiguousarray(e, dtype=np.float32)) for e in extra]
        self.batch_size, self.shuffle, self.kind = int(batch_size), bool(shuffle), kind
        self._rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return -(-len(self.rows) // self.batch_size)

    def __iter__(self):
        order = self._rng.permutation(len(self.rows)) if self.shuffle else np.arange(len(self.rows))
        for a in range(0, len(order), self.batch_size):
            sel = order[a:a + self.batch_size]
            x, xe, _ = self.index.batch(self.rows[sel])
            xt = torch.from_numpy(x)
            et = None if xe is None else torch.from_numpy(xe)
            if self.kind == "label":
                inputs = (xt, et)
            else:
                w = xt if et is None else torch.cat([xt, et], dim=1)
                inputs = (w, *[e[sel] for e in self.extra])
            yield inputs, self.target[sel]


def _window_table(index, lifts_by_key: dict) -> dict:
    """Per window of a WindowIndex: its lift key, last sample and label at the last sample."""
    keys = [index.lift_keys[i] for i in index.lift_of]
    labels = np.array([lifts_by_key[k].labels[s] for k, s in zip(keys, index.last_sample)], np.int64)
    return {"keys": keys, "labels": labels}


def _mid(y6: np.ndarray) -> np.ndarray:
    from bci_learning.metrics import midpoint

    return midpoint(y6)


def _log(msg: str, progress: bool) -> None:
    if progress:
        import sys

        print(f"[copilot_node] {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------------
# Stages (named, typed: the machine's states for the critic, the calibration of one machine mode)
# ---------------------------------------------------------------------------------------------------
def machine_states(copilot: Copilot, lift: CopilotLift, last_samples: np.ndarray, sensor_mode: str) -> np.ndarray:
    """The state machine's state (int64 (N,)) at each of ``last_samples`` of one lift, as a copilot of
    ``sensor_mode`` has it: with sensors (``recorded``, ``robot``), driven by the lift's recorded grasp
    and events; with ``none``, following ``copilot``'s label model alone, stepped through every window
    of the decoder's schedule in order (the filter's state depends on the windows before), read at
    ``last_samples`` (each must be a scheduled window's last sample)."""
    last_samples = np.asarray(last_samples, np.int64).reshape(-1)
    if uses_sensors(sensor_mode):
        machine = StateMachine(copilot.graph, rate_hz=copilot.eeg_rate_hz, use_sensors=True, keep_history=False)
        return run_machine(machine, lift, last_samples)[0]
    ws = lift_windows(lift, copilot.window, copilot.delay_samples, copilot.step)
    probs = copilot.label_probabilities(ws.eeg, ws.emg if copilot.uses_emg else None)
    machine = StateMachine(copilot.graph, rate_hz=copilot.eeg_rate_hz, use_sensors=False, keep_history=False)
    state = run_machine(machine, lift, ws.last_sample, probs)[0]
    pos = {int(x): j for j, x in enumerate(ws.last_sample)}
    missing = [int(x) for x in last_samples if int(x) not in pos]
    if missing:
        raise ValueError(f"lift {lift.key}: windows ending at {missing[:4]} are not on the decoder's schedule")
    return state[[pos[int(x)] for x in last_samples]]


def unrely_only_rejections(confidence: np.ndarray, state: np.ndarray, unrely: np.ndarray,
                           thresholds: Thresholds) -> int:
    """Points that UNRELY's threshold alone rejects: flagged UNRELY, their confidence clearing their
    state's threshold but not ``max(state's, UNRELY's)``. 0 where UNRELY's threshold is at or below every
    UNRELY point's state threshold: UNRELY then adds nothing to the gating."""
    conf = np.asarray(confidence, np.float64).reshape(-1)
    st = np.asarray(state, np.int64).reshape(-1)
    un = np.asarray(unrely, bool).reshape(-1)
    plain = point_thresholds(st, np.zeros_like(un), thresholds)
    return int(np.sum(un & (conf >= plain) & (conf < point_thresholds(st, un, thresholds))))


@dataclass
class ModeCalibration:
    """One machine mode's calibration on validation lifts (:func:`calibrate_machine_mode`).

    Attributes
    ----------
    curve : CalibrationCurve
    thresholds : Thresholds, selected for the target retained fraction with headroom
    report : dict, validation figures (retained, PCC, baselines, UNRELY evidence)
    gated : list of GatedLift, the validation lifts gated with the selected thresholds
    """

    curve: CalibrationCurve
    thresholds: Thresholds
    report: dict
    gated: list


def calibrate_machine_mode(copilot: Copilot, calib_lifts: Sequence[CopilotLift], cache: dict, machine_mode: str,
                           cfg: CopilotTrainConfig) -> ModeCalibration:
    """Calibrate the thresholds of one machine mode (``sensors`` or ``label_model``) on validation lifts.

    Parameters
    ----------
    copilot : Copilot, with the trained label model and critic
    calib_lifts : the validation lifts that calibrate (the decoder never trained on them)
    cache : lift key -> (windows, decoder outputs (N, 6) m, label probabilities (N, 5))
    machine_mode : 'sensors' (the machine driven by the recorded grasp) or 'label_model'
    cfg : CopilotTrainConfig (target, headroom, calibration settings)

    Returns
    -------
    ModeCalibration
    """
    from .evaluate import gating_baselines
    from .gating import gate

    gated = [gate_lift(copilot, lift, pred_m=cache[lift.key][1], windows=cache[lift.key][0],
                       probabilities=cache[lift.key][2], use_sensors=(machine_mode == MODE_SENSORS))
             for lift in calib_lifts]
    confidence = np.concatenate([g.confidence for g in gated])
    state = np.concatenate([g.state for g in gated])
    unrely = np.concatenate([g.unrely for g in gated])
    pred_mid_m = np.concatenate([g.pred_mid_m for g in gated])
    true_mid_m = np.concatenate([g.true_mid_m for g in gated])
    lift_of = np.concatenate([np.full(len(g), i) for i, g in enumerate(gated)])
    curve = calibrate(confidence, state, unrely, pred_mid_m, true_mid_m, lift_index=lift_of,
                      min_retained=cfg.min_retained, min_state_retained=cfg.min_state_retained,
                      step_fraction=cfg.step_fraction, objective=cfg.calibration_objective)
    thresholds, retained, pcc = curve.select(cfg.target_retained_fraction, cfg.retained_margin, cfg.retained_z)
    accepted = gate(confidence, state, unrely, thresholds)
    baselines = gating_baselines(pred_mid_m, true_mid_m, accepted, state, unrely, lift_of, n_draws=100, n_boot=0,
                                 seed=cfg.seed)
    err = np.linalg.norm(pred_mid_m - true_mid_m, axis=1)
    report = {"objective": cfg.calibration_objective, "val_points": int(confidence.size),
              "val_ungated_pcc": curve.ungated_pcc, "val_retained": retained, "val_pcc": pcc,
              "thresholds": thresholds.to_dict(), "val_unrely_fraction": float(unrely.mean()),
              "val_unrely_only_rejected": unrely_only_rejections(confidence, state, unrely, thresholds),
              "val_headline_ungated": baselines["ungated"], "val_headline_gated": baselines["gated"],
              "val_random_drop_pcc_mean": baselines["random"]["pcc_mean"],
              "val_random_drop_pcc_mean_sd": baselines["random"]["pcc_mean_sd"],
              "val_state_matched_random_pcc_mean": baselines["state_matched_random"]["pcc_mean"],
              "val_unrely_median_error_m": float(np.median(err[unrely])) if unrely.any() else float("nan"),
              "val_agreeing_median_error_m": float(np.median(err[~unrely])) if (~unrely).any() else float("nan")}
    for g in gated:  # the selected thresholds' decisions
        g.threshold = point_thresholds(g.state, g.unrely, thresholds)
        g.accepted = g.confidence >= g.threshold
    return ModeCalibration(curve, thresholds, report, gated)


# ---------------------------------------------------------------------------------------------------
# Training: the stages of train_copilot, each a function of what the stages before it made
# ---------------------------------------------------------------------------------------------------
@dataclass
class _TrainingContext:
    """What every stage of :func:`train_copilot` reads: the decoder, the settings, the split and its
    lifts (training and validation, in the split's order), the knowledge graph."""

    decoder: object
    cfg: CopilotTrainConfig
    split: object
    lifts_by_key: dict
    train_lifts: list
    val_lifts: list
    graph: object
    progress: bool

    @property
    def window(self) -> int:
        return self.decoder.window

    @property
    def delay(self) -> int:
        return self.decoder.delay_samples

    @property
    def step(self) -> int:
        return self.decoder.step

    @property
    def use_emg(self) -> bool:
        return self.decoder.uses_emg

    def window_index(self, lifts: Sequence[CopilotLift]):
        """The decoder's WindowIndex of ``lifts`` (its windows, normalisation and inputs)."""
        from bci_learning.training_data import build_window_index

        return build_window_index([lift.record for lift in lifts], self.decoder.normalisation, window=self.window,
                                  delay_samples=self.delay, step=self.step, use_emg=self.use_emg)

    def windows_of(self, lift: CopilotLift):
        """The decoder's scheduled windows of one lift (``offline_gating.lift_windows``)."""
        return lift_windows(lift, self.window, self.delay, self.step)


def _training_context(lifts: Sequence[CopilotLift], decoder, cfg: CopilotTrainConfig, split,
                      progress: bool) -> _TrainingContext:
    """The context of a training run: the decoder's split (stored in its metadata unless given), every
    lift of its training and validation parts present (with EMG when the decoder fuses it)."""
    from bci_data.split import Split, lift_key

    if split is None:
        try:
            split = Split.from_dict(decoder.meta["training"]["split"])
        except KeyError:
            raise ValueError(f"decoder {decoder.model_id} stores no split in meta['training']['split']; "
                             "pass split=") from None
    lifts_by_key = {lift.key: lift for lift in lifts}
    missing = [lift_key(k) for k in list(split.train) + list(split.val) if k not in lifts_by_key]
    if missing:
        raise ValueError(f"the decoder's split names lifts not given to train_copilot: {missing[:6]}"
                         f"{' ...' if len(missing) > 6 else ''}")
    if decoder.uses_emg and any(lifts_by_key[k].emg is None for k in split.train):
        raise ValueError(f"decoder {decoder.model_id} fuses EMG: load the lifts with use_emg=True")
    return _TrainingContext(decoder, cfg, split, lifts_by_key, [lifts_by_key[k] for k in split.train],
                            [lifts_by_key[k] for k in split.val], load_knowledge_graph(cfg.graph_path), progress)


class _StageClock:
    """Seconds of each stage of a training run, in order."""

    def __init__(self):
        self.seconds: dict = {}
        self._since = time.perf_counter()

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = round(now - self._since, 2)
        self._since = now


@dataclass
class LabelModelStage:
    """Stage 1 of :func:`train_copilot`: the label model and the windows it was trained on.

    Attributes
    ----------
    net : torch.nn.Module, the label model (eval mode)
    config : dict, its architecture (``networks.label_model_config``)
    train_index, val_index : WindowIndex, the decoder's windows of the training and validation lifts
    train_lift_keys : list, the lift key of each training window
    """

    net: torch.nn.Module
    config: dict
    train_index: object
    val_index: object
    train_lift_keys: list


def _label_class_weights(train_labels: np.ndarray, report: dict) -> np.ndarray:
    """Cross-entropy weights of the states, inversely proportional to their share of the training
    windows (0 for a state without any); counts and weights go into ``report``."""
    counts = np.bincount(train_labels, minlength=N_STATES).astype(np.float64)
    weights = np.where(counts > 0, counts.sum() / (N_STATES * np.maximum(counts, 1)), 0.0)
    report["label_train_counts"] = dict(zip(STATE_NAMES, counts.astype(int).tolist()))
    report["label_class_weights"] = dict(zip(STATE_NAMES, weights.round(4).tolist()))
    return weights


def _train_label_model(ctx: _TrainingContext, report: dict, clock: _StageClock,
                       label_from: Copilot | None) -> LabelModelStage:
    """Stage 1: the label model on the training windows, labelled with the motion state at their last
    sample, selected on the validation windows' balanced accuracy (or reused from ``label_from``)."""
    from bci_learning.training import fit

    cfg = ctx.cfg
    train_index, val_index = ctx.window_index(ctx.train_lifts), ctx.window_index(ctx.val_lifts)
    clock.done("windows")
    train_table = _window_table(train_index, ctx.lifts_by_key)
    val_table = _window_table(val_index, ctx.lifts_by_key)
    train_rows = np.flatnonzero(train_table["labels"] != UNLABELLED)
    val_rows = np.flatnonzero(val_table["labels"] != UNLABELLED)
    if train_rows.size == 0 or val_rows.size == 0:
        raise ValueError("no labelled windows: the lifts' event times give no motion states")
    weights = _label_class_weights(train_table["labels"][train_rows], report)
    label_config = label_model_config(ctx.decoder.meta["model"], **cfg.label_overrides)
    torch.manual_seed(cfg.seed)
    label_net = build_label_model(label_config)
    if label_from is not None:
        if label_from.decoder_id != ctx.decoder.model_id:
            raise ValueError(f"label_from belongs to decoder {label_from.decoder_id}, not {ctx.decoder.model_id}")
        _log("label model reused from another copilot of this decoder", ctx.progress)
        label_config, label_net = label_from.meta["label_model"], label_from.label_net
        report["label_model"] = {**{k: v for k, v in label_from.meta["metrics"]["val"]["label_model"].items()
                                    if k != "val_confusion"}, "reused": True}
    else:
        class_weights = torch.tensor(weights, dtype=torch.float32)
        _log(f"label model ({label_config['name']}, 5 states) on {train_rows.size} training windows", ctx.progress)
        label_fit = fit(label_net,
                        _Batches(train_index, train_rows, train_table["labels"][train_rows],
                                 batch_size=cfg.label_batch_size, shuffle=True, seed=cfg.seed),
                        _Batches(val_index, val_rows, val_table["labels"][val_rows], batch_size=512),
                        loss_fn=lambda out, y: torch.nn.functional.cross_entropy(out, y, weight=class_weights),
                        score_fn=lambda out, y: balanced_accuracy(y.numpy(), out.argmax(dim=1).numpy()),
                        max_epochs=cfg.label_max_epochs, patience=cfg.label_patience, lr=cfg.label_lr,
                        weight_decay=cfg.label_weight_decay, max_time_s=cfg.label_max_time_s, seed=cfg.seed,
                        progress=ctx.progress, desc="label model", score_name="val_bal_acc")
        report["label_model"] = {"best_epoch": label_fit.best_epoch, "val_balanced_accuracy": label_fit.best_score,
                                 "epochs_run": label_fit.epochs_run, "train_seconds": label_fit.train_seconds}
    label_net.eval()
    clock.done("label_model")
    return LabelModelStage(label_net, label_config, train_index, val_index, train_table["keys"])


@dataclass
class CriticPoints:
    """Windows for the critic: the decoder's WindowIndex, its (cross-fitted or real) predictions
    (N, 6) m and the state machine's state at each window's last sample (N,)."""

    index: object
    pred_m: np.ndarray
    state: np.ndarray


@dataclass
class DecoderErrors:
    """Stage 2 of :func:`train_copilot`: the decoder's errors the critic learns from and is selected
    on, the lifts that calibrate, where the learned errors come from, and the fold decoders' report."""

    learn: CriticPoints
    select: CriticPoints
    calibration_lifts: list
    source: str
    fold_reports: list = field(default_factory=list)


def _machine_states_of(ctx: _TrainingContext, probe: Copilot, index) -> np.ndarray:
    """The machine's state at every window of ``index``, as the copilot's sensor mode has it."""
    state = np.zeros(len(index), np.int64)
    for i, k in enumerate(index.lift_keys):
        sel = index.lift_of == i
        state[sel] = machine_states(probe, ctx.lifts_by_key[k], index.last_sample[sel], ctx.cfg.sensor_mode)
    return state


def _real_predictions(ctx: _TrainingContext, probe: Copilot, lifts: Sequence[CopilotLift]) -> CriticPoints:
    """The decoder's own predictions for lifts it never trained on, in a WindowIndex's order."""
    index = ctx.window_index(lifts)
    pred = np.zeros((len(index), 6))
    for i, k in enumerate(index.lift_keys):
        sel = np.flatnonzero(index.lift_of == i)
        ws = ctx.windows_of(ctx.lifts_by_key[k])
        pos = {int(s): j for j, s in enumerate(ws.last_sample)}
        p = ctx.decoder.predict_m(ws.eeg, ws.emg)
        pred[sel] = p[[pos[int(s)] for s in index.last_sample[sel]]]
    return CriticPoints(index, pred, _machine_states_of(ctx, probe, index))


def _fold_decoder_config(ctx: _TrainingContext):
    """The fold decoders' TrainConfig: the decoder's own recipe with the copilot's fold budget and
    overrides."""
    from bci_learning.training import TrainConfig

    cfg = ctx.cfg
    dec_cfg = dict(ctx.decoder.meta["training"]["config"])
    if cfg.fold_max_epochs is not None:
        dec_cfg["max_epochs"] = int(cfg.fold_max_epochs)
    if cfg.fold_max_time_s is not None:
        dec_cfg["max_time_s"] = float(cfg.fold_max_time_s)
    dec_cfg.update(cfg.fold_overrides)
    known = set(TrainConfig.__dataclass_fields__)
    return TrainConfig(**{k: v for k, v in dec_cfg.items() if k in known})


def _crossfit_fold(ctx: _TrainingContext, fold: int, held_keys: list, rest_keys: list, fold_config,
                   predictions: dict) -> dict:
    """Train fold decoder ``fold`` on ``rest_keys`` (early-stopped on the validation lifts), put its
    predictions of each held-out lift's windows into ``predictions`` (lift key -> last sample ->
    (6,) m), check that the held-out windows share no sample with its lifts, and report on it."""
    from bci_data.split import Split, lift_key, shared_sample_fractions
    from bci_learning.training import train_decoder

    cfg, by_key, split = ctx.cfg, ctx.lifts_by_key, ctx.split
    _log(f"fold decoder {fold + 1}/{cfg.n_folds}: trained on {len(rest_keys)} lifts, predicts "
         f"{len(held_keys)}", ctx.progress)
    fold_training = [by_key[x].record for x in rest_keys + list(split.val)]
    fold_decoder, _ = train_decoder(fold_training, fold_config,
                                    split=Split(rest_keys, list(split.val), [], split.seed),
                                    progress=ctx.progress, desc=f"fold decoder {fold + 1}/{cfg.n_folds}")
    errors = []
    for key in held_keys:
        ws = ctx.windows_of(by_key[key])
        pred = fold_decoder.predict_m(ws.eeg, ws.emg)
        predictions[key] = dict(zip(ws.last_sample.tolist(), pred))
        errors.append(np.linalg.norm(_mid(pred) - _mid(ws.y), axis=1))
    # each lift's record is its own samples of the series: the held-out windows share none with the
    # fold decoder's training and validation windows (measured, not assumed)
    shared = shared_sample_fractions(
        {"held_out": [by_key[x].record for x in held_keys], "fold_training": fold_training},
        window=ctx.window, delay_samples=ctx.delay, step=ctx.step)["held_out|fold_training"]
    if shared["inputs"] or shared["targets"]:
        raise ValueError(f"fold {fold + 1}: {shared['inputs']:.1%} of the held-out input samples lie in the "
                         "fold decoder's training lifts; load the lifts through bci_data.series")
    return {"held_out": [lift_key(x) for x in held_keys],
            "val_concatenated_pcc": fold_decoder.meta["metrics"]["val"]["pcc_overall"],
            "held_out_median_error_m": float(np.median(np.concatenate(errors))),
            "held_out_samples_shared_with_training": shared}


def _crossfit_errors(ctx: _TrainingContext, probe: Copilot, labels: LabelModelStage) -> DecoderErrors:
    """Stage 2, 'crossfit': every training lift predicted by a fold decoder that never saw it; the
    real decoder's predictions of the validation lifts select the critic and calibrate."""
    cfg, train_lifts = ctx.cfg, ctx.train_lifts
    fold_config = _fold_decoder_config(ctx)
    order = np.random.default_rng([cfg.seed, 7]).permutation(len(train_lifts))
    folds = [sorted(int(i) for i in order[k::cfg.n_folds]) for k in range(cfg.n_folds)]
    predictions: dict = {}
    fold_reports = []
    for k, held in enumerate(folds):
        held_keys = [train_lifts[i].key for i in held]
        rest_keys = [train_lifts[i].key for i in range(len(train_lifts)) if i not in set(held)]
        fold_reports.append(_crossfit_fold(ctx, k, held_keys, rest_keys, fold_config, predictions))
    index = labels.train_index
    pred = np.stack([predictions[k][int(s)] for k, s in zip(labels.train_lift_keys, index.last_sample)])
    learn = CriticPoints(index, pred, _machine_states_of(ctx, probe, index))
    return DecoderErrors(learn, _real_predictions(ctx, probe, ctx.val_lifts), ctx.val_lifts,
                         f"{cfg.n_folds}-fold cross-fitted decoder predictions on the training lifts", fold_reports)


def _validation_errors(ctx: _TrainingContext, probe: Copilot, report: dict) -> DecoderErrors:
    """Stage 2, 'validation': the real decoder's errors on a seeded half of the validation lifts; the
    other half selects the critic and calibrates (their keys go into ``report``)."""
    from bci_data.split import lift_key

    val_lifts = ctx.val_lifts
    order = np.random.default_rng([ctx.cfg.seed, 11]).permutation(len(val_lifts))
    half = (len(val_lifts) + 1) // 2
    critic_lifts = [val_lifts[i] for i in sorted(order[:half])]
    calibration_lifts = [val_lifts[i] for i in sorted(order[half:])]
    if len(calibration_lifts) < 2:
        raise ValueError(f"critic_data='validation' needs at least 3 validation lifts, got {len(val_lifts)}")
    learn = _real_predictions(ctx, probe, critic_lifts)
    select = _real_predictions(ctx, probe, calibration_lifts)
    source = (f"the decoder's predictions on {len(critic_lifts)} validation lifts (selection and calibration "
              f"on the other {len(calibration_lifts)})")
    report["critic_lifts"] = [lift_key(lift.key) for lift in critic_lifts]
    report["calibration_lifts"] = [lift_key(lift.key) for lift in calibration_lifts]
    return DecoderErrors(learn, select, calibration_lifts, source)


@dataclass
class CriticStage:
    """Stage 3 of :func:`train_copilot`: the critic and the tolerances that define its target.

    Attributes
    ----------
    net : torch.nn.Module, the critic (eval mode)
    tolerance_m : float, the quantile of all learned midpoint errors
    tolerance_by_state_m : (N_STATES,) float, per machine state (the global one where a state has
        fewer than 10 points, or everywhere without ``tolerance_by_state``)
    """

    net: torch.nn.Module
    tolerance_m: float
    tolerance_by_state_m: np.ndarray

    def by_state_dict(self, cfg: CopilotTrainConfig) -> dict | None:
        """The per-state tolerances by state name (None without ``tolerance_by_state``)."""
        return dict(zip(STATE_NAMES, self.tolerance_by_state_m.tolist())) if cfg.tolerance_by_state else None


def _critic_architecture(ctx: _TrainingContext) -> dict:
    """The critic's configuration for the decoder's window and channels (EMG appended when fused)."""
    meta_d = ctx.decoder.meta
    n_ch = len(meta_d["eeg_channels"]) + (len(meta_d.get("emg_channels") or ()) if ctx.use_emg else 0)
    return critic_config(n_channels=n_ch, n_samples=ctx.window, **ctx.cfg.critic_overrides)


def _midpoint_errors(points: CriticPoints) -> np.ndarray:
    """Euclidean midpoint error (m) of each point's prediction."""
    return np.linalg.norm(_mid(points.pred_m) - _mid(points.index.y_m), axis=1)


def _tolerances(learn_errors: np.ndarray, learn_states: np.ndarray, cfg: CopilotTrainConfig
                ) -> tuple[float, np.ndarray]:
    """The global tolerance and one per machine state (a state without 10 points takes the global)."""
    tol = float(np.quantile(learn_errors, cfg.tolerance_quantile))
    tol_by_state = np.full(N_STATES, tol)
    if cfg.tolerance_by_state:
        for s_id in range(N_STATES):
            if np.sum(learn_states == s_id) >= 10:
                tol_by_state[s_id] = float(np.quantile(learn_errors[learn_states == s_id], cfg.tolerance_quantile))
    return tol, tol_by_state


def _critic_batches(ctx: _TrainingContext, points: CriticPoints, target: np.ndarray, *, train: bool) -> _Batches:
    """Critic batches of ``points``: window, normalised decoder output and one-hot state."""
    norm, cfg = ctx.decoder.normalisation, ctx.cfg
    decoder_out = ((points.pred_m - norm.target_mean_m) / norm.target_std_m).astype(np.float32)
    state_onehot = np.eye(N_STATES, dtype=np.float32)[points.state]
    if train:
        return _Batches(points.index, np.arange(len(points.index)), target, (decoder_out, state_onehot),
                        batch_size=cfg.critic_batch_size, shuffle=True, seed=cfg.seed + 1, kind="critic")
    return _Batches(points.index, np.arange(len(points.index)), target, (decoder_out, state_onehot),
                    batch_size=512, kind="critic")


def _train_critic(ctx: _TrainingContext, errors: DecoderErrors, critic_cfg: dict, report: dict) -> CriticStage:
    """Stage 3: the critic learns whether a point's midpoint error is under its state's tolerance,
    selected on the ROC AUC of its confidence on the selection points (the real decoder's)."""
    from bci_learning.training import fit

    cfg = ctx.cfg
    learn_errors, select_errors = _midpoint_errors(errors.learn), _midpoint_errors(errors.select)
    tol, tol_by_state = _tolerances(learn_errors, errors.learn.state, cfg)
    torch.manual_seed(cfg.seed + 1)
    critic = build_critic(**critic_cfg)
    learn_target = (learn_errors < tol_by_state[errors.learn.state]).astype(np.float32)
    select_target = (select_errors < tol_by_state[errors.select.state]).astype(np.float32)
    per_state = ', per state ' + '/'.join(f'{t * 100:.1f}' for t in tol_by_state) + ' cm'
    _log(f"critic ({SENSOR_MODE_LABELS[cfg.sensor_mode]}) on {len(errors.learn.index)} points of {errors.source} "
         f"(tolerance {tol * 100:.2f} cm{per_state if cfg.tolerance_by_state else ''}, "
         f"{learn_target.mean():.0%} under it); selection: real decoder, {select_target.mean():.0%} under it",
         ctx.progress)
    critic_fit = fit(critic, _critic_batches(ctx, errors.learn, learn_target, train=True),
                     _critic_batches(ctx, errors.select, select_target, train=False),
                     loss_fn=torch.nn.functional.binary_cross_entropy_with_logits,
                     score_fn=lambda out, y: roc_auc(out.numpy(), y.numpy() > 0.5),
                     max_epochs=cfg.critic_max_epochs, patience=cfg.critic_patience, lr=cfg.critic_lr,
                     weight_decay=cfg.critic_weight_decay, max_time_s=cfg.critic_max_time_s, seed=cfg.seed + 1,
                     progress=ctx.progress, desc="critic", score_name="val_auc")
    critic.eval()
    stage = CriticStage(critic, tol, tol_by_state)
    report["critic"] = {"trained_on": errors.source, "n_points": len(errors.learn.index),
                        "sensor_mode": cfg.sensor_mode, "tolerance_m": tol,
                        "tolerance_quantile": cfg.tolerance_quantile, "tolerance_by_state_m": stage.by_state_dict(cfg),
                        "train_fraction_under_tolerance": float(learn_target.mean()),
                        "val_fraction_under_tolerance": float(select_target.mean()),
                        "val_auc": critic_fit.best_score, "best_epoch": critic_fit.best_epoch,
                        "epochs_run": critic_fit.epochs_run, "train_seconds": critic_fit.train_seconds}
    return stage


def _calibrate_modes(ctx: _TrainingContext, copilot: Copilot, calibration_lifts: list, meta: dict,
                     report: dict) -> dict:
    """Stage 4: calibrate every machine mode of the sensor mode on ``calibration_lifts`` with the real
    decoder; the curves and thresholds go into ``meta``, the label model's validation confusion and
    agreement (first machine mode) into ``report``. Returns each mode's report."""
    cfg = ctx.cfg
    calibration: dict = {}
    cache = {}
    for lift in calibration_lifts:  # windows, decoder outputs and label probabilities once for every machine mode
        ws = ctx.windows_of(lift)
        cache[lift.key] = (ws, ctx.decoder.predict_m(ws.eeg, ws.emg),
                           copilot.label_probabilities(ws.eeg, ws.emg if ctx.use_emg else None))
    modes = machine_modes(cfg.sensor_mode)
    for mode in modes:
        mc = calibrate_machine_mode(copilot, calibration_lifts, cache, mode, cfg)
        meta["curves"][mode] = mc.curve.to_dict()
        meta["thresholds"][mode] = mc.thresholds.to_dict()
        calibration[mode] = mc.report
        if mode == modes[0]:
            classifier_state = np.concatenate([g.classifier_state for g in mc.gated])
            true_state = np.concatenate([g.true_state for g in mc.gated])
            machine_state = np.concatenate([g.state for g in mc.gated])
            labelled = true_state >= 0
            report["label_model"]["val_confusion"] = confusion_matrix(true_state, classifier_state).tolist()
            report["label_model"]["val_machine_agreement"] = float(
                np.mean(machine_state[labelled] == true_state[labelled]))
    return calibration


def train_copilot(lifts: Sequence[CopilotLift], decoder, cfg: CopilotTrainConfig | None = None, *,
                  split=None, progress: bool = True, data_description: dict | None = None,
                  label_from: Copilot | None = None) -> tuple[Copilot, dict]:
    """Train the label model and the critic and calibrate the thresholds for ``decoder``.

    Parameters
    ----------
    lifts : sequence of CopilotLift
        At least the decoder's training and validation lifts (preprocessed as for the decoder; with
        EMG when the decoder uses it).
    decoder : bci_learning.checkpoint.Decoder
        The trained decoder the copilot belongs to.
    cfg : CopilotTrainConfig, optional
    split : bci_data.split.Split, optional
        Default: the split stored in the decoder's metadata (the copilot must use the decoder's).
    progress : bool
    data_description : dict, optional
        Stored in the metadata.
    label_from : Copilot, optional
        A copilot of the same decoder and split whose label model is reused as it is (stage 1 is
        skipped; e.g. to compare critics and calibrations on one label model).

    Returns
    -------
    copilot : Copilot
    report : dict
        Figures of each stage (label model accuracy, fold decoders, critic AUC, calibration).
    """
    cfg = cfg or CopilotTrainConfig()
    t_start = time.perf_counter()
    ctx = _training_context(lifts, decoder, cfg, split, progress)
    report: dict = {"n_train_lifts": len(ctx.train_lifts), "n_val_lifts": len(ctx.val_lifts)}
    clock = _StageClock()
    labels = _train_label_model(ctx, report, clock, label_from)                      # 1. label model
    critic_cfg = _critic_architecture(ctx)
    meta = _copilot_meta(decoder, cfg, ctx.split, ctx.graph, labels.config, critic_cfg, data_description)
    # the label model with an untrained critic: the label-model-driven machine's states (mode 'none')
    probe = Copilot(labels.net, build_critic(**critic_cfg), meta)
    errors = (_crossfit_errors(ctx, probe, labels) if cfg.critic_data == "crossfit"  # 2. decoder errors
              else _validation_errors(ctx, probe, report))
    report["fold_decoders"] = errors.fold_reports
    clock.done("decoder_errors")
    critic = _train_critic(ctx, errors, critic_cfg, report)                           # 3. critic
    clock.done("critic")
    meta["critic_target"].update({"tolerance_m": critic.tolerance_m, "trained_on": errors.source,
                                  "tolerance_by_state_m": critic.by_state_dict(cfg)})
    copilot = Copilot(labels.net, critic.net, meta)                                   # 4. calibration
    calibration = _calibrate_modes(ctx, copilot, errors.calibration_lifts, meta, report)
    report["calibration"] = calibration
    clock.done("calibration")
    report["stage_seconds"] = clock.seconds
    report["train_seconds"] = time.perf_counter() - t_start
    meta["metrics"] = {"val": report}
    copilot = Copilot(labels.net, critic.net, meta)
    _log(f"copilot ({SENSOR_MODE_LABELS[cfg.sensor_mode]}) ready in {report['train_seconds']:.0f} s; " + "; ".join(
        describe_calibration(calibration[m], m, cfg.sensor_mode) for m in machine_modes(cfg.sensor_mode)), progress)
    return copilot, report


def _copilot_meta(decoder, cfg: CopilotTrainConfig, split, graph, lab_cfg: dict, crit_cfg: dict,
                  data_description: dict | None) -> dict:
    """The copilot's metadata before its calibration (accept-all thresholds for its machine modes)."""
    meta_d = decoder.meta
    use_emg = decoder.uses_emg
    accept_all = Thresholds.accept_all().to_dict()
    placeholder_curve = CalibrationCurve(np.array([1.0]), np.array([np.nan]), np.zeros((1, N_STATES + 1)),
                                         float("nan"), 0).to_dict()
    modes = machine_modes(cfg.sensor_mode)
    return {
        "format_version": COPILOT_FORMAT_VERSION,
        "decoder_id": decoder.model_id,
        "decoder_model": meta_d["model"].get("name"),
        "decoder_uses_emg": decoder.uses_emg,
        "uses_emg": use_emg,
        "sensor_mode": cfg.sensor_mode,
        "sensor_mode_label": SENSOR_MODE_LABELS[cfg.sensor_mode],
        "sensor_training_source": ("none: the machine follows the label model alone" if cfg.sensor_mode == SENSOR_NONE
                                   else "the recorded grasp (sensors/grasp of the lifts)"),
        "emg_channels": list(meta_d.get("emg_channels") or []) if use_emg else [],
        "emg_rate_hz": meta_d.get("emg_rate_hz") if use_emg else None,
        "window": decoder.window, "step": decoder.step, "delay_samples": decoder.delay_samples,
        "eeg_channels": list(meta_d["eeg_channels"]), "eeg_rate_hz": decoder.eeg_rate_hz,
        "filters": meta_d.get("filters", {}),
        "normalisation": decoder.normalisation.to_dict(),
        "label_model": lab_cfg, "critic": crit_cfg,
        "critic_target": {"kind": "P(midpoint error < tolerance)", "loss": "binary cross-entropy",
                          "tolerance_quantile": cfg.tolerance_quantile,
                          "error": "Euclidean distance of decoded and recorded midpoint, m",
                          "machine_states": SENSOR_MODE_LABELS[cfg.sensor_mode]},
        "label_target": "motion state at the window's last sample (copilot_node.states)",
        "knowledge_graph": graph.to_dict(),
        "curves": {m: placeholder_curve for m in modes},
        "thresholds": {m: accept_all for m in modes},
        "target_retained_fraction": cfg.target_retained_fraction,
        "retained_margin": cfg.retained_margin,
        "retained_z": cfg.retained_z,
        "training": {"config": cfg.to_dict(), "split": split.to_dict(), "data": data_description or {},
                     "decoder_checkpoint_meta": {k: meta_d.get(k) for k in ("model_id", "weights_file")}},
    }


def describe_calibration(c: dict, mode: str, sensor_mode: str = SENSOR_NONE) -> str:
    """One line on a machine mode's validation calibration, beside dropping the same fraction at random."""
    from .sensor_modes import machine_mode_label

    u = c.get("val_headline_ungated", {}).get("pcc_mean", c["val_ungated_pcc"])
    g = c.get("val_headline_gated", {}).get("pcc_mean", c["val_pcc"])
    line = (f"{machine_mode_label(sensor_mode, mode)}: validation PCC (mean of x,y,z) {u:.3f} -> {g:.3f} keeping "
            f"{c['val_retained']:.0%}")
    if c.get("objective", "pcc_mean") != "pcc_mean":
        line += f" (calibrated on {c['objective']}: {c['val_ungated_pcc']:.3f} -> {c['val_pcc']:.3f})"
    if "val_random_drop_pcc_mean" in c:
        line += (f" (random drop of the same fraction {c['val_random_drop_pcc_mean']:.3f} +- "
                 f"{c['val_random_drop_pcc_mean_sd']:.3f}; within the same states "
                 f"{c['val_state_matched_random_pcc_mean']:.3f})")
    return line


def main(argv=None) -> int:
    """Command line: train and calibrate a copilot for a decoder checkpoint."""
    import argparse
    import json
    import sys
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m copilot_node.training",
                                 description="Train the label model and the critic and calibrate the thresholds of a "
                                             "copilot for one decoder checkpoint, on the decoder's own split.")
    ap.add_argument("--decoder", type=Path, required=True, help="decoder checkpoint (.pt with its .json)")
    ap.add_argument("--root", type=Path, default=None,
                    help="dataset folder (default: the one named in the decoder's metadata)")
    ap.add_argument("--out", type=Path, required=True, help="copilot checkpoint to write (.pt; .json beside it)")
    ap.add_argument("--target", type=float, default=0.8, help="target retained fraction (default 0.8)")
    ap.add_argument("--sensor-mode", choices=("none", "recorded", "robot"), default="none",
                    help="the copilot's sensor source (default none: EEG only; recorded: the recorded grasp; robot: "
                         "the robot's touch, trained on the recorded grasp)")
    ap.add_argument("--critic-data", choices=("crossfit", "validation"), default="crossfit",
                    help="where the critic learns the decoder's errors (default crossfit)")
    ap.add_argument("--folds", type=int, default=3, help="folds for the cross-fitted decoder errors (default 3)")
    ap.add_argument("--fold-max-time-s", type=float, default=None, help="time budget of each fold decoder")
    ap.add_argument("--label-max-epochs", type=int, default=15)
    ap.add_argument("--critic-max-epochs", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    from bci_learning.checkpoint import load_decoder
    from bci_data.split import Split
    from bci_data.preprocessing import FilterSettings

    from .copilot_checkpoint import save_copilot
    from .copilot_lifts import load_copilot_lifts

    torch.set_num_threads(max(1, args.threads))
    decoder = load_decoder(args.decoder)
    split = Split.from_dict(decoder.meta["training"]["split"])
    root = args.root or decoder.meta["training"].get("data", {}).get("root")
    if root is None:
        print(f"the metadata of {args.decoder} names no dataset folder: pass --root", file=sys.stderr)
        return 2
    keys = list(split.train) + list(split.val)
    settings = FilterSettings.from_dict((decoder.meta.get("filters") or {}).get("settings"))
    lifts = load_copilot_lifts(root, sorted({k[0] for k in keys}), keys=keys, use_emg=decoder.uses_emg,
                               settings=settings, progress=not args.quiet)
    cfg = CopilotTrainConfig(sensor_mode=args.sensor_mode, critic_data=args.critic_data, n_folds=args.folds, fold_max_time_s=args.fold_max_time_s,
                             label_max_epochs=args.label_max_epochs, critic_max_epochs=args.critic_max_epochs,
                             target_retained_fraction=args.target)
    copilot, report = train_copilot(lifts, decoder, cfg, split=split, progress=not args.quiet,
                                    data_description={"root": str(root), "decoder_checkpoint": str(args.decoder)})
    path = save_copilot(args.out, copilot)
    print(json.dumps({"copilot": str(path), "copilot_id": copilot.copilot_id, "decoder_id": copilot.decoder_id,
                      "calibration": report["calibration"], "label_model": {
                          k: report["label_model"][k] for k in ("val_balanced_accuracy", "val_machine_agreement")},
                      "critic_val_auc": report["critic"]["val_auc"], "seconds": report["train_seconds"]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
