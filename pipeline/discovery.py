"""DDS discovery for a run: this host only (a loopback-bound Fast DDS profile) by default, or the
network (multicast, or unicast peers) with --network."""
from __future__ import annotations

import os
from pathlib import Path

from .config import REPLAY_KINDS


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
