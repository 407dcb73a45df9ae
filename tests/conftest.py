"""Fixtures shared by the whole test tree.

Every test that starts ROS nodes gets its own ROS_DOMAIN_ID, with discovery limited to this host, so
tests never see each other, a running demo, or a lab's network.
"""
from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
# Before any test module imports mujoco: with torch's CUDA build, triton's LLVM must load before Mesa's
# (see mujoco_sim_node.offscreen_gl); otherwise the first torch optimiser after `import mujoco` crashes.
import mujoco_sim_node  # noqa: E402,F401

_used_domains: set[int] = set()


def _free_domain_id() -> int:
    # 1..101 are valid domain ids on Linux with default port ranges; spread by pid so parallel runs differ
    rng = random.Random(os.getpid() * 7919 + len(_used_domains))
    while True:
        d = rng.randint(1, 101)
        if d not in _used_domains:
            _used_domains.add(d)
            return d


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A fresh ROS_DOMAIN_ID for this test, set in os.environ (inherited by child processes)."""
    d = _free_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d


@pytest.fixture
def ros_env(ros_domain) -> dict:
    """Environment for child node processes: this test's domain, unbuffered output."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture(scope="session")
def python_exe() -> str:
    return sys.executable


@pytest.fixture(scope="session")
def without_sys_nice() -> list[str]:
    """A command prefix that runs a process as this root user without CAP_SYS_NICE (as in a container
    without --cap-add=SYS_NICE), so that it may not take a real-time priority; skips where there is none
    (no setpriv, not root, or no CAP_SETPCAP to drop a capability with)."""
    import shutil

    prefix = ["setpriv", "--bounding-set=-sys_nice"]
    if shutil.which("setpriv") is None or os.geteuid() != 0:
        pytest.skip("needs setpriv and root to take CAP_SYS_NICE away")
    if subprocess.run([*prefix, "true"], capture_output=True).returncode != 0:
        pytest.skip("setpriv may not drop CAP_SYS_NICE here (no CAP_SETPCAP)")
    return prefix


@pytest.fixture(scope="session")
def standin_root(tmp_path_factory) -> Path:
    """A small stand-in WAY-EEG-GAL folder (participant 1, series 1), generated once per session."""
    from bci_data.standin import generate_dataset

    root = tmp_path_factory.mktemp("way_eeg_gal")
    generate_dataset(root, participants=[1], series=[1], seed=1234)
    return root


# The embedded default (stand-in and default models) is prepared once per session, as a new user's first
# run prepares it: a run_pipeline.py --prepare-only started as soon as the collected tests are known to
# need it, at the lowest CPU priority, so it uses what the tests before the first whole-graph run leave
# idle (about four minutes of generation and training on 2 cores) instead of adding to the suite's time.
_PREPARE: dict = {}


def _start_prepare() -> None:
    if _PREPARE:
        return
    import shutil
    import tempfile

    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    if not env.get("BCI_CACHE_DIR"):  # CI sets none: a fresh folder, so the first-run path is exercised
        _PREPARE["tmp"] = tempfile.mkdtemp(prefix="bci_cache_")
        env["BCI_CACHE_DIR"] = _PREPARE["tmp"]
    log_path = Path(tempfile.mkstemp(prefix="bci_prepare_", suffix=".log")[1])
    argv = [sys.executable, str(REPO_ROOT / "run_pipeline.py"), "--prepare-only"]
    if shutil.which("nice"):
        argv = ["nice", "-n", "19", *argv]
    with open(log_path, "w") as log:
        # its own process group (to be stopped as one) but this session: with the kernel's autogroup
        # scheduling a new session would be a group of its own, weighted like the tests whatever its nice
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT, process_group=0)
    _PREPARE.update(proc=proc, env=env, log=log_path, started=time.monotonic())


@pytest.hookimpl(trylast=True)  # after -k / -m deselection
def pytest_collection_modifyitems(session, config, items):
    if config.option.collectonly:
        return
    if any("prepared_env" in getattr(item, "fixturenames", ()) for item in items):
        _start_prepare()


def pytest_unconfigure(config):
    import shutil

    proc = _PREPARE.get("proc")
    if proc is not None and proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    if _PREPARE.get("log"):
        _PREPARE["log"].unlink(missing_ok=True)
    if _PREPARE.get("tmp"):
        shutil.rmtree(_PREPARE["tmp"], ignore_errors=True)


@pytest.fixture(scope="session")
def prepared_env():
    """Environment with BCI_CACHE_DIR holding the embedded default (stand-in + default models).

    Uses the user's cache when BCI_CACHE_DIR is set (CI sets none: a fresh folder, so the first-run path
    of generation and training is exercised here). Waits for the preparation started at collection.
    """
    _start_prepare()
    proc = _PREPARE["proc"]
    try:
        rc = proc.wait(timeout=max(60.0, 1500.0 - (time.monotonic() - _PREPARE["started"])))
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        rc = "timed out"
    out = _PREPARE["log"].read_text(errors="replace")
    assert rc == 0, f"run_pipeline.py --prepare-only: {rc}\n" + out[-6000:]
    return dict(_PREPARE["env"])


class Run:
    """run_pipeline.py as a child process (optionally in a namespace), its output collected as it comes."""

    def __init__(self, args, env, out: Path, host=None):
        argv = [sys.executable, str(REPO_ROOT / "run_pipeline.py"), "--out", str(out), *args]
        if host is not None:
            argv = host.argv(argv)
        self.out = out
        self.lines: list[str] = []
        self.proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     bufsize=1, start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                m = re.search(pattern, line)
                if m:
                    return m
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.1)
        raise AssertionError(f"no line matching {pattern!r} within {timeout_s} s:\n" + "\n".join(self.lines[-60:]))

    def pid_of(self, node: str) -> int:
        return int(self.wait_for(rf"started {node} \(pid (\d+)\)", 60).group(1))

    def wait(self, timeout_s: float) -> int:
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(f"run did not end within {timeout_s} s:\n" + "\n".join(self.lines[-60:]))
        self._reader.join(timeout=5)
        return code

    def stop(self) -> None:
        """Ctrl-C, then the whole session if it lingers (the runner stops its nodes in order)."""
        from pipeline.processes import stop_process

        stop_process(self.proc, 30.0, group=True)


@pytest.fixture
def runs():
    """Start runs with runs(args, env, out, host=None); every one still running is stopped at the end."""
    started: list[Run] = []

    def start(args, env, out, host=None) -> Run:
        r = Run(args, env, out, host)
        started.append(r)
        return r

    yield start
    for r in started:
        r.stop()


class NodeProcesses:
    """A test's node processes, started and stopped through the graph's own :class:`ProcessGroup`.

    Each process's output is collected line by line (:meth:`text`, :meth:`wait_for`) and written to
    ``<tmp>/<name>.log``; at the end of the test whatever still runs gets SIGINT, then SIGTERM, then
    SIGKILL, as the runner stops its nodes.
    """

    def __init__(self, log_dir: Path, env: dict):
        from pipeline.processes import ProcessGroup

        self.log_dir, self.env = log_dir, env
        self.lines: dict[str, list[str]] = {}
        self.group = ProcessGroup(log=lambda line: None, colour=False)
        self.group.emit = self._collect  # every node's lines, by name

    def _collect(self, name: str, line: str) -> None:
        self.lines.setdefault(name, []).append(line)
        if name != "pipeline":
            with open(self.log_dir / f"{name}.log", "a") as fh:
                fh.write(line + "\n")

    def start(self, name: str, argv, env: dict | None = None):
        """Start `argv` as `name` (its own process group); returns the ``subprocess.Popen``."""
        from pipeline.processes import NodeSpec

        self.lines[name] = []
        return self.group.start(NodeSpec(name, list(argv), env=dict(self.env if env is None else env))).popen

    def log(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def text(self, name: str) -> str:
        return "\n".join(self.lines.get(name, []))

    def wait_for(self, name: str, pattern: str, timeout_s: float) -> re.Match:
        """The first line of `name`'s output matching `pattern`; fails naming what came when none does."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines.get(name, [])):
                m = re.search(pattern, line)
                if m:
                    return m
            if self.group.procs[name].poll() is not None:
                time.sleep(0.2)  # the last lines may still be on their way
                if not any(re.search(pattern, ln) for ln in self.lines.get(name, [])):
                    break
            time.sleep(0.05)
        raise AssertionError(f"{name}: no line matching {pattern!r} within {timeout_s} s:\n" + self.text(name)[-4000:])

    def wait(self, name: str, timeout_s: float) -> int:
        """`name`'s exit code once it exits by itself (stopped, and the test failed, after `timeout_s`)."""
        mp = self.group.procs[name]
        try:
            code = mp.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop(name)
            raise AssertionError(f"{name} did not exit within {timeout_s} s:\n" + self.text(name)[-4000:])
        for t in mp._threads:
            t.join(timeout=2.0)
        return code

    def stop(self, *names: str, timeout_s: float = 10.0) -> dict[str, int]:
        """Stop `names` (default: all, in start order); their exit codes."""
        return self.group.stop(list(names) or None, timeout_s=timeout_s)


@pytest.fixture
def node_processes(tmp_path, ros_env) -> NodeProcesses:
    """Start a test's node processes with ``node_processes.start(name, argv)``; all are stopped at its end."""
    procs = NodeProcesses(tmp_path, ros_env)
    yield procs
    procs.stop()


@pytest.fixture
def graph_env(prepared_env, ros_domain) -> dict:
    """prepared_env (stand-in and models ready) on this test's ROS domain."""
    return dict(prepared_env, ROS_DOMAIN_ID=str(ros_domain))
