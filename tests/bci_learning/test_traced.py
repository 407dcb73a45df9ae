"""Traced inference (what the decoder and copilot nodes run): the eager network's outputs, for any batch
size and with EMG; a network whose trace would differ stays eager and says why."""
from __future__ import annotations

import numpy as np
import torch

from bci_learning.traced import traced_for_inference


def test_traced_decoder_predicts_what_the_eager_one_does(make_decoder):
    rng = np.random.default_rng(0)
    for use_emg in (False, True):
        dec = make_decoder(use_emg=use_emg)
        eeg = rng.normal(0, 20, (7, 32, 250)).astype(np.float32)
        emg = rng.normal(0, 20, (7, 5, 250)).astype(np.float32) if use_emg else None
        eager = dec.predict_m(eeg, emg)
        assert not dec.traced
        told = []
        dec.prepare_inference(log=told.append)
        assert dec.traced and told == []
        for n in (1, 7):
            np.testing.assert_allclose(dec.predict_m(eeg[:n], None if emg is None else emg[:n]), eager[:n],
                                       rtol=1e-4, atol=1e-6)
        dec.to("cpu")  # moving the network drops the trace (it was made for the old device)
        assert not dec.traced
        np.testing.assert_allclose(dec.predict_m(eeg, emg), eager, rtol=1e-5, atol=1e-7)


class _DependsOnValues(torch.nn.Module):
    """Data-dependent control flow: a trace records one branch and is wrong for the other inputs."""

    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(4, 2)

    def forward(self, x):
        return self.lin(x) if float(x.sum()) > 0 else -self.lin(x)


def test_a_network_whose_trace_differs_stays_eager_and_says_why():
    net = _DependsOnValues()
    told = []
    fn = traced_for_inference(net, net, [(2, 4)], log=told.append)
    assert fn is net
    assert len(told) == 1 and "_DependsOnValues: running eager" in told[0] and "differs" in told[0]
