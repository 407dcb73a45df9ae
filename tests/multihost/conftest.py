"""Fixtures for two hosts on one machine (network namespaces); runs of run_pipeline.py: tests/conftest.py."""
from __future__ import annotations

import pytest

from netns_hosts import TwoHosts, why_not_available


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
