"""End-to-end fixtures: the default stand-in and models, prepared once and shared by the e2e tests."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def prepared_env(tmp_path_factory):
    """Environment with BCI_CACHE_DIR holding the embedded default (stand-in + default models).

    Uses the user's cache when BCI_CACHE_DIR is set (CI sets none: a fresh folder, so the first-run path
    of generation and training is exercised here).
    """
    env = dict(os.environ)
    env.setdefault("BCI_CACHE_DIR", str(tmp_path_factory.mktemp("bci_cache")))
    env["PYTHONUNBUFFERED"] = "1"
    r = subprocess.run([sys.executable, str(ROOT / "run_pipeline.py"), "--prepare-only"], env=env,
                       capture_output=True, text=True, timeout=1500)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return env
