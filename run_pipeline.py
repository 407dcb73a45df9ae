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

import sys
from pathlib import Path

import yaml

from pipeline.agreement import check_agreement
from pipeline.bringup import unpublished_inputs
from pipeline.config import EXIT_CONFIG, EXIT_OK, ROOT, build_arg_parser, choose_domain_id, load_config, local_nodes
from pipeline.discovery import configure_discovery
from pipeline.preparation import prepare_in_child
from pipeline.supervision import run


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
