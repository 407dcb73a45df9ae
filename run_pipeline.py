#!/usr/bin/env python3
"""Bring up the whole decoding graph, run it over a few lifts, and report how it went.

    python run_pipeline.py                       # the embedded stand-in, default models, 3 lifts at 1x
    python run_pipeline.py --emg --speed 5       # EEG+EMG decoder, replay five times faster
    python run_pipeline.py --data-folder /data/WAY-EEG-GAL --participant 4 --series 2 --lifts 1-5
    python run_pipeline.py --source lsl          # a live amplifier over Lab Streaming Layer
    python run_pipeline.py --source file --recording session.xdf --channel-map map.yaml   # a lab's own file
    python run_pipeline.py --foxglove            # watch it live in Foxglove: ws://127.0.0.1:8765
    python run_pipeline.py --record run.mcap --render

Every node is a separate process (ROS 2 launch is not available here): the source (replay of WAY-EEG-GAL
or of a lab's own recording, or LSL), the decoder, the copilot and the simulator (and, with --foxglove, the
live view; with --record, the recorder), with parameters from config/pipeline.yaml and the command line.
The graph runs on its own ROS domain with discovery limited to this host unless told otherwise.

Exit codes: 0 the run completed; 2 bad arguments or configuration; 3 a node died (on_node_death: stop)
or the graph did not come up; 130 interrupted (Ctrl-C or SIGTERM), after an orderly shutdown.
"""
from __future__ import annotations

import argparse
import os
import math
import random
import re
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent
DEFAULT_CONFIG = ROOT / "config" / "pipeline.yaml"
EXIT_OK, EXIT_CONFIG, EXIT_NODE_FAILED, EXIT_INTERRUPTED = 0, 2, 3, 130
NODE_NAMES = dict(source="eeg_source", decoder="decoder", copilot="copilot", sim="mujoco_sim",
                  recorder="mcap_recorder", live_view="live_view")
#: the source kinds that replay a recording (the replay node): WAY-EEG-GAL, or a lab's own file
REPLAY_KINDS = ("replay", "file")


# ---- configuration ------------------------------------------------------------------------------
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
                   help="SCHED_FIFO priority of the source, decoder, copilot and simulator at 1x and with a live "
                        "source (default 40; 0 = time-shared); refused without the right (root, or an rtprio "
                        "limit), said in the report, and the graph runs time-shared")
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


# ---- preparation: the embedded default ----------------------------------------------------------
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


def check_dataset(folder: Path, participant: int, series: list[int], lifts: list[int]) -> dict:
    """Read what the replay will read and refuse what it could not play, before the graph starts.

    Every MAT file of the selection is read in full (so a truncated or corrupt file is found now),
    and the participant, series and lifts must exist in the folder.

    Returns
    -------
    dict
        series -> number of lifts in it.

    Raises
    ------
    bci_data.dataset.DatasetError (a ValueError)
        Naming the file or the selection, what was found and what was expected.
    """
    from bci_data.dataset import DatasetError, WayEegGal

    ds = WayEegGal(folder)
    present = ds.participants()
    if participant not in present:
        raise DatasetError(folder, f"participant {participant}", f"not in the folder (participants present: "
                           f"{present or 'none'})", f"one of {present}" if present else
                           "a folder holding P1/ .. P12/ with WS_P*_S*.mat files")
    have = ds.series(participant)
    n_lifts = {}
    for s in series:
        if s not in have:
            raise DatasetError(folder, f"participant {participant} series {s}",
                               f"not in the folder (series present: {have})", f"one of series {have}")
        n_lifts[s] = len(ds.load_series(participant, s))
        try:
            hs_path = ds.hs_path(participant, s)
        except DatasetError:
            hs_path = None  # the replay of lifts needs no HS file
        if hs_path is not None:
            ds.load_hs(participant, s)
        missing = [k for k in lifts if not 1 <= k <= n_lifts[s]]
        if missing:
            raise DatasetError(folder, f"participant {participant} series {s} lifts",
                               f"lift(s) {missing} not in the series (it has lifts 1..{n_lifts[s]})",
                               f"lifts within 1-{n_lifts[s]}, e.g. --lifts 1-3")
    if lifts and list(lifts) != list(range(lifts[0], lifts[0] + len(lifts))):
        raise DatasetError(folder, "lifts", f"{lifts}: not consecutive and ascending",
                           "a contiguous span of the series (the replay streams it as recorded, each sample "
                           "once), e.g. --lifts 3-7")
    return n_lifts


def replayed_lifts(participant: int, lifts_in_series: dict, lifts: list[int]) -> list[str]:
    """The lifts a replay plays, as lift keys ('P1-S3-L1'): ``lifts`` of each series (all where empty)."""
    from bci_data.split import lift_key

    return [lift_key((participant, int(s), k)) for s, n in lifts_in_series.items()
            for k in (lifts or range(1, int(n) + 1)) if k <= int(n)]


def _existing_file(path: str, key: str) -> Path:
    p = Path(path).expanduser()
    if not p.is_file():
        raise FileNotFoundError(f"{key} {p} does not exist; expected a checkpoint file (.pt with its .json)")
    return p


def prepare(cfg: dict, log, nodes: list[str] | None = None) -> dict:
    """Resolve the data folder and the checkpoints the given nodes need (default: the whole graph),
    generating and training the defaults on first use, and check the replay's selection."""
    nodes = graph_nodes(cfg) if nodes is None else nodes
    prepared = {}
    # a given checkpoint that is not there is named before anything is generated or trained
    if {"decoder", "copilot"} & set(nodes) and cfg["decoder"]["checkpoint"]:
        prepared["decoder_checkpoint"] = str(_existing_file(cfg["decoder"]["checkpoint"], "decoder.checkpoint"))
    if cfg["copilot"]["enabled"] and "copilot" in nodes and cfg["copilot"]["checkpoint"]:
        prepared["copilot_checkpoint"] = str(_existing_file(cfg["copilot"]["checkpoint"], "copilot.checkpoint"))
    s = cfg["source"]
    if s["kind"] == "replay" and ({"source", "sim"} & set(nodes)):
        if s["data_folder"]:
            folder = Path(s["data_folder"]).expanduser()
            if not folder.is_dir():
                raise FileNotFoundError(f"source.data_folder {folder} is not a folder (expected one holding "
                                        f"P1..P12 as distributed)")
            prepared["data_folder"] = str(folder)
        else:
            from bci_data.standin import default_dataset

            log("preparing the embedded stand-in dataset")
            prepared["data_folder"] = str(default_dataset())
        if "source" in nodes:
            series = s["series"] if isinstance(s["series"], list) else [s["series"]]
            n_lifts = check_dataset(Path(prepared["data_folder"]), int(s["participant"]), [int(x) for x in series],
                                    [int(x) for x in s["lifts"]])
            prepared["replayed_lifts"] = replayed_lifts(int(s["participant"]), n_lifts, [int(x) for x in s["lifts"]])
    use_emg = bool(cfg["decoder"]["use_emg"])
    if {"decoder", "copilot"} & set(nodes):
        if not cfg["decoder"]["checkpoint"]:
            from bci_learning.default_models import ensure_default_decoder

            log(f"preparing the default {'EEG+EMG' if use_emg else 'EEG-only'} decoder")
            prepared["decoder_checkpoint"] = str(ensure_default_decoder(use_emg=use_emg))
    if s["kind"] == "file" and "source" in nodes:
        check_recording(cfg, prepared, log)
    if cfg["copilot"]["enabled"] and "copilot" in nodes:
        if not cfg["copilot"]["checkpoint"]:
            from copilot_node.default_models import ensure_default_copilot

            mode = cfg["copilot"]["sensors"]
            log(f"preparing the default copilot (sensor mode {mode})")
            prepared["copilot_checkpoint"] = str(ensure_default_copilot(use_emg=use_emg, sensor_mode=mode))
        _check_copilot_mode(prepared["copilot_checkpoint"], cfg["copilot"]["sensors"])
    if "decoder_checkpoint" in prepared and "source" in nodes:  # the report's timing baseline, fitted once
        _timing_baselines(prepared, log)
    return prepared


def _check_copilot_mode(checkpoint: str, sensor_mode: str) -> None:
    """Refuse, before anything starts, a copilot checkpoint of another sensor mode than copilot.sensors."""
    import json

    from copilot_node.copilot_checkpoint import copilot_meta_path
    from copilot_node.sensor_modes import LEGACY_SENSOR_MODE

    try:
        have = json.loads(copilot_meta_path(checkpoint).read_text()).get("sensor_mode", LEGACY_SENSOR_MODE)
    except (OSError, ValueError):
        return  # the copilot node names what is wrong with the file
    if have != sensor_mode:
        raise ValueError(f"copilot.checkpoint {checkpoint} was trained and calibrated for sensor mode {have!r}, but "
                         f"copilot.sensors is {sensor_mode!r}; use a copilot of mode {sensor_mode!r} (an empty "
                         f"copilot.checkpoint gives the default of each mode) or --set copilot.sensors={have}")


def check_recording(cfg: dict, prepared: dict, log) -> None:
    """Read the lab's recording in full as the replay will, with its channel map, and refuse it (a
    ValueError naming what is missing and what was expected) when its channels cannot fill the decoder's
    inputs, its rate is not the checkpoint's, or it is truncated or corrupt: before the graph starts. A
    recording without the copilot's sensors runs the copilot on EEG alone (copilot.sensors none)."""
    from eeg_source_node.recording_file import load_channel_map, read_recording_file

    s, d = cfg["source"], cfg["decoder"]
    if prepared.get("decoder_checkpoint"):
        from bci_learning.checkpoint import read_decoder_meta

        meta = read_decoder_meta(prepared["decoder_checkpoint"])
    else:  # the decoder runs on another host: the graph's contract
        from bci_data.dataset import EEG_CHANNELS, EEG_RATE_HZ, EMG_CHANNELS, EMG_RATE_HZ

        meta = dict(eeg_channels=list(EEG_CHANNELS), eeg_rate_hz=EEG_RATE_HZ, emg_channels=list(EMG_CHANNELS),
                    emg_rate_hz=EMG_RATE_HZ)
    rec = read_recording_file(Path(s["recording"]).expanduser(), load_channel_map(s["channel_map"] or None),
                              eeg_channels=meta["eeg_channels"], eeg_rate_hz=float(meta["eeg_rate_hz"]),
                              emg_channels=meta.get("emg_channels") or (), emg_rate_hz=meta.get("emg_rate_hz"),
                              need_emg=bool(d["use_emg"]))
    names = sorted({e.name for e in rec.events})
    log(f"recording {s['recording']}: {', '.join(rec.sources)}, EEG{' + EMG' if rec.emg is not None else ''}"
        f"{' + sensors' if rec.sensors is not None else ''}, {len(rec.events)} trial events ({', '.join(names)}), "
        f"no kinematics")
    prepared["recording"] = str(Path(s["recording"]).expanduser().resolve())
    if rec.sensors is None and cfg["copilot"]["enabled"] and cfg["copilot"]["sensors"] == "recorded":
        log("the recording has no grip/load force or object height: the copilot runs on EEG alone "
            "(copilot.sensors none)")
        cfg["copilot"]["sensors"] = "none"


# ---- the graph ----------------------------------------------------------------------------------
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
    prio = str(realtime_priority(cfg))

    def env_of(base: dict | None, priority: str) -> dict:
        env = dict(os.environ if base is None else base)
        env[REALTIME_ENV] = priority
        return env

    def argv(module, name, remaps=()):
        a = [py, "-m", module, "--ros-args", "-r", f"__node:={name}", "--params-file", str(params_file)]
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
                              env=env_of(None, prio)))
    if cfg["copilot"]["enabled"] and "copilot" in nodes:
        # robot: the copilot's sensor stream is the simulated robot's touch, on the same channels and clock
        remap = ("sensors/grasp:=robot/touch",) if cfg["copilot"]["sensors"] == "robot" else ()
        specs.append(NodeSpec("copilot", argv("copilot_node.copilot_node", NODE_NAMES["copilot"], remap),
                              env=env_of(None, prio)))
    if "decoder" in nodes:
        specs.append(NodeSpec("decoder", argv("decoder_node.decoder_node", NODE_NAMES["decoder"]),
                              env=env_of(None, prio)))
    if "source" in nodes:
        module = ("eeg_source_node.replay_node" if cfg["source"]["kind"] in REPLAY_KINDS
                  else "eeg_source_node.lsl_source_node")
        specs.append(NodeSpec("source", argv(module, NODE_NAMES["source"]), env=env_of(source_env, prio),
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


class Interrupt:
    """First SIGINT/SIGTERM: stop the graph in order. A second one: stop at once."""

    def __init__(self):
        self.event = threading.Event()
        self.count = 0
        self.signal_name = ""

    def install(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, _frame):
        self.count += 1
        self.signal_name = signal.Signals(signum).name
        self.event.set()
        if self.count > 1:
            raise KeyboardInterrupt


SOURCE_STATUS = "eeg_source_node"  # the source's /diagnostics status name starts with this (replay or lsl)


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


#: each node's data-path topics (bci_common.graph.TOPICS roles), which a recording must hold from the first
#: message (/clock and /diagnostics it records as it finds them)
RECORDED_ROLES = {"source": ("eeg", "emg", "kinematics", "sensors", "events"), "decoder": ("hand", "midpoint"),
                  "copilot": ("verdict", "target"), "sim": ("joint_states", "ee_pose")}


def _recorded_topics(node: str) -> set[str]:
    """`node`'s data-path topics as the graph names them (RECORDED_ROLES)."""
    from bci_common.graph import TOPICS

    return {"/" + TOPICS[r] for r in RECORDED_ROLES.get(node, ())}


MONITOR_NICENESS = 10


def _yield_cpu(niceness: int) -> None:
    """Raise the calling thread's niceness by `niceness` (Linux: a thread's own; threads it starts
    inherit it, the rest of the process keeps its own). Elsewhere, or where refused, nothing."""
    if niceness and hasattr(os, "setpriority") and sys.platform.startswith("linux"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                           os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) + niceness)
        except OSError:
            pass


def _start_monitor(niceness: int, record_dir: Path | None = None):
    """The monitor (its own rclpy context, its node, its executor spinning) from a thread that yields
    the CPU to the graph's nodes: that thread, and the DDS threads its participant starts, run at
    `niceness` more than this process (the nodes, started from the main thread, keep this process's).
    On a busy machine the monitor's bookkeeping of every message then waits rather than a node's hop (a
    message woke the monitor as often as the node it was for, on a 2-core machine between them the
    publisher's next step); the latencies it reports come from the times the messages carry, not from
    when it got them. Its per-window record goes to files in `record_dir` (pipeline.window_record).
    Returns (monitor, executor)."""
    import queue as queue_mod

    made: queue_mod.SimpleQueue = queue_mod.SimpleQueue()

    def body():
        try:
            import rclpy

            from bci_common.node import make_executor
            from pipeline.monitor import PipelineMonitor

            _yield_cpu(niceness)
            rclpy.init(args=["--ros-args", "--log-level", "warn"],
                       signal_handler_options=rclpy.SignalHandlerOptions.NO)
            monitor = PipelineMonitor(record_dir=record_dir)
            executor = make_executor()
            executor.add_node(monitor)
        except BaseException as e:
            made.put(e)
            return
        made.put((monitor, executor))
        executor.spin()

    threading.Thread(target=body, daemon=True, name="monitor").start()
    got = made.get()
    if isinstance(got, BaseException):
        raise got
    return got


def run(cfg: dict, prepared: dict, out_dir: Path, log, source_env: dict | None = None,
        preparation: dict | None = None) -> int:
    """Start this host's nodes; with the monitor, wait for the whole graph (on every host), start the
    source, supervise, and report (``preparation``: what pipeline.preparation said of its child).
    Returns the exit code."""
    from pipeline.processes import ProcessGroup, describe_exit
    from pipeline.report import build_report, format_report, write_artifacts

    out_dir.mkdir(parents=True, exist_ok=True)
    nodes = local_nodes(cfg)
    use_monitor = bool(cfg["run"]["monitor"])
    params = node_parameters(cfg, prepared, out_dir, nodes)
    params_file = out_dir / "parameters.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    (out_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    specs = node_specs(cfg, params_file, nodes, source_env)
    if not specs and not use_monitor:
        log("nothing to run on this host: no node selected and no monitor")
        return EXIT_CONFIG

    interrupt = Interrupt()
    interrupt.install()
    log_file = open(out_dir / "graph.log", "w")
    group = ProcessGroup(log_file=log_file, self_name="monitor" if use_monitor else "runner")
    monitor = executor = None
    cpu_latency = None  # --low-latency: a PM QoS request held while the graph runs
    scheduling = None  # how the nodes were scheduled, read once they are up
    if cfg["run"]["cpu_wakeup_latency_us"] >= 0:
        from pipeline.cpu_latency import CpuWakeupLatency

        cpu_latency = CpuWakeupLatency(cfg["run"]["cpu_wakeup_latency_us"])
        if not cpu_latency.acquire():
            log(f"CPU wake-up latency {cpu_latency.description}")
    if use_monitor:
        monitor, executor = _start_monitor(MONITOR_NICENESS, out_dir / "record")

    failures: list[str] = []
    exit_code = EXIT_OK
    t0 = time.monotonic()
    try:
        for spec in specs:
            group.start(spec)
        if monitor is None:
            log(f"started {', '.join(nodes)} on this host; the host that runs the monitor starts the graph "
                f"and reports")
            exit_code = _supervise(cfg, group, None, interrupt, failures, log)
        else:
            exit_code = _bring_up(cfg, group, monitor, interrupt, failures, log, t0)
            if exit_code == EXIT_OK:
                scheduling = scheduling_summary(cfg, group)
            if exit_code == EXIT_OK and not interrupt.event.is_set():
                exit_code = _supervise(cfg, group, monitor, interrupt, failures, log)
    except KeyboardInterrupt:
        exit_code = EXIT_INTERRUPTED
    finally:
        if monitor is not None and _alive(group, "source"):  # interrupted: a live source ends cleanly too
            _stop_live_source(cfg, monitor, log)
        order = [s.name for s in reversed(specs) if s.name != "recorder"] + ["recorder"]
        order = ["source"] + [n for n in order if n != "source"]
        codes = group.stop(order, timeout_s=float(cfg["run"]["shutdown_timeout_s"]))
        rec = None
        integrity = None
        if monitor is not None:
            import rclpy

            executor.shutdown(timeout_sec=1.0)
            rec = monitor.snapshot()
            integrity = (monitor.refusals(), list(monitor.recoveries))
            monitor.destroy_node()
            rclpy.try_shutdown()
        if cpu_latency is not None:
            cpu_latency.release()
        log_file.close()
    if interrupt.event.is_set():
        exit_code = EXIT_INTERRUPTED
        failures.append(f"interrupted by {interrupt.signal_name}: graph stopped in order")

    if rec is None:
        from pipeline.monitor import Recording

        rec = Recording()
    from bci_learning.checkpoint_meta import read_decoder_meta

    expected = None
    if prepared.get("decoder_checkpoint") and rec.eeg_samples:  # a host without the decoder expects none
        dmeta = read_decoder_meta(prepared["decoder_checkpoint"])  # the window and step the decoder cuts
        window, step = int(dmeta["window"]), int(cfg["decoder"]["step"]) or int(dmeta["step"])
        expected = expected_windows_in_segments(rec.eeg_segments, window, step)
    rep = build_report(rec, config=dict(cfg, prepared=prepared), exit_codes={k: describe_exit(v) for k, v in codes.items()},
                       node_failures=failures, wall_s=time.monotonic() - t0, expected_windows=expected,
                       hold_start_mid_m=_training_mean_midpoint(prepared), timing=_timing_baselines(prepared, log))
    if integrity is not None:  # what each subscriber refused, who else published, what was sent again
        from pipeline.integrity import integrity_section

        speed = float(cfg["source"].get("speed", 1.0)) if cfg["source"]["kind"] in REPLAY_KINDS else 1.0
        rep["stream_integrity"] = integrity_section(rec, integrity[0], integrity[1], wall_s=rep["wall_time_s"],
                                                    speed=speed)
    rep["split"] = _split_of_run(cfg, prepared)
    rep["exit_code"] = exit_code
    rep["resources"] = group.resource_summary()
    rep["peak_rss"] = group.peak_rss_summary(preparation)
    rep["hosts"] = dict(nodes_here=nodes, monitor_here=use_monitor, discovery=cfg["ros"].get("discovery", ""))
    if cpu_latency is not None:  # asked for: held, or why not
        rep["hosts"]["cpu_wakeup_latency"] = cpu_latency.description
    if scheduling is not None:
        rep["scheduling"] = scheduling
    write_artifacts(rep, rec, out_dir)
    if monitor is None:
        print(f"[pipeline] nodes {', '.join(nodes)} ran here; exit codes: "
              + ", ".join(f"{k} {describe_exit(v)}" for k, v in codes.items())
              + "; the host that runs the monitor has the run's report", flush=True)
    else:
        print(format_report(rep), flush=True)
    print(f"artifacts in {out_dir}", flush=True)
    return exit_code


def _timing_baselines(prepared: dict, log):
    """The timing baselines of the decoder's own training lifts (fitted once, cached beside its checkpoint),
    or None where its training data cannot be read here (a checkpoint trained elsewhere)."""
    if not prepared.get("decoder_checkpoint"):
        return None
    from bci_learning.checkpoint_meta import read_decoder_meta
    from bci_learning.timing_baselines import timing_baselines_for_decoder

    ckpt = Path(prepared["decoder_checkpoint"])
    try:
        return timing_baselines_for_decoder(read_decoder_meta(ckpt), cache_path=ckpt.with_suffix(".timing.npz"))
    except (OSError, ValueError, KeyError) as e:
        log(f"no cue-locked template beside the decoded points: the decoder's training lifts cannot be read ({e})")
        return None


def _training_mean_midpoint(prepared: dict):
    """The decoder's training-mean midpoint (m), where the executed trajectory starts; None without a decoder."""
    if not prepared.get("decoder_checkpoint"):
        return None
    import numpy as np

    from bci_learning.checkpoint_meta import read_decoder_meta
    from bci_learning.metrics import midpoint

    mean = (read_decoder_meta(prepared["decoder_checkpoint"]).get("normalisation") or {}).get("target_mean_m")
    return None if mean is None else midpoint(np.asarray(mean, float)[None])[0].tolist()


def _split_of_run(cfg: dict, prepared: dict) -> dict | None:
    """Which part of the decoder's (and the copilot's) split each replayed lift is (pipeline.report)."""
    from pipeline.report import split_membership

    if not prepared.get("decoder_checkpoint") or cfg["source"]["kind"] != "replay":
        return None
    import json

    from bci_data.checkpoint_files import meta_path
    from bci_learning.checkpoint_meta import read_decoder_meta

    cop_meta = None
    if cfg["copilot"]["enabled"] and prepared.get("copilot_checkpoint"):
        cop_meta = json.loads(meta_path(prepared["copilot_checkpoint"]).read_text())
    return split_membership(prepared.get("replayed_lifts") or [], read_decoder_meta(prepared["decoder_checkpoint"]),
                            cop_meta, data_folder=prepared.get("data_folder"))


def _bring_up(cfg, group, monitor, interrupt, failures, log, t0) -> int:
    """Wait until every node of the graph (here and on other hosts) is up and its subscriptions are
    matched, then start the source. Returns EXIT_OK, or EXIT_NODE_FAILED with the reason in failures."""
    from pipeline.processes import describe_exit

    want_nodes, want_subs = readiness(cfg)

    seen_since = []  # when the graph view was first complete

    touch = "/robot/touch" if sensor_topic_of(cfg) == "/robot/touch" else None
    touch_warned = []

    def graph_ready():
        names = monitor.node_names()
        if not want_nodes <= names:
            return False
        if touch and monitor.count_publishers(touch) == 0:
            if not touch_warned and time.monotonic() - t0 > 10.0:
                touch_warned.append(True)
                log(f"copilot.sensors is robot: waiting for a publisher of {touch} (the simulator's touch of the "
                    f"robot: grip_force_n, load_force_n, object_height_m on the EEG sample clock)")
            return False
        if not all(n <= monitor.subscriber_nodes(t) for t, n in want_subs.items()):
            return False
        if not seen_since:
            seen_since.append(time.monotonic())
        # what the graph shows is each node's announcement; the publishers' own matches come next, and
        # a message sent before them is lost to that subscriber: wait for what the nodes report (a
        # publisher of a user's own that reports no matches is not waited for after REPORT_GRACE_S)
        return not _unmatched_endpoints(monitor, want_subs,
                                        require_reports=time.monotonic() - seen_since[0] < REPORT_GRACE_S)

    def dead():
        return [p for p in group.dead() if not p.spec.finishes or p.poll() != 0]

    timeout_s = float(cfg["run"]["startup_timeout_s"])
    deadline = time.monotonic() + timeout_s
    said_waiting = False
    while not graph_ready() and not dead() and time.monotonic() < deadline and not interrupt.event.is_set():
        if not said_waiting and time.monotonic() - t0 > 15.0 and want_nodes <= monitor.node_names():
            from pipeline.bringup import waiting_lines

            said_waiting = True  # every node is up, yet the graph is not: say on the console what it waits for
            for line in waiting_lines(monitor, want_subs, NODE_NAMES):
                log(f"graph not up yet: {line}")
        time.sleep(0.1)
    if interrupt.event.is_set():
        return EXIT_INTERRUPTED
    if dead() or not graph_ready():
        for p in dead():
            failures.append(f"{p.spec.name} died during start-up ({describe_exit(p.poll())}): "
                            + " | ".join(p.log_tail[-3:]))
        if not dead():
            missing = want_nodes - monitor.node_names()
            unmatched = {t: sorted(n - monitor.subscriber_nodes(t)) for t, n in want_subs.items()
                         if not n <= monitor.subscriber_nodes(t)}
            unmatched.update({t: [f"publisher and subscribers not matched ({why})"]
                              for t, why in _unmatched_endpoints(monitor, want_subs).items() if t not in unmatched})
            if touch and monitor.count_publishers(touch) == 0:
                failures.append(f"copilot.sensors is robot, but nothing published {touch} within {timeout_s:g} s: "
                                f"the simulator must publish the robot's touch there (grip_force_n, load_force_n, "
                                f"object_height_m on the EEG sample clock); a simulator without it cannot drive "
                                f"this mode (use copilot.sensors none or recorded)")
            here = set(local_nodes(cfg))
            remote = sorted(NODE_NAMES[n] for n in graph_nodes(cfg) if n not in here and NODE_NAMES[n] in missing)
            failures.append(f"graph did not come up within {timeout_s:g} s; missing nodes: {sorted(missing) or 'none'}"
                            + (f" (expected from other hosts: {remote}; are they running, on ROS_DOMAIN_ID "
                               f"{os.environ.get('ROS_DOMAIN_ID')}, with --network?)" if remote else "")
                            + f"; subscriptions not matched: {unmatched or 'none'}")
        for f in failures:  # on the console at once, not only in the report
            log(f"graph did not come up: {f}")
        return EXIT_NODE_FAILED
    log(f"graph up in {time.monotonic() - t0:.1f} s: {', '.join(sorted(want_nodes))}")
    if not _start_source(monitor, log, deadline=time.monotonic() + timeout_s, interrupt=interrupt):
        failures.append(f"the source did not take ~/start within {timeout_s:g} s")
        return EXIT_NODE_FAILED
    return EXIT_OK


def _start_source(monitor, log, deadline: float, interrupt=None) -> bool:
    """Call the source's ~/start once it says it waits for it: its publishers have matched the graph's
    subscribers, so nothing it sends first is lost (a source of a user's own that publishes no such
    state is started once its service is there)."""
    quiet_since = time.monotonic()
    while time.monotonic() < deadline and not (interrupt is not None and interrupt.event.is_set()):
        state = monitor.diagnostics_value(SOURCE_STATUS, "state")
        if state == "waiting for ~/start" or (state is None and time.monotonic() - quiet_since > 5.0):
            ok = _call_trigger(monitor, f"/{NODE_NAMES['source']}/start", log,
                               timeout_s=max(1.0, min(10.0, deadline - time.monotonic())))
            if ok:
                monitor.forget_diagnostics(SOURCE_STATUS)  # its next status says it streams
            return ok
        if state in ("streaming", "acquiring", "paused"):
            return True
        time.sleep(0.05)
    return False


#: each node's /diagnostics status name (its start); the source's is SOURCE_STATUS
NODE_STATUS = {"decoder": "decoder_node", "copilot": "copilot_node", "sim": "mujoco_sim_node"}


def _our_subscriptions(monitor, topic: str) -> int:
    """Subscriptions on `topic` of the graph's own nodes and the monitor (a user's extra subscriber, which
    may ask for a QoS that never matches, is not waited for)."""
    ours = set(NODE_NAMES.values()) | {"pipeline_monitor"}
    return sum(1 for i in monitor.get_subscriptions_info_by_topic(topic) if i.node_name in ours)


#: s after the graph view is complete that the start waits for a publisher to report its matches at all
#: (every node of the project reports them within its first diagnostics period, 1 s)
REPORT_GRACE_S = 5.0


def _unmatched_endpoints(monitor, topics, node: str | None = None,
                         require_reports: bool = True) -> dict[str, str]:
    """{topic: why} for the data-path topics whose endpoints have not matched each other yet, by what the
    nodes report on /diagnostics (bci_common.matching): every publisher's writer has matched every
    subscription of the graph's nodes on it, and every subscriber's reader a publisher. With `node`
    (a status name), only that node's own endpoints are looked at: its writers and its readers. With
    require_reports false, a topic whose publisher reports nothing is taken as matched."""
    from bci_common.matching import MATCHED_BY_KEY_PREFIX, parse_matched

    out = {}
    statuses = monitor.diagnostics_statuses()
    if node is not None:
        statuses = {n: v for n, v in statuses.items() if n.startswith(node)}
        if not statuses:
            return {"*": f"no /diagnostics from {node} yet"}
    for t in topics:
        writers = {n: m for n, m in monitor.publisher_matches(t).items() if n in statuses}
        if node is None and not writers and require_reports:
            out[t] = "its publisher has reported no matches yet"
            continue
        need = _our_subscriptions(monitor, t)
        short = {n: m[0] for n, m in writers.items() if m[0] < need}
        if short:
            out[t] = ", ".join(f"{n}'s writer has {c} of {need}" for n, c in sorted(short.items()))
            continue
        readers = {n: parse_matched(v, MATCHED_BY_KEY_PREFIX).get(t) for n, v in statuses.items()}
        if node is None:
            readers["the monitor"] = monitor.reader_matches(t)
        alone = sorted(n for n, m in readers.items() if m is not None and m[0] < 1)
        if alone:
            out[t] = f"{', '.join(alone)}'s reader has matched no publisher"
    return out


def _hold_replay(cfg, monitor, name: str, log):
    """Pause the replay while `name` restarts; returns what _restarted_node_back waits for."""
    from std_srvs.srv import SetBool

    _, want_subs = readiness(cfg)
    node = NODE_NAMES[name]
    old = {t: monitor.subscription_gids(t, node) for t, nodes in want_subs.items() if node in nodes}
    # the publishers' match totals now: each must count the restarted node's new subscription once more
    totals = {t: {n: m[1] for n, m in monitor.publisher_matches(t).items()} for t in old}
    # and the monitor's own readers of the node's topics: each must match the node's new writer
    own = {t: monitor.reader_matches(t) for t in _recorded_topics(name)}
    mine = {t: m[1] for t, m in own.items() if m is not None}
    from pipeline.recovery import read_windows

    windows = read_windows(monitor)  # for what it is sent again once back (pipeline.recovery)
    if name in NODE_STATUS:
        monitor.forget_diagnostics(NODE_STATUS[name])  # what it said before it died no longer holds
    client = monitor.create_client(SetBool, f"/{NODE_NAMES['source']}/pause")
    if client.wait_for_service(timeout_sec=2.0):
        fut = client.call_async(SetBool.Request(data=True))
        deadline = time.monotonic() + 5.0
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        log(f"replay paused while {name} restarts")
    monitor.destroy_client(client)
    return name, old, totals, mine, time.monotonic(), windows


def _restarted_node_back(monitor, held, timeout_s: float, log) -> bool:
    """True once the restarted node is back (then the replay resumes), or after timeout_s (the replay
    resumes anyway). Back: its new subscriptions are in the graph, the publishers on those topics have
    matched one more subscription than when it died (their writers deliver to it), its readers have
    matched them, and its own writers have matched the graph's subscribers."""
    name, old, totals, mine, since, windows = held
    node = NODE_NAMES[name]
    back = all(monitor.subscription_gids(t, node) - gids for t, gids in old.items())
    if back:
        now = {t: monitor.publisher_matches(t) for t in totals}
        back = all(n in now[t] and now[t][n][1] > tot for t in now for n, tot in totals[t].items()) and \
            all((monitor.reader_matches(t) or (0, 0))[1] > tot for t, tot in mine.items())
    if back and name in NODE_STATUS:
        back = not _unmatched_endpoints(monitor, set(old) | _recorded_topics(name), node=NODE_STATUS[name])
    if not back and time.monotonic() - since < timeout_s:
        return False
    if back:  # what it missed, from the source's (and the decoder's) history, before the source goes on
        from pipeline.recovery import resend_missed

        resend_missed(monitor, name, windows, NODE_NAMES["source"], NODE_NAMES["decoder"], log)
    _call_trigger(monitor, f"/{NODE_NAMES['source']}/resume", log)
    log(f"{name} is back after {time.monotonic() - since:.1f} s; replay resumed" if back else
        f"{name} not back after {timeout_s:g} s; replay resumed without it")
    return True


def _alive(group, name: str) -> bool:
    """Whether node `name` was started on this host and has not exited."""
    mp = group.procs.get(name)
    return mp is not None and mp.poll() is None


def _stop_live_source(cfg, monitor, log) -> None:
    """A live source (here or on another host) ends at a chunk every subscriber has acknowledged: its
    ~/stop stops the acquisition and waits for the acknowledgements, then the graph may stop it."""
    if cfg["source"]["kind"] == "lsl":
        _call_trigger(monitor, f"/{NODE_NAMES['source']}/stop", log, timeout_s=8.0,
                      missing="the source is stopped as it is")


def _call_trigger(node, service: str, log, timeout_s: float = 10.0,
                  missing: str = "the source starts on its own") -> bool:
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, service)
    if not client.wait_for_service(timeout_sec=timeout_s):
        log(f"service {service} not available; {missing}")
        return False
    fut = client.call_async(Trigger.Request())
    deadline = time.monotonic() + timeout_s
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    ok = fut.done() and fut.result() is not None and fut.result().success
    log(f"{service}: {fut.result().message if fut.done() and fut.result() else 'no answer'}")
    node.destroy_client(client)
    return bool(ok)


def _supervise(cfg, group, monitor, interrupt, failures, log) -> int:
    """Watch the running graph until the source has finished (here or on another host) and the graph
    drained, the run's duration is over, or a failure. Without a monitor, until this host's finishing
    node ends (or an interrupt)."""
    from pipeline.processes import describe_exit

    here = set(local_nodes(cfg))
    source_here = "source" in here
    duration_s = float(cfg["run"]["duration_s"])
    started = last_start = time.monotonic()
    source_done_at = None
    restart_pending_since = None
    held = None  # a node being restarted while the replay is paused: what _hold_replay returned
    last_counts, stable_since = None, time.monotonic()
    next_sample = 0.0
    lost: set[str] = set()  # non-essential nodes that ended
    while not interrupt.event.is_set():
        now = time.monotonic()
        if now >= next_sample:
            group.sample_resources()
            next_sample = now + 1.0
        for p in group.dead():
            if p.spec.finishes and p.poll() == 0:
                if source_done_at is None:
                    source_done_at = time.monotonic()
                    log(f"{p.spec.name} finished; draining the graph")
                continue
            if p.spec.name == "source" and source_done_at is not None:
                continue  # stopped at the end of the run's duration
            if not p.spec.essential:  # the live view: no part of the data path, the graph runs on
                if p.spec.name not in lost:
                    lost.add(p.spec.name)
                    log(f"{p.spec.name} ended ({describe_exit(p.poll())}: {' | '.join(p.log_tail[-2:])}); "
                        f"the graph runs on without it")
                continue
            why = " | ".join(p.log_tail[-3:]) or "no output"
            failures.append(f"{p.spec.name} ({NODE_NAMES[p.spec.name]}) died: {describe_exit(p.poll())}: {why}")
            if cfg["run"]["on_node_death"] == "restart" and p.restarts < int(cfg["run"]["max_restarts"]):
                log(f"{p.spec.name} died ({describe_exit(p.poll())}); restarting it "
                    f"({p.restarts + 1} of {cfg['run']['max_restarts']})")
                if p.spec.name != "source" and monitor is not None and source_here \
                        and cfg["source"]["kind"] in REPLAY_KINDS + ("lsl",) and source_done_at is None:
                    # hold the source until the restarted node is back and subscribed, then have it sent
                    # what it missed (pipeline.recovery); a live source's inlets keep what comes meanwhile
                    held = _hold_replay(cfg, monitor, p.spec.name, log)
                group.restart(p.spec.name)
                if p.spec.name == "source" and monitor is not None:
                    monitor.forget_diagnostics(SOURCE_STATUS)
                    restart_pending_since = time.monotonic()
            else:
                log(f"{p.spec.name} died ({describe_exit(p.poll())}); stopping the graph")
                return EXIT_NODE_FAILED
        if monitor is None:
            if source_done_at is not None:
                return EXIT_OK
            if duration_s > 0 and time.monotonic() - started > duration_s:
                log(f"duration of {duration_s:g} s reached")
                return EXIT_OK
            time.sleep(0.1)
            continue
        if held is not None and _restarted_node_back(monitor, held, float(cfg["run"]["startup_timeout_s"]), log):
            held = None
        state = monitor.diagnostics_value(SOURCE_STATUS, "state")
        if state == "waiting for ~/start" and time.monotonic() - last_start < 3.0:
            state = None  # a status sent just before the last ~/start
        if state == "waiting for ~/start" and source_done_at is None:
            # the source came back (restarted here or on its own host) and waits to be started again
            if restart_pending_since is None:
                restart_pending_since = time.monotonic()
                log("the source restarted; starting it again")
        if restart_pending_since is not None and state == "waiting for ~/start":
            if _start_source(monitor, log, deadline=time.monotonic() + 10.0, interrupt=interrupt):
                restart_pending_since = None
                last_start = time.monotonic()
        if not source_here and source_done_at is None and state in ("done", "stopped"):
            source_done_at = time.monotonic()
            log(f"the source (on another host) is {state}; draining the graph")
        if duration_s > 0 and source_done_at is None and time.monotonic() - started > duration_s:
            log(f"duration of {duration_s:g} s reached; stopping the source, then draining the graph")
            _stop_live_source(cfg, monitor, log)
            if source_here:
                group.stop(["source"], timeout_s=float(cfg["run"]["shutdown_timeout_s"]))
            source_done_at = time.monotonic()
        if source_done_at is not None:
            counts = monitor.counts()
            if counts != last_counts:
                last_counts, stable_since = counts, time.monotonic()
            quiet = time.monotonic() - stable_since
            # drained: nothing new for 1.5 s and every decoded point judged (the copilot's backlog may take
            # longer than 1.5 s between two batches on a loaded machine)
            judged = not cfg["copilot"]["enabled"] or counts["verdicts"] >= counts["hands"]
            timed_out = time.monotonic() - source_done_at > float(cfg["run"]["drain_timeout_s"])
            if (quiet > 1.5 and judged) or quiet > 5.0 or timed_out:
                if not (quiet > 1.5 and judged):  # a backlog left (or points lost to a restarted copilot)
                    _report_drain_timeout(cfg, group, counts, quiet, failures, log)
                if cfg["sim"]["enabled"]:
                    time.sleep(0.5)  # let the arm reach the last target's trajectory end
                return EXIT_OK
        time.sleep(0.1)
    return EXIT_INTERRUPTED


def _report_drain_timeout(cfg, group, counts: dict, quiet_s: float, failures: list, log) -> None:
    """The graph did not drain (nothing new for 5 s with a backlog left, or run.drain_timeout_s over): say
    what was still missing and have the nodes that were behind print their threads' stacks into graph.log
    (SIGUSR1, see bci_common.node)."""
    behind = []
    if cfg["copilot"]["enabled"] and counts["verdicts"] < counts["hands"]:
        behind.append(("copilot", f"{counts['hands'] - counts['verdicts']} of {counts['hands']} decoded points "
                                  "without a verdict"))
    what = "; ".join(w for _, w in behind) or "messages still arriving"
    log(f"the graph did not drain ({what}; nothing new for {quiet_s:.1f} s); stopping it")
    failures.append(f"graph not drained: {what}")
    for name, _ in behind:
        mp = group.procs.get(name)
        if mp is not None and mp.poll() is None and hasattr(signal, "SIGUSR1"):
            try:
                os.kill(mp.pid, signal.SIGUSR1)
                log(f"{name}: its threads' stacks are in graph.log")
            except OSError:
                pass
    time.sleep(0.5)  # the stack dump reaches the log before the node is stopped


def configure_discovery(cfg: dict, domain: int, out_dir: Path, log) -> dict | None:
    """Set this process's (and so every node's) ROS domain and discovery; returns the source's own
    environment where it differs (its Fast DDS profile), else None."""
    from pipeline.network import (PROFILE_ENV, apply_environment, describe_mode, discovery_environment,
                                  discovery_mode, loopback_profile_xml, parse_peers)

    os.environ["ROS_DOMAIN_ID"] = str(domain)
    peers = parse_peers(cfg["ros"]["peers"])
    mode = discovery_mode(not cfg["ros"]["localhost_only"], peers)
    cfg["ros"]["discovery"] = mode
    if mode != "localhost":
        apply_environment(discovery_environment(mode, peers))
        return None
    if os.environ.get(PROFILE_ENV):
        log(f"{PROFILE_ENV} is set ({os.environ[PROFILE_ENV]}): the nodes use that Fast DDS profile, and its "
            f"transports decide which interfaces they listen on")
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        return None
    profiles = out_dir / "fastdds"
    profiles.mkdir(parents=True, exist_ok=True)
    base = profiles / "loopback.xml"
    base.write_text(loopback_profile_xml())
    apply_environment(discovery_environment(mode, peers, base))
    source_env = None
    if cfg["source"]["kind"] in REPLAY_KINDS:
        # the replay keeps its own writer profile (fast heartbeats) beside the loopback transports
        from eeg_source_node.replay_node import _FASTDDS_PROFILE

        with_writer = profiles / "loopback_replay.xml"
        with_writer.write_text(loopback_profile_xml(_FASTDDS_PROFILE))
        source_env = dict(os.environ, **{PROFILE_ENV: str(with_writer)})
    log(f"discovery: {describe_mode(mode, peers)}")
    return source_env


def main(argv=None) -> int:
    args = build_arg_parser().parse_args(argv)

    def log(msg):
        print(f"[pipeline] {msg}", flush=True)

    try:
        cfg = load_config(args)
        domain = choose_domain_id(cfg["ros"]["domain_id"])
    except (KeyError, ValueError, FileNotFoundError, yaml.YAMLError) as e:
        print(f"run_pipeline.py: {e}", file=sys.stderr)
        return EXIT_CONFIG
    out_dir = Path(cfg["run"]["out_dir"])
    if not out_dir.is_absolute():
        out_dir = ROOT / out_dir
    try:
        from pipeline.agreement import check_agreement
        from pipeline.bringup import unpublished_inputs
        from pipeline.preparation import prepare_in_child

        check_agreement(cfg, local_nodes(cfg))  # checkpoints that disagree: refused before anything is trained
        problems = unpublished_inputs(cfg)  # a graph that could never come up: said at once
        if problems:
            raise ValueError("the graph cannot come up: " + "; ".join(problems))
        prepared, preparation = prepare_in_child(cfg, local_nodes(cfg))  # torch stays out of this process
    except (FileNotFoundError, ValueError) as e:
        print(f"run_pipeline.py: {e}", file=sys.stderr)
        return EXIT_CONFIG
    if args.prepare_only:
        log("prepared: " + ", ".join(f"{k} {v}" for k, v in prepared.items()))
        return EXIT_OK
    source_env = configure_discovery(cfg, domain, out_dir, log)
    log(f"ROS_DOMAIN_ID={domain}, discovery {cfg['ros']['discovery']}; nodes here: "
        f"{', '.join(local_nodes(cfg))}{' + monitor' if cfg['run']['monitor'] else ''}; artifacts in {out_dir}")
    return run(cfg, prepared, out_dir, log, source_env, preparation)


if __name__ == "__main__":
    sys.exit(main())
