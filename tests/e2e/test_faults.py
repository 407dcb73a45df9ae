"""A lab's bad day on one host: the source and a node die mid-run (on_node_death: restart).

The run ends normally (exit 0), the restarted node is the same model (no re-training, the copilot with
its calibrated thresholds), and the report counts what the fault cost. The link between two hosts is
cut in tests/multihost/test_two_hosts.py.
"""
from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(420)]
RESTART = ["--lifts", "1", "--speed", "2", "--no-sim", "--on-node-death", "restart"]


def _kill_mid_run(run, node: str) -> None:
    """SIGKILL `node` 2 s after the replay was started (mid-lift: the lift lasts 4.6 s at 2x)."""
    pid = run.pid_of(node)
    run.wait_for(r"/eeg_source/start: started", 240)
    time.sleep(2.0)
    os.kill(pid, signal.SIGKILL)


def test_source_killed_and_restarted_the_graph_resumes(graph_env, runs, tmp_path):
    run = runs(RESTART, graph_env, tmp_path / "run")
    _kill_mid_run(run, "source")
    assert run.wait(360) == 0, run.text[-4000:]
    assert "source died (killed by SIGKILL); restarting it (1 of 2)" in run.text
    assert run.text.count("/eeg_source/start: started") == 2, "the restarted replay was not started again"
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    c, lo = rep["counts"], rep["losses"]
    # the restarted replay streams the lift again from its first sample: a jump back, counted as a gap
    # (the decoder's ingestion counts a first_sample that goes back as a stream restart, a jump ahead as a gap)
    assert lo["gaps_seen_by_monitor"] >= 1
    assert lo["decoder_gaps"] + lo["decoder_stream_restarts"] == lo["gaps_seen_by_monitor"], lo
    # every window of both stretches decoded (a chunk in flight at the kill may reach one subscriber only)
    assert abs(c["windows_decoded"] - c["windows_expected"]) <= lo["gaps_seen_by_monitor"], c
    assert c["verdicts"] >= c["windows_decoded"] - lo["gaps_seen_by_monitor"], c
    assert any("source (eeg_source) died: killed by SIGKILL" in f for f in rep["node_failures"])


def test_copilot_killed_and_restarted_resumes_with_its_calibrated_thresholds(graph_env, runs, tmp_path):
    run = runs(RESTART, graph_env, tmp_path / "run")
    _kill_mid_run(run, "copilot")
    assert run.wait(360) == 0, run.text[-4000:]
    assert "copilot died (killed by SIGKILL); restarting it (1 of 2)" in run.text
    assert "replay paused while copilot restarts" in run.text
    back = run.wait_for(r"copilot is back after ([\d.]+) s; replay resumed", 1)
    # the same checkpoint, the same thresholds, nothing trained again
    starts = re.findall(r"\[copilot\] .*copilot (\S+) for decoder .*thresholds (.*)$", run.text, re.M)
    assert len(starts) == 2 and starts[0] == starts[1], starts
    assert not re.search(r"\[copilot\].*(training|epoch)", run.text, re.I)
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    c = rep["counts"]
    assert c["windows_decoded"] == c["windows_expected"], "the decoder lost a window while the copilot restarted"
    # the copilot judged the stream after it came back: all but what was in flight when it died (the
    # points decoded between the kill and the pause, about 0.5 s of replay at 2x: 10 windows). The replay
    # resumes only once the decoder's writer has matched the new copilot (bci_common.matching): before,
    # what it published in the first second after the resume was lost, and on a loaded machine all of it
    # (on a miss, what the copilots and the monitor saw: the counters say which side lost the points)
    assert c["verdicts"] >= c["windows_decoded"] - 15, dict(
        counts=c, losses=rep["losses"], copilot=rep["diagnostics"].get("copilot_node"),
        log=[line for line in run.text.splitlines() if "copilot" in line][-25:])
    print(json.dumps(dict(copilot_back_s=float(back.group(1)), windows=c["windows_decoded"], verdicts=c["verdicts"])))
