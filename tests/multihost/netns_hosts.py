"""Two hosts on one machine: two network namespaces joined by a veth pair (root only).

Each namespace has its loopback up, one veth end with an address of the benchmarking range
198.18.0.0/24 (RFC 2544: never routed on a real network) and a multicast route through it, so DDS
discovery between the two works as between two machines on one subnet. Nothing here sends traffic to
any other address.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import uuid
from dataclasses import dataclass

SUBNET_PREFIX = "198.18.0."


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=10)


def why_not_available() -> str | None:
    """None when namespaces can be made here; otherwise the reason (for pytest.skip)."""
    if shutil.which("ip") is None:
        return "the 'ip' command (iproute2) is not installed"
    if os.geteuid() != 0:
        return "creating network namespaces needs root (ip netns add)"
    name = f"bci_probe_{uuid.uuid4().hex[:6]}"
    r = _ip("netns", "add", name, check=False)
    if r.returncode != 0:
        return f"ip netns add is not permitted here: {r.stderr.strip()}"
    _ip("netns", "delete", name, check=False)
    return None


@dataclass
class Host:
    """One namespace: its name, its veth end and its address."""

    netns: str
    veth: str
    address: str

    def argv(self, argv: list[str]) -> list[str]:
        """A command line that runs `argv` inside this host's namespace."""
        return ["ip", "netns", "exec", self.netns, *argv]


class TwoHosts:
    """Create two namespaces `a` (198.18.0.1) and `b` (198.18.0.2) joined by a veth pair; close() removes them."""

    def __init__(self):
        tag = uuid.uuid4().hex[:6]
        self.a = Host(f"bci_a_{tag}", f"bva{tag}", SUBNET_PREFIX + "1")
        self.b = Host(f"bci_b_{tag}", f"bvb{tag}", SUBNET_PREFIX + "2")
        try:
            for h in (self.a, self.b):
                _ip("netns", "add", h.netns)
            _ip("link", "add", self.a.veth, "netns", self.a.netns, "type", "veth",
                "peer", "name", self.b.veth, "netns", self.b.netns)
            for h in (self.a, self.b):
                _ip("-n", h.netns, "link", "set", "lo", "up")
                _ip("-n", h.netns, "addr", "add", f"{h.address}/24", "dev", h.veth)
                _ip("-n", h.netns, "link", "set", h.veth, "up", "multicast", "on")
                _ip("-n", h.netns, "route", "add", "224.0.0.0/4", "dev", h.veth)
        except Exception:
            self.close()
            raise

    def set_link(self, up: bool) -> None:
        """Cut (up=False) or restore the link between the two hosts, as a pulled cable would."""
        state = "up" if up else "down"
        _ip("-n", self.a.netns, "link", "set", self.a.veth, state)
        if up:
            # a link brought down loses its routes: the multicast route comes back with it
            _ip("-n", self.a.netns, "route", "replace", "224.0.0.0/4", "dev", self.a.veth)

    def bytes_sent(self, host: "Host") -> int:
        """Bytes `host` has sent over its veth end (the link's traffic, not loopback's or shared memory's)."""
        info = json.loads(_ip("-j", "-s", "-n", host.netns, "link", "show", "dev", host.veth).stdout)
        return int(info[0]["stats64"]["tx"]["bytes"])

    def close(self) -> None:
        for h in (self.a, self.b):
            _ip("netns", "delete", h.netns, check=False)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
