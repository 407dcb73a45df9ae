"""The offline install's refusals, and the container image built from the wheelhouse (opt-in).

The image test runs docker/build_local.sh: the wheelhouse (about 700 MB from the package index), a
Debian base made with debootstrap where none is there, the image build (apt-get, the set-up from the
wheelhouse, the default models' training) and the main job inside the container with the topic tool
against its graph. That takes longer than the suite allows for one test, so it runs only with
BCI_TEST_IMAGE=1 (BCI_IMAGE_WORK=DIR keeps and reuses the wheelhouse there). It removes its container,
its image, the base if it made it, and its work folder.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
SETUP = REPO_ROOT / "scripts" / "setup.sh"


def _setup(tmp_path: Path, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    # a virtual environment of its own: a refusal that did not happen must not touch the shared one
    return subprocess.run(["bash", str(SETUP), *args], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "BCI_PYTHON": sys.executable, "BCI_VENV": str(tmp_path / "venv"),
                               **(env or {})})


def test_from_wheelhouse_refuses_a_folder_that_is_not_one(tmp_path):
    r = _setup(tmp_path, "--from-wheelhouse", str(tmp_path))
    assert r.returncode == 2
    assert f"{tmp_path} is not a wheelhouse (no WHEELHOUSE.txt in it)" in r.stderr
    assert "scripts/setup.sh --wheelhouse DIR" in r.stderr


def test_from_wheelhouse_refuses_a_wheelhouse_of_another_python(tmp_path):
    (tmp_path / "WHEELHOUSE.txt").write_text("python=cp39\n")
    r = _setup(tmp_path, env={"BCI_WHEELHOUSE": str(tmp_path)})
    assert r.returncode == 2
    pyver = "%d.%d" % sys.version_info[:2]
    assert f"is for cp39, but {sys.executable} is Python {pyver}" in r.stderr


def _wheelhouse_with(tmp_path: Path, content: bytes, listed_sha256: str | None = None) -> Path:
    """A one-wheel wheelhouse for this Python whose manifest lists the wheel with the given sha256."""
    import hashlib

    tmp_path.mkdir(exist_ok=True)
    (tmp_path / "demo-1.0-py3-none-any.whl").write_bytes(content)
    digest = listed_sha256 or hashlib.sha256(content).hexdigest()
    (tmp_path / "MANIFEST.tsv").write_text("package\tversion\tsha256\tsize_bytes\tfile\n"
                                           f"demo\t1.0\t{digest}\t{len(content)}\tdemo-1.0-py3-none-any.whl\n")
    (tmp_path / "WHEELHOUSE.txt").write_text("python=cp%d%d\n" % sys.version_info[:2])
    return tmp_path


def test_verify_accepts_the_wheels_its_manifest_lists(tmp_path):
    r = subprocess.run(["bash", str(REPO_ROOT / "scripts" / "wheelhouse.sh"), "--verify",
                        str(_wheelhouse_with(tmp_path, b"a wheel"))], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr


def test_from_wheelhouse_refuses_a_wheel_that_differs_from_the_manifest(tmp_path):
    wheelhouse = _wheelhouse_with(tmp_path / "wheels", b"a wheel, damaged in the copy", listed_sha256="0" * 64)
    r = _setup(tmp_path, "--from-wheelhouse", str(wheelhouse))
    assert r.returncode == 2
    assert "wheels missing or not as MANIFEST.tsv" in r.stderr and "demo-1.0-py3-none-any.whl" in r.stderr


@pytest.mark.parametrize("args, message", [
    (["--wheelhouse"], "--wheelhouse needs a folder"),
    (["--from-wheelhouse", ""], "--from-wheelhouse needs a folder"),
    (["--offline"], "unknown argument '--offline'; expected none, --wheelhouse DIR or --from-wheelhouse DIR"),
])
def test_setup_refuses_bad_arguments(tmp_path, args, message):
    r = _setup(tmp_path, *args)
    assert r.returncode == 2
    assert message in r.stderr


def _engine_or_skip_reason() -> str | None:
    if os.environ.get("BCI_TEST_IMAGE") != "1":
        return "the image build and run take 20 minutes or more on 2 cores: set BCI_TEST_IMAGE=1 to run it"
    if shutil.which("podman"):
        return None
    if shutil.which("docker") and subprocess.run(["docker", "info"], capture_output=True).returncode == 0:
        return None
    return "neither podman nor a reachable docker daemon on this machine"


def _build_and_run(work: Path, tag: str) -> tuple[int, str, str]:
    """docker/build_local.sh in a process group of its own, ended whole (engine included) on a timeout."""
    proc = subprocess.Popen(["bash", str(REPO_ROOT / "docker" / "build_local.sh"), "--work", str(work),
                             "--tag", tag, "--remove"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=2400)
    except BaseException:   # the timeout, pytest-timeout's or Ctrl-C: the script's trap removes what it made
        os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=120)
        raise
    return proc.returncode, out, err


@pytest.mark.slow
@pytest.mark.timeout(2700)
def test_image_from_the_wheelhouse_decodes_every_window(tmp_path):
    reason = _engine_or_skip_reason()
    if reason:
        pytest.skip(reason)
    work = Path(os.environ.get("BCI_IMAGE_WORK") or tmp_path / "image_work")
    tag = f"localhost/bci-copilot-test:{os.getpid()}"
    try:
        rc, out, err = _build_and_run(work, tag)
        lines = [ln for ln in out.splitlines() if ln.startswith("summary: ")]
        if rc == 3:
            pytest.skip(f"no container engine: {err.strip().splitlines()[-1]}")
        assert rc == 0 and lines, err[-3000:]
        summary = json.loads(lines[-1][len("summary: "):])
        report = json.loads((work / "runs" / "latest" / "report.json").read_text())
    finally:
        if "BCI_IMAGE_WORK" not in os.environ:
            shutil.rmtree(work, ignore_errors=True)
    counts = report["counts"]
    assert counts["windows_expected"] > 0
    assert counts["windows_decoded"] == counts["windows_expected"], counts
    assert summary["run_exit"] == 0
    assert summary["midpoints_echoed"] >= 1, err[-2000:]
