#!/usr/bin/env python3
"""Bring up the whole decoding graph, run it over a few lifts, and report how it went.

    python run_pipeline.py                       # the embedded stand-in, default models, 3 lifts at 1x
    python run_pipeline.py --emg --speed 5       # EEG+EMG decoder, replay five times faster
    python run_pipeline.py --data-folder /data/WAY-EEG-GAL --participant 4 --series 2 --lifts 1-5
    python run_pipeline.py --source lsl          # a live amplifier over Lab Streaming Layer
    python run_pipeline.py --record run.mcap --render

Every node is a separate process (ROS 2 launch is not available here): the source (replay or LSL), the
decoder, the copilot and the simulator, with parameters from config/pipeline.yaml and the command line.
The graph runs on its own ROS domain with discovery limited to this host unless told otherwise.

Exit codes: 0 the run completed; 2 bad arguments or configuration; 3 a node died (on_node_death: stop)
or the graph did not come up; 130 interrupted (Ctrl-C or SIGTERM), after an orderly shutdown.
"""
from __future__ import annotations

import argparse
import copy
import os
import random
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
                  recorder="mcap_recorder")


# ---- configuration ------------------------------------------------------------------------------
def parse_lifts(text: str) -> list[int]:
    """'1-3,7' -> [1, 2, 3, 7]; '' or 'all' -> []."""
    if text in ("", "all"):
        return []
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-", 1)
            out.extend(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def build_arg_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="YAML file of parameters")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter, e.g. --set decoder.step=25 (repeatable)")
    p.add_argument("--data-folder", help="WAY-EEG-GAL folder holding P1..P12 (default: the stand-in)")
    p.add_argument("--participant", type=int)
    p.add_argument("--series", type=str, help="series, e.g. 1 or 1,2")
    p.add_argument("--lifts", type=str, help="lifts of the series, e.g. 1-3,7 or all")
    p.add_argument("--speed", type=float, help="replay speed factor (0 = as fast as possible)")
    p.add_argument("--source", choices=["replay", "lsl"])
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
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: a free one)")
    p.add_argument("--network", action="store_true", help="allow discovery beyond this host")
    p.add_argument("--on-node-death", choices=["stop", "restart"])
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
    if keys[-1] not in d:
        raise KeyError(f"unknown parameter {dotted!r}; {'.'.join(keys[:-1]) or 'top level'} has "
                       f"{sorted(d)}")
    d[keys[-1]] = value


def load_config(args) -> dict:
    if not args.config.is_file():
        raise FileNotFoundError(f"configuration file {args.config} does not exist")
    cfg = yaml.safe_load(args.config.read_text()) or {}
    for item in args.set:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. decoder.step=25")
        k, v = item.split("=", 1)
        _set_path(cfg, k.strip(), yaml.safe_load(v))
    s = cfg["source"]
    if args.data_folder is not None:
        s["data_folder"] = args.data_folder
    if args.participant is not None:
        s["participant"] = args.participant
    if args.series is not None:
        s["series"] = [int(x) for x in args.series.split(",")]
    if args.lifts is not None:
        s["lifts"] = parse_lifts(args.lifts)
    if args.speed is not None:
        s["speed"] = args.speed
    if args.source is not None:
        s["kind"] = args.source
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
        cfg["ros"]["domain_id"] = args.domain_id
    if args.network:
        cfg["ros"]["localhost_only"] = False
    if args.on_node_death is not None:
        cfg["run"]["on_node_death"] = args.on_node_death
    if s["kind"] not in ("replay", "lsl"):
        raise ValueError(f"source.kind is {s['kind']!r}; expected 'replay' or 'lsl'")
    if cfg["run"]["on_node_death"] not in ("stop", "restart"):
        raise ValueError(f"run.on_node_death is {cfg['run']['on_node_death']!r}; expected stop or restart")
    if float(s["speed"]) < 0:
        raise ValueError(f"source.speed is {s['speed']}; expected >= 0 (0 = as fast as possible)")
    return cfg


def choose_domain_id(requested) -> int:
    if requested not in (None, "auto"):
        d = int(requested)
        if not 0 <= d <= 232:
            raise ValueError(f"ros.domain_id {d} is out of range 0..232")
        return d
    return random.Random(os.getpid() ^ time.time_ns()).randint(1, 101)


# ---- preparation: the embedded default ----------------------------------------------------------
def prepare(cfg: dict, log) -> dict:
    """Resolve the data folder and the checkpoints, generating and training the defaults on first use."""
    prepared = {}
    s = cfg["source"]
    if s["kind"] == "replay":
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
    use_emg = bool(cfg["decoder"]["use_emg"])
    if cfg["decoder"]["checkpoint"]:
        prepared["decoder_checkpoint"] = str(Path(cfg["decoder"]["checkpoint"]).expanduser())
    else:
        from decoder_node.default_models import ensure_default_decoder

        log(f"preparing the default {'EEG+EMG' if use_emg else 'EEG-only'} decoder")
        prepared["decoder_checkpoint"] = str(ensure_default_decoder(use_emg=use_emg))
    if cfg["copilot"]["enabled"]:
        if cfg["copilot"]["checkpoint"]:
            prepared["copilot_checkpoint"] = str(Path(cfg["copilot"]["checkpoint"]).expanduser())
        else:
            from copilot_node.default_models import ensure_default_copilot

            log("preparing the default copilot")
            prepared["copilot_checkpoint"] = str(ensure_default_copilot(use_emg=use_emg))
    return prepared


# ---- the graph ----------------------------------------------------------------------------------
def node_parameters(cfg: dict, prepared: dict, out_dir: Path) -> dict:
    """ROS parameters of every node, in --params-file form (keyed by node name)."""
    s, d, c, m = cfg["source"], cfg["decoder"], cfg["copilot"], cfg["sim"]
    params = {}
    if s["kind"] == "replay":
        src = dict(data_folder=prepared["data_folder"], participant=int(s["participant"]),
                   series=[int(x) for x in s["series"]], speed=float(s["speed"]), chunk_ms=float(s["chunk_ms"]),
                   start_paused=True, exit_when_done=True, wait_for_subscribers=0)
        if s["lifts"]:
            src["lifts"] = [int(x) for x in s["lifts"]]
        params[NODE_NAMES["source"]] = src
    else:
        src = dict(eeg_stream_name=str(s["lsl_eeg_name"]), eeg_stream_type=str(s["lsl_eeg_type"]),
                   chunk_ms=float(s["chunk_ms"]), wait_for_subscribers=1)
        if s["lsl_emg_name"] or s["lsl_emg_type"]:
            src.update(emg_stream_name=str(s["lsl_emg_name"]), emg_stream_type=str(s["lsl_emg_type"]))
        params[NODE_NAMES["source"]] = src
    params[NODE_NAMES["decoder"]] = dict(checkpoint=prepared["decoder_checkpoint"], use_emg=bool(d["use_emg"]),
                                         step=int(d["step"]), threads=int(d["threads"]))
    if c["enabled"]:
        params[NODE_NAMES["copilot"]] = dict(checkpoint=prepared["copilot_checkpoint"],
                                             decoder_checkpoint=prepared["decoder_checkpoint"],
                                             target_retained_fraction=float(c["target_retained_fraction"]),
                                             use_sensors=bool(c["use_sensors"]))
    if m["enabled"]:
        sim = dict(render_path=str(out_dir / "clip.mp4") if m["render"] else "")
        if s["kind"] == "replay":
            # the workspace map is fitted on the replayed participant's recorded hand range
            sim.update(map_fit_dataset=prepared["data_folder"], map_fit_participant=int(s["participant"]))
        params[NODE_NAMES["sim"]] = sim
    if cfg.get("record"):
        params[NODE_NAMES["recorder"]] = dict(output=str(Path(cfg["record"]).expanduser().resolve()))
    return {name: {"ros__parameters": p} for name, p in params.items()}


def node_specs(cfg: dict, params_file: Path) -> list:
    from pipeline.processes import NodeSpec

    py = sys.executable

    def argv(module, name, remaps=()):
        a = [py, "-m", module, "--ros-args", "-r", f"__node:={name}", "--params-file", str(params_file)]
        for r in remaps:
            a += ["-r", r]
        return a

    specs = []
    if cfg.get("record"):
        specs.append(NodeSpec("recorder", argv("bci_tools.mcap_recorder_node", NODE_NAMES["recorder"])))
    if cfg["sim"]["enabled"]:
        remap = () if cfg["copilot"]["enabled"] else ("/copilot/target:=/decoder/midpoint",)
        specs.append(NodeSpec("sim", argv("mujoco_sim_node.mujoco_sim_node", NODE_NAMES["sim"], remap)))
    if cfg["copilot"]["enabled"]:
        specs.append(NodeSpec("copilot", argv("copilot_node.copilot_node", NODE_NAMES["copilot"])))
    specs.append(NodeSpec("decoder", argv("decoder_node.decoder_node", NODE_NAMES["decoder"])))
    module = "eeg_source_node.replay_node" if cfg["source"]["kind"] == "replay" else "eeg_source_node.lsl_source_node"
    specs.append(NodeSpec("source", argv(module, NODE_NAMES["source"]), finishes=cfg["source"]["kind"] == "replay"))
    return specs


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


def run(cfg: dict, prepared: dict, out_dir: Path, log) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from pipeline.monitor import PipelineMonitor, spin_until
    from pipeline.processes import ProcessGroup, describe_exit
    from pipeline.report import build_report, format_report, write_artifacts

    out_dir.mkdir(parents=True, exist_ok=True)
    params = node_parameters(cfg, prepared, out_dir)
    params_file = out_dir / "parameters.yaml"
    params_file.write_text(yaml.safe_dump(params, sort_keys=False))
    (out_dir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    specs = node_specs(cfg, params_file)

    interrupt = Interrupt()
    interrupt.install()
    log_file = open(out_dir / "graph.log", "w")
    group = ProcessGroup(log_file=log_file)
    rclpy.init(args=["--ros-args", "--log-level", "warn"], signal_handler_options=rclpy.SignalHandlerOptions.NO)
    monitor = PipelineMonitor()
    executor = SingleThreadedExecutor()
    executor.add_node(monitor)
    spinner = threading.Thread(target=executor.spin, daemon=True, name="monitor-spin")
    spinner.start()

    failures: list[str] = []
    exit_code = EXIT_OK
    t0 = time.monotonic()
    try:
        for spec in specs:
            group.start(spec)
        # ---- wait until every node is up and discovered ------------------------------------------
        want_nodes = {NODE_NAMES[s.name] for s in specs}
        want_subs = {"/eeg/raw": {NODE_NAMES["decoder"], "pipeline_monitor"}}
        if cfg["copilot"]["enabled"]:
            want_subs["/eeg/raw"].add(NODE_NAMES["copilot"])
            want_subs["/decoder/hand"] = {NODE_NAMES["copilot"]}
            if cfg["copilot"]["use_sensors"]:
                want_subs["/sensors/grasp"] = {NODE_NAMES["copilot"]}
        if cfg["sim"]["enabled"]:
            want_subs["/copilot/target" if cfg["copilot"]["enabled"] else "/decoder/midpoint"] = {NODE_NAMES["sim"]}
        if cfg.get("record"):
            for topic in ("/eeg/raw", "/decoder/hand"):
                want_subs.setdefault(topic, set()).add(NODE_NAMES["recorder"])

        def graph_ready():
            if group.dead():
                return True
            names = monitor.node_names()
            if not want_nodes <= names:
                return False
            return all(nodes <= monitor.subscriber_nodes(t) for t, nodes in want_subs.items())

        deadline = time.monotonic() + float(cfg["run"]["startup_timeout_s"])
        while not graph_ready() and time.monotonic() < deadline and not interrupt.event.is_set():
            time.sleep(0.1)
        dead = [p for p in group.dead() if not p.spec.finishes or p.poll() != 0]
        if dead or not graph_ready():
            for p in dead:
                failures.append(f"{p.spec.name} died during start-up ({describe_exit(p.poll())}): "
                                + " | ".join(p.log_tail[-3:]))
            if not dead:
                missing = want_nodes - monitor.node_names()
                failures.append(f"graph did not come up within {cfg['run']['startup_timeout_s']} s; "
                                f"missing nodes: {sorted(missing) or 'none'}; subscriptions not matched")
            exit_code = EXIT_NODE_FAILED
        elif not interrupt.event.is_set():
            time.sleep(0.5)  # the publishers' side of the matches settles
            log(f"graph up in {time.monotonic() - t0:.1f} s: {', '.join(sorted(want_nodes))}")
            if cfg["source"]["kind"] == "replay":
                _call_trigger(monitor, f"/{NODE_NAMES['source']}/start", log)
            exit_code = _supervise(cfg, group, monitor, interrupt, failures, log)
    except KeyboardInterrupt:
        exit_code = EXIT_INTERRUPTED
    finally:
        order = [s.name for s in reversed(specs) if s.name != "recorder"] + ["recorder"]
        order = ["source"] + [n for n in order if n != "source"]
        codes = group.stop(order, timeout_s=float(cfg["run"]["shutdown_timeout_s"]))
        executor.shutdown(timeout_sec=1.0)
        rec = monitor.snapshot()
        monitor.destroy_node()
        rclpy.try_shutdown()
        log_file.close()
    if interrupt.event.is_set():
        exit_code = EXIT_INTERRUPTED
        failures.append(f"interrupted by {interrupt.signal_name}: graph stopped in order")

    from decoder_node.checkpoint import read_decoder_meta

    dmeta = read_decoder_meta(prepared["decoder_checkpoint"])  # the window and step the decoder cuts
    window, step = int(dmeta["window"]), int(cfg["decoder"]["step"]) or int(dmeta["step"])
    expected = expected_window_count(rec.eeg_samples, window, step) if rec.eeg_samples else None
    rep = build_report(rec, config=dict(cfg, prepared=prepared), exit_codes={k: describe_exit(v) for k, v in codes.items()},
                       node_failures=failures, wall_s=time.monotonic() - t0, expected_windows=expected)
    rep["exit_code"] = exit_code
    rep["resources"] = group.resource_summary()
    write_artifacts(rep, rec, out_dir)
    print(format_report(rep), flush=True)
    print(f"artifacts in {out_dir}", flush=True)
    return exit_code


def _call_trigger(node, service: str, log, timeout_s: float = 10.0) -> bool:
    from std_srvs.srv import Trigger

    client = node.create_client(Trigger, service)
    if not client.wait_for_service(timeout_sec=timeout_s):
        log(f"service {service} not available; the source starts on its own")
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
    """Watch the running graph until the source has finished and the graph drained, or a failure."""
    from pipeline.processes import describe_exit

    source_done_at = None
    last_counts, stable_since = None, time.monotonic()
    next_sample = 0.0
    while not interrupt.event.is_set():
        if time.monotonic() >= next_sample:
            group.sample_resources()
            next_sample = time.monotonic() + 1.0
        for p in group.dead():
            if p.spec.finishes and p.poll() == 0:
                if source_done_at is None:
                    source_done_at = time.monotonic()
                    log(f"{p.spec.name} finished; draining the graph")
                continue
            why = " | ".join(p.log_tail[-3:]) or "no output"
            failures.append(f"{p.spec.name} ({NODE_NAMES[p.spec.name]}) died: {describe_exit(p.poll())}: {why}")
            if cfg["run"]["on_node_death"] == "restart" and p.restarts < int(cfg["run"]["max_restarts"]):
                log(f"{p.spec.name} died ({describe_exit(p.poll())}); restarting it "
                    f"({p.restarts + 1} of {cfg['run']['max_restarts']})")
                group.restart(p.spec.name)
            else:
                log(f"{p.spec.name} died ({describe_exit(p.poll())}); stopping the graph")
                return EXIT_NODE_FAILED
        if source_done_at is not None:
            counts = monitor.counts()
            if counts != last_counts:
                last_counts, stable_since = counts, time.monotonic()
            quiet = time.monotonic() - stable_since
            if quiet > 1.5 or time.monotonic() - source_done_at > float(cfg["run"]["drain_timeout_s"]):
                if cfg["sim"]["enabled"]:
                    time.sleep(0.5)  # let the arm reach the last target's trajectory end
                return EXIT_OK
        time.sleep(0.1)
    return EXIT_INTERRUPTED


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
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    if cfg["ros"]["localhost_only"]:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out_dir = Path(cfg["run"]["out_dir"])
    if not out_dir.is_absolute():
        out_dir = ROOT / out_dir
    try:
        prepared = prepare(cfg, log)
    except (FileNotFoundError, ValueError) as e:
        print(f"run_pipeline.py: {e}", file=sys.stderr)
        return EXIT_CONFIG
    if args.prepare_only:
        log("prepared: " + ", ".join(f"{k} {v}" for k, v in prepared.items()))
        return EXIT_OK
    log(f"ROS_DOMAIN_ID={domain}, discovery {'this host only' if cfg['ros']['localhost_only'] else 'network'}; "
        f"artifacts in {out_dir}")
    return run(cfg, prepared, out_dir, log)


if __name__ == "__main__":
    sys.exit(main())
