"""The copilot node's parameters, declared once (bci_common.parameters): the node declares them, the
README's table is generated from them, and run_pipeline.py checks a run's values against them before
anything starts. Importable without torch or rclpy."""
from __future__ import annotations

from .sensor_modes import ROBOT_TOUCH_TOPIC, SENSOR_MODES, SENSOR_NONE

__all__ = ["PARAMS"]

PARAMS = {
    "checkpoint": ("", "copilot checkpoint (.pt with its .json); empty: the embedded default copilot for the "
                       "default decoder, trained on first use"),
    "use_emg": (False, "with checkpoint empty: the default copilot of the EEG+EMG default decoder"),
    "sensor_mode": (SENSOR_NONE, f"what drives the state machine besides the EEG, one of {', '.join(SENSOR_MODES)}: "
                                 "none (EEG only: the label model alone), recorded (the participant's recorded grasp "
                                 "on sensors/grasp and the LED events), robot (the robot's touch: sensors/grasp "
                                 f"remapped to {ROBOT_TOUCH_TOPIC}); the checkpoint must be of this mode (empty: "
                                 "the default copilot of the mode)", {"choices": SENSOR_MODES}),
    "target_retained_fraction": (0.8, "fraction (0..1] of points to keep; thresholds are re-selected from the "
                                      "checkpoint's validation curve", {"positive": True, "range": (None, 1.0)}),
    "sensor_timeout_s": (0.5, "s a point waits for sensor samples up to its window before the machine falls back "
                              "to the label model", {"positive": True, "range": (None, 600.0)}),
    "window_match_timeout_s": (1.0, "s a point waits for the EEG of its window before it is judged unmatched",
                               {"positive": True, "range": (None, 600.0)}),
    "max_batch": (32, "most points judged in one batch (one forward pass of each network) when several are ready "
                      "(past about 64 a point costs more, not less: the batch's buffers no longer fit the caches)",
                  {"range": (1, 100_000)}),
    "decoder_checkpoint": ("", "optional: the decoder checkpoint in use; a copilot of another decoder is refused "
                               "at start"),
    "max_buffer_s": (120.0, "s of filtered EEG (signal time) kept for matching windows: a point whose window is older "
                             "than this when judged is judged with the window's features scored before it left "
                             "(max_backlog_s), or unmatched off the schedule (7.7 MB of 32-channel float32 EEG)",
                     {"positive": True, "range": (None, 3600.0)}),
    "max_backlog_s": (3600.0, "s of signal a point may come after its window and still be judged: a scheduled "
                              "window about to leave the EEG buffer is scored first and its features (about 200 bytes) "
                              "kept this long, so a decoder that falls behind costs latency, not verdicts",
                      {"range": (0.0, 86_400.0)}),
    "diagnostics_period_s": (1.0, "s between /diagnostics messages", {"range": (0.01, 3600.0)}),
    "threads": (1, "torch CPU threads", {"range": (1, 256)}),
    "runtime": ("onnx", "inference runtime of the label model and the critic: 'onnx' (exported at start and "
                        "served by ONNX Runtime, one thread; the least CPU per window), 'torchscript' (traced and "
                        "frozen) or 'eager' (PyTorch); a network whose outputs differ from PyTorch's by more than "
                        "1e-5, or a runtime not installed, falls back to the next with a warning",
                {"choices": ("onnx", "torchscript", "eager")}),
}
