"""Training and calibration of a copilot for one trained decoder, on the decoder's own split.

:func:`train_copilot` runs four stages, none of which sees a test lift:

1. **Label model** (the decoder's architecture and inputs, 5 outputs): trained on the training lifts'
   windows, each labelled with the motion state at the window's last sample; class-weighted
   cross-entropy (weights inversely proportional to each state's share of the training windows, so
   the short LIFTING phase counts); early stopping and selection on the validation lifts' balanced
   accuracy (mean per-state recall).
2. **Decoder errors on unseen lifts**, two ways (``critic_data``):
   ``'crossfit'`` (default): the training lifts are dealt into ``n_folds`` folds; for each fold a
   decoder of the same recipe (``decoder_node.training.train_decoder``, early-stopped on the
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

from .copilot import COPILOT_FORMAT_VERSION, MODES, Copilot
from .copilot_lifts import CopilotLift
from .offline_gating import GatedLift, gate_lift, lift_windows, run_machine
from .gating import CalibrationCurve, Thresholds, calibrate, point_thresholds
from .sensor_modes import SENSOR_NONE, SENSOR_MODE_LABELS, check_sensor_mode, machine_modes, uses_sensors
from .knowledge_graph import load_knowledge_graph
from .networks import build_critic, build_label_model, critic_config, label_model_config
from .state_machine import MODE_LABEL_MODEL, MODE_SENSORS, StateMachine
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
        Other ``decoder_node.training.TrainConfig`` fields for the fold decoders.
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
    from decoder_node.metrics import midpoint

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
    from .state_machine import MODE_SENSORS

    gated = [gate_lift(copilot, l, pred_m=cache[l.key][1], windows=cache[l.key][0], probabilities=cache[l.key][2],
                       use_sensors=(machine_mode == MODE_SENSORS)) for l in calib_lifts]
    conf = np.concatenate([g.confidence for g in gated])
    st = np.concatenate([g.state for g in gated])
    un = np.concatenate([g.unrely for g in gated])
    pm = np.concatenate([g.pred_mid_m for g in gated])
    tm = np.concatenate([g.true_mid_m for g in gated])
    lift_of = np.concatenate([np.full(len(g), i) for i, g in enumerate(gated)])
    curve = calibrate(conf, st, un, pm, tm, lift_index=lift_of, min_retained=cfg.min_retained,
                      min_state_retained=cfg.min_state_retained, step_fraction=cfg.step_fraction,
                      objective=cfg.calibration_objective)
    thr, r, p = curve.select(cfg.target_retained_fraction, cfg.retained_margin, cfg.retained_z)
    acc = gate(conf, st, un, thr)
    b = gating_baselines(pm, tm, acc, st, un, lift_of, n_draws=100, n_boot=0, seed=cfg.seed)
    err = np.linalg.norm(pm - tm, axis=1)
    report = {"objective": cfg.calibration_objective, "val_points": int(conf.size),
              "val_ungated_pcc": curve.ungated_pcc, "val_retained": r, "val_pcc": p,
              "thresholds": thr.to_dict(), "val_unrely_fraction": float(un.mean()),
              "val_unrely_only_rejected": unrely_only_rejections(conf, st, un, thr),
              "val_headline_ungated": b["ungated"], "val_headline_gated": b["gated"],
              "val_random_drop_pcc_mean": b["random"]["pcc_mean"],
              "val_random_drop_pcc_mean_sd": b["random"]["pcc_mean_sd"],
              "val_state_matched_random_pcc_mean": b["state_matched_random"]["pcc_mean"],
              "val_unrely_median_error_m": float(np.median(err[un])) if un.any() else float("nan"),
              "val_agreeing_median_error_m": float(np.median(err[~un])) if (~un).any() else float("nan")}
    for g in gated:  # the selected thresholds' decisions
        g.threshold = point_thresholds(g.state, g.unrely, thr)
        g.accepted = g.confidence >= g.threshold
    return ModeCalibration(curve, thr, report, gated)


# ---------------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------------
def train_copilot(lifts: Sequence[CopilotLift], decoder, cfg: CopilotTrainConfig | None = None, *,
                  split=None, progress: bool = True, data_description: dict | None = None,
                  label_from: Copilot | None = None) -> tuple[Copilot, dict]:
    """Train the label model and the critic and calibrate the thresholds for ``decoder``.

    Parameters
    ----------
    lifts : sequence of CopilotLift
        At least the decoder's training and validation lifts (preprocessed as for the decoder; with
        EMG when the decoder uses it).
    decoder : decoder_node.checkpoint.Decoder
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
    from bci_data.split import Split, lift_key, shared_sample_fractions
    from decoder_node.training_data import Normalisation, build_window_index
    from decoder_node.training import TrainConfig, fit, train_decoder

    cfg = cfg or CopilotTrainConfig()
    t_start = time.perf_counter()
    meta_d = decoder.meta
    if split is None:
        try:
            split = Split.from_dict(meta_d["training"]["split"])
        except KeyError:
            raise ValueError(f"decoder {decoder.model_id} stores no split in meta['training']['split']; "
                             "pass split=") from None
    by_key = {l.key: l for l in lifts}
    missing = [lift_key(k) for k in list(split.train) + list(split.val) if k not in by_key]
    if missing:
        raise ValueError(f"the decoder's split names lifts not given to train_copilot: {missing[:6]}"
                         f"{' ...' if len(missing) > 6 else ''}")
    if decoder.uses_emg and any(by_key[k].emg is None for k in split.train):
        raise ValueError(f"decoder {decoder.model_id} fuses EMG: load the lifts with use_emg=True")
    tr = [by_key[k] for k in split.train]
    va = [by_key[k] for k in split.val]
    window, delay, step = decoder.window, decoder.delay_samples, decoder.step
    norm: Normalisation = decoder.normalisation
    graph = load_knowledge_graph(cfg.graph_path)
    rate = decoder.eeg_rate_hz
    report: dict = {"n_train_lifts": len(tr), "n_val_lifts": len(va)}
    stage_s: dict = {}
    t_stage = time.perf_counter()

    def stage(name: str) -> None:
        nonlocal t_stage
        now = time.perf_counter()
        stage_s[name] = round(now - t_stage, 2)
        t_stage = now

    # ---------------------------------------------------------------- 1. label model
    use_emg = decoder.uses_emg
    kw = dict(window=window, delay_samples=delay, step=step, use_emg=use_emg)
    idx_tr = build_window_index([l.record for l in tr], norm, **kw)
    idx_va = build_window_index([l.record for l in va], norm, **kw)
    stage("windows")
    tab_tr = _window_table(idx_tr, by_key)
    tab_va = _window_table(idx_va, by_key)
    lab_rows_tr = np.flatnonzero(tab_tr["labels"] != UNLABELLED)
    lab_rows_va = np.flatnonzero(tab_va["labels"] != UNLABELLED)
    if lab_rows_tr.size == 0 or lab_rows_va.size == 0:
        raise ValueError("no labelled windows: the lifts' event times give no motion states")
    counts = np.bincount(tab_tr["labels"][lab_rows_tr], minlength=N_STATES).astype(np.float64)
    weights = np.where(counts > 0, counts.sum() / (N_STATES * np.maximum(counts, 1)), 0.0)
    report["label_train_counts"] = dict(zip(STATE_NAMES, counts.astype(int).tolist()))
    report["label_class_weights"] = dict(zip(STATE_NAMES, weights.round(4).tolist()))
    lab_cfg = label_model_config(meta_d["model"], **cfg.label_overrides)
    torch.manual_seed(cfg.seed)
    label_net = build_label_model(lab_cfg)
    if label_from is not None:
        if label_from.decoder_id != decoder.model_id:
            raise ValueError(f"label_from belongs to decoder {label_from.decoder_id}, not {decoder.model_id}")
        lab_cfg = label_from.meta["label_model"]
        label_net = label_from.label_net
    w_t = torch.tensor(weights, dtype=torch.float32)
    ce = lambda out, y: torch.nn.functional.cross_entropy(out, y, weight=w_t)  # noqa: E731
    bal = lambda out, y: balanced_accuracy(y.numpy(), out.argmax(dim=1).numpy())  # noqa: E731
    if label_from is not None:
        _log("label model reused from another copilot of this decoder", progress)
        report["label_model"] = {**{k: v for k, v in label_from.meta["metrics"]["val"]["label_model"].items()
                                    if k != "val_confusion"}, "reused": True}
    else:
        _log(f"label model ({lab_cfg['name']}, 5 states) on {lab_rows_tr.size} training windows", progress)
        res_l = fit(label_net,
                    _Batches(idx_tr, lab_rows_tr, tab_tr["labels"][lab_rows_tr], batch_size=cfg.label_batch_size,
                             shuffle=True, seed=cfg.seed),
                    _Batches(idx_va, lab_rows_va, tab_va["labels"][lab_rows_va], batch_size=512),
                    loss_fn=ce, score_fn=bal, max_epochs=cfg.label_max_epochs, patience=cfg.label_patience,
                    lr=cfg.label_lr, weight_decay=cfg.label_weight_decay, max_time_s=cfg.label_max_time_s,
                    seed=cfg.seed, progress=progress, desc="label model", score_name="val_bal_acc")
        report["label_model"] = {"best_epoch": res_l.best_epoch, "val_balanced_accuracy": res_l.best_score,
                                 "epochs_run": res_l.epochs_run, "train_seconds": res_l.train_seconds}
    label_net.eval()
    stage("label_model")
    n_ch = len(meta_d["eeg_channels"]) + (len(meta_d.get("emg_channels") or ()) if use_emg else 0)
    crit_cfg = critic_config(n_channels=n_ch, n_samples=window, **cfg.critic_overrides)
    meta = _copilot_meta(decoder, cfg, split, graph, lab_cfg, crit_cfg, data_description)
    # the label model with an untrained critic: the label-model-driven machine's states (mode 'none')
    probe = Copilot(label_net, build_critic(**crit_cfg), meta)

    # ---------------------------------------------------------------- 2. decoder errors for the critic
    def with_states(idx) -> np.ndarray:
        st = np.zeros(len(idx), np.int64)
        for i, k in enumerate(idx.lift_keys):
            sel = idx.lift_of == i
            st[sel] = machine_states(probe, by_key[k], idx.last_sample[sel], cfg.sensor_mode)
        return st

    def real_predictions(lifts_: Sequence[CopilotLift]):
        """The decoder's own predictions for lifts it never trained on, in a WindowIndex's order."""
        idx = build_window_index([l.record for l in lifts_], norm, **kw)
        pred = np.zeros((len(idx), 6))
        for i, k in enumerate(idx.lift_keys):
            sel = np.flatnonzero(idx.lift_of == i)
            ws = lift_windows(by_key[k], window, delay, step)
            pos = {int(s): j for j, s in enumerate(ws.last_sample)}
            p = decoder.predict_m(ws.eeg, ws.emg)
            pred[sel] = p[[pos[int(s)] for s in idx.last_sample[sel]]]
        return idx, pred, with_states(idx)

    fold_info = []
    if cfg.critic_data == "crossfit":
        dec_cfg = dict(meta_d["training"]["config"])
        if cfg.fold_max_epochs is not None:
            dec_cfg["max_epochs"] = int(cfg.fold_max_epochs)
        if cfg.fold_max_time_s is not None:
            dec_cfg["max_time_s"] = float(cfg.fold_max_time_s)
        dec_cfg.update(cfg.fold_overrides)
        known = set(TrainConfig.__dataclass_fields__)
        tcfg = TrainConfig(**{k: v for k, v in dec_cfg.items() if k in known})
        rng = np.random.default_rng([cfg.seed, 7])
        order = rng.permutation(len(tr))
        folds = [sorted(int(i) for i in order[k::cfg.n_folds]) for k in range(cfg.n_folds)]
        oof: dict = {}
        for k, held in enumerate(folds):
            held_keys = [tr[i].key for i in held]
            rest_keys = [tr[i].key for i in range(len(tr)) if i not in set(held)]
            _log(f"fold decoder {k + 1}/{cfg.n_folds}: trained on {len(rest_keys)} lifts, predicts "
                 f"{len(held_keys)}", progress)
            fold_dec, _ = train_decoder([by_key[x].record for x in rest_keys + list(split.val)], tcfg,
                                        split=Split(rest_keys, list(split.val), [], split.seed),
                                        progress=progress, desc=f"fold decoder {k + 1}/{cfg.n_folds}")
            errs = []
            for key in held_keys:
                ws = lift_windows(by_key[key], window, delay, step)
                pred = fold_dec.predict_m(ws.eeg, ws.emg)
                oof[key] = dict(zip(ws.last_sample.tolist(), pred))
                errs.append(np.linalg.norm(_mid(pred) - _mid(ws.y), axis=1))
            # each lift's record is its own samples of the series: the held-out windows share none with
            # the fold decoder's training and validation windows (measured, not assumed)
            shared = shared_sample_fractions(
                {"held_out": [by_key[x].record for x in held_keys],
                 "fold_training": [by_key[x].record for x in rest_keys + list(split.val)]},
                window=window, delay_samples=delay, step=step)["held_out|fold_training"]
            if shared["inputs"] or shared["targets"]:
                raise ValueError(f"fold {k + 1}: {shared['inputs']:.1%} of the held-out input samples lie in the "
                                 "fold decoder's training lifts; load the lifts through bci_data.series")
            fold_info.append({"held_out": [lift_key(x) for x in held_keys],
                              "val_concatenated_pcc": fold_dec.meta["metrics"]["val"]["pcc_overall"],
                              "held_out_median_error_m": float(np.median(np.concatenate(errs))),
                              "held_out_samples_shared_with_training": shared})
            del fold_dec
        idx_ctr = idx_tr
        pred_ctr = np.stack([oof[k][int(s)] for k, s in zip(tab_tr["keys"], idx_tr.last_sample)])
        st_ctr = with_states(idx_tr)
        idx_csel, pred_csel, st_csel = real_predictions(va)
        calib_lifts = va
        critic_source = f"{cfg.n_folds}-fold cross-fitted decoder predictions on the training lifts"
    else:  # 'validation': the real decoder's errors on one half of the validation lifts
        rng = np.random.default_rng([cfg.seed, 11])
        order = rng.permutation(len(va))
        half = (len(va) + 1) // 2
        va_a = [va[i] for i in sorted(order[:half])]
        va_b = [va[i] for i in sorted(order[half:])]
        if len(va_b) < 2:
            raise ValueError(f"critic_data='validation' needs at least 3 validation lifts, got {len(va)}")
        idx_ctr, pred_ctr, st_ctr = real_predictions(va_a)
        idx_csel, pred_csel, st_csel = real_predictions(va_b)
        calib_lifts = va_b
        critic_source = (f"the decoder's predictions on {len(va_a)} validation lifts (selection and calibration "
                         f"on the other {len(va_b)})")
        report["critic_lifts"] = [lift_key(l.key) for l in va_a]
        report["calibration_lifts"] = [lift_key(l.key) for l in va_b]
    report["fold_decoders"] = fold_info
    stage("decoder_errors")

    # ---------------------------------------------------------------- 3. critic
    err_tr = np.linalg.norm(_mid(pred_ctr) - _mid(idx_ctr.y_m), axis=1)
    tol = float(np.quantile(err_tr, cfg.tolerance_quantile))
    err_va = np.linalg.norm(_mid(pred_csel) - _mid(idx_csel.y_m), axis=1)
    # one tolerance per machine state (a state without training points takes the global one)
    tol_by_state = np.full(N_STATES, tol)
    if cfg.tolerance_by_state:
        for s_id in range(N_STATES):
            if np.sum(st_ctr == s_id) >= 10:
                tol_by_state[s_id] = float(np.quantile(err_tr[st_ctr == s_id], cfg.tolerance_quantile))

    def dec_in(y):
        return ((y - norm.target_mean_m) / norm.target_std_m).astype(np.float32)

    eye = np.eye(N_STATES, dtype=np.float32)
    torch.manual_seed(cfg.seed + 1)
    critic = build_critic(**crit_cfg)
    y_tr = (err_tr < tol_by_state[st_ctr]).astype(np.float32)
    y_va = (err_va < tol_by_state[st_csel]).astype(np.float32)
    bce = torch.nn.functional.binary_cross_entropy_with_logits
    auc = lambda out, y: roc_auc(out.numpy(), y.numpy() > 0.5)  # noqa: E731
    _log(f"critic ({SENSOR_MODE_LABELS[cfg.sensor_mode]}) on {len(idx_ctr)} points of {critic_source} "
         f"(tolerance {tol * 100:.2f} cm"
         f"{', per state ' + '/'.join(f'{t * 100:.1f}' for t in tol_by_state) + ' cm' if cfg.tolerance_by_state else ''}, "
         f"{y_tr.mean():.0%} under it); selection: real decoder, {y_va.mean():.0%} under it", progress)
    res_c = fit(critic,
                _Batches(idx_ctr, np.arange(len(idx_ctr)), y_tr, (dec_in(pred_ctr), eye[st_ctr]),
                         batch_size=cfg.critic_batch_size, shuffle=True, seed=cfg.seed + 1, kind="critic"),
                _Batches(idx_csel, np.arange(len(idx_csel)), y_va, (dec_in(pred_csel), eye[st_csel]),
                         batch_size=512, kind="critic"),
                loss_fn=bce, score_fn=auc, max_epochs=cfg.critic_max_epochs, patience=cfg.critic_patience,
                lr=cfg.critic_lr, weight_decay=cfg.critic_weight_decay, max_time_s=cfg.critic_max_time_s,
                seed=cfg.seed + 1, progress=progress, desc="critic", score_name="val_auc")
    critic.eval()
    stage("critic")
    report["critic"] = {"trained_on": critic_source, "n_points": len(idx_ctr), "sensor_mode": cfg.sensor_mode,
                        "tolerance_m": tol, "tolerance_quantile": cfg.tolerance_quantile,
                        "tolerance_by_state_m": dict(zip(STATE_NAMES, tol_by_state.tolist()))
                        if cfg.tolerance_by_state else None,
                        "train_fraction_under_tolerance": float(y_tr.mean()),
                        "val_fraction_under_tolerance": float(y_va.mean()),
                        "val_auc": res_c.best_score, "best_epoch": res_c.best_epoch,
                        "epochs_run": res_c.epochs_run, "train_seconds": res_c.train_seconds}

    # ---------------------------------------------------------------- 4. calibration on validation
    meta["critic_target"].update({"tolerance_m": tol, "trained_on": critic_source,
                                  "tolerance_by_state_m": dict(zip(STATE_NAMES, tol_by_state.tolist()))
                                  if cfg.tolerance_by_state else None})
    copilot = Copilot(label_net, critic, meta)
    calib: dict = {}
    calib_cache = {}
    for l in calib_lifts:  # windows, decoder outputs and label probabilities once for every machine mode
        ws = lift_windows(l, window, delay, step)
        calib_cache[l.key] = (ws, decoder.predict_m(ws.eeg, ws.emg),
                              copilot.label_probabilities(ws.eeg, ws.emg if use_emg else None))
    for mode in machine_modes(cfg.sensor_mode):
        mc = calibrate_machine_mode(copilot, calib_lifts, calib_cache, mode, cfg)
        meta["curves"][mode] = mc.curve.to_dict()
        meta["thresholds"][mode] = mc.thresholds.to_dict()
        calib[mode] = mc.report
        if mode == machine_modes(cfg.sensor_mode)[0]:
            cls = np.concatenate([g.classifier_state for g in mc.gated])
            ts = np.concatenate([g.true_state for g in mc.gated])
            st = np.concatenate([g.state for g in mc.gated])
            report["label_model"]["val_confusion"] = confusion_matrix(ts, cls).tolist()
            report["label_model"]["val_machine_agreement"] = float(np.mean(st[ts >= 0] == ts[ts >= 0]))
    report["calibration"] = calib
    stage("calibration")
    report["stage_seconds"] = stage_s
    report["train_seconds"] = time.perf_counter() - t_start
    meta["metrics"] = {"val": report}
    copilot = Copilot(label_net, critic, meta)
    _log(f"copilot ({SENSOR_MODE_LABELS[cfg.sensor_mode]}) ready in {report['train_seconds']:.0f} s; " + "; ".join(
        describe_calibration(calib[m], m, cfg.sensor_mode) for m in machine_modes(cfg.sensor_mode)), progress)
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
    from decoder_node.checkpoint import load_decoder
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
