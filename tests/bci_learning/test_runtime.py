"""ONNX Runtime inference (what the decoder and copilot nodes run by default): the exported networks give
PyTorch's outputs within 1e-5 on the default decoder (EEG alone and EEG+EMG), the copilot's label model
and the critic's window part, for one window and for the batches a fast replay sends; a network whose
export would differ falls back and says why."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from copilot_node.networks import build_critic, build_label_model, label_model_config
from bci_learning.models import model_config
from bci_learning.runtime import ATOL, OnnxFunction, check_runtime, prepare_eeg_emg, prepare_for_inference

BATCHES = (1, 2, 3, 8, 16, 32, 64)


def _with_trained_statistics(net: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """``net`` with batch-norm statistics and affine parameters away from their initial identity (as a
    trained network has them), so that an export that mishandled them would show."""
    gen = torch.Generator().manual_seed(seed)
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=gen) * 0.3)
            m.running_var.copy_(torch.rand(n, generator=gen) + 0.5)
            with torch.no_grad():
                m.weight.copy_(torch.rand(n, generator=gen) + 0.5)
                m.bias.copy_(torch.randn(n, generator=gen) * 0.2)
    return net.eval()


def _assert_equal_outputs(fn, reference, inputs_for) -> float:
    """The largest absolute difference of ``fn`` from ``reference`` over :data:`BATCHES` (asserted <= ATOL)."""
    worst = 0.0
    with torch.no_grad():
        for b in BATCHES:
            inputs = inputs_for(b)
            got, want = fn(*inputs), reference(*inputs)
            assert got.shape == want.shape
            err = float((got - want).abs().max())
            assert err <= ATOL, f"batch {b}: ONNX Runtime differs from PyTorch by {err:.3g}"
            worst = max(worst, err)
    return worst


def _windows(n_eeg: int, n_emg: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    return lambda b: (torch.randn(b, n_eeg, 250, generator=gen),
                      torch.randn(b, n_emg, 250, generator=gen) if n_emg else None)


@pytest.mark.parametrize("n_emg", [0, 5], ids=["eeg", "eeg+emg"])
def test_default_decoder_on_onnx_runtime_gives_pytorchs_outputs(make_decoder, n_emg):
    dec = make_decoder(use_emg=bool(n_emg))
    _with_trained_statistics(dec.net)
    assert dec.net.model_name == "cnn_attention"  # the default architecture, at its default sizes
    eeg, emg = _windows(32, n_emg, 1)(40)
    eager_m = dec.predict_m(eeg.numpy() * 12.0, None if emg is None else emg.numpy() * 20.0)
    told = []
    dec.prepare_inference(log=told.append, runtime="onnx")
    assert dec.runtime == "onnx" and told == [] and isinstance(dec._prepared, OnnxFunction)
    assert not dec.net.training  # the export leaves the network in eval mode
    _assert_equal_outputs(dec._prepared, dec.net, _windows(32, n_emg, 2))
    # and what the node publishes, in metres (the normalised outputs times the targets' std)
    np.testing.assert_allclose(dec.predict_m(eeg.numpy() * 12.0, None if emg is None else emg.numpy() * 20.0),
                               eager_m, rtol=0, atol=ATOL)


@pytest.mark.parametrize("n_emg", [0, 5], ids=["eeg", "eeg+emg"])
def test_copilot_label_model_and_critic_on_onnx_runtime_give_pytorchs_outputs(n_emg):
    torch.manual_seed(0)
    label = _with_trained_statistics(build_label_model(label_model_config(
        model_config("cnn_attention", n_emg_channels=n_emg))), seed=1)
    told = []
    fn, used = prepare_eeg_emg(label, 32, n_emg, 250, "onnx", log=told.append)
    assert used == "onnx" and told == []
    _assert_equal_outputs(fn, label, _windows(32, n_emg, 3))
    critic = _with_trained_statistics(build_critic(n_channels=32 + n_emg), seed=2)
    embed, used = prepare_for_inference(critic, critic.embed, [(2, 32 + n_emg, 250)], "onnx", log=told.append)
    assert used == "onnx" and told == []
    gen = torch.Generator().manual_seed(4)
    _assert_equal_outputs(embed, critic.embed, lambda b: (torch.randn(b, 32 + n_emg, 250, generator=gen),))


@pytest.mark.parametrize("overrides, channels_last", [
    (dict(), True),  # the default sizes (their own tests above), here on short windows: 60 -> 15 -> 7 tokens
    (dict(branch_kernels=(3,), kernel_length_time=5, pool_length=3), True),  # one branch, a pooling remainder
    (dict(input_pool_length=1, branch_kernels=(5, 7), n_filters_fusion=8), True),  # the input rate kept
    (dict(multi_conv_activation="none"), False),  # no ELU: the convolutions as they are
    (dict(input_pool_length=1, n_samples=250), False),  # a banded matrix dearer than the convolutions
    (dict(separable=True), False),
], ids=["default-short", "one-branch", "no-input-pool", "linear", "full-rate", "separable"])
def test_every_cnn_attention_variant_exports_pytorchs_function(overrides, channels_last):
    from bci_learning.models import build_model
    from bci_learning.models.exported import exportable_front

    torch.manual_seed(0)
    n = overrides.pop("n_samples", 60)
    net = _with_trained_statistics(build_model(**model_config("cnn_attention", n_samples=n, **overrides)), seed=5)
    assert exportable_front(net.eeg_multi_conv, n) is channels_last
    fn, used = prepare_eeg_emg(net, 32, 0, n, "onnx", log=pytest.fail)
    assert used == "onnx"
    gen = torch.Generator().manual_seed(6)
    _assert_equal_outputs(fn, lambda eeg: net(eeg, None), lambda b: (torch.randn(b, 32, n, generator=gen) * 3.0,))


class _ExportsSomethingElse(torch.nn.Module):
    """A network whose ONNX graph computes something else than its PyTorch forward pass."""

    def __init__(self):
        super().__init__()
        self.lin = torch.nn.Linear(4, 2)

    def forward(self, x):
        y = self.lin(x)
        return y + 1e-3 if torch.onnx.is_in_onnx_export() else y


def test_a_network_whose_export_differs_falls_back_to_torchscript_and_says_why():
    net = _ExportsSomethingElse()
    told = []
    fn, used = prepare_for_inference(net, net, [(2, 4)], "onnx", log=told.append)
    assert used == "torchscript"
    assert len(told) == 1 and "_ExportsSomethingElse: not on ONNX Runtime" in told[0] and "differ" in told[0]
    x = torch.randn(3, 4)
    with torch.no_grad():
        torch.testing.assert_close(fn(x), net(x))


def test_eager_runtime_runs_the_network_itself_and_a_bad_name_is_refused(make_decoder):
    dec = make_decoder()
    dec.prepare_inference(runtime="eager")
    assert dec.runtime == "eager" and dec._prepared is None
    with pytest.raises(ValueError, match="'runtime' must be one of onnx, torchscript, eager, got 'tensorrt'"):
        check_runtime("tensorrt")
    with pytest.raises(ValueError, match="must be one of"):
        dec.prepare_inference(runtime="ONNX")
