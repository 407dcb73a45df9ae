"""A live run over Lab Streaming Layer: an outlet already streaming when the graph comes up.

The LSL source holds its first publication until every subscriber of the graph is matched (run_pipeline
calls its ~/start once the graph is up), so no window of the live run is lost or left unmatched.
"""
from __future__ import annotations

import json
import threading
import time
import uuid

import numpy as np
import pytest

from bci_data.dataset import EEG_CHANNELS

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(420)]


@pytest.fixture
def lsl_outlet(tmp_path):
    """A 32-channel EEG outlet (channels in another order than the graph's) pushing 500 Hz in real time."""
    import pylsl

    cfg = tmp_path / "lsl_api.cfg"
    cfg.write_text(f"[multicast]\nResolveScope = machine\n[lab]\nSessionID = bci-live-{uuid.uuid4().hex}\n"
                   "KnownPeers = {127.0.0.1}\n")
    import os

    old = os.environ.get("LSLAPICFG")
    os.environ["LSLAPICFG"] = str(cfg)
    name = f"amp-{uuid.uuid4().hex[:8]}"
    labels = list(reversed(EEG_CHANNELS))
    info = pylsl.StreamInfo(name, "EEG", len(labels), 500.0, "float32", f"{name}-src")
    chans = info.desc().append_child("channels")
    for lab in labels:
        ch = chans.append_child("channel")
        ch.append_child_value("label", lab)
        ch.append_child_value("unit", "microvolts")
    outlet = pylsl.StreamOutlet(info, chunk_size=10, max_buffered=60)
    stop = threading.Event()

    def push():
        rng = np.random.default_rng(3)
        t0, sent = time.monotonic(), 0
        while not stop.is_set():
            due = int((time.monotonic() - t0) * 500.0)
            if due > sent:
                outlet.push_chunk(rng.normal(0, 20, (due - sent, len(labels))).astype(np.float32).tolist())
                sent = due
            time.sleep(0.01)

    pusher = threading.Thread(target=push, daemon=True)
    pusher.start()
    yield name, str(cfg)
    stop.set()
    pusher.join(timeout=2)
    if old is None:
        os.environ.pop("LSLAPICFG", None)
    else:
        os.environ["LSLAPICFG"] = old


def test_live_run_loses_no_window_and_leaves_none_unmatched(graph_env, runs, tmp_path, lsl_outlet):
    name, cfg = lsl_outlet
    env = dict(graph_env, LSLAPICFG=cfg)
    run = runs(["--source", "lsl", "--set", f"source.lsl_eeg_name={name}", "--set", "copilot.use_sensors=false",
                "--no-sim", "--duration", "8"], env, tmp_path / "run")
    assert run.wait(360) == 0, run.text[-4000:]
    assert "/eeg_source/start: started" in run.text
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    c, lo = rep["counts"], rep["losses"]
    assert c["windows_expected"] and c["windows_expected"] >= 20, c
    assert c["windows_decoded"] == c["windows_expected"], "a window of the live run was lost"
    assert c["verdicts"] == c["windows_decoded"], "a decoded point got no verdict"
    assert lo["copilot_unmatched"] == 0, "the copilot's buffer began later than the decoder's"
    assert lo["gaps_seen_by_monitor"] == 0 and lo["decoder_gaps"] == 0
