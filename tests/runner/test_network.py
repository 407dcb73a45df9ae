"""Where the graph's DDS traffic may go: the modes' environment and the loopback profile. ROS-free."""
import xml.etree.ElementTree as ET

import pytest

from pipeline.config import build_arg_parser, graph_nodes, load_config, local_nodes
from pipeline.node_specs import expected_window_count, expected_windows_in_segments, node_parameters, node_specs, readiness
from pipeline.network import (FASTDDS_XMLNS, discovery_environment, discovery_mode, loopback_profile_xml,
                              parse_peers)

NS = {"f": FASTDDS_XMLNS}


def test_loopback_profile_allows_only_shared_memory_and_udp_on_127_0_0_1():
    root = ET.fromstring(loopback_profile_xml())
    udp = [d for d in root.findall("f:transport_descriptors/f:transport_descriptor", NS)
           if d.findtext("f:type", namespaces=NS) == "UDPv4"]
    assert [a.text for a in udp[0].findall("f:interfaceWhiteList/f:address", NS)] == ["127.0.0.1"]
    part = root.find("f:participant", NS)
    assert part.get("is_default_profile") == "true"
    assert part.findtext("f:rtps/f:useBuiltinTransports", namespaces=NS) == "false"
    used = [t.text for t in part.findall("f:rtps/f:userTransports/f:transport_id", NS)]
    types = {d.findtext("f:transport_id", namespaces=NS): d.findtext("f:type", namespaces=NS)
             for d in root.findall("f:transport_descriptors/f:transport_descriptor", NS)}
    assert sorted(types[t] for t in used) == ["SHM", "UDPv4"]


def test_a_nodes_writer_profile_is_kept_beside_the_transports():
    from eeg_source_node.replay_node import _FASTDDS_PROFILE

    root = ET.fromstring(loopback_profile_xml(_FASTDDS_PROFILE))
    writer = root.find("f:data_writer", NS)
    assert writer is not None and writer.findtext("f:times/f:heartbeatPeriod/f:nanosec", namespaces=NS) == "10000000"
    assert root.find("f:participant", NS) is not None


def test_modes_and_their_environment(tmp_path):
    assert discovery_mode(False, []) == "localhost"
    assert discovery_mode(True, []) == "network"
    assert discovery_mode(True, ["198.18.0.2"]) == "peers"
    env = discovery_environment("localhost", [], tmp_path / "p.xml")
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(tmp_path / "p.xml") and env["ROS_STATIC_PEERS"] == ""
    assert discovery_environment("network", [])["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    env = discovery_environment("peers", ["198.18.0.1", "lab-pc"])
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "198.18.0.1;lab-pc"}


@pytest.mark.parametrize("text, message", [("198.18.0.1,,x", "empty entry"), ("::1", "IPv6"),
                                            ("300.1.2.3", "neither an IPv4 address"), ("a b", "neither")])
def test_bad_peers_are_named(text, message):
    with pytest.raises(ValueError, match=message):
        parse_peers(text)
    assert parse_peers("198.18.0.1, lab-pc.local") == ["198.18.0.1", "lab-pc.local"]


def test_expected_windows_follow_the_absolute_schedule_in_each_stretch():
    assert expected_windows_in_segments([(0, 249)], 250, 50) == 0
    assert expected_windows_in_segments([(0, 250)], 250, 50) == 1
    assert expected_windows_in_segments([(0, 1000)], 250, 50) == expected_window_count(1000, 250, 50) == 16
    # after a gap at 1003 the first window ends at 1299 (the first k >= 1003 + 249 with (k + 1) % 50 == 0)
    assert expected_windows_in_segments([(0, 1000), (1003, 1300)], 250, 50) == 16 + 1
    assert expected_windows_in_segments([(0, 1000), (0, 1000)], 250, 50) == 32  # a source restarted


def test_a_host_starts_its_nodes_and_waits_for_the_whole_graph(tmp_path):
    cfg = load_config(build_arg_parser().parse_args(["--nodes", "decoder,copilot,sim"]))
    assert local_nodes(cfg) == ["decoder", "copilot", "sim"]
    assert graph_nodes(cfg) == ["source", "decoder", "copilot", "sim"]
    prepared = {"decoder_checkpoint": "d.pt", "copilot_checkpoint": "c.pt", "data_folder": "/x"}
    params = node_parameters(cfg, prepared, tmp_path, local_nodes(cfg))
    assert set(params) == {"decoder", "copilot", "mujoco_sim"}
    assert [s.name for s in node_specs(cfg, tmp_path / "p.yaml", local_nodes(cfg))] == ["sim", "copilot",
                                                                                              "decoder"]
    want_nodes, want_subs = readiness(cfg)
    assert want_nodes == {"eeg_source", "decoder", "copilot", "mujoco_sim"}
    assert want_subs["/eeg/raw"] == {"decoder", "copilot", "pipeline_monitor"}
    # the replay waits for the graph's /eeg/raw subscribers, the monitor's among them (and, in the node,
    # for every subscriber its own view of the graph shows); a source host without the monitor for fewer
    src = node_parameters(cfg, prepared, tmp_path, ["source"])["eeg_source"]["ros__parameters"]
    assert src["wait_for_subscribers"] == len(want_subs["/eeg/raw"]) == 3 and src["start_paused"] is True
    # a recorded run starts only when the recorder has every data-path topic: its counts are the monitor's
    rec = load_config(build_arg_parser().parse_args(["--record", str(tmp_path / "g.mcap")]))
    _, rec_subs = readiness(rec)
    for topic in ("/eeg/raw", "/emg/raw", "/sensors/grasp", "/trial/events", "/decoder/hand", "/decoder/midpoint",
                  "/copilot/verdict", "/copilot/target", "/joint_states", "/arm/ee_pose"):
        assert "mcap_recorder" in rec_subs[topic], topic
    assert "mcap_recorder" not in readiness(cfg)[1]["/eeg/raw"]
    alone = load_config(build_arg_parser().parse_args(["--nodes", "source", "--no-monitor"]))
    assert node_parameters(alone, prepared, tmp_path, ["source"])["eeg_source"]["ros__parameters"][
        "wait_for_subscribers"] == 2


_BACKLOG_SCRIPT = r"""
import os, sys, time, rclpy
from rclpy.node import Node
from bci_common.qos import RESULT_QOS, RESULT_SUB_QOS
from bci_interfaces.msg import HandEstimate
rclpy.init()
pub_node, sub_node = Node("backlog_pub"), Node("backlog_sub")
got = []
sub_node.create_subscription(HandEstimate, "/backlog/hand", lambda m: got.append(m.window_last_sample), RESULT_SUB_QOS)
pub = pub_node.create_publisher(HandEstimate, "/backlog/hand", RESULT_QOS)
t0 = time.monotonic()
while pub.get_subscription_count() < 1 and time.monotonic() - t0 < 20:
    rclpy.spin_once(pub_node, timeout_sec=0.05)
time.sleep(0.5)
m = HandEstimate()
n = int(sys.argv[1])
for i in range(n):  # the subscriber takes nothing meanwhile: n messages wait in its queue
    m.window_last_sample = i
    pub.publish(m)
    if i % 200 == 0:
        time.sleep(0.002)
t0 = time.monotonic()
while len(got) < n and time.monotonic() - t0 < 30:
    rclpy.spin_once(sub_node, timeout_sec=0.2)
print(len(got), len(set(got)))
"""


def test_a_subscriber_8000_messages_behind_gets_every_one_of_them(tmp_path):
    """Fast DDS caps a reader's queue at 5000 samples whatever its ROS depth: the loopback profile lifts the cap,
    so a copilot thousands of points behind the decoder at a fast replay still takes them all."""
    import os
    import subprocess
    import sys

    profile = tmp_path / "loopback.xml"
    profile.write_text(loopback_profile_xml())
    env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 100), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    out = subprocess.run([sys.executable, "-c", _BACKLOG_SCRIPT, "8000"], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-2:] == ["8000", "8000"], out.stdout
