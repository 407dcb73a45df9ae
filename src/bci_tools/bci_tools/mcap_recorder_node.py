"""mcap_recorder_node: records topics of the graph to an MCAP file that `ros2 bag` and Foxglove open.

Subscribes to every topic it discovers (or the ones named), takes the serialized CDR bytes as they
arrive (raw subscriptions, nothing decoded) and writes them with their `ros2msg` schemas.

Parameters: output (path of the .mcap file), topics (list; empty = all), discovery_period_s.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bci_tools.mcap_schema import message_definition, ros2_type_name
from bci_common.ros_common import declare_parameters, run_node

#: reliable and keep-all, like the signal subscribers: a recorder that falls behind holds the publisher
#: back rather than losing messages (it matches transient-local and volatile publishers alike)
_RECORD_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_ALL)
_SKIP = {"/rosout", "/parameter_events"}

PARAMS = {
    "output": ("graph.mcap", "path of the MCAP file to write (folders are created)"),
    "topics": ([""], "topics to record (full names); empty or [''] = every topic discovered"),
    "discovery_period_s": (0.5, "s, how often to look for new topics", {"range": (0.01, 60.0)}),
}


class McapRecorderNode(Node):
    def __init__(self):
        super().__init__("mcap_recorder")
        from mcap.writer import CompressionType, Writer

        p = declare_parameters(self, PARAMS)
        out = Path(p["output"])
        out.parent.mkdir(parents=True, exist_ok=True)
        self._wanted = {t for t in p["topics"] if t}
        self._file = open(out, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="bci-copilot mcap_recorder")
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._subs = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        self.output = out
        self.create_timer(float(p["discovery_period_s"]), self._discover)
        self._discover()
        self.get_logger().info(f"recording to {out}")

    def _discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in _SKIP or (self._wanted and topic not in self._wanted):
                continue
            type_name = types[0]
            try:
                schema_text = message_definition(type_name)
            except (FileNotFoundError, ValueError) as e:
                self.get_logger().warn(f"not recording {topic}: {e}")
                self._subs[topic] = None
                continue
            msg_cls = _import_type(type_name)
            with self._lock:
                if type_name not in self._schemas:
                    self._schemas[type_name] = self._writer.register_schema(
                        name=ros2_type_name(type_name), encoding="ros2msg", data=schema_text.encode())
                self._channels[topic] = self._writer.register_channel(
                    topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name])
            self.counts[topic] = 0
            self._subs[topic] = self.create_subscription(
                msg_cls, topic, lambda data, t=topic: self._write(t, data), _RECORD_QOS, raw=True)

    def _write(self, topic: str, data: bytes):
        now = time.time_ns()
        with self._lock:
            if self._closed:
                return
            self.counts[topic] += 1
            self._writer.add_message(channel_id=self._channels[topic], log_time=now, data=bytes(data),
                                     publish_time=now, sequence=self.counts[topic])

    def close(self):
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._file.close()
        summary = ", ".join(f"{t}: {n}" for t, n in sorted(self.counts.items()))
        # printed, not logged: after Ctrl-C the ROS context (and /rosout) is already gone
        print(f"wrote {self.output} ({summary})", flush=True)


def _import_type(type_name: str):
    import importlib

    pkg, sub, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


def main(args=None):
    return run_node(McapRecorderNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
