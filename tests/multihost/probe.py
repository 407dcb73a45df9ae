"""A participant on another host: what of the graph can it see, and can it get a message into it?

    python probe.py SECONDS    (discovery as the environment says, e.g. ROS_STATIC_PEERS=<graph's host>)

It subscribes /eeg/raw, watches the nodes, topics and /eeg/raw publishers the ROS graph shows, and
calls the replay's /eeg_source/start (a message into the graph: with it the replay starts streaming).
Prints one JSON line.
"""
from __future__ import annotations

import json
import sys
import time

import rclpy
from bci_interfaces.msg import NeuroFrame
from std_srvs.srv import Trigger

from bci_common.ros_common import SIGNAL_QOS


def main() -> None:
    seconds = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("remote_probe")
    frames = []
    node.create_subscription(NeuroFrame, "/eeg/raw", lambda m: frames.append(int(m.first_sample)), SIGNAL_QOS)
    client = node.create_client(Trigger, "/eeg_source/start")
    topics: set[str] = set()
    nodes: set[str] = set()
    eeg_publishers = 0
    start = None
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not frames:
        rclpy.spin_once(node, timeout_sec=0.1)
        topics |= {name for name, _ in node.get_topic_names_and_types()}
        nodes |= set(node.get_node_names()) - {"remote_probe"}
        eeg_publishers = max(eeg_publishers, node.count_publishers("/eeg/raw"))
        if start is None and client.service_is_ready():
            start = client.call_async(Trigger.Request())
    while start is not None and not start.done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    while start is not None and not frames and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    result = start.result() if start is not None and start.done() else None
    print(json.dumps(dict(topics=sorted(topics), nodes=sorted(nodes), eeg_publishers=eeg_publishers,
                          service_seen=start is not None,
                          start_answer=result.message if result is not None else None,
                          eeg_frames=len(frames))), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
