"""The decoder's networks: shapes for any window and with EMG, sizes, config round trip, ablations,
argument errors and that they learn."""
from __future__ import annotations

import json

import pytest
import torch

from bci_learning.models import MODEL_NAMES, build_model, count_parameters, model_config

torch.set_num_threads(1)

N_EEG = 32
N_EMG = 5
PAPER_PARAMS = 1.38e6


def _inputs(batch: int, n_samples: int, n_emg: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    eeg = torch.randn(batch, N_EEG, n_samples, generator=g)
    emg = torch.randn(batch, n_emg, n_samples, generator=g) if n_emg else None
    return eeg, emg


@pytest.mark.parametrize("n_emg", [0, N_EMG], ids=["eeg", "eeg_emg"])
@pytest.mark.parametrize("n_samples", [50, 123, 250, 1000])
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_maps_windows_to_six_outputs(name, n_samples, n_emg):
    model = build_model(name, n_eeg_channels=N_EEG, n_samples=n_samples, n_emg_channels=n_emg).eval()
    eeg, emg = _inputs(3, n_samples, n_emg)
    with torch.no_grad():
        out = model(eeg, emg)
    assert out.shape == (3, 6)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_eval_output_does_not_depend_on_the_batch(name):
    # the decoder node batches windows when it falls behind: a window's output must not change with it
    model = build_model(name, n_emg_channels=N_EMG).eval()
    eeg, emg = _inputs(4, 250, N_EMG, seed=1)
    with torch.no_grad():
        together = model(eeg, emg)
        alone = torch.cat([model(eeg[i:i + 1], emg[i:i + 1]) for i in range(4)])
    torch.testing.assert_close(alone, together, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_emg_changes_the_output(name):
    model = build_model(name, n_emg_channels=N_EMG).eval()
    eeg, emg = _inputs(2, 250, N_EMG, seed=2)
    with torch.no_grad():
        a = model(eeg, emg)
        b = model(eeg, 3.0 * emg.flip(-1))
    assert (a - b).abs().max() > 1e-4


def test_paper_configuration_has_the_authors_size():
    n = count_parameters(build_model("paper"))
    assert abs(n - PAPER_PARAMS) / PAPER_PARAMS < 0.05, n


def test_default_is_much_smaller_than_the_paper_configuration():
    default = count_parameters(build_model("cnn_attention"))
    paper = count_parameters(build_model("paper"))
    assert default * 20 < paper, (default, paper)
    cfg = model_config("cnn_attention")
    assert cfg["input_pool_length"] > 1 and cfg["embed_dim"] <= 48


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_config_round_trip_rebuilds_the_same_architecture(name):
    overrides = {"n_samples": 300, "n_emg_channels": N_EMG}
    cfg = model_config(name, **overrides)
    assert cfg["name"] == name and cfg["n_samples"] == 300 and cfg["n_emg_channels"] == N_EMG
    restored = json.loads(json.dumps(cfg))
    assert restored == cfg
    a = build_model(name, **overrides)
    b = build_model(**restored)
    assert b.config == cfg
    shapes_a = {k: tuple(v.shape) for k, v in a.state_dict().items()}
    shapes_b = {k: tuple(v.shape) for k, v in b.state_dict().items()}
    assert shapes_a == shapes_b
    b.load_state_dict(a.state_dict(), strict=True)
    a.eval()
    b.eval()
    eeg, emg = _inputs(2, 300, N_EMG)
    with torch.no_grad():
        torch.testing.assert_close(a(eeg, emg), b(eeg, emg))


def test_config_holds_every_size():
    cfg = model_config("paper")
    assert cfg["n_filters_time"] == 16 and cfg["kernel_length_time"] == 63
    assert cfg["branch_kernels"] == [5, 7, 9, 11] and cfg["n_filters_branch"] == 32
    assert cfg["n_filters_fusion"] == 128 and cfg["pool_length"] == 2 and cfg["se_reduction"] == 4
    assert cfg["embed_dim"] == 256 and cfg["n_heads"] == 8 and cfg["n_hidden"] == 128
    eegnet = model_config("eegnet")
    assert (eegnet["F1"], eegnet["D"], eegnet["F2"], eegnet["kernel_length"]) == (8, 2, 16, 64)


def _param_names(model):
    return [name for name, _ in model.named_parameters()]


def test_ablations_change_the_structure():
    full = build_model("cnn_attention", n_emg_channels=N_EMG)
    no_se = build_model("cnn_attention", n_emg_channels=N_EMG, use_se=False)
    no_attention = build_model("cnn_attention", n_emg_channels=N_EMG, use_attention=False)
    single = build_model("cnn_attention", n_emg_channels=N_EMG, branch_kernels=(7,))

    assert any("_se." in n for n in _param_names(full))
    assert not any("_se." in n for n in _param_names(no_se))
    assert no_se.eeg_se is None and no_se.emg_se is None

    assert any(n.startswith("attention.") for n in _param_names(full))
    assert not any(n.startswith("attention.") for n in _param_names(no_attention))

    assert len(full.eeg_multi_conv.branches) == 4
    assert len(single.eeg_multi_conv.branches) == 1
    assert single.eeg_multi_conv.branches[0].kernel_size == (1, 7)
    assert len(single.emg_multi_conv.branches) == 1
    for model in (no_se, no_attention, single):
        assert count_parameters(model) < count_parameters(full)
        eeg, emg = _inputs(2, 250, N_EMG)
        assert model.eval()(eeg, emg).shape == (2, 6)


def test_parallel_convolutions_run_as_one_equal_the_separate_branches():
    from bci_learning.models.blocks import MultiConvBlock

    torch.manual_seed(0)
    block = MultiConvBlock(4, 15, 4, "pool", (3, 4, 7), 5, 6, 2, False, 0.0).eval()
    x = torch.randn(2, 4, 3, 40)
    separate = torch.cat([branch(x) for branch in block.branches], dim=1)
    torch.testing.assert_close(block._parallel_convolutions(x), separate, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("n_samples", [50, 51, 250, 1003])
def test_eeg_and_emg_paths_give_the_same_number_of_tokens(n_samples):
    model = build_model("cnn_attention", n_samples=n_samples, n_emg_channels=N_EMG).eval()
    with torch.no_grad():
        eeg_maps = model.eeg_multi_conv(torch.randn(1, 1, N_EEG, n_samples))
        emg_maps = model.emg_multi_conv(torch.randn(1, 1, N_EMG, n_samples))
    assert eeg_maps.shape[-1] == emg_maps.shape[-1] == model.n_tokens == n_samples // 4 // 2


def test_unknown_name_lists_the_allowed_names():
    with pytest.raises(ValueError, match=r"unknown model name 'eegnet2'.*cnn_attention, paper, eegnet"):
        build_model("eegnet2")
    with pytest.raises(ValueError, match="unknown model name"):
        model_config("resnet")


def test_too_short_window_says_how_long_it_must_be():
    with pytest.raises(ValueError, match=r"n_samples=7 is too short for model 'cnn_attention'.*at least 8 samples"):
        build_model("cnn_attention", n_samples=7)
    with pytest.raises(ValueError, match=r"n_samples=1 is too short for model 'paper'.*at least 2 samples"):
        build_model("paper", n_samples=1)
    # input pooling by 4 leaves T // 4 steps; one token of pooling 8 needs 8 of them: T >= 32
    with pytest.raises(ValueError, match=r"too short for model 'cnn_attention'.*at least 32 samples"):
        build_model("cnn_attention", n_samples=20, pool_length=8)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match=r"model 'eegnet' has no argument\(s\) embed_dim; allowed: .*F1"):
        build_model("eegnet", embed_dim=32)
    with pytest.raises(ValueError, match=r"drop_prob is a dropout probability and must be in \[0, 1\), got 1.5"):
        model_config("cnn_attention", drop_prob=1.5)
    with pytest.raises(ValueError, match=r"branch_kernels must be a non-empty sequence of positive integers"):
        model_config("cnn_attention", branch_kernels=[])
    with pytest.raises(ValueError, match=r"use_se must be True or False"):
        model_config("cnn_attention", use_se="no")
    with pytest.raises(ValueError, match=r"n_heads=5 must divide embed_dim=32"):
        build_model("cnn_attention", n_heads=5)


def test_wrong_inputs_are_refused_with_the_expected_shape():
    model = build_model("cnn_attention", n_emg_channels=N_EMG).eval()
    eeg, emg = _inputs(2, 250, N_EMG)
    with pytest.raises(ValueError, match=r"eeg must have shape \(batch, 32, 250\).*got \(2, 32, 200\)"):
        model(eeg[:, :, :200], emg)
    with pytest.raises(ValueError, match=r"emg of shape \(batch, 5, 250\) is required, got None"):
        model(eeg, None)
    eeg_only = build_model("eegnet").eval()
    with pytest.raises(ValueError, match=r"built without EMG"):
        eeg_only(eeg, emg)


# (learning rate, Adam steps) per model; 'paper' shares cnn_attention's code and is too slow for CI
_OPTIMISATION = {
    "cnn_attention": (3e-3, 25),
    "eegnet": (1e-2, 25),
    "deepconvnet": (3e-3, 25),
    "eegtcnet": (1e-2, 40),
    "transformer": (3e-3, 25),
}


def test_every_model_but_paper_has_an_optimisation_check():
    assert set(_OPTIMISATION) == set(MODEL_NAMES) - {"paper"}


@pytest.mark.parametrize("name", sorted(_OPTIMISATION))
def test_a_few_adam_steps_reduce_the_error(name):
    # targets: fixed linear maps of each EEG and EMG channel's mean over the last fifth of the window
    lr, n_steps = _OPTIMISATION[name]
    torch.manual_seed(0)
    n_samples = 100
    eeg, emg = _inputs(32, n_samples, N_EMG, seed=3)
    weights = torch.randn(N_EEG + N_EMG, 6, generator=torch.Generator().manual_seed(4)) / 4
    target = torch.cat([eeg, emg], 1)[:, :, -20:].mean(-1) @ weights
    target = (target - target.mean(0)) / target.std(0)
    model = build_model(name, n_samples=n_samples, n_emg_channels=N_EMG)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)

    def mse() -> float:
        model.eval()
        with torch.no_grad():
            return float(torch.nn.functional.mse_loss(model(eeg, emg), target))

    before = mse()
    for _ in range(n_steps):
        model.train()
        optimiser.zero_grad()
        torch.nn.functional.mse_loss(model(eeg, emg), target).backward()
        optimiser.step()
    after = mse()
    assert after < 0.6 * before, (before, after)


def test_eegnet_keeps_spatial_filters_within_max_norm():
    model = build_model("eegnet")
    optimiser = torch.optim.SGD(model.parameters(), lr=10.0)
    eeg, _ = _inputs(8, 250, 0)
    for _ in range(3):
        optimiser.zero_grad()
        model(eeg).pow(2).mean().backward()
        optimiser.step()
    model(eeg)  # the constraint is applied at the start of a training forward pass
    norms = model.conv_spatial.weight.detach().flatten(1).norm(dim=1)
    assert float(norms.max()) <= 1.0 + 1e-5


def test_benchmark_script_reports_every_requested_model(tmp_path, python_exe):
    import subprocess
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "decoder_models_benchmark.py"
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [python_exe, str(script), "--models", "eegnet", "cnn_attention+emg", "ridge", "--rounds", "1",
         "--latency-calls", "3", "--train-budget-s", "0", "--threads", "1", "--n-samples", "100", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    rows = {r["model"]: r for r in result["models"]}
    assert {"eegnet", "cnn_attention+emg"} <= set(rows)
    import importlib.util

    assert ("ridge" in rows) == (importlib.util.find_spec("bci_learning.ridge") is not None)
    assert rows["cnn_attention+emg"]["n_emg_channels"] == N_EMG
    for row in rows.values():
        assert row["parameters"] > 0 and row["latency_p50_ms"] > 0 and row["train_windows_per_s"] > 0
        assert row["latency_p99_ms"] >= row["latency_p50_ms"]
    assert rows["eegnet"]["parameters"] == count_parameters(build_model("eegnet", n_samples=100))
    assert "eegnet" in proc.stdout and "train win/s" in proc.stdout


@pytest.mark.parametrize("p, n", [(2, 62), (2, 63), (3, 250), (4, 250), (5, 7), (1, 9)])
def test_the_time_pooling_is_average_pooling(p, n):
    from bci_learning.models.blocks import mean_pool_time

    x = torch.randn(3, 4, 5, n, generator=torch.Generator().manual_seed(p * 100 + n))
    want = torch.nn.functional.avg_pool2d(x, (1, p), stride=(1, p))
    got = mean_pool_time(x, p)
    assert got.shape == want.shape == (3, 4, 5, n // p)
    assert torch.allclose(got, want, rtol=1e-6, atol=1e-6)
    if p in (1, 2, 4):  # sums of 2 or 4 and a power-of-two divisor: the same float arithmetic
        assert torch.equal(got, want)
