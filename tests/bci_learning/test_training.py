"""Training: the generic fit loop (regression or classification) and a short run of the default model
on the stand-in, scored on held-out lifts against the training-mean predictor."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bci_learning.training import FitResult, TrainConfig, accuracy_score, fit, predict, train_decoder


class _Batches:
    def __init__(self, x, y, bs=32, shuffle=False, seed=0):
        self.x, self.y, self.bs, self.shuffle = x, y, bs, shuffle
        self.rng = np.random.default_rng(seed)

    def __len__(self):
        return -(-len(self.x) // self.bs)

    def __iter__(self):
        order = self.rng.permutation(len(self.x)) if self.shuffle else np.arange(len(self.x))
        for a in range(0, len(order), self.bs):
            i = order[a:a + self.bs]
            yield (self.x[i],), self.y[i]


def _toy_classes(n, seed):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 8, generator=g)
    y = (x[:, 0] + 0.5 * x[:, 1] > 0).long()
    return x, y


def test_fit_trains_a_classifier_and_keeps_the_best_validation_weights():
    xt, yt = _toy_classes(512, 0)
    xv, yv = _toy_classes(256, 1)
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(8, 16), torch.nn.ReLU(), torch.nn.Linear(16, 2))
    res = fit(net, _Batches(xt, yt, shuffle=True), _Batches(xv, yv), loss_fn=torch.nn.functional.cross_entropy,
              score_fn=accuracy_score, max_epochs=15, patience=3, lr=1e-2, progress=False, score_name="val_acc")
    assert isinstance(res, FitResult)
    pred, tgt = predict(net, _Batches(xv, yv))
    assert accuracy_score(pred, tgt) == pytest.approx(res.best_score)  # the model holds the selected weights
    assert res.best_score > 0.9
    scores = [h["val_acc"] for h in res.history]
    assert res.best_score == max(scores) and res.history[0]["epoch"] == 0
    assert res.epochs_run <= 15 and res.windows_per_s > 0
    if res.stopped_early:
        assert res.epochs_run - res.best_epoch >= 3


def test_fit_is_reproducible_with_a_seed():
    xt, yt = _toy_classes(256, 0)
    states = []
    for _ in range(2):
        torch.manual_seed(3)
        net = torch.nn.Linear(8, 2)
        fit(net, _Batches(xt, yt, shuffle=True, seed=5), _Batches(xt, yt), loss_fn=torch.nn.functional.cross_entropy,
            score_fn=accuracy_score, max_epochs=3, patience=5, seed=7, progress=False)
        states.append(net.weight.detach().clone())
    torch.testing.assert_close(states[0], states[1])


def test_fit_stops_within_its_time_budget_after_scoring_the_last_weights():
    xt, yt = _toy_classes(512, 0)
    net = torch.nn.Linear(8, 2)
    res = fit(net, _Batches(xt, yt, bs=16), _Batches(xt, yt), loss_fn=torch.nn.functional.cross_entropy,
              score_fn=accuracy_score, max_epochs=50, patience=50, max_time_s=0.0, progress=False)
    assert res.epochs_run == 1 and not res.stopped_early
    assert len(res.history) == 2 and res.history[1]["epoch"] == round(1 / 32, 3)  # after the first of 32 batches


def test_fit_rejects_bad_arguments():
    net = torch.nn.Linear(8, 2)
    with pytest.raises(ValueError, match="patience must be >= 1"):
        fit(net, [], [], loss_fn=torch.nn.functional.mse_loss, score_fn=accuracy_score, patience=0)


@pytest.fixture(scope="module")
def standin_lifts(standin_root):
    from bci_data.series import load_lifts

    return load_lifts(standin_root, [1], use_emg=True, progress=False)


@pytest.mark.slow
def test_default_model_beats_the_training_mean_and_emg_beats_eeg_only(standin_lifts):
    """One epoch of the default network on 20 training lifts, scored on 8 held-out lifts."""
    results = {}
    for use_emg in (False, True):
        cfg = TrainConfig(model="cnn_attention", use_emg=use_emg, n_val=6, n_test=8, max_epochs=1,
                          evals_per_epoch=3, patience=5, lr=2e-3, seed=0)
        decoder, fit_result = train_decoder(standin_lifts, cfg, progress=False)
        m = decoder.meta["metrics"]
        results[use_emg] = (m["test"], m["test_mean_predictor"])
        assert m["test"]["n_lifts"] == 8 and m["test"]["n_windows"] > 400  # owned samples: about 6-8 s a lift
        assert set(m["test"]["lifts"]).isdisjoint(decoder.meta["training"]["split"]["train"])
        assert decoder.meta["model"]["name"] == "cnn_attention"
    eeg, eeg_mean = results[False]
    fused, fused_mean = results[True]
    # the training mean has no correlation with the trajectory; the decoders do
    assert eeg_mean["pcc_mean_axis"] == 0.0
    assert eeg["pcc_mean_axis"] > 0.05
    assert eeg["rmse_cm_overall"] < 1.03 * eeg_mean["rmse_cm_overall"]
    # the EEG+EMG model clearly beats the mean (EMG envelopes follow the movement)
    assert fused["pcc_mean_axis"] > 0.5
    # (the stand-in's EMG comes from muscle demand with lift-to-lift variability, not from the hand's position)
    assert fused["rmse_cm_overall"] < 0.75 * fused_mean["rmse_cm_overall"]
    # ... and the EEG-only model
    assert fused["pcc_mean_axis"] > eeg["pcc_mean_axis"] + 0.2
    assert fused["rmse_cm_overall"] < 0.8 * eeg["rmse_cm_overall"]
