#!/usr/bin/env bash
# Sets the project up from a fresh clone, idempotently:
#   1. a virtual environment (.venv, or $BCI_VENV) with the pinned dependencies of requirements.txt
#      and constraints.txt (torch==2.13.0, the CPU build where PyTorch's CPU index is reachable);
#   2. the Debian libraries offscreen rendering needs (libosmesa6), when missing and apt-get is usable;
#   3. the colcon workspace ros_ws (bci_interfaces and the four node packages, --symlink-install).
# Each step is skipped when what it depends on has not changed, so a second run takes seconds.
#
# BCI_SYSTEM_ROS=1 (the docker image): ROS 2 Jazzy comes from /opt/ros/jazzy instead of PyPI; the virtual
# environment then sees the system packages and only the non-ROS requirements are installed into it.
# Afterwards `source scripts/env.sh` puts the environment in the current shell.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${BCI_VENV:-$ROOT/.venv}"
PYTHON="${BCI_PYTHON:-python3.11}"
log() { printf '[setup] %s\n' "$*" >&2; }

command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
pyver="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$pyver" != "3.11" ] && [ "$pyver" != "3.12" ]; then
  log "Python $pyver found; the ROS 2 Jazzy wheels need Python 3.11 (or 3.12). Set BCI_PYTHON to one."
  exit 1
fi

# ---- 1. virtual environment -------------------------------------------------------------------
SYSTEM_ROS="${BCI_SYSTEM_ROS:-0}"
REQS="$ROOT/requirements.txt"
VENV_ARGS=()
if [ "$SYSTEM_ROS" = "1" ]; then
  # shellcheck disable=SC1091
  set +u; . /opt/ros/jazzy/setup.bash; set -u
  REQS="$(mktemp)"
  grep -vE '^(ros-jazzy-|colcon-|catkin-pkg)' "$ROOT/requirements.txt" > "$REQS"
  VENV_ARGS=(--system-site-packages)
fi
req_hash="$(cat "$REQS" "$ROOT/constraints.txt" | sha256sum | cut -d' ' -f1)"
if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$VENV/.requirements.sha256" 2>/dev/null)" != "$req_hash" ]; then
  log "creating the virtual environment in $VENV (first time: about 2 minutes)"
  [ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "${VENV_ARGS[@]}" "$VENV"
  # torch: the CPU build wherever it can be had. PyPI's torch==2.13.0 is the CUDA build (about 3 GB of
  # nvidia-* wheels and triton); PyTorch's own CPU index serves 2.13.0+cpu (about 200 MB), which pip
  # prefers as the higher version once that index is added. BCI_PIP_ARGS (the user's own pip arguments)
  # or BCI_TORCH_INDEX="" leave the choice to pip's configuration.
  TORCH_INDEX="${BCI_TORCH_INDEX-https://download.pytorch.org/whl/cpu}"
  TORCH_ARGS=()
  if [ -n "${BCI_PIP_ARGS:-}" ]; then
    torch_why="BCI_PIP_ARGS is set, so pip's own choice"
  elif [ -z "$TORCH_INDEX" ]; then
    torch_why="BCI_TORCH_INDEX is empty, so pip's own choice"
  elif "$VENV/bin/python" - "$TORCH_INDEX" >/dev/null 2>&1 <<'PY'
import os, sys, urllib.parse, urllib.request
url = sys.argv[1].rstrip("/")
if url.startswith("file://"):   # a local copy of the index (PEP 503 folders)
    sys.exit(0 if os.path.isdir(os.path.join(urllib.parse.urlparse(url).path, "torch")) else 1)
urllib.request.urlopen(url + "/torch/", timeout=8)
PY
  then
    TORCH_ARGS=(--extra-index-url "$TORCH_INDEX"); torch_why="from PyTorch's CPU index $TORCH_INDEX"
  else
    torch_why="$TORCH_INDEX is not reachable, so what pip's configuration gives"
  fi
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check ${BCI_PIP_ARGS:-} "${TORCH_ARGS[@]}" \
      -r "$REQS" -c "$ROOT/constraints.txt" 2> >(grep -v "^WARNING: Location" >&2)
  log "torch $("$VENV/bin/python" -c 'import torch; v = torch.version.cuda; print(torch.__version__ + (": the CUDA " + v + " build" if v else ": the CPU build"))') ($torch_why)"
  echo "$req_hash" > "$VENV/.requirements.sha256"
else
  log "virtual environment up to date ($VENV)"
fi

# ---- 2. offscreen rendering (OSMesa) ------------------------------------------------------------
LDCONFIG="$(command -v ldconfig || echo /sbin/ldconfig)"   # /sbin is not on every user's PATH
if ! "$LDCONFIG" -p 2>/dev/null | grep -q libOSMesa; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    log "installing libosmesa6 for offscreen rendering"
    (apt-get install -y -qq libosmesa6 >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq libosmesa6 >/dev/null 2>&1; }) \
      || log "could not install libosmesa6: rendering will be unavailable (the rest works)"
  else
    log "libOSMesa not found and apt-get is not usable: rendering will be unavailable (the rest works)"
  fi
fi

# ---- 3. colcon workspace ----------------------------------------------------------------------
WS="$ROOT/ros_ws"
ws_hash="$( (cd "$WS" && find -L src cmake -type f \( -name '*.msg' -o -name 'CMakeLists.txt' -o -name 'package.xml' \
            -o -name 'setup.py' -o -name 'setup.cfg' -o -name '*.cmake' \) -not -path '*/__pycache__/*' | sort \
            | xargs sha256sum; echo "$VENV") | sha256sum | cut -d' ' -f1)"
if [ ! -f "$WS/install/local_setup.sh" ] || [ "$(cat "$WS/install/.workspace.sha256" 2>/dev/null)" != "$ws_hash" ]; then
  log "building ros_ws with colcon (about 20 s)"
  (
    cd "$WS"
    rm -rf build install log
    if [ "$SYSTEM_ROS" = "1" ]; then
      COLCON=colcon; EXTRA=()   # a real ROS install: the wheel include rewrite is not needed
    else
      export PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
      COLCON="$VENV/bin/colcon"; EXTRA=(-DCMAKE_PROJECT_INCLUDE="$WS/cmake/fix_wheel_include_dirs.cmake")
    fi
    "$COLCON" --log-base log build --symlink-install --event-handlers console_direct- \
      --cmake-args "${EXTRA[@]}" -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
      > "$WS/colcon-build.log" 2>&1 || { tail -40 "$WS/colcon-build.log" >&2; log "colcon build failed (full log: ros_ws/colcon-build.log)"; exit 1; }
  )
  echo "$ws_hash" > "$WS/install/.workspace.sha256"
else
  log "ros_ws up to date"
fi
log "ready: source scripts/env.sh"
