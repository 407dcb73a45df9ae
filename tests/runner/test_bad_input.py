"""Bad input is refused before the graph starts (exit 2), with what was wrong and what was expected.

Each case runs run_pipeline.main in this process: nothing is started, so a case takes milliseconds
(the dataset cases read the stand-in's MAT files, as the replay would).
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

import run_pipeline as rp
from pipeline.config import EXIT_CONFIG


def _refused(capsys, *argv) -> str:
    # --prepare-only: should a check let the input through, the test fails instead of running a graph
    code = rp.main(["--prepare-only", *argv])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG, f"{argv} was not refused (exit {code}): {err}"
    return err


@pytest.mark.parametrize("argv, wrong, expected", [
    (["--lifts", "3-1"], "the range '3-1' is reversed and selects no lift", "FIRST <= LAST, e.g. 1-3"),
    (["--lifts", ""], "--lifts is empty", "such as 3-7 or all"),
    (["--lifts", "1,,3"], "has an empty entry", "e.g. 3-7 or all"),
    (["--lifts", "0"], "lift 0 does not exist", "numbered from 1"),
    (["--lifts", "two"], "'two' is not a lift number or a range", "e.g. 3-7 or all"),
    (["--lifts", "1-3,2"], "names lift 2 twice", "each lift once"),
    (["--participant", "abc"], "--participant 'abc' is not a whole number", ""),
    (["--participant", "0"], "source.participant is 0", "a participant number >= 1"),
    (["--series", "1,x"], "'x' is not a whole number >= 1", "e.g. 1 or 1,2"),
    (["--speed", "fast"], "--speed 'fast' is not a number", ""),
    (["--speed", "nan"], "--speed 'nan' is not a finite number", ""),
    (["--speed", "-2"], "source.speed is -2.0", "a number >= 0"),
    (["--domain-id", "300"], "ros.domain_id is 300", "auto or a ROS domain id in 0..232"),
    (["--duration", "-1"], "run.duration_s is -1.0", "seconds >= 0"),
    (["--set", "decoder.step=0"], "decoder.step is 0", "a whole number of samples >= 1"),
    (["--set", "decoder.step=ten"], "decoder.step is 'ten'", "a whole number of samples >= 1"),
    (["--set", "copilot.target_retained_fraction=1.5"], "copilot.target_retained_fraction is 1.5",
     "a fraction in (0, 1]"),
    (["--set", "source.chunk_ms=0"], "source.chunk_ms is 0", "ms in (0, 1000]"),
    (["--nodes", "decoder,gpu"], "unknown node(s) ['gpu']", "subset of source, decoder, copilot, sim"),
    (["--no-copilot", "--nodes", "copilot"], "--nodes names ['copilot']", "expected nodes of the graph"),
    (["--peers", "198.18.0.2"], "--peers needs --network", ""),
    (["--network", "--peers", "198.18.0.2,999.1.1.1"], "peer '999.1.1.1' is neither an IPv4 address",
     "e.g. 192.168.1.20"),
    (["--set", "decoder.checkpoint=/nonexistent/model.pt"], "decoder.checkpoint /nonexistent/model.pt does not "
                                                           "exist", "a checkpoint file"),
    # a node's own parameters, checked against what the node declares before any process starts
    (["--set", "sim.ros_params.control_period_s=0"], "sim.ros_params.control_period_s: parameter "
                                                     "'control_period_s': 0 is out of its range", "(> 0 to 1)"),
    (["--set", "decoder.ros_params.stpe=3"], "the decoder node has no parameter 'stpe'", "its parameters: checkpoint"),
    (["--set", "copilot.ros_params.sensor_mode=sensors"], "'sensors' is not one of",
     "'none', 'recorded', 'robot'"),
    (["--set", "source.ros_params.speed=-1"], "source.ros_params.speed: parameter 'speed': -1 is out of its range",
     "(>= 0)"),
])
def test_bad_option_is_refused_naming_it_and_what_is_expected(capsys, argv, wrong, expected):
    err = _refused(capsys, *argv)
    assert wrong in err and expected in err, err


def test_several_bad_values_are_all_named(capsys):
    err = _refused(capsys, "--set", "decoder.step=0", "--set", "decoder.threads=0")
    assert "decoder.step is 0" in err and "decoder.threads is 0" in err


# ---- the dataset: checked before anything starts ----------------------------------------------------
@pytest.fixture(scope="module")
def dataset_copy(standin_root, tmp_path_factory):
    """A folder of links to the stand-in's files, where a test may replace one by a damaged copy."""
    def make(damage: dict[str, bytes] | None = None) -> Path:
        root = tmp_path_factory.mktemp("damaged")
        for src in standin_root.rglob("*"):
            if src.is_file():
                dst = root / src.relative_to(standin_root)
                dst.parent.mkdir(parents=True, exist_ok=True)
                if damage and src.name in damage:
                    dst.write_bytes(damage[src.name] if damage[src.name] is not None else b"")
                else:
                    dst.symlink_to(src)
        return root
    return make


def _head(path: Path, n: int) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def test_participant_or_series_not_in_the_folder(capsys, dataset_copy):
    root = dataset_copy()
    err = _refused(capsys, "--data-folder", str(root), "--participant", "13")
    assert "participant 13" in err and "not in the folder (participants present: [1])" in err
    err = _refused(capsys, "--data-folder", str(root), "--series", "5")
    assert "series 5" in err and "series present: [1]" in err


def test_lifts_not_in_the_series(capsys, dataset_copy, standin_root):
    from bci_data.dataset import WayEegGal

    n = len(WayEegGal(standin_root).load_series(1, 1))
    err = _refused(capsys, "--data-folder", str(dataset_copy()), "--series", "1", "--lifts", f"{n - 1}-{n + 2}")
    assert f"lift(s) [{n + 1}, {n + 2}] not in the series (it has lifts 1..{n})" in err
    assert f"lifts within 1-{n}" in err
    err = _refused(capsys, "--data-folder", str(dataset_copy()), "--series", "1", "--lifts", "99")
    assert "[99] not in the series" in err
    err = _refused(capsys, "--data-folder", str(dataset_copy()), "--series", "1", "--lifts", "1-2,5")
    assert "[1, 2, 5]: not consecutive and ascending" in err and "a contiguous span of the series" in err


@pytest.mark.parametrize("name, how", [("WS_P1_S1.mat", "truncated"), ("HS_P1_S1.mat", "truncated"),
                                       ("WS_P1_S1.mat", "corrupted"), ("P1_AllLifts.mat", "empty")])
def test_damaged_mat_file_is_refused_naming_the_file(capsys, dataset_copy, standin_root, name, how):
    src = next(standin_root.rglob(name))
    if how == "truncated":
        data = _head(src, src.stat().st_size // 3)
    elif how == "corrupted":
        head = _head(src, 4096)
        data = head[:200] + bytes((b * 7 + 3) % 256 for b in head[200:]) + os.urandom(1 << 16)
    else:
        data = b""
    root = dataset_copy({name: data})
    err = _refused(capsys, "--data-folder", str(root), "--series", "1", "--lifts", "1")
    assert name in err, err
    assert "truncated or corrupt" in err or "cannot be read" in err or "not" in err, err
    assert "expected" in err, err
