"""The runner's command line and configuration: parsed, merged with config/pipeline.yaml, checked
before anything starts (a bad value is refused naming what was wrong and what was expected)."""
from __future__ import annotations

import argparse
import math
import os
import random
import re
import sys
import time
from pathlib import Path

import yaml


ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = ROOT / "config" / "pipeline.yaml"
EXIT_OK, EXIT_CONFIG, EXIT_NODE_FAILED, EXIT_INTERRUPTED = 0, 2, 3, 130
NODE_NAMES = dict(source="eeg_source", decoder="decoder", copilot="copilot", sim="mujoco_sim",
                  recorder="mcap_recorder", live_view="live_view")
#: the source kinds that replay a recording (the replay node): WAY-EEG-GAL, or a lab's own file
REPLAY_KINDS = ("replay", "file")
#: the graph's nodes as --nodes names them, in start order's reverse (the source starts last)
GRAPH_NODES = ("source", "decoder", "copilot", "sim", "recorder", "live_view")
_LIFT_PART = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")
LIFTS_EXAMPLE = "3-7 or all"


def parse_lifts(text: str) -> list[int]:
    """'1-3,7' -> [1, 2, 3, 7]; 'all' -> [] (every lift of the series).

    Raises ValueError saying what was wrong and what was expected: an empty entry or selection, a
    reversed range (3-1 selects no lift), a lift below 1, a non-numeric entry, a lift given twice.
    """
    text = str(text).strip()
    if text.lower() == "all":
        return []
    if not text:
        raise ValueError(f"--lifts is empty; expected lift numbers and ranges such as {LIFTS_EXAMPLE}")
    out: list[int] = []
    for part in text.split(","):
        m = _LIFT_PART.match(part)
        if not part.strip():
            raise ValueError(f"--lifts {text!r} has an empty entry; expected e.g. {LIFTS_EXAMPLE}")
        if m is None:
            raise ValueError(f"--lifts {text!r}: {part.strip()!r} is not a lift number or a range FIRST-LAST; "
                             f"expected e.g. {LIFTS_EXAMPLE}")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        if a > b:
            raise ValueError(f"--lifts {text!r}: the range {part.strip()!r} is reversed and selects no lift; "
                             f"expected FIRST-LAST with FIRST <= LAST, e.g. {b}-{a}")
        if a < 1:
            raise ValueError(f"--lifts {text!r}: lift {a} does not exist; lifts are numbered from 1")
        for k in range(a, b + 1):
            if k in out:
                raise ValueError(f"--lifts {text!r} names lift {k} twice; expected each lift once")
            out.append(k)
    return out


def parse_int_list(text: str, option: str, example: str) -> list[int]:
    """'1,2' -> [1, 2], each >= 1; ValueError naming the option otherwise."""
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if not part.isdigit() or int(part) < 1:
            raise ValueError(f"{option} {text!r}: {part!r} is not a whole number >= 1; expected e.g. {example}")
        out.append(int(part))
    return out


def parse_nodes(text: str) -> list[str]:
    """'decoder,copilot,sim' -> those names; 'all' -> every node of the graph."""
    text = str(text).strip()
    if text.lower() in ("all", ""):
        return list(GRAPH_NODES)
    names = [n.strip() for n in text.split(",")]
    bad = [n for n in names if n not in GRAPH_NODES]
    if bad:
        raise ValueError(f"--nodes {text!r}: unknown node(s) {bad}; expected a comma-separated subset of "
                         f"{', '.join(GRAPH_NODES)} (or all)")
    return names


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="YAML file of parameters")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter, e.g. --set decoder.step=25 (repeatable)")
    p.add_argument("--data-folder", help="WAY-EEG-GAL folder holding P1..P12 (default: the stand-in)")
    p.add_argument("--participant", type=str, help="participant number, e.g. 4")
    p.add_argument("--series", type=str, help="series, e.g. 1 or 1,2")
    p.add_argument("--lifts", type=str, help="lifts of the series, e.g. 1-3,7 or all")
    p.add_argument("--speed", type=str, help="replay speed factor (0 = as fast as possible)")
    p.add_argument("--source", choices=["replay", "lsl", "file"],
                   help="replay (WAY-EEG-GAL), lsl (a live amplifier) or file (a lab's own recording: --recording)")
    p.add_argument("--recording", metavar="PATH",
                   help="with --source file: an XDF file, or one MNE reads (EDF, BDF, BrainVision .vhdr, FIF)")
    p.add_argument("--channel-map", metavar="MAP.yaml",
                   help="with --source file: which of the file's channels feed the decoder's inputs, their units, "
                        "its events (eeg_source_node's README)")
    p.add_argument("--foxglove", action="store_true", default=None,
                   help="serve the running graph to Foxglove on a local WebSocket (config foxglove.*)")
    p.add_argument("--foxglove-port", type=str, metavar="PORT", help="the live view's port (default 8765)")
    emg = p.add_mutually_exclusive_group()
    emg.add_argument("--emg", dest="emg", action="store_true", default=None, help="decode EEG+EMG")
    emg.add_argument("--eeg-only", dest="emg", action="store_false", help="decode EEG alone (default)")
    cop = p.add_mutually_exclusive_group()
    cop.add_argument("--copilot", dest="copilot", action="store_true", default=None)
    cop.add_argument("--no-copilot", dest="copilot", action="store_false",
                     help="no copilot: the arm follows /decoder/midpoint")
    rend = p.add_mutually_exclusive_group()
    rend.add_argument("--render", dest="render", action="store_true", default=None,
                      help="render an MP4 clip and PNG stills")
    rend.add_argument("--headless", dest="render", action="store_false")
    p.add_argument("--no-sim", action="store_true", help="leave the simulator out")
    p.add_argument("--record", metavar="FILE.mcap", help="record every topic to an MCAP file")
    p.add_argument("--out", type=Path, help="folder for the run's artifacts")
    p.add_argument("--domain-id", type=str, help="ROS_DOMAIN_ID (default: a free one)")
    p.add_argument("--network", action="store_true",
                   help="discovery and DDS traffic beyond this host (multicast on the subnet); see README")
    p.add_argument("--peers", metavar="HOST[,HOST]",
                   help="with --network: discover these hosts by unicast instead of multicast")
    p.add_argument("--nodes", metavar="NODE[,NODE]",
                   help="start only these nodes here (of source, decoder, copilot, sim, recorder, live_view; default all): "
                        "the rest of the graph runs on other hosts")
    mon = p.add_mutually_exclusive_group()
    mon.add_argument("--monitor", dest="monitor", action="store_true", default=None,
                     help="run the monitor on this host: wait for the whole graph, start it, report (default)")
    mon.add_argument("--no-monitor", dest="monitor", action="store_false",
                     help="only run this host's nodes; the host that runs the monitor starts and reports")
    p.add_argument("--duration", type=str, metavar="S",
                   help="end the run after S seconds (a live source runs until then or Ctrl-C; 0 = no limit)")
    p.add_argument("--on-node-death", choices=["stop", "restart"])
    p.add_argument("--low-latency", action="store_true",
                   help="hold the CPUs out of their idle states while the graph runs (/dev/cpu_dma_latency at 0 us: "
                        "lower latency, the CPUs never idle; needs write access to the device, e.g. root)")
    p.add_argument("--realtime-priority", type=str, metavar="N",
                   help="SCHED_FIFO priority of the source at 1x and with a live source; the simulator, the "
                        "copilot and the decoder run 1, 2 and 3 above it (default 40; 0 = time-shared); refused "
                        "without the right (root, or an rtprio limit), said in the report, and the graph runs "
                        "time-shared")
    p.add_argument("--prepare-only", action="store_true",
                   help="generate the stand-in and train the default models, then exit")
    return p


def _set_path(cfg: dict, dotted: str, value):
    keys = dotted.split(".")
    d = cfg
    for k in keys[:-1]:
        if k not in d or not isinstance(d[k], dict):
            raise KeyError(f"unknown parameter {dotted!r}: no section {k!r}")
        d = d[k]
    if keys[-1] not in d and not (len(keys) > 1 and keys[-2] == "ros_params"):  # a node's own: any name
        raise KeyError(f"unknown parameter {dotted!r}; {'.'.join(keys[:-1]) or 'top level'} has "
                       f"{sorted(d)}")
    d[keys[-1]] = value


def _number(text, option: str, kind=float):
    """A command-line number, or a ValueError naming the option and what it expects."""
    try:
        value = kind(text)
    except (TypeError, ValueError):
        what = "a whole number" if kind is int else "a number"
        raise ValueError(f"{option} {text!r} is not {what}") from None
    if kind is float and not math.isfinite(value):
        raise ValueError(f"{option} {text!r} is not a finite number")
    return value


def _sensors_from_use_sensors(value, where: str) -> str:
    """The deprecated bool copilot.use_sensors as copilot.sensors (true: recorded, false: none), with a warning."""
    if not isinstance(value, bool):
        raise ValueError(f"{where}: copilot.use_sensors is deprecated and takes true or false, got {value!r}; "
                         f"use copilot.sensors (none, recorded or robot)")
    mode = "recorded" if value else "none"
    print(f"run_pipeline.py: warning: {where}: copilot.use_sensors is deprecated; it stands for "
          f"copilot.sensors={mode} (none: EEG only; recorded: the participant's recorded grasp; robot: the "
          f"robot's touch)", file=sys.stderr, flush=True)
    return mode


def load_config(args) -> dict:
    if not args.config.is_file():
        raise FileNotFoundError(f"configuration file {args.config} does not exist")
    cfg = yaml.safe_load(args.config.read_text()) or {}
    if "use_sensors" in (cfg.get("copilot") or {}):  # a configuration file of before copilot.sensors
        cfg["copilot"]["sensors"] = _sensors_from_use_sensors(cfg["copilot"].pop("use_sensors"),
                                                              f"copilot.use_sensors in {args.config}")
    for item in args.set:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. decoder.step=25")
        k, v = item.split("=", 1)
        if k.strip() == "copilot.use_sensors":  # the deprecated alias of copilot.sensors
            cfg["copilot"]["sensors"] = _sensors_from_use_sensors(yaml.safe_load(v), f"--set {item}")
            continue
        _set_path(cfg, k.strip(), yaml.safe_load(v))
    s = cfg["source"]
    if args.data_folder is not None:
        s["data_folder"] = args.data_folder
    if args.participant is not None:
        s["participant"] = _number(args.participant, "--participant", int)
    if args.series is not None:
        s["series"] = parse_int_list(args.series, "--series", "1 or 1,2")
    if args.lifts is not None:
        s["lifts"] = parse_lifts(args.lifts)
    if args.speed is not None:
        s["speed"] = _number(args.speed, "--speed")
    if args.source is not None:
        s["kind"] = args.source
    s.setdefault("recording", "")
    s.setdefault("channel_map", "")
    if args.recording is not None:
        s["recording"] = args.recording
    if args.channel_map is not None:
        s["channel_map"] = args.channel_map
    fox = cfg.setdefault("foxglove", {})
    fox.setdefault("enabled", False)
    fox.setdefault("port", 8765)
    fox.setdefault("host", "127.0.0.1")
    fox.setdefault("ros_params", {})
    if args.foxglove:
        fox["enabled"] = True
    if args.foxglove_port is not None:
        fox["port"] = _number(args.foxglove_port, "--foxglove-port", int)
    if args.emg is not None:
        cfg["decoder"]["use_emg"] = args.emg
    if args.copilot is not None:
        cfg["copilot"]["enabled"] = args.copilot
    if args.render is not None:
        cfg["sim"]["render"] = args.render
    if args.no_sim:
        cfg["sim"]["enabled"] = False
    if args.record is not None:
        cfg["record"] = args.record
    if args.out is not None:
        cfg["run"]["out_dir"] = str(args.out)
    if args.domain_id is not None:
        cfg["ros"]["domain_id"] = _number(args.domain_id, "--domain-id", int)
    cfg["ros"].setdefault("peers", [])
    cfg["run"].setdefault("nodes", "all")
    cfg["run"].setdefault("monitor", True)
    cfg["run"].setdefault("duration_s", 0)
    if args.peers is not None:
        if not args.network:
            raise ValueError("--peers needs --network: naming peers opens the graph to them")
        cfg["ros"]["peers"] = args.peers
    if args.network:
        cfg["ros"]["localhost_only"] = False
        cfg["foxglove"]["host"] = "0.0.0.0"  # the live view is reachable from the network too
    if args.nodes is not None:
        cfg["run"]["nodes"] = args.nodes
    if args.monitor is not None:
        cfg["run"]["monitor"] = args.monitor
    if args.duration is not None:
        cfg["run"]["duration_s"] = _number(args.duration, "--duration")
    if args.on_node_death is not None:
        cfg["run"]["on_node_death"] = args.on_node_death
    if args.low_latency:
        cfg["run"]["cpu_wakeup_latency_us"] = 0
    if args.realtime_priority is not None:
        cfg["run"]["realtime_priority"] = _number(args.realtime_priority, "--realtime-priority", int)
    check_config(cfg)
    return cfg


def node_declarations(key: str, source_kind: str = "replay") -> dict:
    """The parameters node `key` (source, decoder, copilot, sim) declares, as its module declares them
    (bci_common.parameters): names, types, ranges and choices. Imports neither torch nor rclpy's runtime."""
    if key == "source":
        if source_kind == "lsl":
            from eeg_source_node.lsl_source_node import parameters

            return parameters()
        from eeg_source_node.replay_node import _PARAMS as replay_params

        return replay_params
    if key == "decoder":
        from decoder_node.decoder_node import _PARAMS as decoder_params

        return decoder_params
    if key == "copilot":
        from copilot_node.node_parameters import PARAMS as copilot_params

        return copilot_params
    from mujoco_sim_node.mujoco_sim_node import PARAMS as sim_params

    return sim_params


def _node_parameter_problems(key: str, source_kind: str, values: dict) -> list[str]:
    """What is wrong with the node's own parameters a run gives it (`key`.ros_params): a name it does not
    have, a value outside its declared range or choices; each with what was expected."""
    from bci_common.parameters import check_value, parameter_specs

    specs = {spec.name: spec for spec in parameter_specs(node_declarations(key, source_kind))}
    problems = []
    for name, value in values.items():
        if name not in specs:
            problems.append(f"{key}.ros_params.{name}: the {key} node has no parameter {name!r}; its parameters: "
                            f"{', '.join(sorted(specs))}")
            continue
        try:
            check_value(specs[name], value)
        except ValueError as e:
            problems.append(f"{key}.ros_params.{name}: {e}")
    return problems


def check_config(cfg: dict) -> None:
    """Refuse a configuration the graph cannot run, before anything starts.

    Raises ValueError listing every value that is wrong, each with what was given and what is expected.
    """
    from pipeline.network import parse_peers

    problems = []

    def integer(v):
        return isinstance(v, int) and not isinstance(v, bool)

    def number(v):
        return (isinstance(v, (int, float)) and not isinstance(v, bool)) and math.isfinite(float(v))

    def need(ok: bool, key: str, value, expected: str):
        if not ok:
            problems.append(f"{key} is {value!r}; expected {expected}")

    s, d, c, r = cfg["source"], cfg["decoder"], cfg["copilot"], cfg["run"]
    need(s["kind"] in ("replay", "lsl", "file"), "source.kind", s["kind"], "'replay', 'lsl' or 'file'")
    need(s["kind"] != "file" or bool(s.get("recording")), "source.recording", s.get("recording"),
         "the path of the recording to replay with source.kind file (--recording PATH)")
    fox = cfg.setdefault("foxglove", {"enabled": False, "port": 8765, "host": "127.0.0.1", "ros_params": {}})
    need(isinstance(fox["enabled"], bool), "foxglove.enabled", fox["enabled"], "true or false")
    need(integer(fox["port"]) and 0 <= fox["port"] <= 65535, "foxglove.port", fox["port"],
         "a TCP port in 0..65535 (0 = any free one)")
    need(isinstance(fox.get("ros_params") or {}, dict), "foxglove.ros_params", fox.get("ros_params"),
         "a mapping of the live view's parameter names to values")
    need(integer(s["participant"]) and s["participant"] >= 1, "source.participant", s["participant"],
         "a participant number >= 1 (WAY-EEG-GAL has 1..12)")
    series = s["series"] if isinstance(s["series"], list) else [s["series"]]
    need(bool(series) and all(integer(x) and x >= 1 for x in series), "source.series", s["series"],
         "a non-empty list of series numbers >= 1, e.g. [1]")
    lifts = s["lifts"]
    need(isinstance(lifts, list) and all(integer(x) and x >= 1 for x in lifts), "source.lifts", lifts,
         "a list of lift numbers >= 1 ([] = all)")
    need(number(s["speed"]) and float(s["speed"]) >= 0, "source.speed", s["speed"],
         "a number >= 0 (1 = real time, 0 = as fast as reliable delivery allows)")
    need(number(s["chunk_ms"]) and 0 < float(s["chunk_ms"]) <= 1000, "source.chunk_ms", s["chunk_ms"],
         "ms in (0, 1000]")
    need(integer(s.get("repeat", 1)) and s.get("repeat", 1) >= 0, "source.repeat", s.get("repeat", 1),
         "a whole number of passes >= 0 (0 = loop)")
    need(integer(d["step"]) and d["step"] >= 1, "decoder.step", d["step"], "a whole number of samples >= 1")
    need(integer(d["threads"]) and d["threads"] >= 1, "decoder.threads", d["threads"], "a whole number >= 1")
    need(isinstance(d["use_emg"], bool), "decoder.use_emg", d["use_emg"], "true or false")
    need(cfg["sim"].get("clock", "auto") in ("auto", "replay", "wall"), "sim.clock", cfg["sim"].get("clock"),
         "auto (the replay's clock with the replay source, the wall clock with a live one), replay or wall")
    f = c["target_retained_fraction"]
    need(number(f) and 0 < float(f) <= 1, "copilot.target_retained_fraction", f, "a fraction in (0, 1]")
    from copilot_node.sensor_modes import SENSOR_MODES

    c.setdefault("sensors", "none")
    need(c["sensors"] in SENSOR_MODES, "copilot.sensors", c["sensors"],
         "none (EEG only), recorded (the participant's recorded grasp on /sensors/grasp) or robot (the "
         "simulated robot's touch on /robot/touch)")
    if c["enabled"] and c["sensors"] == "robot" and not cfg["sim"]["enabled"]:
        problems.append("copilot.sensors is 'robot' but sim.enabled is false; the robot's touch comes from the "
                        "simulator: expected sim.enabled true, or copilot.sensors none or recorded")
    need(r["on_node_death"] in ("stop", "restart"), "run.on_node_death", r["on_node_death"], "stop or restart")
    need(integer(r["max_restarts"]) and r["max_restarts"] >= 0, "run.max_restarts", r["max_restarts"],
         "a whole number >= 0")
    for key in ("startup_timeout_s", "drain_timeout_s", "shutdown_timeout_s"):
        need(number(r[key]) and float(r[key]) > 0, f"run.{key}", r[key], "seconds > 0")
    need(number(r["duration_s"]) and float(r["duration_s"]) >= 0, "run.duration_s", r["duration_s"],
         "seconds >= 0 (0 = until the source ends)")
    need(isinstance(r["monitor"], bool), "run.monitor", r["monitor"], "true or false")
    for key in ("source", "decoder", "copilot", "sim"):
        extra = cfg[key].get("ros_params") or {}
        need(isinstance(extra, dict), f"{key}.ros_params", extra, "a mapping of the node's parameter names to values")
        if isinstance(extra, dict) and extra:
            problems += _node_parameter_problems(key, s["kind"], extra)
    lat = r.setdefault("cpu_wakeup_latency_us", -1)
    need(integer(lat) and lat >= -1, "run.cpu_wakeup_latency_us", lat,
         "-1 (the CPUs' idle states left alone) or a wake-up latency in whole us >= 0 (0 = poll)")
    prio = r.setdefault("realtime_priority", 0)
    need(integer(prio) and 0 <= prio <= 99, "run.realtime_priority", prio,
         "a SCHED_FIFO priority in 1..99 for the nodes at 1x and with a live source, or 0 (time-shared)")
    dom = cfg["ros"]["domain_id"]
    need(dom in (None, "auto") or (integer(dom) and 0 <= dom <= 232), "ros.domain_id", dom,
         "auto or a ROS domain id in 0..232")
    if problems:
        raise ValueError("; ".join(problems))
    peers = parse_peers(cfg["ros"]["peers"])
    if peers and cfg["ros"]["localhost_only"]:
        raise ValueError("ros.peers is set but ros.localhost_only is true; use --network with --peers")
    nodes = parse_nodes(",".join(r["nodes"]) if isinstance(r["nodes"], list) else r["nodes"])
    disabled = {"copilot": not c["enabled"], "sim": not cfg["sim"]["enabled"], "recorder": not cfg.get("record"),
                "live_view": not live_view_enabled(cfg)}
    explicit = not (isinstance(r["nodes"], str) and r["nodes"].strip().lower() in ("all", ""))
    off = [n for n in nodes if disabled.get(n)]
    if explicit and off:
        raise ValueError(f"--nodes names {off}, which this configuration leaves out of the graph "
                         f"(--no-copilot, --no-sim, no --record, or no --foxglove); expected nodes of the graph")


def choose_domain_id(requested) -> int:
    if requested not in (None, "auto"):
        d = int(requested)
        if not 0 <= d <= 232:
            raise ValueError(f"ros.domain_id {d} is out of range 0..232")
        return d
    return random.Random(os.getpid() ^ time.time_ns()).randint(1, 101)


def live_view_enabled(cfg: dict) -> bool:
    """Whether the graph has the live view (foxglove.enabled, --foxglove)."""
    return bool((cfg.get("foxglove") or {}).get("enabled", False))


def graph_nodes(cfg: dict) -> list[str]:
    """The nodes of the whole graph this configuration describes (on whatever hosts they run)."""
    out = ["source", "decoder"]
    if cfg["copilot"]["enabled"]:
        out.append("copilot")
    if cfg["sim"]["enabled"]:
        out.append("sim")
    if cfg.get("record"):
        out.append("recorder")
    if live_view_enabled(cfg):
        out.append("live_view")
    return out


def local_nodes(cfg: dict) -> list[str]:
    """The nodes this host starts (--nodes), in the graph's order."""
    want = parse_nodes(",".join(cfg["run"]["nodes"]) if isinstance(cfg["run"]["nodes"], list)
                       else cfg["run"]["nodes"])
    return [n for n in graph_nodes(cfg) if n in want]
