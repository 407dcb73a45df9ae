"""The node main() every node of the graph uses, and waiting for subscribers."""
from __future__ import annotations

import re
import time
from typing import Callable, Iterable

import rclpy
from rclpy.executors import ExternalShutdownException

__all__ = ["run_node", "make_executor", "wait_for_subscribers", "ThrottledLog", "message_kind"]

_SWITCH_INTERVAL_S = 0.0005


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def message_kind(message: str) -> str:
    """What a log line says, without its numbers: lines that differ only in sample indices, counts or
    values are one kind (``"no EEG window 1200..1449"`` and ``"no EEG window 1250..1499"``)."""
    return _NUMBER.sub("#", message)


class ThrottledLog:
    """A node's log lines, at most one of each kind (:func:`message_kind`) per ``period_s``.

    Where a fault repeats (every point of a backlog unmatched, every frame of a bad stream refused) the
    first line says what is wrong and the node's /diagnostics counters carry the rest: a log line costs
    rclpy a look up the call stack (about a millisecond), which a node must not pay per message.

    Parameters
    ----------
    logger : the node's ``get_logger()``
    period_s : float
    """

    def __init__(self, logger, period_s: float = 2.0):
        self.logger = logger
        self.period_s = float(period_s)
        self._last: dict[str, float] = {}
        self.suppressed = 0

    def __call__(self, level: str, message: str) -> bool:
        """Log ``message`` at ``level`` ('error', 'warn' or 'info') unless one of its kind was logged
        within the period; True when it was logged."""
        key = level + message_kind(message)
        now = time.monotonic()
        if now - self._last.get(key, -1e9) < self.period_s:
            self.suppressed += 1
            return False
        if len(self._last) > 1000:  # kinds are few; bound the table all the same
            self._last = {k: t for k, t in self._last.items() if now - t < self.period_s}
        self._last[key] = now
        # one call site per severity: rclpy refuses a call site whose severity changes
        if level == "error":
            self.logger.error(message)
        elif level == "warn":
            self.logger.warning(message)
        else:
            self.logger.info(message)
        return True


def wait_for_subscribers(node, publishers: Iterable, timeout_s: float, min_count: int = 1) -> bool:
    """Spin `node` until every publisher has at least `min_count` matched subscriptions, or time out."""
    publishers = list(publishers)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() >= min_count for p in publishers):
            return True
        rclpy.spin_once(node, timeout_sec=0.05)
    return all(p.get_subscription_count() >= min_count for p in publishers)


def make_executor(kind: str | None = None, context=None):
    """The executor a node of the graph spins in: ``kind`` (default: the environment's ``BCI_EXECUTOR``,
    else ``lean``) is ``lean`` (:class:`bci_common.executor.LeanExecutor`, a fraction of rclpy's CPU per
    message) or ``rclpy`` (rclpy's SingleThreadedExecutor, for comparison)."""
    import os

    kind = (kind or os.environ.get("BCI_EXECUTOR") or "lean").strip().lower()
    if kind == "lean":
        from .executor import LeanExecutor
        return LeanExecutor(context=context)
    if kind == "rclpy":
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"BCI_EXECUTOR={kind!r}: expected 'lean' or 'rclpy'")


def run_node(make_node: Callable[[], object], args=None, executor_factory=None) -> int:
    """The standard main(): init rclpy, build the node, spin, shut down cleanly; returns an exit code.

    The node spins in ``executor_factory()`` (default :func:`make_executor`). A node that fails to start
    (bad parameter, bad file, checkpoint that does not fit) raises; the error is printed and the exit
    code is 1. Ctrl-C and external shutdown exit with 0.
    """
    import faulthandler
    import gc
    import os
    import signal
    import sys

    # `kill -USR1 <pid>` prints every thread's stack to stderr (the runner does it to a node that stops
    # keeping up while the graph drains): a stuck node says where it is stuck
    if hasattr(signal, "SIGUSR1"):
        faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)
    # the nodes hand work between the executor's thread and a worker thread (decoder: inference; copilot:
    # judging): a thread woken by a message waits for the GIL up to the switch interval (5 ms by default)
    # while the other runs Python, which is most of a hop's latency; 0.5 ms costs ~nothing at these rates
    sys.setswitchinterval(_SWITCH_INTERVAL_S)
    # BCI_REALTIME_PRIORITY (the runner's run.realtime_priority): SCHED_FIFO for the whole process, set
    # before rclpy starts its threads so that every thread inherits it; a refusal is said and ignored
    from bci_common import realtime

    try:
        held, how = realtime.apply_priority(realtime.requested_priority())
    except ValueError as e:
        print(f"fatal: {e}", file=sys.stderr, flush=True)
        return 1
    if not held and realtime.requested_priority():
        print(f"real-time scheduling: {how}", file=sys.stderr, flush=True)
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = make_node()
        # what start-up built (models, the loaded recording, message types) stays: keep it out of the
        # collector's scans, whose full passes otherwise pause a node for milliseconds now and then
        gc.collect()
        gc.freeze()
        ex = (executor_factory or make_executor)()
        ex.add_node(node)
        profile_dir = os.environ.get("BCI_PROFILE_DIR")
        if profile_dir:  # the executor's thread under cProfile, written as <dir>/<node>.prof at the end
            import cProfile
            profiler = cProfile.Profile()
            try:
                profiler.runcall(ex.spin)
            finally:
                os.makedirs(profile_dir, exist_ok=True)
                profiler.dump_stats(os.path.join(profile_dir, f"{node.get_name()}.prof"))
        else:
            ex.spin()
        code = int(getattr(node, "exit_code", 0) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = int(getattr(node, "exit_code", 0) or 0) if node is not None else 0
    except SystemExit as e:  # a node may stop itself with an exit code
        code = int(e.code or 0)
    except Exception as e:
        if node is not None and not node.context.ok():
            # the node ended itself (a replay that is done shuts its context down from its own thread): the
            # executor may then fail to build its next wait set (RCLError "context is not valid"); that is
            # the node's normal end, not a failure
            code = int(getattr(node, "exit_code", 0) or 0)
        else:
            name = getattr(node, "get_name", lambda: "node")() if node is not None else "node"
            print(f"[{name}] fatal: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
            code = 1
    finally:
        # a second Ctrl-C (or SIGTERM) must not interrupt the clean-up: files are finished, the node
        # destroyed, and the exit code kept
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
            except Exception as e:
                print(f"[{node.get_name()}] error while closing: {type(e).__name__}: {e}", file=sys.stderr,
                      flush=True)
                code = code or 1
            try:
                node.destroy_node()
            except Exception:
                pass
        rclpy.try_shutdown()
    return code
