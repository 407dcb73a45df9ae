"""Motion-state labels from a lift's event times (copilot_node.states)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from copilot_node.states import (STATE_NAMES, UNLABELLED, MotionState, motion_state_labels, state_boundaries_s,
                                 state_name)
from bci_data.dataset import LiftEvents

# P1's mean event times (docs/way-eeg-gal.md), seconds of window time
EVENTS = LiftEvents(led_on_s=2.0, led_off_s=5.61, hand_start_s=2.34, first_digit_touch_s=3.07,
                    both_digit_touch_s=3.09, load_phase_start_s=3.14, lift_off_s=3.35, replace_s=6.38,
                    both_released_s=6.60, hand_stop_s=7.12, grip_aperture_max_s=2.88)


def test_states_match_the_verdict_message_constants():
    from bci_interfaces.msg import CopilotVerdict

    for s in MotionState:
        assert getattr(CopilotVerdict, s.name) == int(s)
    assert CopilotVerdict.UNRELY == 5
    assert state_name(5) == "UNRELY" and state_name(-1) == "UNLABELLED"
    with pytest.raises(ValueError, match="state must be"):
        state_name(7)


def test_labels_follow_the_documented_mapping():
    t = np.arange(0, 9.8, 0.002)
    lab = motion_state_labels(EVENTS, t)

    def at(ts):
        return STATE_NAMES[lab[int(round(ts / 0.002))]]

    # rest before the cue and after hand stop: RETURNING; cue -> touch: SEARCHING (reaction time included)
    assert at(0.0) == at(1.99) == "RETURNING"
    assert at(2.0) == at(2.2) == at(2.34) == at(3.06) == "SEARCHING"
    assert at(3.08) == at(3.34) == "LIFTING"
    assert at(3.36) == at(5.6) == "HOLDING"
    assert at(5.62) == at(6.38) == at(6.58) == "PUTTING"
    assert at(6.62) == at(7.12) == at(9.7) == "RETURNING"
    # each state occupies the documented span, to the sample
    n = np.bincount(lab, minlength=5) * 0.002
    assert n[MotionState.SEARCHING] == pytest.approx(3.07 - 2.0, abs=0.003)
    assert n[MotionState.LIFTING] == pytest.approx(3.35 - 3.07, abs=0.003)
    assert n[MotionState.HOLDING] == pytest.approx(5.61 - 3.35, abs=0.003)
    assert n[MotionState.PUTTING] == pytest.approx(6.60 - 5.61, abs=0.003)


def test_fallbacks_and_unlabelled_lifts():
    t = np.arange(0, 9.8, 0.002)
    ev = LiftEvents(**{**EVENTS.as_dict(), "first_digit_touch_s": math.nan, "both_released_s": math.nan})
    b = state_boundaries_s(ev)
    assert b[1] == pytest.approx(3.09)  # both-digit touch stands in for the first touch
    assert b[4] == pytest.approx(6.38)  # replacement stands in for the release
    no_lift_off = LiftEvents(**{**EVENTS.as_dict(), "lift_off_s": math.nan})
    assert state_boundaries_s(no_lift_off) is None
    assert np.all(motion_state_labels(no_lift_off, t) == UNLABELLED)
    out_of_order = LiftEvents(**{**EVENTS.as_dict(), "led_off_s": 3.0})  # LED off before lift-off
    assert np.all(motion_state_labels(out_of_order, t) == UNLABELLED)
    with pytest.raises(TypeError, match="LiftEvents"):
        motion_state_labels(object(), t)
    with pytest.raises(ValueError, match="1-D"):
        motion_state_labels(EVENTS, t.reshape(-1, 2))


def test_stand_in_lifts_are_all_labelled(standin_root):
    from copilot_node.states import lift_state_labels
    from bci_data.dataset import WayEegGal

    lifts = WayEegGal(standin_root).lifts(1, 1)
    for lift in lifts:
        lab = lift_state_labels(lift)
        assert lab.shape == (lift.n_samples,)
        # every lift runs RETURNING -> SEARCHING -> LIFTING -> HOLDING -> PUTTING -> RETURNING
        runs = [int(lab[0])] + [int(v) for i, v in enumerate(lab[1:], 1) if v != lab[i - 1]]
        assert runs == [4, 0, 1, 2, 3, 4], (lift.lift, runs)
