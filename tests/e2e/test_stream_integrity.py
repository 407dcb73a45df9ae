"""One stream, one source: the graph holds its ground against a second publisher and malformed messages,
a killed decoder or copilot loses no window, and checkpoints that disagree with the run are refused
before anything is trained.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(420)]
HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]

#: what every subscriber of /eeg/raw must have refused of the peer's frames, by reason
EEG_REASONS = ("data_length", "no_channels", "rate", "unflagged_nonfinite", "flagged_rows", "first_sample_range",
               "too_long", "foreign_source")


def _status(diag: dict, prefix: str) -> dict:
    """What a node said last on /diagnostics (its status name starts with `prefix`)."""
    return next(v for k, v in diag.items() if k.startswith(prefix))


def _reasons(text: str) -> dict:
    return {k: int(v) for k, v in (p.split("=") for p in text.split(", ") if p)} if text else {}


def test_a_hostile_second_publisher_moves_nothing(graph_env, runs, tmp_path):
    # the run on this test's domain, where the peer joins it
    run = runs(["--lifts", "1-2", "--speed", "1", "--domain-id", graph_env["ROS_DOMAIN_ID"]], graph_env,
               tmp_path / "run")
    run.wait_for(r"/eeg_source/start: started", 240)
    time.sleep(1.0)
    peer = subprocess.run([sys.executable, str(HERE / "hostile_peer.py"), "5"], env=graph_env, capture_output=True,
                          text=True, timeout=60)
    assert peer.returncode == 0, peer.stderr[-3000:]
    sent = json.loads(peer.stdout.strip().splitlines()[-1])
    assert run.wait(360) == 0, run.text[-4000:]
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    c, lo, diag = rep["counts"], rep["losses"], rep["diagnostics"]
    # every node stayed up and exited cleanly; the real stream was taken whole and nothing else
    assert set(rep["exit_codes"].values()) == {"exit code 0"}, rep["exit_codes"]
    assert c["eeg_samples"] == int(_status(diag, "eeg_source_node")["eeg_samples"]), c
    assert c["windows_expected"] and c["windows_decoded"] == c["windows_expected"], c
    assert c["verdicts"] == c["windows_decoded"], c
    assert lo["gaps_seen_by_monitor"] == 0 and lo["decoder_gaps"] == 0 and lo["decoder_stream_restarts"] == 0, lo
    assert lo["copilot_unmatched"] == 0, lo
    # each refusal counted by reason, in the decoder, the copilot and the monitor
    for status in ("decoder_node", "copilot_node"):
        values = _status(diag, status)
        got = _reasons(values["eeg_refused_by_reason"])
        assert set(EEG_REASONS) <= set(got), (status, got, sent["eeg/raw"])
        assert all(got[r] <= sent["eeg/raw"][r] for r in got), (status, got, sent["eeg/raw"])  # none twice
        assert "/intruder" in values["eeg_foreign_sources"], values
    cop = _reasons(_status(diag, "copilot_node")["hand_refused_by_reason"])
    assert cop.get("nonfinite_point", 0) >= 1 and cop.get("frame", 0) >= 1, cop
    # the simulator refused the peer's points (its aperture) and its NaN and unknown-frame targets
    sim = _reasons(rep["stream_integrity"]["nodes"]["mujoco_sim_node"]["hand"]["refused_by_reason"])
    assert sim.get("nonfinite_point", 0) >= 1 and sim.get("frame", 0) >= 1, sim
    assert lo["sim_rejected_nan"] >= 1 and lo["sim_rejected_wrong_frame"] >= 1, lo
    integrity = rep["stream_integrity"]["nodes"]
    assert "foreign_source" in integrity["pipeline_monitor"]["eeg"]["refused_by_reason"], integrity
    assert rep["stream_integrity"]["eeg_samples_within_bound"]
    # named at ERROR, in the log and the printed report
    assert "a second source" in run.text and "/intruder" in run.text
    report = (tmp_path / "run" / "report.txt").read_text()
    assert "stream integrity" in report and "ERROR" in report and "/intruder" in report
    print(report)
    print(json.dumps(dict(counts=c, sent=sent)))


def _kill(run, node: str) -> None:
    os.kill(run.pid_of(node), signal.SIGKILL)


def test_a_killed_decoder_and_copilot_lose_no_window(graph_env, runs, tmp_path):
    run = runs(["--lifts", "1-2", "--speed", "1", "--no-sim", "--on-node-death", "restart"], graph_env,
               tmp_path / "run")
    run.wait_for(r"/eeg_source/start: started", 240)
    time.sleep(3.0)
    _kill(run, "decoder")
    run.wait_for(r"decoder is back after [\d.]+ s; replay resumed", 120)
    time.sleep(3.0)
    _kill(run, "copilot")
    run.wait_for(r"copilot is back after [\d.]+ s; replay resumed", 120)
    assert run.wait(360) == 0, run.text[-4000:]
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    c, lo = rep["counts"], rep["losses"]
    recoveries = rep["stream_integrity"]["recoveries"]
    assert len(recoveries) == 2 and "samples lost" not in " ".join(recoveries), recoveries
    assert c["windows_expected"] and c["windows_decoded"] == c["windows_expected"], (c, recoveries)
    assert c["verdicts"] == c["windows_decoded"], (c, recoveries)
    assert lo["copilot_unmatched"] == 0 and lo["gaps_seen_by_monitor"] == 0, lo
    print(json.dumps(dict(counts=c, recoveries=recoveries)))


def test_a_decoder_checkpoint_that_disagrees_with_emg_is_refused_at_once(prepared_env, tmp_path):
    models = Path(prepared_env["BCI_CACHE_DIR"]) / "models"
    eeg_only = next(p for p in sorted(models.glob("default_*_eeg_*.pt"))
                    if not json.loads(p.with_suffix(".json").read_text())["uses_emg"])
    p = subprocess.run([sys.executable, str(REPO / "run_pipeline.py"), "--emg", "--set",
                        f"decoder.checkpoint={eeg_only}", "--out", str(tmp_path / "run")], env=prepared_env,
                       capture_output=True, text=True, timeout=5)
    assert p.returncode == 2, p.stderr
    assert f"decoder.checkpoint {eeg_only} is EEG-only, but the run asks for --emg" in p.stderr
    assert "preparing" not in p.stdout  # nothing generated or trained first


def test_a_live_source_without_the_copilots_sensors_is_refused_at_once(prepared_env, tmp_path):
    p = subprocess.run([sys.executable, str(REPO / "run_pipeline.py"), "--source", "lsl", "--set",
                        "copilot.sensors=recorded", "--out", str(tmp_path / "run")], env=prepared_env,
                       capture_output=True, text=True, timeout=5)
    assert p.returncode == 2, p.stderr
    assert "the copilot (copilot.sensors recorded) reads sensors/grasp, which the LSL source does not publish" \
        in p.stderr and "--set copilot.sensors=none" in p.stderr
