"""Discovery stays on this host by default, down to the sockets; --network opens the graph, on purpose.

A default run binds no DDS socket to every interface (0.0.0.0), only to loopback; with two network
namespaces as two hosts, a participant on the other host that names this one as a static peer neither
sees the graph's topics nor gets a message into it (the replay's ~/start), while with --network it does.
"""
from __future__ import annotations

import ipaddress
import json
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
PROBE = Path(__file__).with_name("probe.py")
# the source alone (no copilot or simulator in the graph): the probe's subscription is the one it waits for
SOURCE_ONLY = ["--nodes", "source", "--no-monitor", "--no-copilot", "--no-sim", "--lifts", "1", "--speed", "20"]


def _udp_sockets(pid: int) -> list[tuple[str, int]]:
    proc = psutil.Process(pid)
    return [(c.laddr.ip, c.laddr.port) for p in [proc, *proc.children(recursive=True)]
            for c in p.net_connections(kind="udp4")]


def test_a_default_run_binds_its_dds_sockets_to_loopback_only(graph_env, runs, tmp_path):
    run = runs([*SOURCE_ONLY, "--domain-id", graph_env["ROS_DOMAIN_ID"]], graph_env, tmp_path / "run")
    pid = run.pid_of("source")
    run.wait_for(r"waiting for subscribers|replaying participant", 120)
    sockets = _udp_sockets(pid)
    assert len(sockets) >= 3, f"expected the node's DDS sockets, found {sockets}"
    wide = [s for s in sockets if not (ipaddress.ip_address(s[0]).is_loopback
                                       or ipaddress.ip_address(s[0]).is_multicast)]
    assert not wide, f"sockets bound beyond loopback in a default run: {wide} (all: {sockets})"


def _probe(hosts, env, seconds: float) -> dict:
    # the other host's participant names the graph's host as a static peer, as an intruder would
    probe_env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", ROS_STATIC_PEERS=hosts.a.address)
    probe_env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    r = subprocess.run(hosts.b.argv([sys.executable, str(PROBE), str(seconds)]), env=probe_env,
                       capture_output=True, text=True, timeout=seconds + 60)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_peer_on_another_host_reaches_the_graph_only_with_network(two_hosts, graph_env, runs, tmp_path):
    domain = ["--domain-id", graph_env["ROS_DOMAIN_ID"]]
    closed = runs([*SOURCE_ONLY, *domain], graph_env, tmp_path / "closed", host=two_hosts.a)
    closed.wait_for(r"waiting for subscribers|replaying participant", 120)
    seen = _probe(two_hosts, graph_env, 8.0)
    assert not seen["nodes"] and seen["eeg_publishers"] == 0 and "/diagnostics" not in seen["topics"], seen
    assert not seen["service_seen"] and seen["eeg_frames"] == 0, seen
    closed.stop()
    assert "replay done" not in closed.text, "the replay was started from the other host"

    opened = runs([*SOURCE_ONLY, *domain, "--network"], graph_env, tmp_path / "open", host=two_hosts.a)
    opened.wait_for(r"waiting for subscribers|replaying participant", 120)
    seen = _probe(two_hosts, graph_env, 60.0)
    assert "eeg_source" in seen["nodes"] and seen["eeg_publishers"] == 1 and "/diagnostics" in seen["topics"], seen
    assert seen["start_answer"] == "started" and seen["eeg_frames"] > 0, seen
    assert opened.wait(120) == 0, opened.text[-3000:]
