"""`ros2 topic` for machines without ros2cli: list, echo, hz and info on any message type.

Run::

    python -m bci_tools.topic_tool list -t
    python -m bci_tools.topic_tool echo /eeg/raw --once --no-arr
    python -m bci_tools.topic_tool echo /trial/events -n 4
    python -m bci_tools.topic_tool hz /eeg/raw --window 100 --duration 5
    python -m bci_tools.topic_tool info /eeg/raw -v

(``scripts/bci-topic`` runs it in the project's environment.) The output follows ``ros2 topic``:
``list -t`` prints ``/name [pkg/msg/Type]``; ``echo`` prints each message as the YAML of
``rosidl_runtime_py.message_to_yaml`` followed by ``---`` (arrays, strings and bytes longer than
``--truncate-length``, default 128, end in ``...``; ``--no-arr`` prints ``<sequence type: float, length:
320>`` instead of an array); ``hz`` prints ``average rate``, ``min``, ``max``, ``std dev`` and ``window``
every second, from the arrival times of the last ``--window`` messages. A topic's type is found in the
ROS graph and its class imported from ``pkg/msg/Type``, so any message type of the workspace works.
Subscriptions take the publishers' reliability and durability, as ros2cli does.
"""
from __future__ import annotations

import argparse
import array
import importlib
import json
import math
import os
import sys
import time
from collections import OrderedDict, deque

import numpy as np
import yaml

DEFAULT_TRUNCATE_LENGTH = 128
DEFAULT_WINDOW_SIZE = 10000

__all__ = ["main", "message_to_yaml", "message_to_ordereddict", "get_message_class", "RateStats"]


# ---------------------------------------------------------------------------- message -> YAML (ROS-free)
def _type_name(value_type) -> str:
    from rosidl_parser import definition as d

    if isinstance(value_type, d.BasicType):
        return value_type.typename
    if isinstance(value_type, d.AbstractString):
        return "string"
    if isinstance(value_type, d.AbstractWString):
        return "wstring"
    if isinstance(value_type, d.NamedType):
        return value_type.name
    if isinstance(value_type, d.NamespacedType):
        return "/".join(value_type.namespaced_name())
    return "unknown"


def _abbreviate(value, field_type) -> str:
    from rosidl_parser import definition as d

    name = _type_name(field_type.value_type)
    if isinstance(field_type, d.Array):
        return f"<array type: {name}[{field_type.size}]>"
    if isinstance(field_type, d.BoundedSequence):
        return f"<sequence type: {name}[{field_type.maximum_size}], length: {len(value)}>"
    if isinstance(field_type, d.UnboundedSequence):
        return f"<sequence type: {name}, length: {len(value)}>"
    return "unknown"


def message_to_ordereddict(msg, *, truncate_length: int | None = None, no_arr: bool = False,
                           no_str: bool = False) -> OrderedDict:
    """A ROS message as an OrderedDict of its fields in .msg order (as rosidl_runtime_py builds it).

    Parameters
    ----------
    msg : ROS message instance
    truncate_length : int, optional
        Arrays, strings and bytes longer than this are cut and end in ``'...'``.
    no_arr, no_str : bool
        Replace arrays (strings) by a short description of their type and length.
    """
    d = OrderedDict()
    for field_name, field_type in zip(msg.get_fields_and_field_types().keys(), msg.SLOT_TYPES):
        d[field_name] = _convert_value(getattr(msg, field_name, None), field_type=field_type,
                                       truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return d


def _convert_value(value, *, field_type=None, truncate_length=None, no_arr=False, no_str=False):
    if isinstance(value, bytes):
        if truncate_length is not None and len(value) > truncate_length:
            value = "".join(chr(c) for c in value[:truncate_length]) + "..."
        else:
            value = "".join(chr(c) for c in value)
    elif isinstance(value, str):
        if no_str:
            value = f"<string length: <{len(value)}>>"
        elif truncate_length is not None and len(value) > truncate_length:
            value = value[:truncate_length] + "..."
    elif isinstance(value, (list, tuple, array.array, np.ndarray)):
        typename = tuple if isinstance(value, tuple) else list
        if no_arr and field_type is not None:
            value = _abbreviate(value, field_type)
        elif truncate_length is not None and len(value) > truncate_length:
            value = typename([_convert_value(v, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
                              for v in value[:truncate_length]] + ["..."])
        else:
            value = typename([_convert_value(v, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
                              for v in value])
    elif isinstance(value, dict):
        value = type(value)((_convert_value(k), _convert_value(v, truncate_length=truncate_length,
                                                                no_arr=no_arr, no_str=no_str))
                            for k, v in value.items())
    elif isinstance(value, np.number):
        value = value.item()
    elif not isinstance(value, (bool, float, int)) and value is not None:
        value = message_to_ordereddict(value, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return value


class _Dumper(yaml.SafeDumper):
    pass


def _represent_ordereddict(dumper, data):
    return yaml.nodes.MappingNode("tag:yaml.org,2002:map",
                                  [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()])


_Dumper.add_representer(OrderedDict, _represent_ordereddict)


def message_to_yaml(msg, *, truncate_length: int | None = None, no_arr: bool = False, no_str: bool = False,
                    flow_style: bool = False) -> str:
    """A ROS message as the YAML text ``ros2 topic echo`` prints (without the ``---`` line).

    Parameters are those of :func:`message_to_ordereddict`; ``flow_style`` prints one line per message.
    """
    data = message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str) \
        if hasattr(msg, "get_fields_and_field_types") else _convert_value(msg, truncate_length=truncate_length)
    return yaml.dump(data, Dumper=_Dumper, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style)


def get_message_class(type_name: str):
    """The message class of ``'pkg/msg/Type'`` (or ``'pkg/Type'``), imported with importlib.

    Raises
    ------
    ValueError
        When the name is not of that form, or the package or type cannot be imported.
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != "msg":
        raise ValueError(f"message type {type_name!r} is not of the form 'pkg/msg/Type'")
    try:
        module = importlib.import_module(f"{parts[0]}.msg")
    except ImportError as e:
        raise ValueError(f"message type {type_name!r}: cannot import package {parts[0]!r} ({e}); is the "
                         f"workspace sourced (scripts/env.sh)?") from None
    cls = getattr(module, parts[2], None)
    if cls is None:
        raise ValueError(f"message type {type_name!r}: package {parts[0]!r} has no message {parts[2]!r}")
    return cls


class RateStats:
    """Rate of a message stream from arrival times, as ``ros2 topic hz`` computes it.

    Parameters
    ----------
    window_size : int
        Number of most recent intervals the statistics are computed over.
    """

    def __init__(self, window_size: int = DEFAULT_WINDOW_SIZE):
        if int(window_size) < 1:
            raise ValueError(f"window_size must be a positive integer, got {window_size!r}")
        self.intervals_s: deque = deque(maxlen=int(window_size))
        self.last_s: float | None = None
        self.n_messages = 0

    def add(self, t_s: float) -> None:
        """Record a message arriving at time ``t_s`` (s)."""
        if self.last_s is not None:
            self.intervals_s.append(t_s - self.last_s)
        self.last_s = t_s
        self.n_messages += 1

    def summary(self) -> dict | None:
        """rate_hz (1 / mean interval), min_s, max_s, std_dev_s and window; None before two messages."""
        if not self.intervals_s:
            return None
        x = np.asarray(self.intervals_s, dtype=float)
        mean = float(x.mean())
        return {"rate_hz": 1.0 / mean if mean > 0 else 0.0, "min_s": float(x.min()), "max_s": float(x.max()),
                "std_dev_s": float(math.sqrt(((x - mean) ** 2).mean())), "window": int(x.size),
                "messages": self.n_messages}

    @staticmethod
    def format(s: dict) -> str:
        """The two lines ``ros2 topic hz`` prints."""
        return (f"average rate: {s['rate_hz']:.3f}\n\tmin: {s['min_s']:.3f}s max: {s['max_s']:.3f}s "
                f"std dev: {s['std_dev_s']:.5f}s window: {s['window']}")


# ---------------------------------------------------------------------------- ROS glue
def _full_name(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def _wait_for_type(node, topic: str, wait_s: float):
    import rclpy

    deadline = time.monotonic() + wait_s
    while True:
        for name, types in node.get_topic_names_and_types():
            if name == topic:
                if len(types) > 1:
                    raise SystemExit(f"Cannot echo topic '{topic}', as it contains more than one type: "
                                     f"[{', '.join(types)}]")
                return types[0]
        if time.monotonic() >= deadline:
            return None
        rclpy.spin_once(node, timeout_sec=0.1)


def _choose_qos(node, topic: str, depth: int, reliability: str | None, durability: str | None):
    """QoS matching the topic's publishers, as ros2cli chooses it (overridable)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    infos = node.get_publishers_info_by_topic(topic)
    rel = ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.VOLATILE
    if infos:
        if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            rel = ReliabilityPolicy.BEST_EFFORT
        if all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
            dur = DurabilityPolicy.TRANSIENT_LOCAL
    if reliability:
        rel = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}[reliability]
    if durability:
        dur = {"volatile": DurabilityPolicy.VOLATILE,
               "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[durability]
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur)


def _node(name: str):
    import rclpy

    rclpy.init(args=None)
    return rclpy.create_node(name, start_parameter_services=False)


#: the command's nodes, destroyed by _teardown once its exit status is known
_to_close: list = []


def _close(node):
    """Hand the node to main's teardown, which runs once the command's exit status is known."""
    _to_close.append(node)


#: seconds the command's DDS teardown may take before the kernel ends the process (SIGALRM)
TEARDOWN_LIMIT_S = 3


def _teardown(status: int) -> None:
    """End the process with the command's status once its output is complete, after the DDS teardown
    (the nodes destroyed, rclpy shut down), which tells every publisher at once that the command's
    readers are gone: a reliable publisher otherwise keeps a reader that went with its process until the
    participant's lease ends, and the next reader to join got a burst of old messages (an `hz` right
    after three `echo --once` saw 228 messages a second on a 50 a second stream). The teardown hung, now
    and then under load, holding the interpreter's lock, so that not even a watchdog thread could end the
    process (a 5 s watchdog did not fire in 60 s): SIGALRM at its default action, which the kernel
    carries out whatever the process holds, ends it after TEARDOWN_LIMIT_S (its output is complete by
    then; its exit status is then the signal's)."""
    import signal

    sys.stdout.flush()
    sys.stderr.flush()
    if hasattr(signal, "SIGALRM"):
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.alarm(TEARDOWN_LIMIT_S)
    try:
        import rclpy

        for node in _to_close:
            node.destroy_node()
        rclpy.try_shutdown()
    except Exception:
        pass
    _to_close.clear()
    os._exit(status)


def cmd_list(args) -> int:
    import rclpy

    node = _node("_topic_tool_list")
    try:
        deadline = time.monotonic() + args.spin_time
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        topics = sorted(node.get_topic_names_and_types())
        for name, types in topics:
            if not args.include_hidden_topics and any(part.startswith("_") for part in name.split("/")):
                continue
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
        if args.count_topics:
            print(len(topics))
    finally:
        _close(node)
    return 0


def _subscribe_setup(args, node):
    topic = _full_name(args.topic_name)
    type_name = getattr(args, "message_type", None) or _wait_for_type(node, topic, args.wait)
    if type_name is None:
        print(f"WARNING: topic [{topic}] does not appear to be published yet", file=sys.stderr)
        print(f"Could not determine the type for the passed topic {topic} after {args.wait:g} s",
              file=sys.stderr)
        return topic, None
    return topic, get_message_class(type_name)


def cmd_echo(args) -> int:
    import rclpy

    node = _node("_topic_tool_echo")
    try:
        topic, cls = _subscribe_setup(args, node)
        if cls is None:
            return 1
        qos = _choose_qos(node, topic, args.qos_depth, args.qos_reliability, args.qos_durability)
        limit = 1 if args.once else args.count
        truncate = None if args.full_length else args.truncate_length
        fields = [f for f in (args.field or "").split(".") if f]
        printed = [0]

        def cb(msg):
            if limit and printed[0] >= limit:
                return
            sub = msg
            for f in fields:
                if not hasattr(sub, f):
                    raise SystemExit(f"Invalid field '{args.field}': '{type(sub).__name__}' has no field '{f}'")
                sub = getattr(sub, f)
            text = message_to_yaml(sub, truncate_length=truncate, no_arr=args.no_arr, no_str=args.no_str,
                                   flow_style=args.flow_style)
            sys.stdout.write(text + ("" if text.endswith("\n") else "\n") + "---\n")
            sys.stdout.flush()
            printed[0] += 1

        node.create_subscription(cls, topic, cb, qos)
        deadline = time.monotonic() + args.timeout if args.timeout > 0 else math.inf
        while rclpy.ok() and not (limit and printed[0] >= limit):
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() > deadline:
                print(f"echo: {printed[0]} message(s) on {topic} within {args.timeout:g} s", file=sys.stderr)
                return 1 if limit else 0
    except KeyboardInterrupt:
        pass
    finally:
        _close(node)
    return 0


def cmd_hz(args) -> int:
    import rclpy

    node = _node("_topic_tool_hz")
    stats = RateStats(args.window_size)
    try:
        topic, cls = _subscribe_setup(args, node)
        if cls is None:
            return 1
        qos = _choose_qos(node, topic, max(args.qos_depth, 100), args.qos_reliability, args.qos_durability)
        clock = time.monotonic

        def cb(_raw):
            stats.add(clock())

        node.create_subscription(cls, topic, cb, qos, raw=True)  # rate only: no deserialisation
        t_end = clock() + args.duration if args.duration > 0 else math.inf
        next_print = clock() + 1.0
        while rclpy.ok() and clock() < t_end:
            rclpy.spin_once(node, timeout_sec=min(0.1, max(0.0, t_end - clock())))
            if clock() >= next_print:
                next_print += 1.0
                s = stats.summary()
                if s is not None and not args.json:
                    print(RateStats.format(s), flush=True)
        s = stats.summary()
        if args.json:
            print(json.dumps({"topic": topic, **(s or {"messages": stats.n_messages})}), flush=True)
        elif args.duration > 0 and s is not None:
            print(RateStats.format(s), flush=True)
        if s is None:
            print(f"hz: fewer than two messages on {topic}", file=sys.stderr)
            return 1
    except KeyboardInterrupt:
        pass
    finally:
        _close(node)
    return 0


#: the node name rclpy gives an endpoint whose node has not been announced yet
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def cmd_info(args) -> int:
    import rclpy

    node = _node("_topic_tool_info")
    try:
        topic = _full_name(args.topic_name)
        # wait for the topic to be discovered (at most --spin-time), then a little more for its other
        # endpoints, and (within --spin-time) until each endpoint's node is known: a participant's
        # endpoints are discovered before the ROS node that owns them is announced
        deadline = time.monotonic() + args.spin_time
        found_at = None

        def named() -> bool:
            eps = node.get_publishers_info_by_topic(topic) + node.get_subscriptions_info_by_topic(topic)
            return all(e.node_name != UNKNOWN_NODE for e in eps)

        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            if found_at is None and topic in dict(node.get_topic_names_and_types()):
                found_at = time.monotonic()
            if found_at is not None and time.monotonic() > found_at + 0.5 and named():
                break
        types = dict(node.get_topic_names_and_types()).get(topic)
        if not types:
            print(f"Unknown topic '{topic}'", file=sys.stderr)
            return 1
        pubs = node.get_publishers_info_by_topic(topic)
        subs = [s for s in node.get_subscriptions_info_by_topic(topic) if s.node_name != node.get_name()]
        print(f"Type: {', '.join(types)}")
        for label, endpoints in (("Publisher", pubs), ("Subscription", subs)):
            print(("\n" if args.verbose else "") + f"{label} count: {len(endpoints)}")
            if args.verbose:
                for e in endpoints:
                    print(f"\n{e}")  # rclpy formats an endpoint as ros2cli prints it
    finally:
        _close(node)
    return 0


def _positive_int(s: str) -> int:
    v = int(s)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {s}")
    return v


def _non_negative_int(s: str) -> int:
    v = int(s)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {s}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The command line: list, echo, hz, info."""
    ap = argparse.ArgumentParser(prog="bci-topic", description="Inspect ROS 2 topics (like `ros2 topic`).")
    sub = ap.add_subparsers(dest="verb", required=True)

    p = sub.add_parser("list", help="Output a list of available topics")
    p.add_argument("-t", "--show-types", action="store_true", help="Additionally show the topic type")
    p.add_argument("-c", "--count-topics", action="store_true", help="Only display the number of topics")
    p.add_argument("--include-hidden-topics", action="store_true", help="Consider hidden topics as well")
    p.add_argument("--spin-time", type=float, default=1.5, help="s to wait for discovery (default 1.5)")
    p.set_defaults(func=cmd_list)

    def add_sub_args(p):
        p.add_argument("topic_name", help="Name of the ROS topic (e.g. '/eeg/raw')")
        p.add_argument("message_type", nargs="?", help="Type of the message (e.g. 'bci_interfaces/msg/NeuroFrame'); "
                                                        "default: found in the graph")
        p.add_argument("--wait", type=float, default=5.0, help="s to wait for the topic to appear (default 5)")
        p.add_argument("--qos-depth", type=_positive_int, default=10, help="queue depth (default 10)")
        p.add_argument("--qos-reliability", choices=["reliable", "best_effort"],
                       help="default: as the publishers")
        p.add_argument("--qos-durability", choices=["volatile", "transient_local"],
                       help="default: as the publishers")

    p = sub.add_parser("echo", help="Output messages from a topic")
    add_sub_args(p)
    p.add_argument("--once", action="store_true", help="Print the first message received and then exit")
    p.add_argument("-n", "--count", type=_non_negative_int, default=0,
                   help="Print this many messages and then exit (0 = no limit)")
    p.add_argument("--field", help="Echo a selected field of the message (e.g. 'header.stamp')")
    p.add_argument("--full-length", "-f", action="store_true", help="Output all elements of arrays and strings")
    p.add_argument("--truncate-length", "-l", type=_non_negative_int, default=DEFAULT_TRUNCATE_LENGTH,
                   help=f"Truncate arrays, bytes and strings to this length (default {DEFAULT_TRUNCATE_LENGTH})")
    p.add_argument("--no-arr", action="store_true", help="Don't print array fields of messages")
    p.add_argument("--no-str", action="store_true", help="Don't print string fields of messages")
    p.add_argument("--flow-style", action="store_true", help="Print collections in the block style")
    p.add_argument("--timeout", type=float, default=0.0,
                   help="s; give up after this long (exit 1 when --once/-n was not satisfied; 0 = never)")
    p.set_defaults(func=cmd_echo)

    p = sub.add_parser("hz", help="Print the average receiving rate")
    add_sub_args(p)
    p.add_argument("--window", "-w", dest="window_size", type=_positive_int, default=DEFAULT_WINDOW_SIZE,
                   help=f"window size, in # of messages (default {DEFAULT_WINDOW_SIZE})")
    p.add_argument("--duration", type=float, default=0.0,
                   help="s; measure for this long, print the result and exit (0 = until Ctrl-C)")
    p.add_argument("--json", action="store_true", help="print only the final result, as one JSON line")
    p.set_defaults(func=cmd_hz)

    p = sub.add_parser("info", help="Print information about a topic")
    p.add_argument("topic_name", help="Name of the ROS topic")
    p.add_argument("-v", "--verbose", action="store_true", help="Node names, GIDs and QoS of the endpoints")
    p.add_argument("--spin-time", type=float, default=2.0,
                   help="s to wait at most for the topic to be discovered (default 2.0)")
    p.set_defaults(func=cmd_info)
    return ap


def main(argv=None) -> int:
    """Entry point: ``python -m bci_tools.topic_tool {list,echo,hz,info} ...``."""
    args = build_parser().parse_args(argv)
    rc = 1
    try:
        rc = int(args.func(args) or 0)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        rc = 2
    except KeyboardInterrupt:
        rc = 130
    except SystemExit as e:  # said before the process ends without unwinding
        if isinstance(e.code, str):
            print(e.code, file=sys.stderr)
        rc = 1 if isinstance(e.code, str) else int(e.code or 0)
    except Exception:
        import traceback

        traceback.print_exc()
        rc = 1
    finally:
        if _to_close:
            _teardown(rc)
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
