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
def standin_root(tmp_path_factory) -> Path:
    """A small stand-in WAY-EEG-GAL folder (participant 1, series 1), generated once per session."""
    from bci_data.standin import generate_dataset

    root = tmp_path_factory.mktemp("way_eeg_gal")
    generate_dataset(root, participants=[1], series=[1], seed=1234)
    return root


@pytest.fixture(scope="session")
def prepared_env(tmp_path_factory):
    """Environment with BCI_CACHE_DIR holding the embedded default (stand-in + default models).

    Uses the user's cache when BCI_CACHE_DIR is set (CI sets none: a fresh folder, so the first-run path
    of generation and training is exercised here).
    """
    env = dict(os.environ)
    env.setdefault("BCI_CACHE_DIR", str(tmp_path_factory.mktemp("bci_cache")))
    env["PYTHONUNBUFFERED"] = "1"
    r = subprocess.run([sys.executable, str(REPO_ROOT / "run_pipeline.py"), "--prepare-only"], env=env,
                       capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return env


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
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()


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


@pytest.fixture
def graph_env(prepared_env, ros_domain) -> dict:
    """prepared_env (stand-in and models ready) on this test's ROS domain."""
    return dict(prepared_env, ROS_DOMAIN_ID=str(ros_domain))
