"""Real-time scheduling of a node's process (Linux SCHED_FIFO), asked for through its environment.

``BCI_REALTIME_PRIORITY=<1..99>`` in a node's environment (the runner sets it from
``run.realtime_priority`` at 1x and with a live source) makes :func:`bci_common.node.run_node` put the
process under SCHED_FIFO at that priority before rclpy starts, so that every thread it starts (the
executor's, the decoder's inference worker, the copilot's judging thread, the DDS threads) inherits it. A
node woken by a message then runs at once, instead of after the slice of a time-shared process that holds
the CPU (the runner's monitor, a browser, a build): on a 2-core machine the window's last sample reaches
the joint command several milliseconds sooner at the 99th percentile (README, "Real-time scheduling").

Where the system refuses it (an ordinary user without a real-time priority limit, a container without
CAP_SYS_NICE, a system without SCHED_FIFO), the node says so in one line and runs time-shared, as before.
Nothing here imports rclpy.
"""
from __future__ import annotations

import os

__all__ = ["ENV", "requested_priority", "apply_priority", "probe_priority", "describe_process", "HOW_TO_ALLOW"]

#: the environment variable a node reads at start
ENV = "BCI_REALTIME_PRIORITY"

HOW_TO_ALLOW = ("to allow it, run as root or give the user a real-time priority limit (a line "
                "'<user> - rtprio 99' in /etc/security/limits.d/realtime.conf, then log in again; "
                "in a container, --cap-add=SYS_NICE)")


def requested_priority(environ=None) -> int:
    """The SCHED_FIFO priority asked for in `environ` (default ``os.environ``): 0 when unset or empty.

    Raises ValueError naming the variable when it is not a whole number in 0..99.
    """
    raw = (os.environ if environ is None else environ).get(ENV, "").strip()
    if not raw:
        return 0
    try:
        prio = int(raw)
    except ValueError:
        prio = -1
    if not 0 <= prio <= 99:
        raise ValueError(f"{ENV} is {raw!r}; expected a SCHED_FIFO priority in 1..99, or 0 (time-shared)")
    return prio


_UNAVAILABLE = "time-shared: SCHED_FIFO is not available on this system"


def _refused(priority: int, e: OSError) -> str:
    return f"time-shared: SCHED_FIFO priority {priority} refused ({e.strerror or e}); {HOW_TO_ALLOW}"


def _available() -> bool:
    return hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")


def apply_priority(priority: int) -> tuple[bool, str]:
    """Put the calling process (every thread it has, and those it starts after) under SCHED_FIFO at
    `priority`. Returns (held, what happened, in words); never raises for a refusal."""
    if priority <= 0:
        return False, "time-shared (not asked for)"
    if not _available():
        return False, _UNAVAILABLE
    param = os.sched_param(int(priority))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, param)
    except OSError as e:
        return False, _refused(priority, e)
    # Linux sets the calling thread only: the threads the imports already started (a BLAS pool, a
    # library's worker) are set too, where the system shows them
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = []
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except OSError:
            pass  # a thread that ended meanwhile
    return True, f"SCHED_FIFO priority {priority}"


def probe_priority(priority: int) -> tuple[bool, str]:
    """Whether this process may take SCHED_FIFO at `priority`, and why not: asked by a thread of its own
    that ends at once, so the caller's scheduling is left as it is."""
    import threading

    got: list = []

    def ask():
        if not _available():
            got.append((False, _UNAVAILABLE))
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))  # this thread only
        except OSError as e:
            got.append((False, _refused(priority, e)))
            return
        got.append((True, f"SCHED_FIFO priority {priority}"))

    t = threading.Thread(target=ask, name="realtime-probe")
    t.start()
    t.join()
    return got[0]


def describe_process(pid: int) -> str:
    """How `pid`'s main thread is scheduled, in words ("SCHED_FIFO 40", "time-shared, nice 0"), or why
    that cannot be read."""
    try:
        policy = os.sched_getscheduler(pid)
        if policy in (getattr(os, "SCHED_FIFO", None), getattr(os, "SCHED_RR", None)):
            name = "SCHED_FIFO" if policy == os.SCHED_FIFO else "SCHED_RR"
            return f"{name} {os.sched_getparam(pid).sched_priority}"
        return f"time-shared, nice {os.getpriority(os.PRIO_PROCESS, pid)}"
    except (OSError, AttributeError) as e:
        return f"unknown ({getattr(e, 'strerror', None) or e})"
