"""A live run over Lab Streaming Layer: an outlet already streaming when the graph comes up.

The LSL source holds its first publication until every subscriber of the graph is matched (run_pipeline
calls its ~/start once the graph is up), so no window of the live run is lost or left unmatched.
"""
from __future__ import annotations

import json
import subprocess
import sys
import uuid

import pytest

from bci_data.dataset import EEG_CHANNELS

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(420)]


AMPLIFIER = """
import sys, time
import numpy as np
import pylsl
name, labels = sys.argv[1], sys.argv[2].split(",")
info = pylsl.StreamInfo(name, "EEG", len(labels), 500.0, "float32", name + "-src")
chans = info.desc().append_child("channels")
for lab in labels:
    ch = chans.append_child("channel")
    ch.append_child_value("label", lab)
    ch.append_child_value("unit", "microvolts")
outlet = pylsl.StreamOutlet(info, chunk_size=10, max_buffered=60)
print("streaming", flush=True)
rng = np.random.default_rng(3)
t0, sent = time.monotonic(), 0
while True:
    due = int((time.monotonic() - t0) * 500.0)
    if due > sent:
        outlet.push_chunk(rng.normal(0, 20, (due - sent, len(labels))).astype(np.float32).tolist())
        sent = due
    time.sleep(0.01)
"""


@pytest.fixture
def lsl_outlet(tmp_path, graph_env):
    """An amplifier's 32-channel EEG outlet (channels in another order than the graph's) streaming at
    500 Hz in real time, in a process of its own (liblsl reads its configuration once per process), on
    this machine only, in an LSL session of its own."""
    cfg = tmp_path / "lsl_api.cfg"
    cfg.write_text(f"[multicast]\nResolveScope = machine\n[lab]\nSessionID = bci-live-{uuid.uuid4().hex}\n"
                   "KnownPeers = {127.0.0.1}\n")
    name = f"amp-{uuid.uuid4().hex[:8]}"
    env = dict(graph_env, LSLAPICFG=str(cfg))
    amp = subprocess.Popen([sys.executable, "-c", AMPLIFIER, name, ",".join(reversed(EEG_CHANNELS))], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert amp.stdout.readline().strip() == "streaming", "the test's LSL outlet did not start"
        yield name, str(cfg)
    finally:
        amp.kill()
        amp.wait()


def test_live_run_loses_no_window_and_leaves_none_unmatched(graph_env, runs, tmp_path, lsl_outlet):
    """The README's live command with the default configuration (the copilot on EEG alone, which a live
    amplifier supports: sensors/grasp is not needed)."""
    name, cfg = lsl_outlet
    env = dict(graph_env, LSLAPICFG=cfg)
    run = runs(["--source", "lsl", "--set", f"source.lsl_eeg_name={name}", "--no-sim", "--duration", "8"], env,
               tmp_path / "run")
    assert run.wait(360) == 0, run.text[-4000:]
    assert "/eeg_source/start: started" in run.text
    # the run ended the acquisition at a chunk every subscriber had acknowledged, then stopped the graph
    assert "/eeg_source/stop: stopped after" in run.text and "every subscriber acknowledged them" in run.text
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    c, lo = rep["counts"], rep["losses"]
    assert c["windows_expected"] and c["windows_expected"] >= 20, c
    lasts = [int(r.split(",")[0]) for r in (tmp_path / "run" / "hops.csv").read_text().splitlines()[1:] if r]
    assert c["windows_decoded"] == c["windows_expected"], (
        f"a window of the live run was lost: decoded {c['windows_decoded']}, expected {c['windows_expected']} from "
        f"the EEG the monitor saw, samples {rep['stream']['eeg_segments']}; the verdicts' windows end at "
        f"{lasts[:2]} ... {lasts[-2:]}")
    assert c["verdicts"] == c["windows_decoded"], "a decoded point got no verdict"
    assert lo["copilot_unmatched"] == 0, "the copilot's buffer began later than the decoder's"
    assert lo["gaps_seen_by_monitor"] == 0 and lo["decoder_gaps"] == 0
    assert rep["copilot"]["sensor_mode"].startswith("none"), rep["copilot"]["sensor_mode"]
    print(json.dumps(dict(counts=c, copilot_unmatched=lo["copilot_unmatched"], gaps=lo["gaps_seen_by_monitor"])))
