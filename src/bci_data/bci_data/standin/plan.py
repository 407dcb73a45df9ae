"""The series plan: conditions, event times of every lift and where each window sits in the series.

The real protocol's make-up, P1's event-time distributions and P1's spacing of lifts by block type
(docs/way-eeg-gal.md, "Where a window sits in the series").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .forces import LF_HOLD_N
from .participant import ParticipantModel
from .signals import FS

#: series make-up of the real protocol: block type, weight ids, surface ids, lifts
SERIES_MAKEUP = {
    **{s: (1, (1, 2, 4), (3,), 34) for s in (1, 4, 7, 8, 9)},
    **{s: (2, (2,), (1, 2, 3), 34) for s in (2, 6)},
    **{s: (3, (1, 2), (1, 3), 28) for s in (3, 5)},
}
#: time between consecutive LED-on cues by block type (s): median, log-SD, range. P1: 6.8 s
#: (5.7-8.6) in the weight series, about 15 s (12.9-19.7) in the friction and mixed series
LIFT_SPACING_S = {1: (6.8, 0.09, 5.7, 8.6), 2: (15.0, 0.11, 12.9, 19.7), 3: (15.0, 0.11, 12.9, 19.7)}
#: LED-on of every series' first lift on the series clock (P1's StartTime of lift 1)
FIRST_LED_ON_S = 2.002
#: a window starts this long before its LED-on (window time of the LED cue)
WINDOW_LEAD_S = 2.0
#: the hand rests at least this long between one lift's hand stop and the next reach
MIN_REST_S = 0.5


@dataclass
class LiftPlan:
    """Conditions and event times (window time, s) of one simulated lift."""

    weight_id: int
    surface_id: int
    prev_weight_id: int
    prev_surface_id: int
    t: dict = field(default_factory=dict)  # event name -> window time, s
    n_samples: int = 0
    start_sample: int = 0  # window start, sample of the continuous series


def _conditions(rng: np.random.Generator, series: int) -> tuple[int, list[tuple[int, int]]]:
    block, weights, surfaces, n = SERIES_MAKEUP[series]
    combos = [(w, s) for w in weights for s in surfaces]
    seq = [combos[i % len(combos)] for i in range(n)]
    rng.shuffle(seq)
    return block, seq


def _draw_events(rng: np.random.Generator, pm: ParticipantModel, w: int, w_prev: int) -> dict:
    def clip(v, lo, hi):
        return float(min(max(v, lo), hi))

    e: dict[str, float] = {"LEDOn": 2.0}
    hs = clip(rng.normal(pm.hand_start_mean_s, 0.10), 2.12, 2.9)
    reach = clip(pm.reach_dur_s * math.exp(rng.normal(0.0, 0.08 / 0.73)), 0.45, 1.2)
    e["tHandStart"] = hs
    first = hs + reach
    thumb_first = rng.random() < 0.6
    d_both = clip(abs(rng.normal(0.0, 0.025)), 0.002, 0.1)
    e["tThumbTouch"] = first if thumb_first else first + d_both
    e["tIndTouch"] = first + d_both if thumb_first else first
    e["tFirstDigitTouch"] = first
    e["tBothDigitTouch"] = first + d_both
    frac = clip(rng.normal(0.74, 0.05), 0.55, 0.88)
    e["tGripAparture_Max"] = hs + frac * reach
    preload = clip(rng.normal(0.045, 0.03), 0.01, 0.15)
    load_start = e["tBothDigitTouch"] + preload
    # the load-force rate is planned for the weight expected from the last lift (sensorimotor
    # memory): a heavier object than expected prolongs the load phase, a lighter one shortens it
    expected = LF_HOLD_N[w_prev] if w_prev in LF_HOLD_N else LF_HOLD_N[2]
    load_dur = pm.load_dur_s * (LF_HOLD_N[w] / LF_HOLD_N[2]) ** 0.35
    load_dur *= (LF_HOLD_N[w] / expected) ** 0.3 * math.exp(rng.normal(0.0, 0.3))
    load_dur = clip(load_dur, 0.06, 0.8)
    lag = abs(rng.normal(0.0, 0.012))
    e["tBothStartLoadPhase"] = load_start
    if rng.random() < 0.5:
        e["tIndStartLoadPhase"], e["tThuStartLoadPhase"] = load_start, load_start - lag
    else:
        e["tIndStartLoadPhase"], e["tThuStartLoadPhase"] = load_start - lag, load_start
    e["tLiftOff"] = load_start + load_dur
    e["LEDOff"] = e["tLiftOff"] + clip(rng.normal(2.26, 0.12), 1.3, 3.0)
    e["tReplace"] = e["LEDOff"] + clip(rng.normal(0.76, 0.11), 0.45, 1.2)
    rel = clip(pm.release_dur_s * math.exp(rng.normal(0.0, 0.3)), 0.08, 0.6)
    e["tBothReleased"] = e["tReplace"] + rel
    lag = clip(abs(rng.normal(0.03, 0.03)), 0.0, rel - 0.02)
    if rng.random() < 0.5:
        e["tIndRelease"], e["tThuRelease"] = e["tBothReleased"], e["tBothReleased"] - lag
    else:
        e["tIndRelease"], e["tThuRelease"] = e["tBothReleased"] - lag, e["tBothReleased"]
    e["tHandStop"] = e["tBothReleased"] + clip(
        pm.stop_after_release_s * math.exp(rng.normal(0.0, 0.06 / 0.52)), 0.35, 0.8)
    # kinematic phase boundaries (not in AllLifts)
    e["_reach0"] = hs - 0.04
    e["_up_dur"] = clip(rng.normal(0.45, 0.06) * (1.1 if w == 4 else 1.0), 0.25, 0.6)
    e["_down_dur"] = clip(rng.normal(0.45, 0.07), 0.3, 0.62)
    e["_retract0"] = e["tBothReleased"] - 0.10
    e["_retract1"] = e["tHandStop"] + 0.12
    # load and grip forces decline together once the object touches the table (release phase)
    e["_unload_dur"] = clip(0.7 * rel * math.exp(rng.normal(0.0, 0.1)), 0.05, 0.4)
    return e


def plan_series(pm: ParticipantModel, series: int, seed: int) -> tuple[int, list[LiftPlan], int]:
    """Conditions, event times and window placement of every lift of a series.

    Returns
    -------
    block_type, plans, n_series_samples
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7002, pm.participant, int(series)]))
    block, seq = _conditions(rng, series)
    plans: list[LiftPlan] = []
    w_prev, s_prev = -1, -1
    for w, s in seq:
        plan = LiftPlan(weight_id=w, surface_id=s, prev_weight_id=w_prev, prev_surface_id=s_prev)
        plan.t = _draw_events(rng, pm, w, w_prev)
        plan.n_samples = int(round((plan.t["LEDOff"] + pm.window_tail_s + rng.normal(0.0, 0.04))
                                   * FS))
        plans.append(plan)
        w_prev, s_prev = w, s
    med, sd_log, lo, hi = LIFT_SPACING_S[block]
    lead = int(round(WINDOW_LEAD_S * FS))
    led = int(round(FIRST_LED_ON_S * FS))
    for i, plan in enumerate(plans):
        plan.start_sample = led - lead
        if i + 1 < len(plans):
            nxt = plans[i + 1]
            spacing = med * pm.spacing_scale * math.exp(rng.normal(0.0, sd_log))
            while not lo <= spacing <= hi:  # a truncated log-normal: P1's range, no pile-up at its ends
                spacing = med * pm.spacing_scale * math.exp(rng.normal(0.0, sd_log))
            # the next reach begins once this lift's hand has stopped and rested
            spacing = max(spacing, plan.t["tHandStop"] + MIN_REST_S - nxt.t["_reach0"])
            led += int(round(spacing * FS))
    last = plans[-1]
    n_total = last.start_sample + last.n_samples + int(round(rng.uniform(2.0, 4.0) * FS))
    return block, plans, n_total

