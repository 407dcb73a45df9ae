"""Training: a generic, reusable fit loop, and the within-participant training of a hand decoder.

:func:`fit` trains any ``torch.nn.Module`` on any batches (regression or classification: the loss
and the validation score are arguments), with Adam, a fixed seed, early stopping and model selection
on the validation score only, and a progress bar showing the loss, the validation score and the ETA.
:func:`train_decoder` applies it to hand-position decoding: preprocessed lifts, the protocol's split,
normalisation fitted on the training lifts, MSE on normalised targets, selection on the validation
MSE (the bar shows the validation midpoint PCC), and returns a :class:`~bci_learning.checkpoint.Decoder` with full metadata.
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import numpy as np
import torch

from bci_data.series import LiftRecord
from bci_data.split import Split, lift_key

from .training_data import BatchLoader, Normalisation, build_window_index
from .metrics import headline_metrics, mean_axis_pcc, midpoint, regression_metrics, split_by_lift, timing_headline, \
    timing_lift_statistics
from .timing_baselines import TimingBaselines, template_predictions

__all__ = ["FitResult", "fit", "predict", "seed_everything", "TrainConfig", "train_decoder",
           "midpoint_pcc_score", "hand_validation_score", "neg_loss_score", "accuracy_score"]


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch (CPU) generators."""
    import random

    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)


def _call(model, inputs):
    if isinstance(inputs, (tuple, list)):
        return model(*inputs)
    return model(inputs)


def _to(x, device):
    if x is None:
        return None
    if isinstance(x, (tuple, list)):
        return type(x)(_to(v, device) for v in x)
    return x.to(device)


@torch.no_grad()
def predict(model: torch.nn.Module, batches: Iterable, device: str | torch.device = "cpu"
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """Run `model` in eval mode over ``(inputs, target)`` batches; returns (outputs, targets) concatenated on CPU."""
    was_training = model.training
    model.eval()
    outs, tgts = [], []
    for inputs, target in batches:
        outs.append(_call(model, _to(inputs, device)).detach().cpu())
        tgts.append(target.detach().cpu())
    model.train(was_training)
    if not outs:
        raise ValueError("no batches to predict")
    return torch.cat(outs), torch.cat(tgts)


def midpoint_pcc_score(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Mean over x, y, z of the PCC of the index-thumb midpoint (6-output hand regression)."""
    p = pred.double().numpy()
    t = target.double().numpy()
    return mean_axis_pcc(midpoint(p), midpoint(t))


def hand_validation_score(pred: torch.Tensor, target: torch.Tensor) -> dict:
    """Selection score for hand regression: minus the validation MSE (normalised targets), shown with
    the validation midpoint PCC, mean over axes (``val_pcc_mean``).

    The MSE is what training minimises and punishes both poor tracking and wrong scale; the
    "overall" PCC (axes concatenated) would not do for selection, as the offsets between the axes'
    means alone give it a high value.
    """
    mse = float(torch.mean((pred.double() - target.double()) ** 2))
    return {"score": -mse, "val_mse": mse, "val_pcc_mean": midpoint_pcc_score(pred, target)}


def neg_loss_score(loss_fn: Callable) -> Callable:
    """A score that is minus the loss (for selection on validation loss)."""
    def score(pred, target):
        return -float(loss_fn(pred, target))
    return score


def accuracy_score(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Classification accuracy from logits (N, K) and integer labels (N,)."""
    return float((pred.argmax(dim=1) == target).double().mean())


@dataclass
class FitResult:
    """What :func:`fit` returns. The model itself is left holding the best (selected) weights.

    Attributes
    ----------
    best_epoch : int (1-based; 0 when the untrained model was never beaten)
    best_score : float, validation score of the selected weights
    history : list of dicts (epoch, train_loss, val_score, seconds)
    epochs_run : int
    stopped_early : bool
    train_seconds : float, wall time of the whole fit (validation included)
    windows_per_s : float, training throughput: samples per second of training steps (forward,
        loss, backward, optimiser step; validation excluded)
    """

    best_epoch: int
    best_score: float
    history: list
    epochs_run: int
    stopped_early: bool
    train_seconds: float
    windows_per_s: float
    best_state: dict = field(repr=False, default_factory=dict)


class _Validator:
    """The validation score of the model as it is (``-inf`` when not finite), and the other figures
    a dict-valued score function returns (``shown``: on the bar and in the history)."""

    def __init__(self, model: torch.nn.Module, val_batches: Iterable, score_fn: Callable, device):
        self.model, self.val_batches, self.score_fn, self.device = model, val_batches, score_fn, device
        self.shown: dict = {}

    def __call__(self) -> float:
        pred, tgt = predict(self.model, self.val_batches, self.device)
        r = self.score_fn(pred, tgt)
        if isinstance(r, dict):
            self.shown.clear()
            self.shown.update({k: float(v) for k, v in r.items() if k != "score"})
            r = r["score"]
        s = float(r)
        return s if math.isfinite(s) else -math.inf

    def postfix(self, loss) -> dict:
        d = {"loss": loss}
        d.update({k: f"{v:.3f}" for k, v in self.shown.items()})
        return d


@dataclass
class _Selection:
    """Model selection over a fit: the best validation score so far, its weights and epoch, the
    evaluations since, and the history of every evaluation."""

    score_name: str
    best_score: float
    best_state: dict
    best_epoch: int = 0
    since_best: int = 0
    history: list = field(default_factory=list)

    @classmethod
    def of_untrained(cls, model: torch.nn.Module, validator: _Validator, score_name: str) -> "_Selection":
        """The selection before training: the model as it is, evaluated, is the best so far (epoch 0)."""
        best_score = validator()
        selection = cls(score_name, best_score, copy.deepcopy(model.state_dict()))
        selection.history.append({"epoch": 0, "train_loss": float("nan"), score_name: best_score,
                                  **validator.shown, "seconds": 0.0})
        return selection

    def record(self, model: torch.nn.Module, score: float, epoch: int, epoch_label: float, train_loss: float,
               shown: dict, seconds: float) -> None:
        """Add an evaluation at ``epoch_label`` (fractional epoch); keep the weights when it is the best."""
        self.history.append({"epoch": epoch_label, "train_loss": train_loss, self.score_name: score, **shown,
                             "seconds": seconds})
        if score > self.best_score:
            self.best_score, self.best_epoch, self.since_best = score, epoch, 0
            self.best_state = copy.deepcopy(model.state_dict())
        else:
            self.since_best += 1


def _check_fit_counts(**counts: int) -> None:
    """ValueError naming the first of :func:`fit`'s counts below 1."""
    for name, value in counts.items():
        if int(value) < 1:
            raise ValueError(f"{name} must be >= 1, got {value!r}")


def _length_or_none(batches: Iterable) -> int | None:
    """Batches per epoch, None when the batches do not say."""
    try:
        return len(batches)  # type: ignore[arg-type]
    except TypeError:
        return None


def _evaluation_batches(n_batches: int | None, evals_per_epoch: int) -> set:
    """The (1-based) batches of an epoch after which to evaluate, evenly spread; none for batches of
    unknown length (they are evaluated once at each epoch's end)."""
    if not n_batches:
        return set()
    return {max(1, round(n_batches * (k + 1) / evals_per_epoch)) for k in range(evals_per_epoch)}


def _train_step(model: torch.nn.Module, opt: torch.optim.Optimizer, loss_fn: Callable, inputs, target, *,
                device, grad_clip_norm: float | None, epoch: int, batch: int) -> float:
    """One optimiser step on a batch; its loss (FloatingPointError when not finite)."""
    inputs, target = _to(inputs, device), target.to(device)
    opt.zero_grad(set_to_none=True)
    out = _call(model, inputs)
    loss = loss_fn(out, target)
    if not torch.isfinite(loss):
        raise FloatingPointError(f"training loss became {float(loss)} at epoch {epoch}, batch {batch}; "
                                 "lower the learning rate")
    loss.backward()
    if grad_clip_norm:
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip_norm)
    opt.step()
    return loss.detach().item()


class _FitLoop:
    """The epochs of :func:`fit`: training steps, evaluations at the chosen batches (or at each
    epoch's end for batches of unknown length), early stopping and the time budget."""

    def __init__(self, model, train_batches, opt, loss_fn, validator: _Validator, selection: _Selection, bar, *,
                 n_batches: int | None, eval_at: set, patience: int, max_time_s: float | None, device,
                 grad_clip_norm: float | None):
        self.model, self.train_batches, self.opt, self.loss_fn = model, train_batches, opt, loss_fn
        self.validator, self.selection, self.bar = validator, selection, bar
        self.n_batches, self.eval_at, self.patience = n_batches, eval_at, patience
        self.max_time_s, self.device, self.grad_clip_norm = max_time_s, device, grad_clip_norm
        self.t0 = time.perf_counter()
        self.seen, self.step_s = 0, 0.0
        self.stopped_early = False

    def _out_of_time(self) -> bool:
        return self.max_time_s is not None and time.perf_counter() - self.t0 > self.max_time_s

    def _evaluate(self, epoch: int, epoch_label: float, train_loss: float) -> None:
        score = self.validator()
        self.selection.record(self.model, score, epoch, epoch_label, train_loss, self.validator.shown,
                              time.perf_counter() - self.t0)

    def run_epoch(self, epoch: int) -> bool:
        """Train one epoch; whether training stops after it."""
        self.model.train()
        losses = []
        stop = False
        for b, (inputs, target) in enumerate(self.train_batches, start=1):
            t_step = time.perf_counter()
            losses.append(_train_step(self.model, self.opt, self.loss_fn, inputs, target, device=self.device,
                                      grad_clip_norm=self.grad_clip_norm, epoch=epoch, batch=b))
            self.seen += int(target.shape[0])
            self.step_s += time.perf_counter() - t_step
            self.bar.update(1)
            last_of_epoch = self.n_batches is not None and b == self.n_batches
            if b in self.eval_at or self._out_of_time():
                self._evaluate(epoch, round(epoch - 1 + b / (self.n_batches or 1), 3), float(np.mean(losses)))
                self.bar.set_postfix(self.validator.postfix(f"{np.mean(losses):.4f}"))
                if self.selection.since_best >= self.patience:
                    self.stopped_early, stop = True, True
                if self._out_of_time():
                    stop = True
                if stop and not last_of_epoch:
                    break
        if self.n_batches is None:  # unknown length: evaluate once per epoch
            self._evaluate(epoch, epoch, float(np.mean(losses)) if losses else float("nan"))
            stop = self.selection.since_best >= self.patience or self._out_of_time()
            self.stopped_early = self.selection.since_best >= self.patience
        return stop


def fit(model: torch.nn.Module, train_batches: Iterable, val_batches: Iterable, *,
        loss_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        score_fn: Callable[[torch.Tensor, torch.Tensor], float],
        max_epochs: int = 30, patience: int = 5, lr: float = 1e-3, weight_decay: float = 0.0,
        optimizer: torch.optim.Optimizer | None = None, grad_clip_norm: float | None = 1.0,
        max_time_s: float | None = None, seed: int = 0, device: str | torch.device = "cpu",
        progress: bool = True, desc: str = "train", evals_per_epoch: int = 1,
        score_name: str = "val_score") -> FitResult:
    """Train `model` with early stopping and model selection on the validation score.

    Parameters
    ----------
    model : torch.nn.Module
        Called as ``model(*inputs)`` when a batch's inputs are a tuple, else ``model(inputs)``.
    train_batches, val_batches : re-iterable of ``(inputs, target)``
        Iterated once per epoch (e.g. :class:`~bci_learning.training_data.BatchLoader`, a torch DataLoader).
    loss_fn : callable(output, target) -> scalar tensor
        E.g. ``torch.nn.functional.mse_loss`` (regression) or ``cross_entropy`` (classification).
    score_fn : callable(outputs, targets) -> float or dict
        Validation score over the whole validation set, higher is better (e.g.
        :func:`accuracy_score`, ``neg_loss_score(loss_fn)``, :func:`hand_validation_score`). A dict
        holds the score under ``'score'`` and other figures to show on the bar and keep in the history.
    max_epochs : int
    patience : int
        Stop after this many evaluations without a better validation score.
    lr, weight_decay : float
        Adam's learning rate and (L2) weight decay; ignored when `optimizer` is given.
    optimizer : torch.optim.Optimizer, optional
    grad_clip_norm : float or None
        Clip the gradient norm (default 1.0; None: no clipping).
    max_time_s : float, optional
        Wall-clock budget: once exceeded, the weights are evaluated at the end of the current batch
        and training stops.
    seed : int
        Seeds torch, NumPy and Python before training (initial weights are the caller's).
    device : str
    progress : bool
        Show a tqdm bar (loss, validation score, ETA for `max_epochs`).
    desc : str
        The bar's label.
    evals_per_epoch : int
        Validation evaluations per epoch (more for tiny datasets or slow models).
    score_name : str
        The score's label on the bar.

    Returns
    -------
    FitResult
        `model` holds the selected weights on return.
    """
    from tqdm.auto import tqdm

    _check_fit_counts(max_epochs=max_epochs, patience=patience, evals_per_epoch=evals_per_epoch)
    seed_everything(seed)
    model.to(device)
    opt = optimizer or torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    n_batches = _length_or_none(train_batches)
    validator = _Validator(model, val_batches, score_fn, device)
    selection = _Selection.of_untrained(model, validator, score_name)
    bar = tqdm(total=(n_batches or 0) * int(max_epochs) or None, desc=desc, unit="batch", dynamic_ncols=True,
               mininterval=1.0, disable=not progress)
    bar.set_postfix(validator.postfix("-"))
    loop = _FitLoop(model, train_batches, opt, loss_fn, validator, selection, bar, n_batches=n_batches,
                    eval_at=_evaluation_batches(n_batches, evals_per_epoch), patience=patience,
                    max_time_s=max_time_s, device=device, grad_clip_norm=grad_clip_norm)
    epochs_run = 0
    for epoch in range(1, int(max_epochs) + 1):
        epochs_run = epoch
        if loop.run_epoch(epoch):
            break
    bar.close()
    train_s = time.perf_counter() - loop.t0
    model.load_state_dict(selection.best_state)
    model.eval()
    return FitResult(selection.best_epoch, selection.best_score, selection.history, epochs_run, loop.stopped_early,
                     train_s, loop.seen / loop.step_s if loop.step_s > 0 else float("nan"), selection.best_state)


@dataclass
class TrainConfig:
    """Settings of one decoder training run (all stored in the checkpoint's metadata).

    Attributes
    ----------
    model : str
        A name of :data:`bci_learning.models.MODEL_NAMES`, or 'ridge'.
    model_overrides : dict
        Keyword overrides for :func:`bci_learning.models.build_model`.
    use_emg : bool
    window, delay_samples, step : int
        Window length, target delay and hop, samples at the EEG rate.
    n_val, n_test : int
        Validation and test lifts per participant.
    split_seed, seed : int
        Seeds of the lift shuffle and of training.
    max_epochs, patience, batch_size : int
    lr, weight_decay : float
    max_time_s : float or None
    evals_per_epoch : int
    device : str
    score_min_window : int
        Test scores count only the targets a window of this many samples also reaches (0: every
        target of this configuration's window), so that configurations of different windows (a window
        sweep) are scored on one common set of targets.
    """

    model: str = "cnn_attention"
    model_overrides: dict = field(default_factory=dict)
    use_emg: bool = False
    window: int = 250
    delay_samples: int = 100
    step: int = 50
    n_val: int = 30
    n_test: int = 30
    split_seed: int = 0
    seed: int = 0
    max_epochs: int = 30
    patience: int = 5
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    max_time_s: float | None = None
    evals_per_epoch: int = 1
    device: str = "cpu"
    score_min_window: int = 0

    def to_dict(self) -> dict:
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.__dict__.items()}


def _records_by_key(records: Sequence[LiftRecord]) -> dict:
    return {r.key: r for r in records}


def train_decoder(records: Sequence[LiftRecord], cfg: TrainConfig, *, split: Split | None = None,
                  data_description: dict | None = None, filters: dict | None = None, progress: bool = True,
                  desc: str | None = None):
    """Train one hand decoder on preprocessed lifts under the protocol, and score it on the test lifts.

    Parameters
    ----------
    records : sequence of LiftRecord
        All lifts of the participants to train on (preprocessed with the same filters).
    cfg : TrainConfig
    split : Split, optional
        Default: :func:`~bci_data.split.split_lifts` with ``cfg.n_val``, ``cfg.n_test``, ``cfg.split_seed``.
    data_description : dict, optional
        Stored as ``meta['training']['data']`` (dataset root, participants, series).
    filters : dict, optional
        Filter description for the metadata (default: the settings' description).
    progress : bool
    desc : str, optional
        Progress bar label.

    Returns
    -------
    decoder : bci_learning.checkpoint.Decoder
        The selected model with its normalisation and metadata (``meta['metrics']`` holds the
        validation and test figures, and those of the training-mean predictor).
    result : FitResult or None (None for ridge)
    """
    from .checkpoint import Decoder, make_meta
    from bci_data.split import split_lifts
    from bci_data.preprocessing import FilterSettings, filter_description

    if not records:
        raise ValueError("no lifts to train on")
    if cfg.use_emg and any(r.emg is None for r in records):
        raise ValueError("cfg.use_emg is True but the lifts were loaded without EMG (load_lifts(use_emg=True))")
    split = split or split_lifts(records, n_val=cfg.n_val, n_test=cfg.n_test, seed=cfg.split_seed)
    by_key = _records_by_key(records)
    try:
        tr = [by_key[k] for k in split.train]
        va = [by_key[k] for k in split.val]
        te = [by_key[k] for k in split.test]
    except KeyError as e:
        raise ValueError(f"split names lift {e.args[0]} that is not among the records") from None
    norm = Normalisation.fit(tr, use_emg=cfg.use_emg)
    kw = dict(window=cfg.window, delay_samples=cfg.delay_samples, step=cfg.step, use_emg=cfg.use_emg)
    idx_tr = build_window_index(tr, norm, **kw)
    idx_va = build_window_index(va, norm, **kw)
    r0 = records[0]
    n_emg = len(r0.emg_names) if cfg.use_emg else 0
    seed_everything(cfg.seed)
    result = None
    if cfg.model == "ridge":
        from .ridge import fit_ridge

        net, ridge_info = fit_ridge(idx_tr, idx_va, window=cfg.window, use_emg=cfg.use_emg,
                                    n_eeg_channels=len(r0.eeg_names), n_emg_channels=n_emg,
                                    **cfg.model_overrides)
        model_config = net.config()
        train_info = {"ridge": ridge_info}
    else:
        from .models import build_model, model_config as _model_config

        overrides = dict(cfg.model_overrides)
        model_config = _model_config(cfg.model, n_eeg_channels=len(r0.eeg_names), n_samples=cfg.window,
                                     n_outputs=6, n_emg_channels=n_emg, **overrides)
        net = build_model(**model_config)
        train_loader = BatchLoader(idx_tr, cfg.batch_size, shuffle=True, seed=cfg.seed)
        val_loader = BatchLoader(idx_va, 512, shuffle=False)
        result = fit(net, train_loader, val_loader, loss_fn=torch.nn.functional.mse_loss,
                     score_fn=hand_validation_score, max_epochs=cfg.max_epochs, patience=cfg.patience, lr=cfg.lr,
                     weight_decay=cfg.weight_decay, max_time_s=cfg.max_time_s, seed=cfg.seed, device=cfg.device,
                     progress=progress, desc=desc or f"{cfg.model}{'+emg' if cfg.use_emg else ''}",
                     evals_per_epoch=cfg.evals_per_epoch, score_name="val_score")
        net.to("cpu")
        best = next((h for h in result.history if h["val_score"] == result.best_score), {})
        train_info = {"best_epoch": result.best_epoch, "best_val_mse": -result.best_score,
                      "best_val_pcc_mean": best.get("val_pcc_mean", float("nan")),
                      "epochs_run": result.epochs_run, "stopped_early": result.stopped_early,
                      "train_seconds": result.train_seconds, "train_windows_per_s": result.windows_per_s,
                      "history": result.history}
    settings = FilterSettings()
    meta = make_meta(model_config=model_config, eeg_names=r0.eeg_names, emg_names=r0.emg_names if cfg.use_emg else (),
                     eeg_rate_hz=r0.eeg_rate_hz, emg_rate_hz=r0.emg_rate_hz if cfg.use_emg else None,
                     window=cfg.window, delay_samples=cfg.delay_samples, step=cfg.step,
                     filters=filters or filter_description(settings, r0.eeg_rate_hz,
                                                          r0.emg_rate_hz if cfg.use_emg else None),
                     normalisation=norm.to_dict(),
                     training={"config": cfg.to_dict(), "split": split.to_dict(), "data": data_description or {},
                               "n_train_windows": len(idx_tr), "n_val_windows": len(idx_va), **train_info})
    decoder = Decoder(net, meta)
    # scores: validation (selection) and test (scored once)
    metrics = {"val": evaluate_records(decoder, va, progress=False)}
    if te:
        metrics["test"] = evaluate_records(decoder, te, progress=False, timing=TimingBaselines.fit(tr),
                                           min_last_sample=max(cfg.score_min_window, cfg.window) - 1)
        metrics["test_mean_predictor"] = mean_predictor_on(decoder, te)
    decoder.meta["metrics"] = metrics
    return decoder, result


def evaluate_records(decoder, records: Sequence[LiftRecord], *, progress: bool = False, return_predictions: bool = False,
                     n_boot: int = 1000, timing: TimingBaselines | None = None, min_last_sample: int = 0):
    """Score `decoder` on the scheduled windows of `records` (metres; midpoint PCC/RMSE, per output).

    Returns
    -------
    metrics : dict (see :func:`bci_learning.metrics.regression_metrics`), with ``headline``: the
        headline figures beside the training-mean floor, with `n_boot` bootstrap resamples of the lifts
        (:func:`bci_learning.metrics.headline_metrics`); with `timing` (the timing baselines fitted on the
        training lifts) also the templates' figures on the same points and the residual figures
        (:func:`bci_learning.metrics.timing_headline`). Only windows whose last sample is at least row
        `min_last_sample` of their lift are scored.
    (pred_m, true_m, index) when `return_predictions`: predictions and truth (N, 6) in m and the WindowIndex.
    """
    norm = decoder.normalisation
    idx = build_window_index(records, norm, window=decoder.window, delay_samples=decoder.delay_samples,
                             step=decoder.step, use_emg=decoder.uses_emg, min_last_sample=min_last_sample)
    if len(idx) < 2:
        raise ValueError(f"only {len(idx)} scored windows in {len(records)} lifts; need at least 2")
    pred_norm, _ = predict(decoder.net, BatchLoader(idx, 512, shuffle=False))
    pred_m = norm.y_m(pred_norm.numpy())
    m = regression_metrics(pred_m, idx.y_m, target_std_m=norm.target_std_m, midpoint_std_m=norm.midpoint_std_m)
    m["headline"] = headline_metrics(split_by_lift(idx.y_m, idx.lift_of), split_by_lift(pred_m, idx.lift_of),
                                     norm.target_mean_m, n_boot=n_boot)
    if timing is not None:
        m["headline"].update(timing_figures(timing, records, idx, pred_m, decoder.delay_samples, n_boot=n_boot))
    m["n_lifts"] = len(records)
    m["lifts"] = [lift_key(r.key) for r in records]
    if return_predictions:
        return m, pred_m, idx.y_m, idx
    return m


def timing_figures(timing: TimingBaselines, records: Sequence[LiftRecord], idx, pred_m: np.ndarray,
                   delay_samples: int, *, n_boot: int = 1000) -> dict:
    """A decoder's predictions `pred_m` (N, 6) of the windows `idx` of `records` against the timing
    baselines (:func:`bci_learning.metrics.timing_headline`), with the lifts' keys in order."""
    rows = idx.last_sample + int(delay_samples)
    by_lift = lambda a: split_by_lift(a, idx.lift_of)  # noqa: E731
    templates = {"cue": by_lift(template_predictions(timing.cue, records, idx.lift_of, rows)),
                 "warped": by_lift(template_predictions(timing.warped, records, idx.lift_of, rows))}
    out = timing_headline(by_lift(idx.y_m), by_lift(pred_m), templates, n_boot=n_boot)
    # per-lift statistics, so that tables can pool the lifts of several seeds or folds
    out["lift_stats"] = {k: v.tolist() for k, v in timing_lift_statistics(
        by_lift(idx.y_m), by_lift(pred_m), templates, timing.train_mean_m).items()}
    out["per_lift_keys"] = [lift_key(idx.lift_keys[i]) for i in dict.fromkeys(idx.lift_of.tolist())]
    out["timing_n_train_lifts"] = timing.cue.n_lifts
    return out


def mean_predictor_on(decoder, records: Sequence[LiftRecord]) -> dict:
    """Metrics of the training-mean predictor on the windows of `records`."""
    from .metrics import mean_predictor_metrics

    norm = decoder.normalisation
    idx = build_window_index(records, norm, window=decoder.window, delay_samples=decoder.delay_samples,
                             step=decoder.step, use_emg=decoder.uses_emg)
    return mean_predictor_metrics(idx.y_m, norm.target_mean_m, target_std_m=norm.target_std_m,
                                  midpoint_std_m=norm.midpoint_std_m)
