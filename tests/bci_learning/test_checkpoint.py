"""Checkpoints: state_dict + JSON metadata, weights-only loading, and refusal of streams that do not fit."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from bci_learning.checkpoint import (CheckpointError, CheckpointMismatch, check_stream_fits, load_checkpoint,
                                     load_decoder, meta_path)

from decoder_testlib import EEG_NAMES, EMG_NAMES


def _windows(n=5, c=32, t=250, seed=0):
    return np.random.default_rng(seed).normal(0, 15, (n, c, t)).astype(np.float32)


@pytest.mark.parametrize("use_emg", [False, True])
def test_round_trip_keeps_predictions_and_metadata(tmp_path, make_decoder, use_emg):
    dec = make_decoder("cnn_attention", use_emg=use_emg)
    x, xe = _windows(), (_windows(5, 5, seed=1) if use_emg else None)
    before = dec.predict_m(x, xe)
    path = dec.save(tmp_path / "sub" / "model.pt")
    assert path.is_file() and meta_path(path).is_file()
    meta = json.loads(meta_path(path).read_text())
    for key in ("model", "eeg_channels", "eeg_rate_hz", "window", "delay_s", "step", "filters", "normalisation",
                "training", "metrics", "model_id"):
        assert key in meta
    assert meta["eeg_channels"] == list(EEG_NAMES) and meta["window"] == 250 and meta["delay_s"] == 0.2
    assert meta["uses_emg"] is use_emg and meta["emg_channels"] == (list(EMG_NAMES) if use_emg else [])
    assert meta["filters"]["eeg"]["l_freq_hz"] == 0.1 and meta["filters"]["eeg"]["h_freq_hz"] == 40.0
    # the weights file holds tensors only: it loads with weights_only=True
    state = torch.load(path, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    loaded = load_decoder(path)
    np.testing.assert_allclose(loaded.predict_m(x, xe), before, rtol=1e-6, atol=1e-7)
    assert before.shape == (5, 6)
    # outputs are metres around the training mean (normalisation applied)
    assert np.abs(before - np.array(meta["normalisation"]["target_mean_m"])).max() < 1.0
    net, meta2 = load_checkpoint(path)
    assert meta2["model_id"] == loaded.model_id and not net.training


def test_ridge_checkpoint_round_trip(tmp_path):
    from bci_learning.checkpoint import Decoder
    from bci_learning.ridge import RidgeDecoder
    from decoder_testlib import build_decoder

    base = build_decoder()
    net = RidgeDecoder(n_eeg_channels=32, n_samples=250, bin_samples=10)
    torch.nn.init.normal_(net.linear.weight, std=0.01)
    meta = dict(base.meta, model=net.config())
    dec = Decoder(net, meta)
    x = _windows()
    p = dec.save(tmp_path / "ridge.pt")
    np.testing.assert_allclose(load_decoder(p).predict_m(x), dec.predict_m(x), rtol=1e-6)


def test_missing_and_broken_files_are_named(tmp_path, make_decoder):
    with pytest.raises(CheckpointError, match="nothing.pt does not exist"):
        load_checkpoint(tmp_path / "nothing.pt")
    path = make_decoder().save(tmp_path / "m.pt")
    meta = json.loads(meta_path(path).read_text())
    meta_path(path).unlink()
    with pytest.raises(CheckpointError, match="m.json does not exist"):
        load_checkpoint(path)
    del meta["window"]
    meta_path(path).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="lacks the fields \\['window'\\]"):
        load_checkpoint(path)
    meta["window"] = 250
    meta["model"]["embed_dim"] = meta["model"]["embed_dim"] * 2
    meta_path(path).write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="weights do not fit the architecture"):
        load_checkpoint(path)
    path.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="cannot be read as a weights-only state_dict"):
        load_checkpoint(path)


def test_stream_mismatch_says_what_differs(make_decoder):
    meta = make_decoder(use_emg=True).meta
    check_stream_fits(meta, EEG_NAMES, 500.0, 250)  # fits: no error
    check_stream_fits(meta, EMG_NAMES, 4000.0, stream="EMG")
    with pytest.raises(CheckpointMismatch, match="EEG channel count: stream has 31, checkpoint expects 32"):
        check_stream_fits(meta, EEG_NAMES[:31], 500.0)
    swapped = list(EEG_NAMES)
    swapped[3], swapped[4] = swapped[4], swapped[3]
    with pytest.raises(CheckpointMismatch, match="#3: stream 'Fz' vs checkpoint 'F3'"):
        check_stream_fits(meta, swapped, 500.0)
    with pytest.raises(CheckpointMismatch, match="EEG sampling rate: stream has 256.0 Hz, checkpoint expects 500.0 Hz"):
        check_stream_fits(meta, EEG_NAMES, 256.0)
    with pytest.raises(CheckpointMismatch, match="window: 500 samples requested, checkpoint was trained on 250"):
        check_stream_fits(meta, EEG_NAMES, 500.0, 500)
    with pytest.raises(CheckpointMismatch, match="EMG sampling rate: stream has 2000.0 Hz"):
        check_stream_fits(meta, EMG_NAMES, 2000.0, stream="EMG")
    with pytest.raises(CheckpointMismatch, match="is EEG-only: it takes no EMG stream"):
        check_stream_fits(make_decoder().meta, EMG_NAMES, 4000.0, stream="EMG")


def test_predict_checks_its_input(make_decoder):
    dec = make_decoder(use_emg=True)
    with pytest.raises(ValueError, match="emg_windows are required"):
        dec.predict_m(_windows())
    with pytest.raises(ValueError, match="eeg_windows must be \\(N, C, 250\\)"):
        dec.predict_m(_windows(t=200), _windows(c=5, t=200))
