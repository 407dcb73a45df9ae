"""The MCAP recorder: a separate process records what this test publishes; the file is read back as a ROS 2
tool reads a bag: each message's type looked up by its schema name (``pkg/msg/Type``, as rosbag2 names it),
decoded by the mcap ROS 2 decoder and deserialized by rclpy from the recorded CDR bytes."""
import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def test_recorded_file_holds_every_topic_and_message(tmp_path, python_exe, node_processes):
    import rclpy
    from geometry_msgs.msg import PointStamped

    from bci_interfaces.msg import NeuroFrame
    from bci_common.ros_common import RESULT_QOS, SIGNAL_QOS, array_to_neuroframe

    out = tmp_path / "run.mcap"
    node_processes.start("recorder", [python_exe, "-m", "bci_tools.mcap_recorder_node", "--ros-args",
                                      "-p", f"output:={out}", "-p", "topics:=['/eeg/raw','/decoder/midpoint']"])
    rclpy.init()
    node = rclpy.create_node("mcap_test_publisher")
    try:
        eeg_pub = node.create_publisher(NeuroFrame, "/eeg/raw", SIGNAL_QOS)
        mid_pub = node.create_publisher(PointStamped, "/decoder/midpoint", RESULT_QOS)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (eeg_pub.get_subscription_count() < 1
                                               or mid_pub.get_subscription_count() < 1):
            rclpy.spin_once(node, timeout_sec=0.1)
        assert eeg_pub.get_subscription_count() >= 1, "the recorder never subscribed to /eeg/raw"
        rng = np.random.default_rng(0)
        sent = []
        for k in range(25):
            data = rng.standard_normal((10, 32)).astype(np.float32)
            sent.append(data)
            eeg_pub.publish(array_to_neuroframe(data, first_sample=10 * k, sampling_rate=500.0,
                                                channel_names=[f"ch{i}" for i in range(32)], unit="uV",
                                                stamp_ns=k * 20_000_000))
        for k in range(7):
            p = PointStamped()
            p.header.frame_id = "way_eeg_gal"
            p.point.x = float(k)
            mid_pub.publish(p)
        assert eeg_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        assert mid_pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        time.sleep(0.5)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        code = node_processes.stop("recorder", timeout_s=20)["recorder"]  # SIGINT: the recorder closes its file
    log = node_processes.text("recorder")
    assert code == 0, log

    import importlib
    import re

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message

    def type_by_name(name):  # how ros2 bag / rosidl look a type up: pkg/msg/Type, nothing else
        pkg, sub, cls = name.split("/")
        return getattr(importlib.import_module(f"{pkg}.{sub}"), cls)

    got = {}
    eeg_back = []
    schemas = {}
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            got[channel.topic] = got.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema
            msg = deserialize_message(message.data, type_by_name(schema.name))
            if channel.topic == "/eeg/raw":
                eeg_back.append(np.asarray(ros_msg.data, np.float32).reshape(ros_msg.n_samples, -1))
                np.testing.assert_array_equal(np.asarray(msg.data, np.float32), np.asarray(ros_msg.data, np.float32))
    assert got == {"/eeg/raw": 25, "/decoder/midpoint": 7}
    assert schemas["/eeg/raw"].name == "bci_interfaces/msg/NeuroFrame"
    assert schemas["/decoder/midpoint"].name == "geometry_msgs/msg/PointStamped"
    nested = re.findall(r"^MSG: (\S+)$", schemas["/eeg/raw"].data.decode(), flags=re.MULTILINE)
    # nested types named as the fields reference them (pkg/Type), which Foxglove's parser needs
    assert "std_msgs/Header" in nested and all(n.count("/") == 1 for n in nested), nested
    np.testing.assert_array_equal(np.concatenate(eeg_back), np.concatenate(sent))
    assert "/eeg/raw: 25" in log
