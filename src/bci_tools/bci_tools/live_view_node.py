"""live_view_node: the running graph, served to Foxglove (or Lichtblick) over a local WebSocket.

Run (run_pipeline.py --foxglove starts it)::

    python -m bci_tools.live_view_node --ros-args -p port:=8765

then open ``ws://127.0.0.1:8765`` in Foxglove ("Open connection", Foxglove WebSocket) with the layout
``config/foxglove/bci_copilot_layout.json``.

Subscribes to every topic it discovers (or those of ``topics``) raw, the CDR bytes as they arrive
(nothing decoded), with best-effort, volatile QoS: a viewer that falls behind loses frames and never
holds a publisher back, so the live view is no part of the data path (it runs time-shared, at
``niceness`` more than the graph). Each topic is served under its own name with its ROS 2 schema
(``ros2msg``, the definition ``bci_tools.mcap_schema`` gives, as in the run's MCAP) and the CDR payload,
at the rate it comes (a ``thin`` entry ``/topic=HZ`` caps one). Derived for the display (serialized
here; the rates are the most it sends):

==========================  ==============================  =======  ===================================
channel                     schema                          rate     what
==========================  ==============================  =======  ===================================
/robot_description          std_msgs/msg/String (ros2msg)   once     the Panda's URDF (the simulator's);
                                                                     sent again to each new subscriber
/tf                         foxglove.FrameTransforms        30 Hz    every link in panda_link0, from
                                                                     /joint_states (URDF chain, Pinocchio)
/live_view/scene            foxglove.SceneUpdate            20 Hz    object, current target, decoded
                                                                     hand, recorded midpoint (panda_link0)
/live_view/eeg_plot         bci_interfaces/msg/NeuroFrame   chunks   eeg_plot_channels, one sample per
                                                                     /eeg/raw chunk: its mean, uV
/live_view/recorded_midpoint geometry_msgs/msg/PointStamped chunks   index-thumb midpoint of each
                                                                     /kinematics/true chunk's last sample
==========================  ==============================  =======  ===================================

Markers are mapped from the dataset's frame (way_eeg_gal) into ``panda_link0`` by the simulator's
workspace map, built from the same parameters (``map_file``, ``map_fit_dataset``, ...). The URDF's
``package://example-robot-data/...`` meshes are served to the app by the WebSocket's asset requests.
Derived channels are computed only while a client subscribes to them (or ``record_path`` records them:
run_pipeline.py --record RUN.mcap --foxglove writes them to RUN.view.mcap, which Foxglove opens together
with RUN.mcap).
"""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from bci_common.graph import DATASET_FRAME, ROBOT_BASE_FRAME, TOPICS
from bci_common.stream_lock import GateSet, HandGate, StreamGate, graph_publishers
from bci_common.ros_common import array_to_neuroframe, declare_parameters, run_node, time_msg_to_ns
from bci_tools.live_view import (RateLimiter, RobotFrames, SceneState, eeg_plot_values, frame_transforms,
                                 recorded_midpoint_m, scene_update)
from bci_tools.mcap_recorder_node import _import_type
from bci_tools.mcap_schema import message_definition, ros2_type_name

#: best effort, volatile: matches every publisher of the graph and never holds one back
VIEW_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=50)
_SKIP = {"/rosout", "/parameter_events"}
#: the channels the live view adds to the graph's topics (name -> what), for the layout's check
DERIVED_CHANNELS = {
    "/robot_description": "std_msgs/msg/String",
    "/tf": "foxglove.FrameTransforms",
    "/live_view/scene": "foxglove.SceneUpdate",
    "/live_view/eeg_plot": "bci_interfaces/msg/NeuroFrame",
    "/live_view/recorded_midpoint": "geometry_msgs/msg/PointStamped",
}

PARAMS = {
    "host": ("127.0.0.1", "address the WebSocket listens on: 127.0.0.1 (this host only) or 0.0.0.0 (every "
                          "interface: run_pipeline.py --network)"),
    "port": (8765, "TCP port of the WebSocket (0 = any free port, logged)", {"range": (0, 65535)}),
    "topics": ([""], "topics to serve (full names); empty or [''] = every topic discovered"),
    "thin": ([""], "topics served at most at a rate, '/topic=HZ' each (e.g. '/emg/raw=10'); [''] = none: "
                   "every topic at the rate it comes"),
    "discovery_period_s": (0.5, "s, how often to look for new topics", {"range": (0.01, 60.0)}),
    "tf_max_rate_hz": (30.0, "Hz, most /tf messages a second (from /joint_states)", {"positive": True}),
    "scene_max_rate_hz": (20.0, "Hz, most /live_view/scene messages a second", {"positive": True}),
    "eeg_plot_channels": (["C3", "Cz", "C4", "Pz"], "EEG channels of /live_view/eeg_plot"),
    "urdf_path": ("", "the robot's URDF; '' = the simulator's (example-robot-data's panda_collision.urdf)"),
    "map_file": ("", "JSON workspace map (as the simulator's map_file); overrides the source_* parameters"),
    "map_fit_dataset": ("", "WAY-EEG-GAL folder the simulator fits its map on ('' = its parameter defaults)"),
    "map_fit_participant": (1, "participant whose lifts the map is fitted on"),
    "niceness": (10, "added to the process's niceness at start (the graph's nodes go first)", {"range": (0, 19)}),
    "record_path": ("", "MCAP file to write the derived channels to (/robot_description, /tf, /live_view/*), to open "
                        "beside the run's own recording; '' = none"),
}


class LiveViewNode(Node):
    """Serves the graph to Foxglove; see the module docstring."""

    def __init__(self):
        super().__init__("live_view")
        import foxglove

        p = declare_parameters(self, PARAMS)
        if int(p["niceness"]) > 0:
            try:
                os.nice(int(p["niceness"]))
            except OSError:
                pass
        self._fg = foxglove
        self._wanted = {t for t in p["topics"] if t}
        self._thin = _parse_thin(p["thin"])
        self._lock = threading.Lock()
        self._channels: dict[str, object] = {}
        self._subs: dict[str, object] = {}
        self._limits: dict[str, RateLimiter] = {t: RateLimiter(hz) for t, hz in self._thin.items()}
        self.counts: dict[str, int] = {}
        self._gates = GateSet(log=lambda _level, line: self.get_logger().error(line))
        self._scene = SceneState()
        self._tf_limit = RateLimiter(float(p["tf_max_rate_hz"]))
        self._scene_limit = RateLimiter(float(p["scene_max_rate_hz"]))
        self._eeg_plot_channels = [str(c) for c in p["eeg_plot_channels"]]
        self._set_up_robot(p)
        self._roles = {self.resolve_topic_name(TOPICS[r]): r
                       for r in ("joint_states", "hand", "target", "kinematics", "eeg")}
        self._msg_types = {}
        self.server = foxglove.start_server(name="bci-copilot live view", host=str(p["host"]), port=int(p["port"]),
                                            server_listener=_listener(self), asset_handler=self._asset)
        self._derived = self._make_derived_channels()
        self._mcap = None
        if p["record_path"]:
            Path(p["record_path"]).parent.mkdir(parents=True, exist_ok=True)
            self._mcap = foxglove.open_mcap(str(p["record_path"]), allow_overwrite=True,
                                            channel_filter=lambda ch: ch.topic in DERIVED_CHANNELS)
        self._publish_robot_description()
        self.create_timer(float(p["discovery_period_s"]), self._discover)
        self._discover()
        self.get_logger().info(f"serving the graph to Foxglove on ws://{p['host']}:{self.server.port} "
                               f"(best-effort subscriptions; {self._thin or 'no topic thinned'})")

    # ------------------------------------------------------------------ set-up
    def _set_up_robot(self, p) -> None:
        from mujoco_sim_node.robot import example_robot_data_dir, panda_urdf_path

        urdf = Path(p["urdf_path"]) if p["urdf_path"] else panda_urdf_path()
        self._urdf_text = urdf.read_text()
        self._asset_root = example_robot_data_dir().parent.resolve()  # package://example-robot-data/ -> here
        self.frames = RobotFrames(urdf)
        self.map = _workspace_map(p)
        from mujoco_sim_node.scene import SceneConfig

        # the object as the simulator places it: the grasp point 1.5 cm below its top (scene.SceneConfig)
        grasp, _ = self.map.apply(np.asarray(_sim_default("grasp_point_m"), float))
        half = np.asarray(SceneConfig().object_half_size_m, float)
        self._scene.object_m = np.asarray(grasp, float).reshape(3) - np.array([0.0, 0.0, half[2] - 0.015])
        self._scene.object_size_m = tuple(2 * half)

    def _make_derived_channels(self) -> dict:
        fg = self._fg
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        def ros_channel(topic, type_name):
            return fg.Channel(topic, schema=fg.Schema(name=ros2_type_name(type_name), encoding="ros2msg",
                                                      data=message_definition(type_name).encode()),
                              message_encoding="cdr")

        return {
            "/robot_description": ros_channel("/robot_description", "std_msgs/msg/String"),
            "/tf": FrameTransformsChannel("/tf"),
            "/live_view/scene": SceneUpdateChannel("/live_view/scene"),
            "/live_view/eeg_plot": ros_channel("/live_view/eeg_plot", "bci_interfaces/msg/NeuroFrame"),
            "/live_view/recorded_midpoint": ros_channel("/live_view/recorded_midpoint",
                                                        "geometry_msgs/msg/PointStamped"),
        }

    def _publish_robot_description(self) -> None:
        from std_msgs.msg import String

        self._derived["/robot_description"].log(serialize_message(String(data=self._urdf_text)),
                                                log_time=time.time_ns())

    def _asset(self, uri: str) -> bytes | None:
        """The bytes of a ``package://example-robot-data/...`` mesh the URDF names (None for anything else)."""
        prefix = "package://example-robot-data/"
        if not uri.startswith(prefix):
            return None
        path = (self._asset_root / uri[len(prefix):]).resolve()
        if self._asset_root not in path.parents or not path.is_file():
            return None
        return path.read_bytes()

    # ------------------------------------------------------------------ the graph's topics
    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in _SKIP or topic in DERIVED_CHANNELS or \
                    (self._wanted and topic not in self._wanted):
                continue
            type_name = types[0]
            try:
                schema_text = message_definition(type_name)
                msg_cls = _import_type(type_name)
            except (FileNotFoundError, ValueError, ImportError, AttributeError) as e:
                self.get_logger().warning(f"not serving {topic}: {e}")
                self._subs[topic] = None
                continue
            self._msg_types[topic] = msg_cls
            self._channels[topic] = self._fg.Channel(
                topic, schema=self._fg.Schema(name=ros2_type_name(type_name), encoding="ros2msg",
                                              data=schema_text.encode()), message_encoding="cdr")
            self.counts[topic] = 0
            self._subs[topic] = self.create_subscription(
                msg_cls, topic, lambda data, t=topic: self._on_message(t, data), VIEW_QOS, raw=True)

    def _on_message(self, topic: str, data: bytes) -> None:
        now_ns = time.time_ns()
        limit = self._limits.get(topic)
        if limit is not None and not limit.due(now_ns * 1e-9):
            return
        data = bytes(data)
        self.counts[topic] += 1
        self._channels[topic].log(data, log_time=now_ns)
        role = self._roles.get(topic)
        if role is not None:
            try:
                self._derive(role, topic, data, now_ns)
            except Exception as e:
                self.get_logger().warning(f"live view: {topic}: {type(e).__name__}: {e}",
                                          throttle_duration_sec=10.0)

    # ------------------------------------------------------------------ derived channels
    def _admitted(self, role: str, topic: str, msg) -> bool:
        """Whether a message of a drawn stream comes from the stream's source and is valid (a second
        publisher's, or a malformed one, is not drawn; bci_common.stream_lock). No jump bound: the view
        deserialises only while someone watches."""
        gates = self._gates
        if role not in gates.gates:
            pubs = graph_publishers(self)
            gates.add(role, HandGate(topic, (DATASET_FRAME, ROBOT_BASE_FRAME), publishers=pubs) if role == "hand"
                      else StreamGate(topic, max_jump_s=float("inf"), publishers=pubs))
        ok = gates[role].admit(msg)
        gates.flush_log()
        return bool(ok) if role == "hand" else ok is not None

    def _derive(self, role: str, topic: str, data: bytes, now_ns: int) -> None:
        d = self._derived
        if role == "joint_states":
            if d["/tf"].has_sinks() and self._tf_limit.due(now_ns * 1e-9):
                js = deserialize_message(data, self._msg_types[topic])
                poses = self.frames.link_poses(list(js.name), list(js.position))
                d["/tf"].log(frame_transforms(self.frames.root_link, poses, now_ns), log_time=now_ns)
            self._maybe_scene(now_ns)
        elif role == "eeg" and d["/live_view/eeg_plot"].has_sinks():
            m = deserialize_message(data, self._msg_types[topic])
            if self._admitted(role, topic, m):
                self._eeg_plot(m, now_ns)
        elif role == "kinematics" and (d["/live_view/recorded_midpoint"].has_sinks() or
                                       d["/live_view/scene"].has_sinks()):
            m = deserialize_message(data, self._msg_types[topic])
            if self._admitted(role, topic, m):
                self._recorded_hand(m, now_ns)
        elif role == "hand" and d["/live_view/scene"].has_sinks():
            h = deserialize_message(data, self._msg_types[topic])
            if not self._admitted(role, topic, h):
                return
            self._scene.decoded_index_m = self._mapped([h.index.x, h.index.y, h.index.z])
            self._scene.decoded_thumb_m = self._mapped([h.thumb.x, h.thumb.y, h.thumb.z])
            self._scene.decoded_midpoint_m = self._mapped([h.midpoint.x, h.midpoint.y, h.midpoint.z])
        elif role == "target" and d["/live_view/scene"].has_sinks():
            m = deserialize_message(data, self._msg_types[topic])
            if hasattr(m, "point"):
                self._scene.target_m = self._mapped([m.point.x, m.point.y, m.point.z])

    def _mapped(self, p_m) -> np.ndarray:
        """A point of the dataset's frame (m) in panda_link0 by the workspace map (m)."""
        out, _ = self.map.apply(np.asarray(p_m, float))
        return np.asarray(out, float).reshape(3)

    def _maybe_scene(self, now_ns: int) -> None:
        if self._derived["/live_view/scene"].has_sinks() and self._scene_limit.due(now_ns * 1e-9):
            self._derived["/live_view/scene"].log(scene_update(self._scene, ROBOT_BASE_FRAME, now_ns), log_time=now_ns)

    def _eeg_plot(self, frame, now_ns: int) -> None:
        names, values = eeg_plot_values(np.asarray(frame.data, np.float32), list(frame.channel_names),
                                        self._eeg_plot_channels)
        msg = array_to_neuroframe(values[None, :], first_sample=int(frame.first_sample),
                                  sampling_rate=float(frame.sampling_rate) / max(1, int(frame.n_samples)),
                                  channel_names=names, unit=frame.unit, stamp_ns=time_msg_to_ns(frame.header.stamp),
                                  frame_id=frame.header.frame_id, source_wall_ns=time_msg_to_ns(frame.source_wall_time))
        self._derived["/live_view/eeg_plot"].log(serialize_message(msg), log_time=now_ns)

    def _recorded_hand(self, frame, now_ns: int) -> None:
        from geometry_msgs.msg import PointStamped

        mid = recorded_midpoint_m(np.asarray(frame.data, np.float32), list(frame.channel_names))
        if mid is None or not np.all(np.isfinite(mid)):
            return
        msg = PointStamped()
        msg.header = frame.header
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in mid)
        self._derived["/live_view/recorded_midpoint"].log(serialize_message(msg), log_time=now_ns)
        self._scene.recorded_midpoint_m = self._mapped(mid)

    def close(self) -> None:
        """Stop the WebSocket server (called by run_node before the node is destroyed)."""
        try:
            self.server.stop()
            if self._mcap is not None:
                self._mcap.close()
        finally:
            summary = ", ".join(f"{t}: {n}" for t, n in sorted(self.counts.items()))
            refused = {k: v for k, v in self._gates.diagnostics()[0].items() if k.endswith("_refused_by_reason") and v}
            print(f"live view served {summary}" + (f"; not drawn: {refused}" if refused else ""), flush=True)


def _listener(node: "LiveViewNode"):
    """The WebSocket server's callbacks (foxglove.websocket.ServerListener)."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        """A new subscriber of /robot_description gets the URDF again (it is sent once, not latched)."""

        def on_subscribe(self, client, channel) -> None:
            if channel.topic == "/robot_description":
                node._publish_robot_description()

    return Listener()


def _parse_thin(items) -> dict[str, float]:
    """``['/topic=HZ', ...]`` -> {topic: Hz}; raises ValueError naming a malformed entry."""
    out = {}
    for item in items:
        if not item:
            continue
        topic, sep, hz = str(item).partition("=")
        try:
            rate = float(hz)
        except ValueError:
            rate = float("nan")
        if not sep or not topic.startswith("/") or not rate > 0:
            raise ValueError(f"parameter 'thin': {item!r} is not '/topic=HZ' with HZ > 0, e.g. '/emg/raw=10'")
        out[topic] = rate
    return out


def _sim_default(name: str):
    from mujoco_sim_node.mujoco_sim_node import PARAMS as SIM_PARAMS

    return SIM_PARAMS[name][0]


def _workspace_map(p):
    """The simulator's workspace map from the same parameters (its own defaults for the rest)."""
    from mujoco_sim_node.mujoco_sim_node import PARAMS as SIM_PARAMS, workspace_map_from_params

    values = {name: spec[0] for name, spec in SIM_PARAMS.items()}
    values.update(map_file=str(p["map_file"]), map_fit_dataset=str(p["map_fit_dataset"]),
                  map_fit_participant=int(p["map_fit_participant"]))
    return workspace_map_from_params(values.__getitem__)[0]


def main(args=None):
    return run_node(LiveViewNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
