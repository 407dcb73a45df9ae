"""The graph's nodes as processes: their parameters, command lines and scheduling, which topics must
be matched before the replay starts, and how many windows a run should decode."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from .config import NODE_NAMES, REPLAY_KINDS, graph_nodes, live_view_enabled


#: each node's data-path topics (bci_common.graph.TOPICS roles), which a recording must hold from the first
#: message (/clock and /diagnostics it records as it finds them)
RECORDED_ROLES = {"source": ("eeg", "emg", "kinematics", "sensors", "events"), "decoder": ("hand", "midpoint"),
                  "copilot": ("verdict", "target"), "sim": ("joint_states", "ee_pose")}


def signal_subscribers(cfg: dict) -> int:
    """Subscribers of /eeg/raw in the graph (the monitor's among them when it runs on the source's host):
    the source waits until its publisher has matched at least these, and on every topic at least the
    subscribers its own view of the ROS graph shows, so no node's buffer begins later than another's. (Its
    view can lag the monitor's by seconds while a node is busy starting: with only the decoder and the
    monitor matched, a fast replay was over before the copilot's reader matched.)"""
    return (1 + int(bool(cfg["copilot"]["enabled"])) + int(bool(cfg.get("record")))
            + int(bool(cfg["run"].get("monitor", True))))


def sim_target_label(cfg: dict) -> str:
    """What the simulated arm follows, named in its clip and task outcome: the decoder (EEG or EEG+EMG), and
    the copilot with the sensors that drive its state machine when it is on."""
    d, c = cfg["decoder"], cfg["copilot"]
    label = f"decoder ({'EEG+EMG' if d.get('use_emg') else 'EEG'})"
    if c.get("enabled"):
        label += f" + copilot (sensors: {c['sensors']})"
    return label


def node_parameters(cfg: dict, prepared: dict, out_dir: Path, nodes: list[str] | None = None) -> dict:
    """ROS parameters of the given nodes (default: the whole graph), in --params-file form (by node name)."""
    s, d, c, m = cfg["source"], cfg["decoder"], cfg["copilot"], cfg["sim"]
    nodes = graph_nodes(cfg) if nodes is None else nodes
    params = {}
    if "source" in nodes and s["kind"] in REPLAY_KINDS:
        src = dict(speed=float(s["speed"]), chunk_ms=float(s["chunk_ms"]),
                   start_paused=True, exit_when_done=True, wait_for_subscribers=signal_subscribers(cfg),
                   wait_for_topics=["eeg/raw"], repeat=int(s.get("repeat", 1)))
        if s["kind"] == "file":
            src.update(recording=prepared["recording"], recording_needs_emg=bool(d["use_emg"]),
                       channel_map=str(Path(s["channel_map"]).expanduser().resolve()) if s["channel_map"] else "")
        else:
            src.update(data_folder=prepared["data_folder"], participant=int(s["participant"]),
                       series=[int(x) for x in s["series"]])
            if s["lifts"]:
                src["lifts"] = [int(x) for x in s["lifts"]]
        params[NODE_NAMES["source"]] = src
    elif "source" in nodes:
        src = dict(eeg_stream_name=str(s["lsl_eeg_name"]), eeg_stream_type=str(s["lsl_eeg_type"]),
                   chunk_ms=float(s["chunk_ms"]), wait_for_subscribers=signal_subscribers(cfg),
                   start_paused=True)
        if s["lsl_emg_name"] or s["lsl_emg_type"]:
            src.update(emg_stream_name=str(s["lsl_emg_name"]), emg_stream_type=str(s["lsl_emg_type"]))
        params[NODE_NAMES["source"]] = src
    if "decoder" in nodes:
        params[NODE_NAMES["decoder"]] = dict(checkpoint=prepared["decoder_checkpoint"], use_emg=bool(d["use_emg"]),
                                             step=int(d["step"]), threads=int(d["threads"]))
    if c["enabled"] and "copilot" in nodes:
        params[NODE_NAMES["copilot"]] = dict(checkpoint=prepared["copilot_checkpoint"],
                                             decoder_checkpoint=prepared["decoder_checkpoint"],
                                             target_retained_fraction=float(c["target_retained_fraction"]),
                                             sensor_mode=str(c["sensors"]))
    if m["enabled"] and "sim" in nodes:
        clock = m.get("clock", "auto")
        sim = dict(render_path=str(out_dir / "clip.mp4") if m["render"] else "",
                   # the recorded hand is drawn in the clip and used for nothing else: without a clip the
                   # simulator does not take its 50 messages a second
                   use_true_hand=bool(m["render"]),
                   clock=("replay" if s["kind"] in REPLAY_KINDS else "wall") if clock == "auto" else clock,
                   render_label=sim_target_label(cfg))
        if s["kind"] == "replay":
            # the workspace map is fitted on the replayed participant's recorded hand range
            sim.update(map_fit_dataset=prepared["data_folder"], map_fit_participant=int(s["participant"]))
        params[NODE_NAMES["sim"]] = sim
    if cfg.get("record") and "recorder" in nodes:
        params[NODE_NAMES["recorder"]] = dict(output=str(Path(cfg["record"]).expanduser().resolve()))
    fox = cfg.get("foxglove") or {}
    if live_view_enabled(cfg) and "live_view" in nodes:
        view = dict(host=str(fox["host"]), port=int(fox["port"]))
        if cfg.get("record"):  # the derived channels (robot, frames, markers, plots) beside the run's recording
            rec = Path(cfg["record"]).expanduser().resolve()
            view["record_path"] = str(rec.with_name(rec.stem + ".view.mcap"))
        if s["kind"] == "replay" and prepared.get("data_folder"):
            # the markers are mapped into the robot's frame as the simulator maps its targets
            view.update(map_fit_dataset=prepared["data_folder"], map_fit_participant=int(s["participant"]))
        params[NODE_NAMES["live_view"]] = view
    for key, section in (("source", s), ("decoder", d), ("copilot", c), ("sim", m), ("live_view", fox)):
        if section.get("ros_params") and NODE_NAMES[key] in params:  # the node checks the names (an unknown
            params[NODE_NAMES[key]].update(section["ros_params"])   # one stops it at start)
    return {name: {"ros__parameters": p} for name, p in params.items()}


#: SCHED_FIFO priority of each data-path node above ``run.realtime_priority``. Equal priorities never
#: preempt one another, so a node woken on a point's path waited for whichever peer held the CPU: the
#: copilot scoring the same window, or the simulator stepping its physics (a tick of about 2 ms every
#: 10 ms on two cores). In the order a point travels: the decoder takes the CPU from every peer, the
#: copilot (which scores the window while the decoder decodes it, then judges) from the simulator and the
#: source, the simulator from the source. The simulator above the copilot instead (its physics ticks then
#: preempt the copilot's scoring) put the decoder's point 2 ms later into the copilot.
PRIORITY_OFFSETS = {"source": 0, "sim": 1, "copilot": 2, "decoder": 3}


def node_priority(cfg: dict, node: str) -> int:
    """The SCHED_FIFO priority ``node`` runs at in this run (0: time-shared); see :data:`PRIORITY_OFFSETS`."""
    prio = realtime_priority(cfg)
    return min(99, prio + PRIORITY_OFFSETS.get(node, 0)) if prio else 0


def realtime_priority(cfg: dict) -> int:
    """The SCHED_FIFO priority the data path's nodes ask for in this run: ``run.realtime_priority`` where
    the graph runs at the recording's rate (a live source, or a replay at 1x or slower), else 0. Faster
    replays are about throughput: there every process, the monitor too, shares the CPUs fairly."""
    prio = int(cfg["run"].get("realtime_priority", 0))
    speed = float(cfg["source"]["speed"])
    return prio if cfg["source"]["kind"] == "lsl" or 0 < speed <= 1 else 0


def scheduling_summary(cfg: dict, group) -> dict:
    """How this host's running nodes are scheduled, as the kernel has it once they are up: the priority
    asked for (:func:`realtime_priority`), each node's policy, and why the data path is time-shared where
    it is (the option off or not for this speed, or the system's refusal)."""
    from bci_common.realtime import describe_process, probe_priority

    prio = realtime_priority(cfg)
    order = ("source", "decoder", "copilot", "sim", "recorder", "live_view")
    running = sorted((name for name, mp in group.procs.items() if mp.poll() is None),
                     key=lambda n: order.index(n) if n in order else len(order))
    nodes = {name: describe_process(group.procs[name].pid) for name in running}
    out = {"asked": f"SCHED_FIFO {prio}" if prio else "time-shared", "nodes": nodes}
    # the recorder and the live view are time-shared on purpose: no part of the data path
    if prio and not all(v.startswith("SCHED_FIFO") for k, v in nodes.items() if k not in ("recorder", "live_view")):
        held, how = probe_priority(prio)
        out["why"] = how if not held else "a node could not take it (its log says why)"
    elif not prio:
        speed = float(cfg["source"]["speed"])
        out["why"] = ("run.realtime_priority is 0" if not cfg["run"].get("realtime_priority") else
                      "run.realtime_priority applies at 1x or slower and with a live source; this replay runs "
                      + ("as fast as delivery allows" if speed == 0 else f"at {speed:g}x"))
    return out


def node_specs(cfg: dict, params_file: Path, nodes: list[str] | None = None, source_env: dict | None = None) -> list:
    """How to start each of the given nodes (default: the whole graph); the source last. The data path's
    nodes get ``BCI_REALTIME_PRIORITY`` (:func:`realtime_priority`), the recorder time-sharing."""
    from bci_common.realtime import ENV as REALTIME_ENV
    from pipeline.processes import NodeSpec

    py = sys.executable
    nodes = graph_nodes(cfg) if nodes is None else nodes

    def prio(node: str) -> str:
        return str(node_priority(cfg, node))

    def env_of(base: dict | None, priority: str) -> dict:
        env = dict(os.environ if base is None else base)
        env[REALTIME_ENV] = priority
        return env

    def argv(module, name, remaps=()):
        a = [py, "-O", "-m", module, "--ros-args", "-r", f"__node:={name}", "--params-file", str(params_file)]
        for r in remaps:
            a += ["-r", r]
        return a

    specs = []
    if live_view_enabled(cfg) and "live_view" in nodes:
        # time-shared and niced (its own parameter), and not essential: the graph runs on without a viewer
        specs.append(NodeSpec("live_view", argv("bci_tools.live_view_node", NODE_NAMES["live_view"]),
                              essential=False, env=env_of(None, "0")))
    if cfg.get("record") and "recorder" in nodes:
        specs.append(NodeSpec("recorder", argv("bci_tools.mcap_recorder_node", NODE_NAMES["recorder"]),
                              env=env_of(None, "0")))
    if cfg["sim"]["enabled"] and "sim" in nodes:
        remap = () if cfg["copilot"]["enabled"] else ("/copilot/target:=/decoder/midpoint",)
        specs.append(NodeSpec("sim", argv("mujoco_sim_node.mujoco_sim_node", NODE_NAMES["sim"], remap),
                              env=env_of(None, prio("sim"))))
    if cfg["copilot"]["enabled"] and "copilot" in nodes:
        # robot: the copilot's sensor stream is the simulated robot's touch, on the same channels and clock
        remap = ("sensors/grasp:=robot/touch",) if cfg["copilot"]["sensors"] == "robot" else ()
        specs.append(NodeSpec("copilot", argv("copilot_node.copilot_node", NODE_NAMES["copilot"], remap),
                              env=env_of(None, prio("copilot"))))
    if "decoder" in nodes:
        specs.append(NodeSpec("decoder", argv("decoder_node.decoder_node", NODE_NAMES["decoder"]),
                              env=env_of(None, prio("decoder"))))
    if "source" in nodes:
        module = ("eeg_source_node.replay_node" if cfg["source"]["kind"] in REPLAY_KINDS
                  else "eeg_source_node.lsl_source_node")
        specs.append(NodeSpec("source", argv(module, NODE_NAMES["source"]), env=env_of(source_env, prio("source")),
                              finishes=cfg["source"]["kind"] in REPLAY_KINDS))
    return specs


def expected_windows_in_segments(segments, window: int, step: int) -> int:
    """Windows the decoder can cut from contiguous stretches [(first_sample, end_sample), ...] of the stream.

    The schedule is absolute (a window ends at every sample index `last` with (last + 1) % step == 0) and
    a gap resets the buffers, so each stretch holds the windows that lie wholly inside it.
    """
    total = 0
    for first, end in segments:
        lo = int(first) + window - 1            # the earliest last sample of a window inside the stretch
        hi = int(end) - 1                       # the latest
        if hi < lo:
            continue
        # last sample indices k with (k + 1) % step == 0 in [lo, hi]
        total += (hi + 1) // step - lo // step
    return total


def expected_window_count(n_samples: int, window: int, step: int) -> int:
    """Scheduled windows (the decoder's schedule, bci_data.windows) over a contiguous stream of n_samples."""
    from bci_data.windows import scheduled_window_count

    return scheduled_window_count(n_samples, window=window, step=step)


def sensor_topic_of(cfg: dict) -> str | None:
    """The topic the copilot's state machine takes its sensors from (copilot.sensors), or None (none)."""
    mode = cfg["copilot"].get("sensors", "none")
    if not cfg["copilot"]["enabled"] or mode == "none":
        return None
    return "/robot/touch" if mode == "robot" else "/sensors/grasp"


def readiness(cfg: dict) -> tuple[set, dict]:
    """The nodes of the whole graph, and each topic's subscriber nodes, that must be up before it starts."""
    want_nodes = {NODE_NAMES[n] for n in graph_nodes(cfg)}
    want_subs = {"/eeg/raw": {NODE_NAMES["decoder"], "pipeline_monitor"}}
    if cfg["copilot"]["enabled"]:
        want_subs["/eeg/raw"].add(NODE_NAMES["copilot"])
        want_subs["/decoder/hand"] = {NODE_NAMES["copilot"], "pipeline_monitor"}
        want_subs["/copilot/verdict"] = {"pipeline_monitor"}  # the run's verdict counts are the monitor's
        sensor_topic = sensor_topic_of(cfg)
        if sensor_topic:
            want_subs[sensor_topic] = {NODE_NAMES["copilot"]}
    if cfg["sim"]["enabled"]:
        want_subs["/copilot/target" if cfg["copilot"]["enabled"] else "/decoder/midpoint"] = {NODE_NAMES["sim"]}
    # the recorder and the live view subscribe to a topic once they have seen it published; the run starts
    # only when they have every topic of the data path, so the recording's counts are the monitor's (the
    # first verdict came before the recorder had found /copilot/verdict) and the view misses nothing
    watchers = [NODE_NAMES[n] for n, on in (("recorder", bool(cfg.get("record"))),
                                            ("live_view", live_view_enabled(cfg))) if on]
    for node in graph_nodes(cfg):
        topics = _recorded_topics(node)
        if node == "source" and cfg["source"]["kind"] != "replay":
            topics = {"/eeg/raw"}  # a live source or a lab's file publishes the streams it has
        for topic in topics:
            for watcher in watchers:
                want_subs.setdefault(topic, set()).add(watcher)
    return want_nodes, want_subs


def _recorded_topics(node: str) -> set[str]:
    """`node`'s data-path topics as the graph names them (RECORDED_ROLES)."""
    from bci_common.graph import TOPICS

    return {"/" + TOPICS[r] for r in RECORDED_ROLES.get(node, ())}
