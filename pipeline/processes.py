"""Child processes of the graph: start, prefix their log lines, watch, stop in order. ROS-free."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence


@dataclass
class NodeSpec:
    """How to start one node: its name (log prefix), command line, and whether it must stay up."""

    name: str
    argv: Sequence[str]
    essential: bool = True          # its death is a failure of the graph (the source's normal exit is not)
    finishes: bool = False          # it is expected to exit by itself (the replay with exit_when_done)
    env: dict | None = None


@dataclass
class ManagedProcess:
    spec: NodeSpec
    popen: subprocess.Popen
    started_at: float
    restarts: int = 0
    log_tail: list = field(default_factory=list)
    resources: list = field(default_factory=list)   # (s since start, cpu %, rss MiB)
    _threads: list = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self):
        return self.popen.poll()


_COLOURS = ["\033[36m", "\033[33m", "\033[35m", "\033[32m", "\033[34m", "\033[31m"]


_CHILDREN_REFRESH_S = 10.0


class ProcessGroup:
    """Starts nodes as separate processes (own process group each), prefixes their output, stops them.

    Parameters
    ----------
    log : callable
        Receives each prefixed line (default: print to stdout).
    colour : bool
        Colour the prefixes (only when stdout is a terminal).
    """

    def __init__(self, log: Callable[[str], None] | None = None, colour: bool | None = None,
                 log_file=None, self_name: str | None = None):
        self._log = log or (lambda line: print(line, flush=True))
        # this process's own CPU and memory, sampled beside the nodes' under this name (the runner's monitor
        # shares the machine with the graph)
        self.self_name = self_name
        self._self_started = time.monotonic()
        self._self_proc = None
        self._self_resources: list = []
        self._colour = sys.stdout.isatty() if colour is None else colour
        self._log_file = log_file
        self._lock = threading.Lock()
        self.procs: dict[str, ManagedProcess] = {}
        self._order: list[str] = []

    def emit(self, name: str, line: str):
        prefix = f"[{name}]"
        if self._colour:
            c = _COLOURS[hash(name) % len(_COLOURS)]
            prefix = f"{c}{prefix}\033[0m"
        with self._lock:
            self._log(f"{prefix} {line}")
            if self._log_file is not None:
                self._log_file.write(f"[{name}] {line}\n")
                self._log_file.flush()

    def start(self, spec: NodeSpec, restarts: int = 0) -> ManagedProcess:
        env = dict(os.environ if spec.env is None else spec.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
        popen = subprocess.Popen(list(spec.argv), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, env=env, start_new_session=True,
                                 text=True, bufsize=1, errors="replace")
        mp = ManagedProcess(spec=spec, popen=popen, started_at=time.monotonic(), restarts=restarts)
        t = threading.Thread(target=self._pump, args=(mp,), daemon=True, name=f"log-{spec.name}")
        t.start()
        mp._threads.append(t)
        self.procs[spec.name] = mp
        if spec.name not in self._order:
            self._order.append(spec.name)
        self.emit("pipeline", f"started {spec.name} (pid {popen.pid})")
        return mp

    def _pump(self, mp: ManagedProcess):
        for raw in mp.popen.stdout:
            line = raw.rstrip("\n")
            mp.log_tail.append(line)
            del mp.log_tail[:-40]
            self.emit(mp.spec.name, line)

    def restart(self, name: str) -> ManagedProcess:
        old = self.procs[name]
        return self.start(old.spec, restarts=old.restarts + 1)

    def sample_resources(self) -> None:
        """Record CPU (% of one core) and resident memory (MiB) of every running node (with children)."""
        import psutil

        now = time.monotonic()
        for mp in self.procs.values():
            if mp.poll() is not None:
                continue
            try:
                proc = mp._psutil if getattr(mp, "_psutil", None) else psutil.Process(mp.pid)
                mp._psutil = proc
                # the children (scanning every process's parent costs a runner's core ~7 % at 1 Hz): looked
                # up every 10 s, each kept as one psutil.Process so its CPU share is measured between calls
                kids = getattr(mp, "_psutil_children", None)
                if kids is None or now - mp._psutil_children_at >= _CHILDREN_REFRESH_S:
                    old = kids or {}
                    kids = {c.pid: old.get(c.pid, c) for c in proc.children(recursive=True)}
                    mp._psutil_children, mp._psutil_children_at = kids, now
                cpu, rss = proc.cpu_percent(None), proc.memory_info().rss
                for pid, c in list(kids.items()):
                    try:
                        cpu += c.cpu_percent(None)
                        rss += c.memory_info().rss
                    except (psutil.NoSuchProcess, psutil.AccessDenied):
                        del kids[pid]
                rss /= 2 ** 20
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
            mp.resources.append((now - mp.started_at, cpu, rss))
        if self.self_name:
            try:
                if self._self_proc is None:
                    self._self_proc = psutil.Process()
                self._self_resources.append((now - self._self_started, self._self_proc.cpu_percent(None),
                                             self._self_proc.memory_info().rss / 2 ** 20))
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                pass

    def resource_summary(self) -> dict:
        """Per node: mean and peak CPU %, RSS (MiB) over the first and last fifth of the run and at peak,
        and RSS over time ([s since the node started, MiB], at most about 360 points)."""
        out = {}
        samples = [(name, mp.resources) for name, mp in self.procs.items()]
        if self.self_name:
            samples.append((self.self_name, self._self_resources))
        for name, resources in samples:
            r = [x for x in resources[1:]]  # the first cpu_percent reading is always 0
            if not r:
                continue
            cpu = [x[1] for x in r]
            rss = [x[2] for x in r]
            n = max(1, len(r) // 5)
            every = max(1, len(r) // 360)  # the timeline, at most about 360 points (every 10 s over an hour)
            out[name] = dict(samples=len(r), cpu_mean_pct=sum(cpu) / len(cpu), cpu_max_pct=max(cpu),
                             rss_first_mib=sum(rss[:n]) / n, rss_last_mib=sum(rss[-n:]) / n, rss_max_mib=max(rss),
                             rss_timeline_mib=[[round(x[0], 1), round(x[2], 2)] for x in r[::every]])
        return out

    def dead(self) -> list[ManagedProcess]:
        """Processes that exited."""
        return [p for p in self.procs.values() if p.poll() is not None]

    def stop(self, names: Sequence[str] | None = None, timeout_s: float = 4.0) -> dict[str, int]:
        """Stop nodes in the given order (default: start order): SIGINT, then SIGTERM, then SIGKILL.

        Returns each node's exit code. Every process group is gone when this returns.
        """
        codes = {}
        for name in (names or list(self._order)):
            mp = self.procs.get(name)
            if mp is None:
                continue
            codes[name] = self._stop_one(mp, timeout_s)
        return codes

    def _stop_one(self, mp: ManagedProcess, timeout_s: float) -> int:
        code = stop_process(mp.popen, timeout_s, group=True,
                            said=lambda sig, wait: self.emit("pipeline", f"{mp.spec.name} did not exit on "
                                                                         f"{sig} within {wait:.0f} s"))
        for t in mp._threads:
            t.join(timeout=1.0)
        return code


def stop_process(popen: subprocess.Popen, timeout_s: float = 4.0, *, group: bool = False,
                 said: Callable[[str, float], None] | None = None) -> int:
    """Stop one process as the graph stops its nodes: SIGINT, then SIGTERM, then SIGKILL, each given its time.

    Parameters
    ----------
    popen : subprocess.Popen
        The process (already exited is fine).
    timeout_s : float
        How long SIGINT is given (a node finishing a clip or a bag needs seconds); SIGTERM and SIGKILL get 2 s.
    group : bool
        Signal its whole process group (a process started with ``start_new_session=True``), and kill what
        it leaves in the group at the end.
    said : callable, optional
        ``said(signal_name, seconds)`` for each signal the process outlived.

    Returns
    -------
    int
        Its exit code (negative: the signal that ended it; -9 when even SIGKILL left it unreaped).
    """
    def send(sig):
        if group:
            os.killpg(popen.pid, sig)
        else:
            popen.send_signal(sig)

    for sig, wait in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        if popen.poll() is not None:
            break
        try:
            send(sig)
        except ProcessLookupError:
            break
        try:
            popen.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            if sig != signal.SIGKILL and said is not None:
                said(signal.Signals(sig).name, wait)
    if group:  # whatever the process left in its group goes too
        try:
            os.killpg(popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    return popen.returncode if popen.returncode is not None else -9


def describe_exit(code: int | None) -> str:
    """'exit code 1', 'killed by SIGKILL', ..."""
    if code is None:
        return "running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"
