"""The graph's constants, defined once: topic names, sensor channels, trial events, frames. ROS-free.

Every package imports these from here (this module imports nothing, so the ROS-free cores may use it).
Topic names are relative: a node started in a namespace (``--ros-args -r __ns:=/lab1``) publishes and
subscribes under it, and ``-r eeg/raw:=/other`` moves one topic.
"""
from __future__ import annotations

__all__ = ["TOPICS", "SIGNAL_TOPICS", "SENSOR_CHANNELS", "TRIAL_START", "LED_ON", "LED_OFF", "TRIAL_END",
           "EVENT_NAMES", "EVENT_CODES", "EVENT_ORDER", "DATASET_FRAME", "ROBOT_BASE_FRAME"]

#: Every topic of the graph by role, as relative names (DESIGN.md's table, without the leading '/').
TOPICS = {
    "eeg": "eeg/raw",
    "emg": "emg/raw",
    "kinematics": "kinematics/true",
    "sensors": "sensors/grasp",
    "events": "trial/events",
    "clock": "clock",
    "hand": "decoder/hand",
    "midpoint": "decoder/midpoint",
    "verdict": "copilot/verdict",
    "target": "copilot/target",
    "joint_states": "joint_states",
    "ee_pose": "arm/ee_pose",
    "diagnostics": "diagnostics",
}
#: The source's signal streams (bci_interfaces/NeuroFrame), stream name -> topic.
SIGNAL_TOPICS = {k: TOPICS[k] for k in ("eeg", "emg", "kinematics", "sensors")}

#: Channels of /sensors/grasp (the copilot's external sensors), in order: N, N, m.
SENSOR_CHANNELS = ("grip_force_n", "load_force_n", "object_height_m")

#: Trial event codes, as the constants of bci_interfaces/TrialEvent.
TRIAL_START, LED_ON, LED_OFF, TRIAL_END = 0, 1, 2, 3
#: code -> name, as TrialEvent.event_name carries it.
EVENT_NAMES = {TRIAL_START: "trial_start", LED_ON: "led_on", LED_OFF: "led_off", TRIAL_END: "trial_end"}
#: name -> code.
EVENT_CODES = {name: code for code, name in EVENT_NAMES.items()}
#: Order of events that fall on the same sample (a trial starts before its LED turns on, ...).
EVENT_ORDER = {name: code for code, name in EVENT_NAMES.items()}

#: The dataset's tracker frame (REP-103 metres) and the robot's base frame.
DATASET_FRAME = "way_eeg_gal"
ROBOT_BASE_FRAME = "panda_link0"
