"""run_pipeline.py's options for the live view (--foxglove) and a lab's own recording (--source file)."""
from pathlib import Path

import pytest

from pipeline.config import build_arg_parser, graph_nodes, load_config
from pipeline.node_specs import node_parameters, node_specs, readiness


def _cfg(*argv):
    return load_config(build_arg_parser().parse_args(list(argv)))


def test_the_live_view_is_a_time_shared_non_essential_node_on_loopback_unless_network(tmp_path):
    cfg = _cfg("--foxglove", "--foxglove-port", "9001", "--record", str(tmp_path / "r.mcap"))
    assert "live_view" in graph_nodes(cfg)
    params = node_parameters(cfg, {"data_folder": "/d", "decoder_checkpoint": "d.pt",
                                      "copilot_checkpoint": "c.pt"}, tmp_path)["live_view"]["ros__parameters"]
    assert params["host"] == "127.0.0.1" and params["port"] == 9001
    assert params["record_path"] == str((tmp_path / "r.view.mcap").resolve())
    spec = next(s for s in node_specs(cfg, tmp_path / "p.yaml") if s.name == "live_view")
    assert spec.essential is False and spec.env["BCI_REALTIME_PRIORITY"] == "0"
    assert "/live_view" not in str(readiness(cfg)[1].get("/eeg/raw"))
    assert "live_view" in readiness(cfg)[1]["/decoder/hand"]  # subscribed before the source starts
    net = _cfg("--foxglove", "--network")
    assert net["foxglove"]["host"] == "0.0.0.0"
    assert "live_view" not in graph_nodes(_cfg())


@pytest.mark.parametrize("argv, message", [
    (["--source", "file"], "source.recording is ''; expected the path of the recording"),
    (["--foxglove", "--foxglove-port", "70000"], "foxglove.port is 70000; expected a TCP port"),
])
def test_bad_live_view_or_file_options_are_named(argv, message):
    with pytest.raises(ValueError, match=message):
        _cfg(*argv)


def test_a_file_source_plays_through_the_replay_node_with_its_recording(tmp_path):
    cfg = _cfg("--source", "file", "--recording", "s.xdf", "--channel-map", "m.yaml", "--speed", "2")
    prepared = {"recording": "/abs/s.xdf", "decoder_checkpoint": "d.pt", "copilot_checkpoint": "c.pt"}
    src = node_parameters(cfg, prepared, tmp_path)["eeg_source"]["ros__parameters"]
    assert src["recording"] == "/abs/s.xdf" and src["channel_map"] == str(Path("m.yaml").resolve())
    assert src["speed"] == 2.0 and "participant" not in src and src["recording_needs_emg"] is False
    spec = next(s for s in node_specs(cfg, tmp_path / "p.yaml") if s.name == "source")
    assert "eeg_source_node.replay_node" in spec.argv and spec.finishes
    sim = node_parameters(cfg, prepared, tmp_path)["mujoco_sim"]["ros__parameters"]
    assert sim["clock"] == "replay" and "map_fit_dataset" not in sim
