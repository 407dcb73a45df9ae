"""Fixtures shared by the whole test tree.

Every test that starts ROS nodes gets its own ROS_DOMAIN_ID, with discovery limited to this host, so
tests never see each other, a running demo, or a lab's network.
"""
from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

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
