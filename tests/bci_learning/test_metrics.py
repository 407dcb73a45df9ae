"""Metrics on the index-thumb midpoint, and the ridge baseline on data with a known linear map."""
from __future__ import annotations

import numpy as np
import pytest

from bci_data.series import LiftRecord
from bci_learning.training_data import Normalisation, build_window_index
from bci_learning.metrics import (mean_predictor_metrics, midpoint, pcc, concatenated_pcc, pcc_per_axis,
                                  regression_metrics, rmse)
from bci_learning.ridge import fit_ridge


def test_pcc_and_rmse_on_known_values():
    t = np.linspace(0, 1, 200)
    true = np.stack([np.sin(6 * t), t, t ** 2], axis=1)
    np.testing.assert_allclose(pcc_per_axis(true * 3 + 1, true), 1.0)
    np.testing.assert_allclose(pcc_per_axis(-true, true), -1.0)
    assert pcc_per_axis(np.zeros_like(true), true).tolist() == [0.0, 0.0, 0.0]  # constant: no correlation
    np.testing.assert_allclose(rmse(true + 0.5, true), 0.5)
    c = pcc(true + 0.01 * np.random.default_rng(0).normal(size=true.shape), true)
    assert set(c) == {"x", "y", "z", "overall"} and min(c.values()) > 0.99
    # overall = PCC of the concatenated columns
    assert concatenated_pcc(true, true) == pytest.approx(1.0)
    shuffled = true[::-1]
    np.testing.assert_allclose(concatenated_pcc(shuffled, true), np.corrcoef(shuffled.T.ravel(), true.T.ravel())[0, 1])


def test_regression_metrics_in_cm_and_normalised_units():
    rng = np.random.default_rng(1)
    true = rng.normal(0.2, 0.05, (500, 6))
    pred = true.copy()
    pred[:, :3] += 0.01  # index 1 cm off on each axis; thumb exact -> midpoint 0.5 cm off
    m = regression_metrics(pred, true, target_std_m=np.full(6, 0.05), midpoint_std_m=np.full(3, 0.025))
    assert m["rmse_cm_overall"] == pytest.approx(0.5)
    assert m["rmse_norm_overall"] == pytest.approx(0.005 / 0.025)
    assert m["per_output"]["Px2"]["rmse_cm"] == pytest.approx(1.0)
    assert m["per_output"]["Px3"]["rmse_cm"] == pytest.approx(0.0, abs=1e-12)
    assert m["per_output"]["Px2"]["rmse_norm"] == pytest.approx(0.2)
    assert m["n_windows"] == 500 and m["pcc_x"] == pytest.approx(1.0)
    np.testing.assert_allclose(midpoint(true), 0.5 * (true[:, :3] + true[:, 3:]))
    floor = mean_predictor_metrics(true, true.mean(axis=0))
    assert floor["pcc_x"] == 0.0 and floor["rmse_cm_overall"] > m["rmse_cm_overall"]
    with pytest.raises(ValueError, match="expected 6 outputs"):
        regression_metrics(pred[:, :3], true[:, :3])


def test_ridge_recovers_a_linear_decoder():
    rng = np.random.default_rng(2)
    recs = []
    mixing = rng.normal(0, 1, (3, 32))
    w = rng.normal(0, 1, (3, 6))
    from scipy.signal import lfilter

    for lift in range(1, 9):
        n = 1500
        latent = lfilter([0.02], [1, -0.98], rng.normal(0, 1, (n, 3)), axis=0)  # three slow sources
        eeg = (latent @ mixing + rng.normal(0, 0.02, (n, 32))).astype(np.float32)  # seen through a mixing
        y = latent @ w  # the target is a linear map of the sources at the same sample
        recs.append(LiftRecord(1, 1, lift, eeg, None, y, tuple(f"E{i}" for i in range(32)), (), 500.0, 4000.0))
    tr, va, te = recs[:5], recs[5:7], recs[7:]
    norm = Normalisation.fit(tr, use_emg=False)
    kw = dict(window=250, delay_samples=0, step=5, use_emg=False)
    model, info = fit_ridge(build_window_index(tr, norm, **kw), build_window_index(va, norm, **kw), window=250,
                            use_emg=False, n_eeg_channels=32, n_emg_channels=0)
    idx = build_window_index(te, norm, **kw)
    import torch

    x, _, _ = idx.batch(np.arange(len(idx)))
    pred = norm.y_m(model(torch.from_numpy(x)).detach().numpy())
    assert min(pcc_per_axis(midpoint(pred), midpoint(idx.y_m))) > 0.9
    assert info["alpha"] in [float(k) for k in info["val_by_alpha"]] or info["alpha"] > 0
    assert info["n_features"] == 32 * 25


def _lifts(seed=3, n_lifts=20, n=60):
    """Lifts of smooth index and thumb paths with different means per axis (as the hand's are)."""
    rng = np.random.default_rng(seed)
    offset = np.array([0.05, 0.25, 0.10, 0.07, 0.27, 0.12])
    return [offset + np.cumsum(rng.normal(0, 0.004, (n, 6)), axis=0) for _ in range(n_lifts)]


def test_training_mean_predictor_scores_zero_on_the_headline_pcc():
    from bci_learning.metrics import headline_metrics

    true = _lifts()
    train_mean = np.concatenate(_lifts(seed=4)).mean(axis=0)
    floor = [np.broadcast_to(train_mean, t.shape) for t in true]
    h = headline_metrics(true, floor, train_mean, n_boot=200)
    for k in ("pcc_x", "pcc_y", "pcc_z", "pcc_mean", "pcc_mean_lo", "pcc_mean_hi"):
        assert h[k] == 0.0, k
    # ... and the model equals its own floor, while the paper's concatenated PCC calls it a good decoder
    assert h["rmse_cm"] == pytest.approx(h["floor_rmse_cm"]) and h["rmse_cm_gain"] == pytest.approx(0.0)
    assert h["pcc_concat_paper"] > 0.5 and h["floor_pcc_concat_paper"] == pytest.approx(h["pcc_concat_paper"])


def test_headline_metrics_agree_with_the_pooled_figures_and_give_intervals_over_lifts():
    from bci_learning.metrics import headline_metrics, headline_point

    true = _lifts()
    rng = np.random.default_rng(5)
    pred = [t + rng.normal(0, 0.01, t.shape) for t in true]
    train_mean = np.concatenate(true).mean(axis=0)
    h = headline_metrics(true, pred, train_mean, n_boot=500, seed=1)
    mp, mt = midpoint(np.concatenate(pred)), midpoint(np.concatenate(true))
    per_axis = pcc_per_axis(mp, mt)
    for j, a in enumerate("xyz"):
        assert h[f"pcc_{a}"] == pytest.approx(per_axis[j], abs=1e-9)
        assert h[f"pcc_{a}_lo"] < h[f"pcc_{a}"] < h[f"pcc_{a}_hi"]
    assert h["pcc_mean"] == pytest.approx(per_axis.mean(), abs=1e-9)
    assert h["rmse_cm"] == pytest.approx(float(rmse(mp, mt, axis=None)) * 100, rel=1e-9)
    assert h["pcc_concat_paper"] == pytest.approx(concatenated_pcc(mp, mt), abs=1e-9)
    assert h["rmse_cm_lo"] < h["rmse_cm"] < h["rmse_cm_hi"] and h["rmse_cm_gain_lo"] > 0
    assert h["n_lifts"] == 20 and h["n_points"] == 1200
    assert headline_point(mp, mt)["pcc_mean"] == pytest.approx(h["pcc_mean"], abs=1e-9)
    # a lift-level interval: fewer lifts, wider interval
    h5 = headline_metrics(true[:5], pred[:5], train_mean, n_boot=500, seed=1)
    assert h5["pcc_mean_hi"] - h5["pcc_mean_lo"] > h["pcc_mean_hi"] - h["pcc_mean_lo"]
    with pytest.raises(ValueError, match="train_mean must hold 6"):
        headline_metrics(true, pred, [0.1, 0.2])
    with pytest.raises(ValueError, match="lifts of truth"):
        headline_metrics(true, pred[:3], train_mean)
