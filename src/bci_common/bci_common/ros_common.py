"""ROS glue shared by every node of the graph: QoS profiles, NeuroFrame conversion, diagnostics, main().

This module imports rclpy; the ROS-free cores of the packages never import it.
"""
from __future__ import annotations

import array
import time
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

#: Signal streams (/eeg/raw, /emg/raw, /kinematics/true, /sensors/grasp), for subscriptions: reliable and
#: keep-all, so a subscriber that is slower than the source loses nothing: samples wait in its queue, and
#: when that is full (Fast DDS: 5000 chunks) it refuses more, which holds back a replay played as fast as
#: possible until the subscriber catches up (a keep-last queue would drop the oldest chunks instead).
SIGNAL_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_ALL)
#: Signal streams, for the sources' publishers: reliable, keep-last 2000 chunks (40 s of EEG at 20 ms a
#: chunk) kept for retransmission. A live source never blocks on a stuck subscriber; the replay, played as
#: fast as possible, waits for acknowledgements well before 2000 chunks are in flight.
SIGNAL_PUB_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                            history=HistoryPolicy.KEEP_LAST, depth=2000)
#: Derived per-window outputs (/decoder/hand, /copilot/verdict, /copilot/target, ...): reliable, deep.
RESULT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST, depth=1000)
#: /trial/events: reliable, and latched (transient local) so a late joiner gets the recent events.
EVENT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                       history=HistoryPolicy.KEEP_LAST, depth=100)
#: State streams (/joint_states, /arm/ee_pose, /diagnostics): latest value matters.
STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                       history=HistoryPolicy.KEEP_LAST, depth=50)


def ns_to_time_msg(t_ns: int) -> TimeMsg:
    """builtin_interfaces/Time from integer nanoseconds."""
    t_ns = int(t_ns)
    return TimeMsg(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def time_msg_to_ns(t: TimeMsg) -> int:
    """Integer nanoseconds from a builtin_interfaces/Time."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def wall_time_msg() -> TimeMsg:
    """The wall clock (system time) now, as builtin_interfaces/Time."""
    return ns_to_time_msg(time.time_ns())


def neuroframe_to_array(msg) -> np.ndarray:
    """The samples of a bci_interfaces/NeuroFrame as a float32 array (n_samples x n_channels).

    Raises ValueError when the data length does not match n_samples x len(channel_names).
    """
    n_ch = len(msg.channel_names)
    data = np.asarray(msg.data, dtype=np.float32)
    if n_ch == 0 or data.size != int(msg.n_samples) * n_ch:
        raise ValueError(f"NeuroFrame holds {data.size} values, expected n_samples ({msg.n_samples}) x "
                         f"channels ({n_ch})")
    return data.reshape(int(msg.n_samples), n_ch)


def array_to_neuroframe(data: np.ndarray, *, first_sample: int, sampling_rate: float,
                        channel_names: Sequence[str], unit: str, stamp_ns: int, frame_id: str = "",
                        source_wall_ns: int | None = None):
    """A bci_interfaces/NeuroFrame from samples (n x channels); non-finite rows are listed in flagged_samples."""
    from bci_interfaces.msg import NeuroFrame

    data = np.ascontiguousarray(data, dtype=np.float32)
    if data.ndim != 2 or data.shape[1] != len(channel_names):
        raise ValueError(f"data has shape {data.shape}, expected (n_samples, {len(channel_names)})")
    msg = NeuroFrame()
    msg.header.stamp = ns_to_time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.sampling_rate = float(sampling_rate)
    msg.first_sample = int(first_sample)
    msg.n_samples = int(data.shape[0])
    msg.channel_names = list(channel_names)
    msg.unit = unit
    # an array.array('f') is taken as it is; a numpy array would be checked value by value (~20x slower)
    flat = array.array("f")
    flat.frombytes(data.tobytes())
    msg.data = flat
    bad = ~np.isfinite(data).all(axis=1)
    msg.flagged_samples = np.flatnonzero(bad).astype(np.uint32).tolist()
    msg.source_wall_time = ns_to_time_msg(time.time_ns() if source_wall_ns is None else source_wall_ns)
    return msg


def diagnostic_array(node, name: str, values: Mapping[str, object], *, level=DiagnosticStatus.OK,
                     message: str = "ok", hardware_id: str = "") -> DiagnosticArray:
    """A DiagnosticArray with one status named `name` holding `values` as key/value strings."""
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus()
    # DiagnosticStatus.level is a byte: OK, WARN, ERROR, STALE are b'\x00'..b'\x03'
    st.level = level if isinstance(level, bytes) else bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id or name
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def wait_for_subscribers(node, publishers: Iterable, timeout_s: float, min_count: int = 1) -> bool:
    """Spin `node` until every publisher has at least `min_count` matched subscriptions, or time out."""
    publishers = list(publishers)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() >= min_count for p in publishers):
            return True
        rclpy.spin_once(node, timeout_sec=0.05)
    return all(p.get_subscription_count() >= min_count for p in publishers)


def run_node(make_node: Callable[[], object], args=None, executor_factory=None) -> int:
    """The standard main(): init rclpy, build the node, spin, shut down cleanly; returns an exit code.

    A node that fails to start (bad parameter, bad file, checkpoint that does not fit) raises; the
    error is printed and the exit code is 1. Ctrl-C and external shutdown exit with 0.
    """
    import sys

    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        if executor_factory is not None:
            ex = executor_factory()
            ex.add_node(node)
            ex.spin()
        else:
            rclpy.spin(node)
        code = int(getattr(node, "exit_code", 0) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = int(getattr(node, "exit_code", 0) or 0) if node is not None else 0
    except SystemExit as e:  # a node may stop itself with an exit code
        code = int(e.code or 0)
    except Exception as e:  # noqa: BLE001 - report any start-up or runtime failure, then exit non-zero
        name = getattr(node, "get_name", lambda: "node")() if node is not None else "node"
        print(f"[{name}] fatal: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        code = 1
    finally:
        # a second Ctrl-C (or SIGTERM) must not interrupt the clean-up: files are finished, the node
        # destroyed, and the exit code kept
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                signal.signal(sig, signal.SIG_IGN)
            except (ValueError, OSError):  # not the main thread
                pass
        if node is not None:
            try:
                close = getattr(node, "close", None)
                if close:
                    close()
            except Exception as e:  # noqa: BLE001
                print(f"[{node.get_name()}] error while closing: {type(e).__name__}: {e}", file=sys.stderr,
                      flush=True)
                code = code or 1
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return code
