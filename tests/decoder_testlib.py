"""Helpers of the decoder and learning tests: decoders built without training, one torch thread (the
fixtures are imported by tests/bci_learning/conftest.py and tests/decoder_node/conftest.py)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from bci_learning.checkpoint import Decoder, make_meta
from bci_data.dataset import EEG_CHANNELS, EMG_CHANNELS
from bci_learning.training_data import Normalisation
from bci_data.preprocessing import FilterSettings, filter_description

EEG_NAMES = tuple(EEG_CHANNELS)
EMG_NAMES = tuple(EMG_CHANNELS)


def build_decoder(model: str = "cnn_attention", *, use_emg: bool = False, window: int = 250, step: int = 50,
                  delay_samples: int = 100, seed: int = 0, **overrides) -> Decoder:
    """A Decoder with freshly initialised weights (seeded) and plausible normalisation."""
    from bci_learning.models import build_model, model_config

    torch.manual_seed(seed)
    cfg = model_config(model, n_eeg_channels=32, n_samples=window, n_outputs=6,
                       n_emg_channels=5 if use_emg else 0, **overrides)
    net = build_model(**cfg)
    norm = Normalisation(eeg_scale_uv=np.full(32, 12.0), emg_scale=np.full(5, 20.0) if use_emg else None,
                         target_mean_m=np.array([0.02, 0.25, 0.07, -0.04, 0.23, 0.06]),
                         target_std_m=np.full(6, 0.05), midpoint_mean_m=np.array([-0.01, 0.24, 0.065]),
                         midpoint_std_m=np.full(3, 0.05))
    meta = make_meta(model_config=cfg, eeg_names=EEG_NAMES, emg_names=EMG_NAMES if use_emg else (),
                     eeg_rate_hz=500.0, emg_rate_hz=4000.0 if use_emg else None, window=window,
                     delay_samples=delay_samples, step=step,
                     filters=filter_description(FilterSettings(), 500.0, 4000.0 if use_emg else None),
                     normalisation=norm.to_dict(), training={"note": "untrained, for tests"})
    meta["model_id"] = f"{model}-test"
    return Decoder(net, meta)


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """Tests of the networks run on one torch thread, as the nodes do."""
    torch.set_num_threads(1)


@pytest.fixture
def make_decoder():
    """Factory: make_decoder(model='cnn_attention', use_emg=False, window=250, ...) -> Decoder."""
    return build_decoder
