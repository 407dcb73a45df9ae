"""The experiment grid: a small grid on a local Ray instance writes a table holding every cell, a rerun
runs nothing, a failing cell is recorded with its error while the others finish, a removed result is
recomputed (serially) to the same figures; the grid files expand as documented."""
from __future__ import annotations

import csv
import math
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

from bci_data.standin import cut_ws_file

from bci_learning import grid, grid_cell

N_LIFTS = 10
#: A CNN-attention network small enough to train an epoch in a few seconds on one core.
TINY_CNN = {"n_filters_time": 4, "kernel_length_time": 7, "branch_kernels": [3, 5], "n_filters_branch": 2,
            "n_filters_fusion": 8, "embed_dim": 8, "n_heads": 2, "n_hidden": 8}


@pytest.fixture(scope="module")
def grid_root(standin_root, tmp_path_factory) -> Iterator[Path]:
    """Two participants of 10 lifts each, from series 1 of the session's stand-in (participant 2
    holds its lifts 11 to 20)."""
    root = tmp_path_factory.mktemp("grid_data")
    src = standin_root / "P1" / "WS_P1_S1.mat"
    cut_ws_file(src, root / "P1" / "WS_P1_S1.mat", slice(0, N_LIFTS), participant=1)
    cut_ws_file(src, root / "P2" / "WS_P2_S1.mat", slice(N_LIFTS, 2 * N_LIFTS), participant=2)
    yield root
    shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_local(tmp_path_factory):
    """A local Ray instance (2 CPUs) for the module; the caches of the cells in a temporary folder
    (set before Ray starts, so its workers inherit it)."""
    ray = pytest.importorskip("ray")
    mp = pytest.MonkeyPatch()
    mp.setenv("BCI_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
    mp.delenv("RAY_ADDRESS", raising=False)
    if ray.is_initialized():
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()
        mp.undo()


def _small_grid(path: Path, root: Path) -> Path:
    g = {
        "name": "ci",
        "data": str(root),
        "participants": [1, 2],
        "split_seeds": [0],
        "protocols": ["lifts"],
        "defaults": {"epochs": 1, "patience": 1, "n_val": 2, "n_test": 3, "step": 100, "n_boot": 200,
                     "max_time_s": 10},
        "experiments": {
            "models": {"model": "ridge"},
            "tiny_cnn": {"model": "cnn_attention", "model_options": TINY_CNN},
            # an impossible configuration: the network pools its input by 4 and its features by 2
            "impossible": {"model": "cnn_attention", "window": 4, "participants": [1]},
        },
    }
    path.write_text(yaml.safe_dump(g))
    return path


def _rows(out: Path) -> list[dict]:
    with open(out / "results.csv") as fh:
        return list(csv.DictReader(fh))


def _png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_small_grid_on_ray_table_rerun_failure_and_resume(grid_root, ray_local, tmp_path, capsys):
    spec = _small_grid(tmp_path / "ci.yaml", grid_root)
    out = tmp_path / "out"
    assert grid.main(["run", "--grid", str(spec), "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "5 cells, 0 already finished" in err and "on Ray" in err
    assert err.count("ok   ") == 4 and err.count("FAIL ") == 1
    rows = _rows(out)
    assert len(rows) == 5 and len({r["key"] for r in rows}) == 5
    by = {(r["experiments"], r["participant"]): r for r in rows}
    assert set(by) == {("models", "1"), ("models", "2"), ("tiny_cnn", "1"), ("tiny_cnn", "2"), ("impossible", "1")}
    failed = by[("impossible", "1")]
    assert failed["status"] == "failed" and "too short" in failed["error"] and "cnn_attention" in failed["error"]
    for key, r in by.items():
        if key[0] == "impossible":
            continue
        assert r["status"] == "ok", r["error"]
        for fig in ("pcc_x", "pcc_y", "pcc_z", "pcc_mean_axis", "rmse_cm"):
            v, lo, hi = float(r[fig]), float(r[f"{fig}_lo"]), float(r[f"{fig}_hi"])
            assert lo <= v + 1e-9 and v <= hi + 1e-9, (fig, lo, v, hi)
        assert -1.0 <= float(r["pcc_mean_axis"]) <= 1.0
        assert float(r["floor_pcc_mean_axis"]) == 0.0 and float(r["floor_rmse_cm"]) > 1.0
        assert int(r["n_test_lifts"]) == 3 and int(r["n_test_windows"]) > 30
        assert float(r["wall_s"]) > 0 and r["split_seed"] == "0" and r["seed"] == "0" and r["threads"] == "1"
    md = (out / "results.md").read_text()
    assert "## tiny_cnn" in md and "## Failed cells" in md and "[95 % CI]" in md
    assert _png(out / "plot_models.png") and _png(out / "plot_tiny_cnn.png")
    stored = {p.name: p.read_text() for p in (out / "cells").glob("*.json")}
    assert len(stored) == 5

    # a rerun runs nothing: every cell, the failed one too, is taken from the results folder
    assert grid.main(["run", "--grid", str(spec), "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "5 already finished" in err and "0 to run" in err and "ok   " not in err and "FAIL" not in err
    assert {p.name: p.read_text() for p in (out / "cells").glob("*.json")} == stored
    assert [r["key"] for r in _rows(out)] == [r["key"] for r in rows]

    # a result removed is computed again (here in this process) and gives the same figures
    ridge2 = by[("models", "2")]
    (out / "cells" / f"{ridge2['key']}.json").unlink()
    assert grid.main(["run", "--grid", str(spec), "--out", str(out), "--no-progress", "--serial",
                      "--threads", "1"]) == 0
    err = capsys.readouterr().err
    assert "1 to run" in err and err.count("ok   ") == 1 and "P2 lifts s0 ridge" in err
    again = {r["key"]: r for r in _rows(out)}[ridge2["key"]]
    for fig in ("pcc_mean_axis", "rmse_cm", "pcc_mean_axis_lo", "floor_rmse_cm"):
        assert float(again[fig]) == pytest.approx(float(ridge2[fig]), abs=1e-6)

    # --retry-failed runs the failed cell again (and it fails again, with its error)
    assert grid.main(["run", "--grid", str(spec), "--out", str(out), "--no-progress", "--serial",
                      "--retry-failed"]) == 0
    err = capsys.readouterr().err
    assert "1 to run" in err and err.count("FAIL ") == 1 and "too short" in err


def test_paper_grid_expands_every_experiment_and_shares_cells():
    g = grid.load_grid("paper")
    cells = grid.expand_grid(g, series_of=lambda p: [1, 2, 3])
    labels = [grid.cell_label(c) for c, _ in cells]
    assert len(labels) == len(set(labels))
    per_cell_within = 5 * 3 * (1 + 3)   # participants x split seeds x (lifts + one cell per held-out series)
    n_models = 6 * 3 * (per_cell_within + 3)  # models x modalities x (within + cross on P1, 3 seeds)
    # the other experiments vary one axis of the default cell; their default value is a models cell
    n_other = (5 - 1 + 7 - 1 + 4 - 1) * per_cell_within
    assert len(cells) == n_models + n_other
    shared = [exps for c, exps in cells if len(exps) > 1]
    assert ["models", "window", "delay", "ablation"] in shared
    cross = [c for c, _ in cells if c["scope"] == "cross"]
    assert {c["participant"] for c in cross} == {1} and all(c["train_participants"] == [3, 4, 5, 7, 9] for c in cross)
    loso = [c for c, _ in cells if c["protocol"] == "loso"]
    assert {c["test_series"] for c in loso} == {1, 2, 3} and all(c["n_test"] == 0 for c in loso)


def test_grid_files_are_checked_with_messages_naming_the_field(tmp_path):
    with pytest.raises(ValueError, match="unknown axis/axes \\['windows'\\]"):
        grid.load_grid({"experiments": {"w": {"windows": [50]}}})
    with pytest.raises(ValueError, match="modality: 'eog' is not allowed"):
        grid.expand_grid(grid.load_grid({"experiments": {"m": {"modality": ["eog"]}}}), lambda p: [1])
    with pytest.raises(ValueError, match="both trained and tested"):
        grid.load_grid({"cross": {"train": [1, 2], "test": [2]}})
    with pytest.raises(FileNotFoundError, match="no grid named 'nope'.*small"):
        grid.load_grid("nope")
    with pytest.raises(ValueError, match="--set wndow"):
        grid.load_grid("small", ["wndow=10"])
    assert grid.load_grid("small", ["epochs=3"])["defaults"]["epochs"] == 3
    assert grid.main(["list", "--grid", str(tmp_path / "missing.yaml")]) == 2


def test_bootstrap_over_lifts_intervals():
    rng = np.random.default_rng(0)
    lift_of = np.repeat(np.arange(8), 50)
    true = rng.normal(size=(400, 6)) * 0.05
    mean = true.mean(axis=0)
    perfect = grid_cell.bootstrap_over_lifts(true, true, lift_of, mean, n_boot=200)
    assert perfect["pcc_x_lo"] == pytest.approx(1.0) and perfect["rmse_cm_hi"] == pytest.approx(0.0)
    assert perfect["floor_rmse_cm_lo"] > 1.0 and perfect["rmse_gain_cm_lo"] > 1.0
    noisy = grid_cell.bootstrap_over_lifts(true + rng.normal(size=true.shape) * 0.05, true, lift_of, mean, n_boot=200)
    assert -1.0 < noisy["pcc_mean_axis_lo"] < noisy["pcc_mean_axis_hi"] < 1.0
    one = grid_cell.bootstrap_over_lifts(true[:50], true[:50], lift_of[:50], mean)
    assert all(math.isnan(v) for v in one.values())  # one test lift: no interval
