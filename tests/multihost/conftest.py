"""Fixtures for two hosts on one machine (network namespaces) and for runs of run_pipeline.py in them."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from netns_hosts import TwoHosts, why_not_available

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def two_hosts():
    """Two namespaces joined by a veth pair; skipped, with the reason, where they cannot be made."""
    why = why_not_available()
    if why:
        pytest.skip(why)
    hosts = TwoHosts()
    try:
        yield hosts
    finally:
        hosts.close()


class Run:
    """run_pipeline.py as a child process (optionally in a namespace), its output collected as it comes."""

    def __init__(self, args, env, out: Path, host=None):
        argv = [sys.executable, str(ROOT / "run_pipeline.py"), "--out", str(out), *args]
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
