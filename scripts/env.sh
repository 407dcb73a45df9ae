# Source this file (after scripts/setup.sh) to get the project's environment in the current shell:
# the virtual environment, the built colcon workspace and safe ROS defaults.
_bci_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
_bci_venv="${BCI_VENV:-$_bci_root/.venv}"
if [ "${BCI_SYSTEM_ROS:-0}" = "1" ]; then set +u; . /opt/ros/jazzy/setup.bash; fi
export VIRTUAL_ENV="$_bci_venv"
export PATH="$_bci_venv/bin:$PATH"
export AMENT_PREFIX_PATH="$_bci_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$_bci_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
# colcon's setup scripts read unset variables: relax `set -u` while sourcing them
case $- in *u*) _bci_nounset=1; set +u ;; *) _bci_nounset=0 ;; esac
# shellcheck disable=SC1091
. "$_bci_root/ros_ws/install/local_setup.sh"
[ "$_bci_nounset" = 1 ] && set -u
# Keep discovery on this host unless the user says otherwise (a demo never reaches a lab's network).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Offscreen rendering without a GPU.
export MUJOCO_GL="${MUJOCO_GL:-osmesa}"
export PYOPENGL_PLATFORM="${PYOPENGL_PLATFORM:-osmesa}"
export BCI_ROOT="$_bci_root"
unset _bci_root _bci_venv _bci_nounset
