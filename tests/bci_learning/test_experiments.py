"""The experiment commands: tables printed and written (CSV, JSON), plots (PNG), checkpoints that
re-evaluate to the same figures, cross-participant runs."""
from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from bci_data.standin import cut_ws_file

from bci_learning.experiments import main

N_LIFTS = 12


@pytest.fixture(scope="module")
def small_root(standin_root, tmp_path_factory) -> Iterator[Path]:
    """Participants 1 and 2, 12 lifts each (participant 2 generated here with its own seed)."""
    from bci_data.standin import generate_dataset

    gen = tmp_path_factory.mktemp("p2")
    generate_dataset(gen, participants=[2], series=[1], seed=99, with_hs=False, progress=False)
    root = tmp_path_factory.mktemp("small")
    cut_ws_file(standin_root / "P1" / "WS_P1_S1.mat", root / "P1" / "WS_P1_S1.mat", N_LIFTS)
    cut_ws_file(gen / "P2" / "WS_P2_S1.mat", root / "P2" / "WS_P2_S1.mat", N_LIFTS)
    shutil.rmtree(gen, ignore_errors=True)
    yield root
    shutil.rmtree(root, ignore_errors=True)


def _rows(out: Path) -> list[dict]:
    with open(out / "results.csv") as fh:
        return list(csv.DictReader(fh))


def _png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


@pytest.mark.slow
def test_compare_writes_tables_plots_and_checkpoints_that_re_evaluate(small_root, tmp_path, capsys):
    out = tmp_path / "cmp"
    quick = ["--data", str(small_root), "--participants", "1", "--n-val", "3",
             "--n-test", "3", "--epochs", "1", "--no-progress"]
    assert main(["compare", *quick, "--emg", "--models", "ridge", "eegnet", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "model comparison" in printed and "pcc_concat_paper" in printed and "eegnet" in printed
    rows = _rows(out)
    # the models, then the baselines on the same test lifts: training mean, the two timing templates, ridge on
    # EEG, EMG alone, EEG+EMG
    assert [r["model"] for r in rows] == ["ridge", "eegnet", "training mean", "cue-locked template",
                                          "event-warped template", "ridge", "ridge, EMG alone", "ridge, EEG+EMG"]
    assert [r["inputs"] for r in rows] == ["EEG+EMG", "EEG+EMG", "-", "time since LED-on", "the lift's own events",
                                           "EEG", "EMG", "EEG+EMG"]
    # the cue-locked template reads no signal: its residual PCC is 0, and it stands beside every model's row
    cue = rows[3]
    assert float(cue["residual_pcc_mean"]) == 0.0 and float(cue["rmse_ratio_template"]) == 1.0
    assert float(cue["pcc_mean"]) > 0.3 and float(cue["rmse_cm"]) < float(cue["floor_rmse_cm"])
    for r in rows[:2] + rows[5:]:
        assert float(r["cue_template_pcc_mean"]) == pytest.approx(float(cue["pcc_mean"]))
        assert -1.0 <= float(r["residual_pcc_mean"]) <= 1.0 and r["residual_pcc_mean_ci"].startswith("[")
    assert len({r["n_windows"] for r in rows}) == 1  # every row scored on the same test windows
    for r in rows:
        assert -1.0 <= float(r["pcc_mean"]) <= 1.0 and float(r["rmse_cm"]) > 0
        assert float(r["floor_rmse_cm"]) == pytest.approx(float(rows[2]["rmse_cm"]))
        assert r["pcc_mean_ci"].startswith("[") and float(r["pcc_mean_lo"]) <= float(r["pcc_mean_hi"])
    for r in rows[:2]:
        assert int(r["n_windows"]) > 150 and int(r["n_params"]) > 0
    floor = rows[2]
    assert float(floor["pcc_mean"]) == 0.0 and float(floor["pcc_concat_paper"]) > 0.3
    payload = json.loads((out / "results.json").read_text())
    assert set(payload["rows"][0]["per_output"]) == {"Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3"}
    assert _png(out / "comparison.png") and _png(out / "trajectories_P1_ridge.png")
    # the ridge decoder with EMG beats the training mean on held-out lifts (the EMG envelope is linear enough)
    ridge = rows[0]
    assert float(ridge["rmse_cm"]) < float(ridge["floor_rmse_cm"])
    # a saved checkpoint re-evaluates to the same figures on its own test lifts
    ev = tmp_path / "ev"
    assert main(["evaluate", "--checkpoint", str(out / "checkpoints" / "P1_ridge.pt"), "--data", str(small_root),
                 "--out", str(ev), "--no-progress"]) == 0
    again = _rows(ev)[0]
    assert float(again["pcc_mean"]) == pytest.approx(float(ridge["pcc_mean"]), abs=1e-6)
    assert float(again["rmse_cm"]) == pytest.approx(float(ridge["rmse_cm"]), abs=1e-6)
    assert _rows(ev)[1]["model"] == "training mean"
    assert _png(ev / "trajectories_P1.png")


def test_sweeps_and_cross_participant(small_root, tmp_path, capsys):
    quick = ["--data", str(small_root), "--n-val", "3", "--n-test", "3", "--no-progress", "--no-checkpoints",
             "--emg"]
    out = tmp_path / "win"
    assert main(["window-sweep", *quick, "--participants", "1", "--model", "ridge", "--windows", "100", "250",
                 "--out", str(out)]) == 0
    assert [int(r["window"]) for r in _rows(out)] == [100, 250] and _png(out / "window_sweep.png")
    # every window size is scored on the same targets: those the longest window reaches
    assert len({r["n_windows"] for r in _rows(out)}) == 1
    out = tmp_path / "delay"
    assert main(["delay-sweep", *quick, "--participants", "1", "--model", "ridge", "--delays-ms", "100", "400",
                 "--out", str(out)]) == 0
    assert [float(r["delay_ms"]) for r in _rows(out)] == [100.0, 400.0] and _png(out / "delay_sweep.png")
    out = tmp_path / "cross"
    assert main(["cross", *quick, "--train-participants", "1", "--test-participants", "2", "--model", "ridge",
                 "--out", str(out)]) == 0
    rows = _rows(out)
    row = rows[0]
    assert row["train_participants"] == "1" and row["participant"] == "2" and int(row["n_windows"]) > 600
    assert [r["model"] for r in rows[1:]] == ["training mean", "cue-locked template", "event-warped template", "ridge",
                                             "ridge, EMG alone", "ridge, EEG+EMG"]
    assert all(r["participant"] == "2" and r["n_windows"] == row["n_windows"] for r in rows)
    assert "cross-participant" in capsys.readouterr().out
    with pytest.raises(ValueError, match="both trained and tested on"):
        main(["cross", *quick, "--train-participants", "1", "--test-participants", "1", "--model", "ridge",
              "--out", str(tmp_path / "bad")])
