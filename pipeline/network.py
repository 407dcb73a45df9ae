"""Where the graph's DDS traffic may go: this host only (the default), the subnet, or a list of peers. ROS-free.

The three modes, as environment variables for rclpy with Fast DDS (rmw_fastrtps_cpp, ROS 2 Jazzy):

- ``localhost`` (default): discovery and data stay on this machine, and no socket of a node listens on
  another interface. ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` alone only changes where discovery is
  *sent*: Fast DDS still binds its unicast ports to 0.0.0.0, so a participant on another machine that
  names this one as a static peer is discovered and exchanges data with the graph (checked with two
  network namespaces). So this mode gives every node a Fast DDS profile whose only transports are
  shared memory and UDPv4 restricted to the loopback interface (``interfaceWhiteList`` 127.0.0.1), with
  multicast discovery (``SUBNET``) over loopback: every socket is bound to 127.0.0.1 (or a multicast
  group joined on loopback).
- ``network`` (``--network``): multicast discovery on the subnet (``SUBNET``) and Fast DDS' default
  transports, bound to every interface, as a ROS 2 install does by default.
- ``peers`` (``--network --peers A,B``): no multicast (``LOCALHOST`` range) and unicast discovery with the
  listed hosts (``ROS_STATIC_PEERS``), for networks where multicast is not wanted or not routed.
"""
from __future__ import annotations

import ipaddress
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

FASTDDS_XMLNS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: The shared-memory transport's segment per participant (bytes) and listening port (messages).
SHM_SEGMENT_BYTES = 8 * 1024 * 1024
SHM_PORT_QUEUE = 4096
#: The most messages a subscription's queue holds (its ROS depth applies below that); memory only while behind.
READER_MAX_SAMPLES = 40000
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_HOSTNAME_RE = re.compile(rf"^(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*$")


def parse_peers(value) -> list[str]:
    """'198.18.0.1,lab-pc' or a list -> ['198.18.0.1', 'lab-pc']; raises ValueError naming a bad entry.

    A peer is an IPv4 address or a host name (Fast DDS' static peers are IPv4 here).
    """
    if value in (None, "", []):
        return []
    items = value.split(",") if isinstance(value, str) else list(value)
    out = []
    for raw in items:
        peer = str(raw).strip()
        if not peer:
            raise ValueError(f"peer list {value!r} has an empty entry; expected comma-separated IPv4 "
                             f"addresses or host names, e.g. 192.168.1.20,lab-pc")
        try:
            addr = ipaddress.ip_address(peer)
        except ValueError:
            if not _HOSTNAME_RE.match(peer) or peer.replace(".", "").isdigit():
                raise ValueError(f"peer {peer!r} is neither an IPv4 address nor a host name; expected e.g. "
                                 f"192.168.1.20 or lab-pc") from None
        else:
            if addr.version != 4:
                raise ValueError(f"peer {peer!r} is an IPv6 address; expected an IPv4 address or host name")
        out.append(peer)
    return out


def discovery_mode(network: bool, peers: list[str]) -> str:
    """'localhost', 'network' or 'peers' (peers imply the network)."""
    if peers:
        return "peers"
    return "network" if network else "localhost"


def loopback_profile_xml(writer_profiles_xml: str | None = None) -> str:
    """A Fast DDS profiles file whose default participant uses shared memory and loopback-only UDPv4.

    Parameters
    ----------
    writer_profiles_xml : str, optional
        Another profiles document whose <data_writer>/<data_reader> profiles are kept in the result
        (a node's own QoS profile, e.g. the replay's fast heartbeats), since Fast DDS reads one file.
    """
    ET.register_namespace("", FASTDDS_XMLNS)
    q = lambda tag: f"{{{FASTDDS_XMLNS}}}{tag}"  # noqa: E731
    root = ET.Element(q("profiles"))
    descs = ET.SubElement(root, q("transport_descriptors"))
    udp = ET.SubElement(descs, q("transport_descriptor"))
    ET.SubElement(udp, q("transport_id")).text = "bci_udpv4_loopback"
    ET.SubElement(udp, q("type")).text = "UDPv4"
    allow = ET.SubElement(udp, q("interfaceWhiteList"))
    ET.SubElement(allow, q("address")).text = "127.0.0.1"
    shm = ET.SubElement(descs, q("transport_descriptor"))
    ET.SubElement(shm, q("transport_id")).text = "bci_shm"
    ET.SubElement(shm, q("type")).text = "SHM"
    # room for a fast replay: the default 512 kB segment holds four of the 100x replay's EEG chunks (128 kB)
    # and a port 512 messages, so a subscriber a second behind lost samples to the slow reliable repair
    ET.SubElement(shm, q("segment_size")).text = str(SHM_SEGMENT_BYTES)
    ET.SubElement(shm, q("port_queue_capacity")).text = str(SHM_PORT_QUEUE)
    part = ET.SubElement(root, q("participant"), profile_name="bci_loopback_participant",
                         is_default_profile="true")
    rtps = ET.SubElement(part, q("rtps"))
    user = ET.SubElement(rtps, q("userTransports"))
    for tid in ("bci_shm", "bci_udpv4_loopback"):
        ET.SubElement(user, q("transport_id")).text = tid
    ET.SubElement(rtps, q("useBuiltinTransports")).text = "false"
    # every reader may hold a backlog of READER_MAX_SAMPLES messages: Fast DDS's default of 5000 caps a
    # subscription's queue below its ROS depth (a copilot 7000 points behind at 100x lost the rest)
    reader = ET.SubElement(root, q("data_reader"), profile_name="bci_reader", is_default_profile="true")
    limits = ET.SubElement(ET.SubElement(reader, q("topic")), q("resourceLimitsQos"))
    for tag, value in (("max_samples", READER_MAX_SAMPLES), ("max_instances", 1),
                       ("max_samples_per_instance", READER_MAX_SAMPLES), ("allocated_samples", 100)):
        ET.SubElement(limits, q(tag)).text = str(value)
    if writer_profiles_xml:
        other = ET.fromstring(writer_profiles_xml)
        for child in other:
            if child.tag in (q("data_writer"), q("data_reader")):
                root.append(child)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def discovery_environment(mode: str, peers: list[str], profile_path: Path | None = None) -> dict[str, str]:
    """Environment variables for `mode` (see the module docstring); '' means: remove the variable.

    For 'localhost' the profile is written to `profile_path` (required then).
    """
    if mode == "localhost":
        if profile_path is None:
            raise ValueError("mode 'localhost' needs profile_path for its Fast DDS profile")
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": "",
                PROFILE_ENV: str(profile_path)}
    if mode == "network":
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": ""}
    if mode == "peers":
        if not peers:
            raise ValueError("mode 'peers' needs at least one peer")
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": ";".join(peers)}
    raise ValueError(f"discovery mode {mode!r}; expected localhost, network or peers")


def apply_environment(env: dict[str, str], target: dict | None = None) -> dict:
    """Set (or, for '', remove) the variables in `target` (default os.environ); returns target."""
    target = os.environ if target is None else target
    for k, v in env.items():
        if v == "":
            target.pop(k, None)
        else:
            target[k] = v
    return target


def describe_mode(mode: str, peers: list[str]) -> str:
    return {"localhost": "this host only (DDS sockets bound to loopback)",
            "network": "the network (multicast discovery on the subnet, DDS on every interface)",
            "peers": f"the listed peers {', '.join(peers)} (unicast discovery, no multicast)"}[mode]
