"""run_pipeline.py's configuration: overrides, and clear errors for bad values."""
import subprocess
import sys
from pathlib import Path

import pytest

import run_pipeline as rp

ROOT = Path(__file__).resolve().parents[2]


def _cfg(*argv):
    return rp.load_config(rp.build_arg_parser().parse_args(list(argv)))


def test_lifts_ranges():
    assert rp.parse_lifts("1-3,7") == [1, 2, 3, 7]
    assert rp.parse_lifts("all") == []


def test_overrides_reach_the_config():
    cfg = _cfg("--participant", "4", "--series", "2,3", "--lifts", "1-2", "--speed", "5", "--emg",
               "--no-copilot", "--set", "decoder.step=25", "--record", "x.mcap")
    assert cfg["source"]["participant"] == 4 and cfg["source"]["series"] == [2, 3]
    assert cfg["source"]["lifts"] == [1, 2] and cfg["source"]["speed"] == 5.0
    assert cfg["decoder"]["use_emg"] is True and cfg["decoder"]["step"] == 25
    assert cfg["copilot"]["enabled"] is False and cfg["record"] == "x.mcap"


@pytest.mark.parametrize("argv, message", [
    (["--set", "decoder.stpe=25"], "unknown parameter 'decoder.stpe'"),
    (["--set", "nosuch.x=1"], "no section 'nosuch'"),
    (["--set", "decoder.step"], "expected KEY=VALUE"),
    (["--speed", "-1"], "expected a number >= 0"),
    (["--set", "run.on_node_death=ignore"], "expected stop or restart"),
    (["--set", "sim.clock=ros"], "sim.clock is 'ros'; expected auto"),
    (["--realtime-priority", "high"], "--realtime-priority 'high' is not a whole number"),
    (["--set", "run.realtime_priority=120"], "run.realtime_priority is 120; expected a SCHED_FIFO priority in 1..99"),
])
def test_bad_configuration_is_refused_with_its_reason(argv, message):
    with pytest.raises((KeyError, ValueError)) as e:
        _cfg(*argv)
    assert message in str(e.value)


def test_cli_exits_2_and_names_the_problem(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "run_pipeline.py"), "--data-folder", str(tmp_path / "nope"),
                        "--prepare-only"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "nope is not a folder" in r.stderr


def test_expected_windows():
    assert rp.expected_window_count(249, 250, 50) == 0
    assert rp.expected_window_count(250, 250, 50) == 1
    assert rp.expected_window_count(1000, 250, 50) == 16


@pytest.mark.parametrize("argv, clock", [([], "replay"), (["--source", "lsl"], "wall"),
                                         (["--set", "sim.clock=wall"], "wall")])
def test_the_arm_follows_the_replays_clock_with_the_replay_source(tmp_path, argv, clock):
    cfg = _cfg(*argv)
    prepared = {"decoder_checkpoint": "d.pt", "copilot_checkpoint": "c.pt", "data_folder": "/x"}
    sim = rp.node_parameters(cfg, prepared, tmp_path, ["sim"])["mujoco_sim"]["ros__parameters"]
    assert sim["clock"] == clock


def test_a_nodes_own_parameters_pass_through(tmp_path):
    """``--set sim.ros_params.<name>=<value>`` reaches the node's parameters as it is (the node refuses a name
    it does not have: tests/bci_common/test_parameters_and_paramdoc.py)."""
    cfg = _cfg("--set", "sim.ros_params.control_period_s=0.005", "--set", "decoder.ros_params.max_batch=4")
    prepared = {"decoder_checkpoint": "d.pt", "copilot_checkpoint": "c.pt", "data_folder": "/x"}
    params = rp.node_parameters(cfg, prepared, tmp_path, ["sim", "decoder"])
    assert params["mujoco_sim"]["ros__parameters"]["control_period_s"] == 0.005
    assert params["decoder"]["ros__parameters"]["max_batch"] == 4
    with pytest.raises(ValueError, match="expected a mapping"):
        rp.node_parameters(_cfg("--set", "sim.ros_params=3"), prepared, tmp_path, ["sim"])


def test_realtime_priority_for_the_data_path_at_the_recordings_rate(tmp_path):
    """SCHED_FIFO (run.realtime_priority, default 40) for source, decoder, copilot and sim at 1x or
    slower and with a live source; at any other speed, and for the recorder, time-shared."""
    from bci_common.realtime import ENV

    for argv, want in ((["--speed", "1"], 40), (["--speed", "0.5"], 40), (["--speed", "20"], 0),
                       (["--speed", "0"], 0), (["--speed", "1", "--realtime-priority", "0"], 0),
                       (["--speed", "1", "--realtime-priority", "70"], 70),
                       (["--source", "lsl", "--speed", "1"], 40)):
        cfg = _cfg(*argv)
        assert rp.realtime_priority(cfg) == want, argv
        cfg["record"] = str(tmp_path / "x.mcap")
        env = {s.name: s.env.get(ENV) for s in rp.node_specs(cfg, tmp_path / "p.yaml")}
        assert env == {"recorder": "0", "sim": str(want), "copilot": str(want), "decoder": str(want),
                       "source": str(want)}, (argv, env)
