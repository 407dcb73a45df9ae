"""The topic tool lists, echoes and measures the replay's topics (separate processes, real DDS)."""
from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from bci_data.dataset import WayEegGal
from bci_tools.topic_tool import RateStats, message_to_yaml
from pipeline.processes import stop_process

TOOL = ["-m", "bci_tools.topic_tool"]


def _docs(text: str) -> list:
    """The YAML documents of an echo's output (separated by '---' lines)."""
    parts = [p for p in re.split(r"^---$", text, flags=re.M) if p.strip()]
    return [yaml.safe_load(p) for p in parts]


def test_yaml_is_that_of_ros2_topic_echo():
    from bci_interfaces.msg import NeuroFrame, TrialEvent

    msg = NeuroFrame(sampling_rate=500.0, first_sample=7, n_samples=2, channel_names=["Fp1", "Fp2"],
                     unit="uV", data=[1.5, -2.0, 3.25, 0.1], flagged_samples=[1])
    msg.header.stamp.sec, msg.header.frame_id = 3, "way_eeg_gal"
    text = message_to_yaml(msg)
    assert text.startswith("header:\n  stamp:\n    sec: 3\n    nanosec: 0\n  frame_id: way_eeg_gal\n"
                           "sampling_rate: 500.0\nfirst_sample: 7\nn_samples: 2\nchannel_names:\n- Fp1\n- Fp2\n"
                           "unit: uV\ndata:\n- 1.5\n- -2.0\n- 3.25\n- 0.10000000149011612\n"
                           "flagged_samples:\n- 1\n")
    assert "data: '<sequence type: float, length: 4>'" in message_to_yaml(msg, no_arr=True)
    # arrays and strings longer than truncate_length are cut, as rosidl_runtime_py does
    assert "channel_names:\n- F...\n- '...'\nunit: u...\n" in message_to_yaml(msg, truncate_length=1)
    assert message_to_yaml(TrialEvent(event_name="led_on"), no_str=True).count("<string length: <6>>") == 1
    stats = RateStats(window_size=3)
    for t in (0.0, 0.02, 0.04, 0.07, 0.09):
        stats.add(t)
    s = stats.summary()
    assert s["window"] == 3 and s["rate_hz"] == pytest.approx(3 / 0.07)
    assert RateStats.format(s).startswith("average rate: 42.857\n\tmin: 0.020s max: 0.030s std dev: 0.00471s")


@pytest.mark.ros
def test_tool_lists_echoes_and_measures_the_replay(standin_root, ros_env, python_exe, node_processes):
    lift = WayEegGal(standin_root).lifts(1, 1, [1])[0]
    replay = [python_exe, "-m", "eeg_source_node.replay_node", "--ros-args", "-p", f"data_folder:={standin_root}",
              "-p", "lifts:=[1]", "-p", "repeat:=0", "-p", "wait_for_subscribers:=0", "-p", "exit_when_done:=false"]
    node_processes.start("replay", replay)
    tools = {}
    try:
        # the node logs "replaying ..." once its publishers exist (loading the lifts takes a while)
        node_processes.wait_for("replay", "replaying participant", 120)

        def run(*args, timeout=60):
            return subprocess.run([python_exe, *TOOL, *args], env=ros_env, capture_output=True, text=True,
                                  timeout=timeout)

        def listed(*args, wanted):
            # discovery of a just-started node (each listing is a new participant) can take seconds on a
            # loaded machine: ask again until the wanted line is seen, at most a minute
            deadline = time.monotonic() + 60
            while True:
                listing = run("list", *args)
                assert listing.returncode == 0, listing.stderr
                lines = set(listing.stdout.splitlines())
                if wanted in lines or time.monotonic() > deadline:
                    return listing, lines

        listing, lines = listed("-t", "--spin-time", "2.0", wanted="/eeg/raw [bci_interfaces/msg/NeuroFrame]")
        for topic in ("/eeg/raw", "/emg/raw", "/kinematics/true", "/sensors/grasp"):
            assert f"{topic} [bci_interfaces/msg/NeuroFrame]" in lines, listing.stdout
        assert "/trial/events [bci_interfaces/msg/TrialEvent]" in lines
        assert "/clock [rosgraph_msgs/msg/Clock]" in lines
        assert "/diagnostics [diagnostic_msgs/msg/DiagnosticArray]" in lines
        plain, _ = listed("--spin-time", "2.0", wanted="/eeg/raw")
        assert "/eeg/raw" in plain.stdout.split() and "[" not in plain.stdout, plain.stdout
        info = run("info", "/eeg/raw", "-v", "--spin-time", "20.0")
        assert info.returncode == 0, info.stderr
        info = info.stdout

        # the echoes run side by side; then hz alone, right after they ended: each echo's teardown tells
        # the replay its reader is gone (one that did not left the next reader a burst of old messages,
        # 2-7 times the stream's rate over hz's window)
        cmds = {
            "eeg": ["echo", "/eeg/raw", "--once"],
            "eeg_no_arr": ["echo", "/eeg/raw", "-n", "2", "--no-arr"],
            "sensors": ["echo", "/sensors/grasp", "--once"],
            "events": ["echo", "/trial/events", "-n", "1"],
            "clock": ["echo", "clock", "--once"],
            "stamp": ["echo", "/eeg/raw", "--once", "--field", "header.stamp"],
        }
        tools = {k: subprocess.Popen([python_exe, *TOOL, *a], env=ros_env, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True) for k, a in cmds.items()}
        res = {}
        for k, p in tools.items():
            out, err = p.communicate(timeout=60)
            res[k] = (p.returncode, out, err)
            assert p.returncode == 0, f"{k}: {err}\n{out}"
        hz = run("hz", "/eeg/raw", "--window", "150", "--duration", "5")
        assert hz.returncode == 0, hz.stderr
        res["hz"] = (hz.returncode, hz.stdout, hz.stderr)
    finally:
        for p in tools.values():  # the tool's own processes; the replay is the fixture's to stop
            stop_process(p, 10.0)

    # echo: YAML as ros2 prints it, with arrays truncated at 128 values
    (eeg,) = _docs(res["eeg"][1])
    assert eeg["sampling_rate"] == 500.0 and eeg["n_samples"] == 10 and eeg["unit"] == "uV"
    assert eeg["channel_names"] == list(lift.eeg_names)
    assert len(eeg["data"]) == 129 and eeg["data"][-1] == "..."
    from bci_data.series import recording

    played = recording(WayEegGal(standin_root), 1, 1, [1]).eeg_uv  # the stretch of the series the replay streams
    row = eeg["first_sample"] % len(played)  # repeat: the counter runs on across passes
    want = played[row:row + 4].ravel()
    assert np.array_equal(np.asarray(eeg["data"][:128], dtype=np.float32), want)
    no_arr = _docs(res["eeg_no_arr"][1])
    assert len(no_arr) == 2
    assert no_arr[0]["data"] == "<sequence type: float, length: 320>"
    assert no_arr[0]["channel_names"] == "<sequence type: string, length: 32>"
    assert no_arr[1]["first_sample"] == no_arr[0]["first_sample"] + 10
    (sensors,) = _docs(res["sensors"][1])
    # the grasp sensors and the sample-aligned trial marker, 10 samples (20 ms) of each
    assert sensors["channel_names"] == ["grip_force_n", "load_force_n", "object_height_m", "trial_marker"]
    assert sensors["header"]["frame_id"] == "way_eeg_gal" and len(sensors["data"]) == 40
    (event,) = _docs(res["events"][1])
    # which event comes first depends on when the echo joined the looping replay (and on whether it had
    # seen the publisher's transient-local QoS by then): any of the lift's four, on the stream's counter
    assert event["event_name"] in ("trial_start", "led_on", "led_off", "trial_end")
    assert isinstance(event["sample_index"], int) and event["sample_index"] >= 0
    assert (event["participant"], event["series"], event["lift"]) == (1, 1, 1)
    assert event["weight_kg"] == pytest.approx(lift.weight_kg)
    (clock,) = _docs(res["clock"][1])
    assert set(clock["clock"]) == {"sec", "nanosec"} and clock["clock"]["sec"] > 1_600_000_000
    (stamp,) = _docs(res["stamp"][1])
    assert set(stamp) == {"sec", "nanosec"}
    # hz: 10-sample chunks at 500 Hz = 50 messages a second (arrival times, which a loaded machine delays
    # by up to a few hundred ms at either end of the window: 20 %; a wrong rate is 25 or 100, not 45)
    text = res["hz"][1]
    blocks = re.findall(r"average rate: ([\d.]+)\n\tmin: ([\d.]+)s max: ([\d.]+)s std dev: ([\d.]+)s window: (\d+)",
                        text)
    assert len(blocks) >= 3, text
    rate, mn, mx, sd, window = blocks[-1]
    assert float(rate) == pytest.approx(50.0, rel=0.20), text + "\nthe replay's log:\n" + node_processes.text("replay")[-3000:]
    assert float(mn) <= 0.020 <= float(mx) and 50 <= int(window) <= 150  # at most the --window
    assert float(sd) > 0.0  # (its size is the machine's load: arrival times, as ros2 topic hz measures)
    # info
    assert info.startswith("Type: bci_interfaces/msg/NeuroFrame")
    assert "Publisher count: 1" in info and "Node name: replay_node" in info
    assert "Reliability: RELIABLE" in info and "Durability: VOLATILE" in info


@pytest.mark.ros
def test_tool_reports_an_unknown_topic(ros_env, python_exe):
    script = Path(__file__).resolve().parents[2] / "scripts" / "bci-topic"
    p = subprocess.run([str(script), "info", "/no/such/topic", "--spin-time", "0.5"], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1 and "Unknown topic '/no/such/topic'" in p.stderr
    p = subprocess.run([python_exe, *TOOL, "echo", "/no/such/topic", "--wait", "1.0"], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 1
    assert "topic [/no/such/topic] does not appear to be published yet" in p.stderr
    p = subprocess.run([python_exe, *TOOL, "echo", "/x", "not_a_type"], env=ros_env, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "'not_a_type' is not of the form 'pkg/msg/Type'" in p.stderr
