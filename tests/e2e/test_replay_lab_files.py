"""A lab's own recordings through the whole graph: an XDF file (LabRecorder's layout, written by the
tests' XDF writer) and an EDF file (MNE's export), each a lift of the stand-in's EEG with the lab's own
marker texts, replayed with run_pipeline.py --source file: every window decoded, the events mapped; a
file missing a channel the decoder needs is refused before the graph starts (exit 2)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.eeg_source_node.lab_recordings import write_channel_map, write_lab_edf, write_lab_xdf

ROOT = Path(__file__).resolve().parents[2]
SECONDS = 4.0


def _trial_events(mcap_path: Path) -> list[tuple[int, str, int]]:
    from bci_interfaces.msg import TrialEvent
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    out = []
    with open(mcap_path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/trial/events"]):
            e = deserialize_message(message.data, TrialEvent)
            out.append((int(e.sample_index), e.event_name, int(e.participant)))
    return out


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("fmt", ["xdf", "edf"])
def test_a_labs_recording_replays_through_the_whole_graph(graph_env, runs, tmp_path, fmt):
    """About 35 s each: the whole graph on 4 s of signal, as fast as delivery allows."""
    if fmt == "xdf":
        path, events, _ = write_lab_xdf(tmp_path / "session.xdf", SECONDS)
        cmap = write_channel_map(tmp_path / "map.yaml", xdf=True)
    else:
        path, events, _ = write_lab_edf(tmp_path / "session.edf", SECONDS)
        cmap = write_channel_map(tmp_path / "map.yaml", prefix="EEG ")
    run = runs(["--source", "file", "--recording", str(path), "--channel-map", str(cmap), "--speed", "0",
                "--record", str(tmp_path / "run.mcap")], graph_env, tmp_path / "run")
    assert run.wait(400) == 0, run.text[-4000:]
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    counts = report["counts"]
    assert counts["eeg_samples"] == int(SECONDS * 500)
    assert counts["windows_expected"] > 20 and counts["windows_decoded"] == counts["windows_expected"], counts
    assert counts["verdicts"] == counts["windows_decoded"]
    # the lab's marker texts, mapped by the channel map, on the samples where the file has them
    assert [(s, n) for s, n, _ in _trial_events(tmp_path / "run.mcap")] == events and len(events) == 2
    assert {p for _, _, p in _trial_events(tmp_path / "run.mcap")} == {3}
    # no kinematics in the file: none published, so the report has no accuracy against a recorded hand
    assert report["decoded"]["n"] == 0 and report["decoded"]["pcc_mean_axes"] is None
    assert "no kinematics" in run.text and report["copilot"]["sensor_mode"] == "none"


@pytest.mark.ros
def test_a_recording_missing_a_decoder_channel_is_refused_before_the_graph_starts(prepared_env, tmp_path):
    path, _, _ = write_lab_xdf(tmp_path / "session.xdf", 2.0, drop_channel="C3")
    cmap = write_channel_map(tmp_path / "map.yaml", xdf=True)
    proc = subprocess.run([sys.executable, str(ROOT / "run_pipeline.py"), "--source", "file", "--recording", str(path),
                           "--channel-map", str(cmap), "--out", str(tmp_path / "run")], env=prepared_env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "EEG: 1 of the decoder's 32 inputs are not in the file: 'C3'" in proc.stderr
    assert "session.xdf" in proc.stderr and "expected the file's channels" in proc.stderr
    assert "started" not in proc.stdout  # no node was started
