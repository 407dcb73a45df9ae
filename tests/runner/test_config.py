"""run_pipeline.py's configuration: overrides, and clear errors for bad values."""
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.config import build_arg_parser, load_config, parse_lifts
from pipeline.node_specs import expected_window_count, node_parameters, node_specs, readiness, realtime_priority, sensor_topic_of
from pipeline.prepare import _check_copilot_mode, replayed_lifts

ROOT = Path(__file__).resolve().parents[2]


def _cfg(*argv):
    return load_config(build_arg_parser().parse_args(list(argv)))


def test_lifts_ranges():
    assert parse_lifts("1-3,7") == [1, 2, 3, 7]
    assert parse_lifts("all") == []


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
    assert expected_window_count(249, 250, 50) == 0
    assert expected_window_count(250, 250, 50) == 1
    assert expected_window_count(1000, 250, 50) == 16


@pytest.mark.parametrize("argv, clock", [([], "replay"), (["--source", "lsl"], "wall"),
                                         (["--set", "sim.clock=wall"], "wall")])
def test_the_arm_follows_the_replays_clock_with_the_replay_source(tmp_path, argv, clock):
    cfg = _cfg(*argv)
    prepared = {"decoder_checkpoint": "d.pt", "copilot_checkpoint": "c.pt", "data_folder": "/x"}
    sim = node_parameters(cfg, prepared, tmp_path, ["sim"])["mujoco_sim"]["ros__parameters"]
    assert sim["clock"] == clock


def test_a_nodes_own_parameters_pass_through(tmp_path):
    """``--set sim.ros_params.<name>=<value>`` reaches the node's parameters as it is (the node refuses a name
    it does not have: tests/bci_common/test_parameters_and_paramdoc.py)."""
    cfg = _cfg("--set", "sim.ros_params.control_period_s=0.005", "--set", "decoder.ros_params.max_batch=4")
    prepared = {"decoder_checkpoint": "d.pt", "copilot_checkpoint": "c.pt", "data_folder": "/x"}
    params = node_parameters(cfg, prepared, tmp_path, ["sim", "decoder"])
    assert params["mujoco_sim"]["ros__parameters"]["control_period_s"] == 0.005
    assert params["decoder"]["ros__parameters"]["max_batch"] == 4
    with pytest.raises(ValueError, match="expected a mapping"):
        node_parameters(_cfg("--set", "sim.ros_params=3"), prepared, tmp_path, ["sim"])


def test_realtime_priority_for_the_data_path_at_the_recordings_rate(tmp_path):
    """SCHED_FIFO (run.realtime_priority, default 40, and above it along a point's path) for source,
    sim, copilot and decoder at 1x or slower and with a live source; at any other speed, and for the
    recorder, time-shared."""
    from bci_common.realtime import ENV

    for argv, want in ((["--speed", "1"], 40), (["--speed", "0.5"], 40), (["--speed", "20"], 0),
                       (["--speed", "0"], 0), (["--speed", "1", "--realtime-priority", "0"], 0),
                       (["--speed", "1", "--realtime-priority", "70"], 70),
                       (["--source", "lsl", "--speed", "1"], 40)):
        cfg = _cfg(*argv)
        assert realtime_priority(cfg) == want, argv
        cfg["record"] = str(tmp_path / "x.mcap")
        env = {s.name: s.env.get(ENV) for s in node_specs(cfg, tmp_path / "p.yaml")}
        # in the order a point travels, the later stage never waits for the earlier one's other work
        # (pipeline.node_specs.PRIORITY_OFFSETS): decoder > copilot > sim > source
        up = (lambda k: str(want + k)) if want else (lambda k: "0")
        assert env == {"recorder": "0", "sim": up(1), "copilot": up(2), "decoder": up(3),
                       "source": up(0)}, (argv, env)
    cfg = _cfg("--speed", "1", "--realtime-priority", "98")  # never above the kernel's 99
    assert {s.name: s.env.get(ENV) for s in node_specs(cfg, tmp_path / "p.yaml")}["decoder"] == "99"


def test_copilot_sensor_mode_reaches_the_node_and_the_deprecated_alias_warns(tmp_path, capsys):
    prepared = {"decoder_checkpoint": "d.pt", "copilot_checkpoint": "c.pt", "data_folder": "/x"}

    def copilot_of(cfg):
        params = node_parameters(cfg, prepared, tmp_path, ["copilot"])["copilot"]["ros__parameters"]
        spec = next(s for s in node_specs(cfg, tmp_path / "p.yaml", ["copilot"]) if s.name == "copilot")
        return params, spec.argv

    cfg = _cfg()  # the default: EEG only, no sensor stream for the machine
    params, argv = copilot_of(cfg)
    assert cfg["copilot"]["sensors"] == "none" and params["sensor_mode"] == "none" and "use_sensors" not in params
    assert sensor_topic_of(cfg) is None and "/sensors/grasp" not in readiness(cfg)[1]
    assert not any("robot/touch" in a for a in argv)
    cfg = _cfg("--set", "copilot.sensors=recorded")
    assert copilot_of(cfg)[0]["sensor_mode"] == "recorded"
    assert readiness(cfg)[1]["/sensors/grasp"] == {"copilot"}
    # robot: the copilot's sensors/grasp is remapped to the robot's touch, and the start waits for a subscriber
    cfg = _cfg("--set", "copilot.sensors=robot")
    params, argv = copilot_of(cfg)
    assert params["sensor_mode"] == "robot" and "sensors/grasp:=robot/touch" in argv
    assert readiness(cfg)[1]["/robot/touch"] == {"copilot"} and "/sensors/grasp" not in readiness(cfg)[1]
    # the deprecated bool: true stands for recorded, false for none, with a warning naming the new key
    capsys.readouterr()
    assert _cfg("--set", "copilot.use_sensors=true")["copilot"]["sensors"] == "recorded"
    assert _cfg("--set", "copilot.use_sensors=false")["copilot"]["sensors"] == "none"
    err = capsys.readouterr().err
    assert err.count("copilot.use_sensors is deprecated") == 2 and "copilot.sensors=recorded" in err


@pytest.mark.parametrize("argv, message", [
    (["--set", "copilot.sensors=eeg"], "copilot.sensors is 'eeg'; expected none (EEG only), recorded"),
    (["--set", "copilot.sensors=robot", "--no-sim"], "the robot's touch comes from the simulator"),
    (["--set", "copilot.use_sensors=maybe"], "copilot.use_sensors is deprecated and takes true or false"),
])
def test_bad_sensor_modes_are_refused(argv, message):
    with pytest.raises(ValueError) as e:
        _cfg(*argv)
    assert message in str(e.value)


def test_a_copilot_checkpoint_of_another_sensor_mode_is_refused_before_the_start(tmp_path):
    import json

    (tmp_path / "c.json").write_text(json.dumps({"sensor_mode": "recorded"}))
    with pytest.raises(ValueError) as e:
        _check_copilot_mode(str(tmp_path / "c.pt"), "none")
    assert "sensor mode 'recorded'" in str(e.value) and "copilot.sensors is 'none'" in str(e.value)
    _check_copilot_mode(str(tmp_path / "c.pt"), "recorded")


def test_the_report_says_which_part_of_the_split_each_replayed_lift_is():
    from pipeline.report import format_report, split_membership

    assert replayed_lifts(1, {3: 34}, [1, 2, 3]) == ["P1-S3-L1", "P1-S3-L2", "P1-S3-L3"]
    assert len(replayed_lifts(1, {3: 34}, [])) == 34
    dmeta = {"training": {"split": {"protocol": "leave-one-series-out (series 3)", "train": ["P1-S1-L2"],
                                    "val": ["P1-S1-L1", "P1-S1-L3"], "test": ["P1-S3-L1", "P1-S3-L2"]},
                          "data": {"root": "/data"}}}
    cmeta = {"metrics": {"val": {"critic_lifts": ["P1-S1-L1"], "calibration_lifts": ["P1-S1-L3"]}}}
    test = split_membership(["P1-S3-L1", "P1-S3-L2"], dmeta, cmeta, data_folder="/data")
    assert test["all_test"] and test["warning"] is None
    assert [(x["decoder"], x["copilot"]) for x in test["lifts"]] == [("test", "test"), ("test", "test")]
    mixed = split_membership(["P1-S1-L1", "P1-S1-L2", "P1-S1-L3", "P1-S3-L1"], dmeta, cmeta, data_folder="/data")
    assert [(x["decoder"], x["copilot"]) for x in mixed["lifts"]] == [
        ("validation", "critic training"), ("training", "label model training"),
        ("validation", "calibration and critic selection"), ("test", "test")]
    assert not mixed["all_test"] and "P1-S1-L1 (validation), P1-S1-L2 (training)" in mixed["warning"]
    other = split_membership(["P1-S3-L1"], dmeta, None, data_folder="/elsewhere")
    assert other["lifts"] == [{"lift": "P1-S3-L1", "decoder": "another dataset", "copilot": None}]
    # the report's text: the split lines and the warning
    rep = {"counts": dict(eeg_samples=0, eeg_chunks=0, windows_expected=0, windows_decoded=0, verdicts=0,
                          targets_accepted=0, trial_events=0), "wall_time_s": 1.0,
           "decoded": {"n": 0}, "accepted": {"n": 0}, "executed": {"n": 0},
           "copilot": {"retained_fraction": float("nan"), "per_state": {}, "sensor_mode": "none"},
           "latency": {k: {"p50_ms": float("nan"), "p99_ms": float("nan")} for k in
                       ("source_to_decoder", "source_to_copilot", "source_to_joint_command")},
           "losses": {}, "arm": {"max_joint_displacement_rad": 0.0, "tracking_error_cm": 0.0, "real_time_factor": 1.0},
           "node_failures": [], "exit_codes": {}, "split": mixed}
    for k in ("decoded", "accepted"):
        rep[k].update({f: float("nan") for f in ("pcc_x", "pcc_y", "pcc_z", "pcc_mean_axes", "rmse_cm",
                                                 "pcc_overall")})
    text = format_report(rep)
    assert "copilot sensor mode: none (EEG only (classifier + critic))" in text
    assert "P1-S1-L2     decoder: training; copilot: label model training" in text
    assert "WARNING: replayed lift(s) P1-S1-L1 (validation), P1-S1-L2 (training), P1-S1-L3 (validation)" in text
