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
#
# Without internet (a lab's acquisition PC, a container build), from a wheelhouse made where there is one:
#   scripts/setup.sh --wheelhouse DIR        fill DIR with every pinned package as wheels (scripts/wheelhouse.sh)
#   scripts/setup.sh --from-wheelhouse DIR   (or BCI_WHEELHOUSE=DIR) set up from DIR alone: pip --no-index,
#                                            colcon from the same wheels; libosmesa6 only if already there
# Afterwards `source scripts/env.sh` puts the environment in the current shell.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${BCI_VENV:-$ROOT/.venv}"
PYTHON="${BCI_PYTHON:-python3.11}"
log() { printf '[setup] %s\n' "$*" >&2; }
WHEELHOUSE="${BCI_WHEELHOUSE:-}"
MAKE_WHEELHOUSE=""
case "${1:-}" in
  "") ;;
  --wheelhouse|--from-wheelhouse)
    [ $# -eq 2 ] && [ -n "$2" ] || { log "$1 needs a folder: scripts/setup.sh $1 DIR"; exit 2; }
    if [ "$1" = --wheelhouse ]; then MAKE_WHEELHOUSE="$2"; else WHEELHOUSE="$2"; fi ;;
  *) log "unknown argument '$1'; expected none, --wheelhouse DIR or --from-wheelhouse DIR"; exit 2 ;;
esac

command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
pyver="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
if [ "$pyver" != "3.11" ] && [ "$pyver" != "3.12" ]; then
  log "Python $pyver found; the ROS 2 Jazzy wheels need Python 3.11 (or 3.12). Set BCI_PYTHON to one."
  exit 1
fi
if [ -n "$MAKE_WHEELHOUSE" ]; then
  BCI_PYTHON="$PYTHON" exec bash "$ROOT/scripts/wheelhouse.sh" "$MAKE_WHEELHOUSE"
fi
PIP_SOURCE_ARGS=()
if [ -n "$WHEELHOUSE" ]; then
  info="$WHEELHOUSE/WHEELHOUSE.txt"
  [ -f "$info" ] || { log "$WHEELHOUSE is not a wheelhouse (no WHEELHOUSE.txt in it); make one where there is internet: scripts/setup.sh --wheelhouse DIR"; exit 2; }
  made_for="$(sed -n 's/^python=//p' "$info")"
  [ "$made_for" = "cp${pyver/./}" ] || { log "the wheelhouse $WHEELHOUSE is for $made_for, but $PYTHON is Python $pyver: make it with Python $pyver (BCI_PYTHON)"; exit 2; }
  grep -qx "requirements_sha256=$(cat "$ROOT/requirements.txt" "$ROOT/constraints.txt" | sha256sum | cut -d' ' -f1)" "$info" \
    || log "the wheelhouse $WHEELHOUSE was made for other requirements.txt/constraints.txt than these: pip may miss a pin"
  bash "$ROOT/scripts/wheelhouse.sh" --verify "$WHEELHOUSE" || exit 2
  PIP_SOURCE_ARGS=(--no-index --find-links "$WHEELHOUSE")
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
  if [ -n "$WHEELHOUSE" ]; then
    TORCH_ARGS=(); torch_why="from the wheelhouse $WHEELHOUSE"
  else
    # torch: the CPU build wherever it can be had (scripts/torch_index.sh says how it is chosen)
    # shellcheck disable=SC1091
    . "$ROOT/scripts/torch_index.sh"
    bci_torch_args "$VENV/bin/python"
  fi
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "${PIP_SOURCE_ARGS[@]}" ${BCI_PIP_ARGS:-} "${TORCH_ARGS[@]}" \
      -r "$REQS" -c "$ROOT/constraints.txt" 2> >(grep -v "^WARNING: Location" >&2)
  log "torch $("$VENV/bin/python" -c 'import torch; v = torch.version.cuda; print(torch.__version__ + (": the CUDA " + v + " build" if v else ": the CPU build"))') ($torch_why)"
  echo "$req_hash" > "$VENV/.requirements.sha256"
else
  log "virtual environment up to date ($VENV)"
fi

# ---- 2. offscreen rendering (OSMesa) ------------------------------------------------------------
LDCONFIG="$(command -v ldconfig || echo /sbin/ldconfig)"   # /sbin is not on every user's PATH
if ! "$LDCONFIG" -p 2>/dev/null | grep -q libOSMesa; then
  if [ -n "$WHEELHOUSE" ]; then
    log "libOSMesa not found: --render is unavailable (the rest works); install the Debian/Ubuntu package libosmesa6 for it"
  elif [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    log "installing libosmesa6 for offscreen rendering"
    (apt-get install -y -qq libosmesa6 >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq libosmesa6 >/dev/null 2>&1; }) \
      || log "could not install libosmesa6: rendering will be unavailable (the rest works)"
  else
    log "libOSMesa not found and apt-get is not usable: rendering will be unavailable (the rest works)"
  fi
fi

# ---- 3. colcon workspace ----------------------------------------------------------------------
WS="$ROOT/ros_ws"
ws_hash="$( (cd "$WS" && find -L src cmake -type f \( -name '*.msg' -o -name '*.srv' -o -name 'CMakeLists.txt' -o -name 'package.xml' \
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
