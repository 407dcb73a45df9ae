"""Fixtures of the decoder tests: one torch thread, and decoders built without training."""
from __future__ import annotations

import pytest
import torch

from decoder_testlib import build_decoder


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    torch.set_num_threads(1)


@pytest.fixture
def make_decoder():
    """Factory: make_decoder(model='cnn_attention', use_emg=False, window=250, ...) -> Decoder."""
    return build_decoder
