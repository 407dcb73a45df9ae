"""The copilot's sensor source: what drives its state machine besides the EEG. ROS-free.

Three modes, each with its own trained and calibrated copilot (a checkpoint names its mode in its
metadata, ``sensor_mode``, and is refused in another):

* ``none`` (the default): **EEG only (classifier + critic)**, what a deployed BCI has. The state machine
  follows the label model alone (the knowledge graph as a hidden Markov model); the critic is trained on
  the states of that machine.
* ``recorded``: **recorded grasp**: the participant's recorded grip force, load force and object height on
  ``sensors/grasp`` drive the machine (the paper's "external sensor information"). The machine is then
  told the true motion phase; the label model takes over where the sensors go silent.
* ``robot``: **robot touch**: the simulated robot's own grip on ``robot/touch`` (the same channels,
  grip_force_n, load_force_n, object_height_m, on the EEG sample clock) drives the machine; the runner
  remaps the copilot's ``sensors/grasp`` to ``robot/touch``.

The machine's own modes (``state_machine.MODE_SENSORS`` / ``MODE_LABEL_MODEL``: driven by live sensors
or by the label model) are per point; a sensor mode fixes which of them can occur and so which
threshold sets a copilot holds (:func:`machine_modes`).
"""
from __future__ import annotations

from bci_common.graph import TOPICS

from .state_machine import MODE_LABEL_MODEL, MODE_SENSORS

__all__ = ["SENSOR_NONE", "SENSOR_RECORDED", "SENSOR_ROBOT", "SENSOR_MODES", "SENSOR_MODE_LABELS",
           "ROBOT_TOUCH_TOPIC", "SensorModeMismatch", "check_sensor_mode", "machine_modes", "uses_sensors",
           "machine_mode_label", "LEGACY_SENSOR_MODE"]

SENSOR_NONE = "none"
SENSOR_RECORDED = "recorded"
SENSOR_ROBOT = "robot"
#: In the order tables list them: the EEG-only BCI headline first.
SENSOR_MODES = (SENSOR_NONE, SENSOR_RECORDED, SENSOR_ROBOT)
#: How logs, reports and tables name each mode.
SENSOR_MODE_LABELS = {SENSOR_NONE: "EEG only (classifier + critic)",
                      SENSOR_RECORDED: "recorded grasp (the participant's grip and load forces, object height)",
                      SENSOR_ROBOT: "robot touch (the simulated robot's own grip)"}
#: The topic the simulator publishes the robot's touch on (relative: a namespace applies).
ROBOT_TOUCH_TOPIC = TOPICS["robot_touch"]
#: The mode of a checkpoint that names none: such copilots were trained on sensor-driven states.
LEGACY_SENSOR_MODE = SENSOR_RECORDED


class SensorModeMismatch(ValueError):
    """A copilot checkpoint used in another sensor mode than it was trained for; the message names both."""


def check_sensor_mode(value, what: str = "sensor_mode") -> str:
    """``value`` if it is one of :data:`SENSOR_MODES`, else a ValueError naming ``what`` and the choices."""
    if not isinstance(value, str) or value not in SENSOR_MODES:
        raise ValueError(f"{what} is {value!r}; expected one of {', '.join(SENSOR_MODES)} (none: EEG only; "
                         f"recorded: the participant's recorded grasp on sensors/grasp; robot: the robot's touch "
                         f"on {ROBOT_TOUCH_TOPIC})")
    return value


def uses_sensors(sensor_mode: str) -> bool:
    """Whether the machine takes a sensor stream in this mode (``recorded`` and ``robot``)."""
    return check_sensor_mode(sensor_mode) != SENSOR_NONE


def machine_modes(sensor_mode: str) -> tuple[str, ...]:
    """The machine modes that occur in a sensor mode, each with its calibrated threshold set: the label
    model alone without sensors; with them, sensor-driven and (where the sensors go silent) the label model."""
    return (MODE_SENSORS, MODE_LABEL_MODEL) if uses_sensors(sensor_mode) else (MODE_LABEL_MODEL,)


def machine_mode_label(sensor_mode: str, machine_mode: str) -> str:
    """How a table names the points of one machine mode of a copilot of ``sensor_mode``."""
    check_sensor_mode(sensor_mode)
    if sensor_mode == SENSOR_NONE:
        return SENSOR_MODE_LABELS[SENSOR_NONE]
    short = "recorded grasp" if sensor_mode == SENSOR_RECORDED else "robot touch"
    if machine_mode == MODE_SENSORS:
        return f"{short} (sensors drive the machine)"
    return f"{short} copilot, sensors silent (label model alone)"
