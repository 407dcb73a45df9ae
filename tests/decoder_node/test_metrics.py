"""Metrics on the index-thumb midpoint, and the ridge baseline on data with a known linear map."""
from __future__ import annotations

import numpy as np
import pytest

from bci_data.series import LiftRecord
from decoder_node.training_data import Normalisation, build_window_index
from decoder_node.metrics import (mean_predictor_metrics, midpoint, pcc, pcc_overall, pcc_per_axis,
                                  regression_metrics, rmse)
from decoder_node.ridge import fit_ridge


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
    assert pcc_overall(true, true) == pytest.approx(1.0)
    shuffled = true[::-1]
    np.testing.assert_allclose(pcc_overall(shuffled, true), np.corrcoef(shuffled.T.ravel(), true.T.ravel())[0, 1])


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
