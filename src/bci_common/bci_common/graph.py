"""The graph's constants, defined once: topic names, sensor channels, trial events, frames. ROS-free.

Every package imports these from here (this module imports nothing, so the ROS-free cores may use it).
Topic names are relative: a node started in a namespace (``--ros-args -r __ns:=/lab1``) publishes and
subscribes under it, and ``-r eeg/raw:=/other`` moves one topic.
"""
from __future__ import annotations

__all__ = ["TOPICS", "SIGNAL_TOPICS", "SENSOR_CHANNELS", "MARKER_CHANNEL", "SENSOR_STREAM_CHANNELS",
           "marker_value", "marker_events", "TRIAL_START", "LED_ON", "LED_OFF", "TRIAL_END",
           "EVENT_NAMES", "EVENT_CODES", "EVENT_ORDER", "DATASET_FRAME", "ROBOT_BASE_FRAME"]

#: Every topic of the graph by role, as relative names (docs/design.md's table, without the leading '/').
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
    "robot_touch": "robot/touch",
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

#: The sample-aligned trigger channel that /sensors/grasp carries after SENSOR_CHANNELS, as an amplifier
#: delivers its triggers: 0 on most samples; on a sample where trial events fall, the sum of
#: ``1 << code`` over them (:func:`marker_value`). An event thus reaches a subscriber in the same message
#: as the sample it belongs to, whatever the order topics are delivered in; /trial/events still carries
#: every event with its metadata (participant, series, lift, weight, surface).
MARKER_CHANNEL = "trial_marker"
#: Channels of /sensors/grasp as the replay publishes them.
SENSOR_STREAM_CHANNELS = SENSOR_CHANNELS + (MARKER_CHANNEL,)


def marker_value(event_codes) -> float:
    """The trigger channel's value on a sample where the events ``event_codes`` (TrialEvent codes) fall."""
    v = 0
    for c in event_codes:
        if int(c) not in EVENT_NAMES:
            raise ValueError(f"unknown trial event code {c!r}; expected one of {sorted(EVENT_NAMES)}")
        v |= 1 << int(c)
    return float(v)


def marker_events(value) -> list[str]:
    """Names of the events a trigger-channel value holds, in :data:`EVENT_ORDER` (``[]`` for 0 or NaN)."""
    try:
        v = int(value)
    except (TypeError, ValueError, OverflowError):  # NaN or inf: no trigger readable on this sample
        return []
    if v != value or v < 0:
        return []
    return [EVENT_NAMES[c] for c in sorted(EVENT_NAMES) if v & (1 << c)]

#: The dataset's tracker frame (REP-103 metres) and the robot's base frame.
DATASET_FRAME = "way_eeg_gal"
ROBOT_BASE_FRAME = "panda_link0"
