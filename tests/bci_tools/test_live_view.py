"""The live view as Foxglove sees it: Foxglove's own reference client of its WebSocket protocol
(@foxglove/ws-protocol from npm, run with the machine's node; tests/foxglove_client/subscribe_all.mjs)
subscribes to every channel of a short run, and decodes each CDR message with the schema the server
advertised (@foxglove/rosmsg + @foxglove/rosmsg2-serialization, in the JS client). What it decoded is
compared with what the graph published, as the run's recorder (reliable, keep-all) wrote it to MCAP and
rclpy deserializes it."""
from __future__ import annotations

import importlib
import json
import shutil
import socket
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from bci_common.graph import TOPICS

ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / "config" / "foxglove" / "bci_copilot_layout.json"
CLIENT = ROOT / "tests" / "foxglove_client"

#: messages a second at 1x (docs/design.md; the replay's 20 ms chunks, the decoder's step of 50 samples, the
#: simulator's publish_rate_hz) and the live view's own channels at most
DOCUMENTED_RATE_HZ = {"/eeg/raw": 50.0, "/emg/raw": 50.0, "/kinematics/true": 50.0, "/sensors/grasp": 50.0,
                      "/clock": 50.0, "/decoder/hand": 10.0, "/decoder/midpoint": 10.0, "/copilot/verdict": 10.0,
                      "/joint_states": 100.0, "/arm/ee_pose": 100.0, "/live_view/eeg_plot": 50.0,
                      "/live_view/recorded_midpoint": 50.0}
MAX_RATE_HZ = {"/tf": 30.0, "/live_view/scene": 20.0}
#: the topics of the data path, which flow only while the source streams
DATA_PATH = {"/" + TOPICS[r] for r in ("eeg", "emg", "kinematics", "sensors", "events", "hand", "midpoint",
                                       "verdict", "target")}


def _layout_topics(layout: dict) -> set[str]:
    """Every topic a layout's panels name (message paths' topics, 3D topics and layers, raw messages)."""
    out = set()
    for cfg in layout["configById"].values():
        for path in cfg.get("paths", []):
            out.add(path["value"].split(".", 1)[0])
        out.update(cfg.get("topics", {}))
        for layer in cfg.get("layers", {}).values():
            if layer.get("topic"):
                out.add(layer["topic"])
        if cfg.get("topicPath"):
            out.add(cfg["topicPath"].split(".", 1)[0])
    return out


def test_the_layout_names_only_topics_the_graph_or_the_live_view_publishes():
    from bci_tools.live_view_node import DERIVED_CHANNELS

    served = {"/" + t for t in TOPICS.values()} | set(DERIVED_CHANNELS)
    named = _layout_topics(json.loads(LAYOUT.read_text()))
    assert named and named <= served, sorted(named - served)
    # every panel the issue asks for is there
    assert {"/robot_description", "/live_view/scene", "/decoder/midpoint", "/live_view/recorded_midpoint",
            "/copilot/verdict", "/live_view/eeg_plot"} <= named


def test_the_layout_titles_its_panels_for_both_apps_and_keeps_the_state_panel_off_the_plots_sync():
    configs = json.loads(LAYOUT.read_text())["configById"]
    for panel_id, cfg in configs.items():
        if panel_id.startswith("RawMessages!"):
            continue  # shows its topic as its title
        # Lichtblick reads lichtblickPanelTitle, Foxglove foxglovePanelTitle; any other key is ignored
        assert cfg.get("lichtblickPanelTitle") and cfg.get("foxglovePanelTitle") == cfg["lichtblickPanelTitle"], \
            panel_id
    # the state-transitions chart, synced, imposes its own x range on the synced plots (Lichtblick: blank
    # plots with "Reset view"); the plots stay synced with each other
    assert configs["StateTransitions!copilot"]["isSynced"] is False
    assert all(cfg["isSynced"] for pid, cfg in configs.items() if pid.startswith("Plot!"))


def _plain(value):
    """A deserialized ROS message as the JS client's JSON has it (dicts, lists, numbers; NaN as None)."""
    if hasattr(value, "get_fields_and_field_types"):
        out = {}
        for f, kind in value.get_fields_and_field_types().items():
            v = getattr(value, f)
            # a scalar 'byte' (octet) field: rclpy gives bytes of length 1, the JS reader a number
            out[f] = v[0] if kind == "octet" and isinstance(v, bytes) and len(v) == 1 else _plain(v)
        return out
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return [_plain(v) for v in (value.tolist() if hasattr(value, "tolist") else value)]
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, bytes):
        return list(value)
    return value


def _numbers_as_floats(value):
    """JSON from JS writes 0.0 as 0 (and -0.0 as 0): every number as a float, -0.0 as 0.0, for comparing."""
    if isinstance(value, dict):
        return {k: _numbers_as_floats(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_numbers_as_floats(v) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value) + 0.0
    return value


def _key(msg) -> str:
    return json.dumps(_numbers_as_floats(msg), sort_keys=True)


def _recorded(mcap_path: Path) -> dict[str, list]:
    """topic -> the messages the recorder wrote, deserialized with rclpy, as plain JSON-like values."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    out = defaultdict(list)
    with open(mcap_path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            pkg, sub, name = schema.name.split("/")
            cls = getattr(importlib.import_module(f"{pkg}.{sub}"), name)
            out[channel.topic].append(_plain(deserialize_message(message.data, cls)))
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _client_ready() -> None:
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node or npm is not installed: Foxglove's reference client (@foxglove/ws-protocol) runs on node")
    subprocess.run(["bash", str(ROOT / "scripts" / "setup_foxglove_client.sh")], check=True, timeout=300)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_foxglove_reference_client_gets_every_topic_at_its_rate_decoding_to_what_was_published(
        graph_env, runs, tmp_path):
    """About 60 s: the whole graph (one lift, 7.5 s at 1x) with the live view, the recorder and the client."""
    _client_ready()
    port = _free_port()
    client_out = tmp_path / "client"
    client = subprocess.Popen(["node", str(CLIENT / "subscribe_all.mjs"), f"ws://127.0.0.1:{port}", str(client_out),
                               "--connect-timeout-s", "240", "--max-s", "400", "--idle-s", "10"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        run = runs(["--lifts", "1", "--speed", "1", "--foxglove", "--foxglove-port", str(port), "--record",
                    str(tmp_path / "run.mcap")], graph_env, tmp_path / "run")
        assert run.wait(300) == 0, run.text[-4000:]
        out, _ = client.communicate(timeout=60)
    finally:
        if client.poll() is None:
            client.kill()
    assert client.returncode == 0, out
    channels = {c["topic"]: c for c in json.loads((client_out / "channels.json").read_text())["channels"]}
    got = defaultdict(list)
    for line in (client_out / "messages.jsonl").read_text().splitlines():
        m = json.loads(line)
        got[m["topic"]].append(m)
    published = _recorded(tmp_path / "run.mcap")

    # every topic the graph published is advertised with its ROS 2 schema, received, and decodes (in the JS
    # client, by the advertised ros2msg schema) to messages the graph published, nearly all of them
    for topic, msgs in published.items():
        if not msgs:
            continue
        ch = channels.get(topic)
        assert ch is not None, f"{topic} not advertised; advertised: {sorted(channels)}"
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg" and ch["decodeError"] is None, ch
        decoded = [m["msg"] for m in got[topic]]
        if topic in DATA_PATH:  # (/diagnostics and /clock come before and after the client is connected too)
            assert len(decoded) >= 0.95 * len(msgs) - 1, f"{topic}: {len(decoded)} received of {len(msgs)} published"
        sent = {_key(m) for m in msgs}
        foreign = [m for m in decoded if _key(m) not in sent]
        assert not foreign, f"{topic}: {len(foreign)} decoded messages the graph did not publish: {foreign[0]}"

    # at the documented rate (over the stretch the stream flowed), within 15 %
    for topic, hz in DOCUMENTED_RATE_HZ.items():
        if topic == "/emg/raw" and topic not in published:
            continue
        t_s = np.array([m["t_ms"] for m in got[topic]]) * 1e-3
        assert t_s.size > 20, f"{topic}: {t_s.size} messages"
        rate = (t_s.size - 1) / (t_s[-1] - t_s[0])
        assert abs(rate - hz) <= 0.15 * hz, f"{topic}: {rate:.1f} messages a second, documented {hz:g}"
    for topic, hz in MAX_RATE_HZ.items():
        t_s = np.array([m["t_ms"] for m in got[topic]]) * 1e-3
        assert t_s.size > 20 and (t_s.size - 1) / (t_s[-1] - t_s[0]) <= 1.1 * hz, (topic, t_s.size)

    # the live view's own channels: the URDF, the EEG plot (means of the published chunks), the recorded midpoint
    urdf = got["/robot_description"][0]["msg"]["data"]
    assert '<robot name="panda"' in urdf and "panda_link0" in urdf
    eeg_by_first = {m["first_sample"]: m for m in published["/eeg/raw"]}
    for m in [x["msg"] for x in got["/live_view/eeg_plot"][::25]]:
        frame = eeg_by_first[m["first_sample"]]
        data = np.asarray(frame["data"], np.float32).reshape(frame["n_samples"], -1)
        want = [data[:, frame["channel_names"].index(c)].mean() for c in m["channel_names"]]
        np.testing.assert_allclose(m["data"], want, rtol=1e-5, atol=1e-4)
    assert m["channel_names"] == ["C3", "Cz", "C4", "Pz"]
    kin = {(k["header"]["stamp"]["sec"], k["header"]["stamp"]["nanosec"]): k for k in published["/kinematics/true"]}
    for m in [x["msg"] for x in got["/live_view/recorded_midpoint"][::25]]:
        k = kin[(m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"])]
        last = np.asarray(k["data"], np.float64).reshape(k["n_samples"], -1)[-1]
        idx = [k["channel_names"].index(c) for c in ("Px2", "Py2", "Pz2", "Px3", "Py3", "Pz3")]
        np.testing.assert_allclose([m["point"]["x"], m["point"]["y"], m["point"]["z"]],
                                   (last[idx[:3]] + last[idx[3:]]) / 2, atol=1e-6)
    # the frames and the scene (Foxglove's own schemas) came, and the derived channels were recorded too
    assert channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert channels["/live_view/scene"]["schemaName"] == "foxglove.SceneUpdate"
    view_mcap = tmp_path / "run.view.mcap"
    from mcap.reader import make_reader

    with open(view_mcap, "rb") as f:
        topics = {c.topic for _, c, _ in make_reader(f).iter_messages()}
    assert {"/tf", "/live_view/scene", "/robot_description", "/live_view/eeg_plot"} <= topics, topics
