"""Motion states of the grasp-and-lift task and their per-sample labels from a lift's event times.

The five states follow the task's phases (bci_interfaces/CopilotVerdict holds the same constants).
Each sample of a lift is labelled from the lift's event times (seconds of window time, LED on = 2 s;
see docs/way-eeg-gal.md and ``bci_data.dataset.LiftEvents``):

=========  ==========================================  ==========================================
state      from (inclusive)                            to (exclusive)
=========  ==========================================  ==========================================
RETURNING  start of the window                         LED on (the cue to reach, LEDOn)
SEARCHING  LED on                                      first digit touch (tFirstDigitTouch)
LIFTING    first digit touch                           lift-off (tLiftOff)
HOLDING    lift-off                                    LED off (the cue to replace, LEDOff)
PUTTING    LED off                                     both digits released (tBothReleased)
RETURNING  both digits released                        end of the window
=========  ==========================================  ==========================================

* **Before hand start** (tHandStart): from the window's start to the LED cue the hand rests where the
  previous lift's return left it, waiting for the cue; that rest is RETURNING (the return ends at
  rest, and rest lasts until the next cue). From the cue to hand start (the reaction time, about
  0.34 s, while the reach is being prepared) is SEARCHING: the search for the object starts with
  the cue.
* **After hand stop** (tHandStop): the hand rests at the end of its return; that rest is RETURNING,
  until the next lift's cue.
* So every stretch of rest is RETURNING and every lift runs RETURNING -> SEARCHING -> LIFTING ->
  HOLDING -> PUTTING -> RETURNING. (Rest before and after a lift looks alike in the EEG and in the
  hand's position, so giving them one state keeps the classes separable.) LIFTING covers the grasp
  (first touch, preload, load phase) until the object leaves the table; HOLDING covers the lift of
  the object and the static hold; PUTTING covers the transport down from the LED-off cue (with the
  reaction time to it), the replacement and the release.
* Fallbacks for unknown (NaN) boundaries: LED on falls back to hand start; first digit touch falls
  back to both-digit touch, then to the start of the load phase; both digits released falls back to
  the replacement (tReplace). A lift whose boundaries remain unknown, or are not in time order, is
  not labelled: every sample gets ``UNLABELLED`` (-1) and the lift is left out of training and of
  per-state scores.

All functions here are ROS-free and work on numpy arrays.
"""
from __future__ import annotations

import enum
import math
from typing import Sequence

import numpy as np

__all__ = [
    "MotionState", "STATE_NAMES", "N_STATES", "UNRELY", "UNLABELLED", "state_name",
    "state_boundaries_s", "motion_state_labels", "lift_state_labels", "states_at_samples",
]


class MotionState(enum.IntEnum):
    """The five motion states, numbered as in bci_interfaces/CopilotVerdict."""

    SEARCHING = 0
    LIFTING = 1
    HOLDING = 2
    PUTTING = 3
    RETURNING = 4


#: Names of the five states, index = state id.
STATE_NAMES: tuple[str, ...] = tuple(s.name for s in MotionState)
#: Number of real motion states (UNRELY is virtual).
N_STATES: int = len(STATE_NAMES)
#: Virtual state id for a point whose classifier state differs from the machine's (CopilotVerdict.UNRELY).
UNRELY: int = 5
#: Label of a sample whose state cannot be derived from its lift's events.
UNLABELLED: int = -1
#: State of the samples after the k-th boundary (k = 0: before the LED cue).
_STATE_AFTER = np.array([4, 0, 1, 2, 3, 4], dtype=np.int8)

#: Event fields (LiftEvents attribute names) that open each state, in order, with fallbacks.
_BOUNDARY_FIELDS: tuple[tuple[str, ...], ...] = (
    ("led_on_s", "hand_start_s"),                                          # -> SEARCHING
    ("first_digit_touch_s", "both_digit_touch_s", "load_phase_start_s"),  # -> LIFTING
    ("lift_off_s",),                                                       # -> HOLDING
    ("led_off_s",),                                                        # -> PUTTING
    ("both_released_s", "replace_s"),                                      # -> RETURNING
)


def state_name(state: int) -> str:
    """Name of a state id: 'SEARCHING'..'RETURNING', 'UNRELY' (5) or 'UNLABELLED' (-1)."""
    state = int(state)
    if 0 <= state < N_STATES:
        return STATE_NAMES[state]
    if state == UNRELY:
        return "UNRELY"
    if state == UNLABELLED:
        return "UNLABELLED"
    raise ValueError(f"state must be 0..{N_STATES - 1}, {UNRELY} (UNRELY) or {UNLABELLED}, got {state}")


def _event(events, name: str) -> float:
    if not hasattr(events, name):
        raise TypeError(f"events must be a LiftEvents (with field {name!r}), got {type(events).__name__}")
    v = getattr(events, name)
    return float("nan") if v is None else float(v)


def state_boundaries_s(events) -> np.ndarray | None:
    """The four state boundaries of one lift, in seconds of window time.

    Parameters
    ----------
    events : bci_data.dataset.LiftEvents
        The lift's event times (s, window time; NaN when unknown).

    Returns
    -------
    numpy.ndarray of shape (5,) or None
        Start times (s) of SEARCHING, LIFTING, HOLDING, PUTTING and RETURNING, non-decreasing; None
        when a boundary is unknown after the documented fallbacks or the boundaries are out of time
        order. Samples before the first boundary are RETURNING (rest before the cue).
    """
    out = []
    for fields in _BOUNDARY_FIELDS:
        t = float("nan")
        for f in fields:
            t = _event(events, f)
            if math.isfinite(t):
                break
        if not math.isfinite(t):
            return None
        out.append(t)
    b = np.asarray(out, dtype=np.float64)
    if np.any(np.diff(b) < 0):
        return None
    return b


def motion_state_labels(events, t_s: np.ndarray) -> np.ndarray:
    """Per-sample motion-state labels of one lift.

    Parameters
    ----------
    events : bci_data.dataset.LiftEvents
        The lift's event times (s, window time).
    t_s : numpy.ndarray of shape (n,)
        Times of the samples to label (s, window time; e.g. ``lift.eeg_t_s``).

    Returns
    -------
    numpy.ndarray of shape (n,), int8
        State id per sample (``MotionState``), or ``UNLABELLED`` (-1) for every sample when the lift's
        boundaries are unknown (see the module docstring for the mapping).
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    if t_s.ndim != 1:
        raise ValueError(f"t_s must be 1-D (sample times in s), got shape {t_s.shape}")
    b = state_boundaries_s(events)
    if b is None:
        return np.full(t_s.shape, UNLABELLED, dtype=np.int8)
    # a sample at time t lies after k = (number of boundaries <= t) boundaries
    return _STATE_AFTER[np.searchsorted(b, t_s, side="right")]


def lift_state_labels(lift) -> np.ndarray:
    """Per-EEG-sample motion-state labels of a ``bci_data.dataset.Lift`` (shape (n_samples,), int8)."""
    if not hasattr(lift, "events") or not hasattr(lift, "eeg_t_s"):
        raise TypeError(f"lift must be an bci_data.dataset.Lift, got {type(lift).__name__}")
    return motion_state_labels(lift.events, lift.eeg_t_s)


def states_at_samples(labels: np.ndarray, sample_index: Sequence[int] | np.ndarray) -> np.ndarray:
    """Labels at given sample indices (e.g. each window's last sample); out-of-range indices raise."""
    labels = np.asarray(labels)
    idx = np.asarray(sample_index, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= labels.shape[0]):
        raise IndexError(f"sample indices {idx.min()}..{idx.max()} outside the lift's 0..{labels.shape[0] - 1}")
    return labels[idx]
