"""The copilot evaluation's baselines: random drop, random drop within the same states, whole-state drop."""
from __future__ import annotations

import numpy as np
import pytest

from copilot_node.evaluate import baseline_rows, gating_baselines
from copilot_node.states import STATE_NAMES
from decoder_node.metrics import headline_point


def _points(n_lifts=20, n=50, seed=0):
    """Decoded points whose error is large at rest (RETURNING, state 4) and varies within every state."""
    rng = np.random.default_rng(seed)
    lift_of = np.repeat(np.arange(n_lifts), n)
    state = np.tile(np.repeat(np.arange(5), n // 5), n_lifts)
    true = rng.normal(size=(lift_of.size, 3)) * [0.03, 0.10, 0.02] + [0.0, 0.3, 0.1]
    noise_sd = rng.uniform(0.002, 0.12, lift_of.size) ** 2 / 0.06 * np.where(state == 4, 1.6, 1.0)
    pred = true + rng.normal(size=true.shape) * noise_sd[:, None]
    return pred, true, state, lift_of, noise_sd


def test_random_and_whole_state_baselines():
    pred, true, state, lift_of, _ = _points()
    unrely = np.zeros(state.size, bool)
    rng = np.random.default_rng(1)
    acc = rng.uniform(size=state.size) < 0.8
    b = gating_baselines(pred, true, acc, state, unrely, lift_of, n_draws=300, n_boot=200)
    assert b["retained_fraction"] == pytest.approx(acc.mean())
    ung = headline_point(pred, true)
    assert b["ungated"]["pcc_mean"] == pytest.approx(ung["pcc_mean"], abs=1e-9)
    # random dropping of the same fraction neither helps nor hurts on average, and spreads
    r = b["random"]
    assert abs(r["pcc_mean"] - ung["pcc_mean"]) < 3 * r["pcc_mean_sd"] and r["pcc_mean_sd"] > 0
    assert r["pcc_mean_lo"] < r["pcc_mean"] < r["pcc_mean_hi"]
    # a random gating does not beat random dropping
    assert not b["verdict"]["beats_random"]
    # whole-state drops: every state, its retained fraction and figures on the points it keeps
    assert set(b["whole_state"]) == set(STATE_NAMES)
    for s_id, name in enumerate(STATE_NAMES):
        w = b["whole_state"][name]
        keep = state != s_id
        assert w["retained_fraction"] == pytest.approx(keep.mean())
        assert w["pcc_mean"] == pytest.approx(headline_point(pred[keep], true[keep])["pcc_mean"], abs=1e-9)
    assert b["verdict"]["best_whole_state_drop"] == "RETURNING"  # the worst-decoded state
    rows = baseline_rows({"baselines": b})
    assert [row["gating"] for row in rows[:4]] == ["none (all points)", "copilot (critic + state thresholds)",
                                                   "random drop, same fraction",
                                                   "random drop within the same states"]
    assert len(rows) == 4 + 5


def test_dropping_a_whole_state_is_not_credited_to_the_critic():
    pred, true, state, lift_of, _ = _points()
    unrely = np.zeros(state.size, bool)
    acc = state != 4  # "gating" that only drops the rest phase
    b = gating_baselines(pred, true, acc, state, unrely, lift_of, n_draws=100, n_boot=200)
    v = b["verdict"]
    assert v["gain_pcc_mean"] > 0 and v["beats_random"]  # it beats random dropping ...
    assert not v["beats_state_matched_random"]  # ... but the same states dropped at random do as well
    assert b["state_matched_random"]["pcc_mean"] == pytest.approx(b["gated"]["pcc_mean"], abs=1e-9)
    assert not v["beats_every_whole_state_drop"]  # and it is exactly the RETURNING drop
    assert any("critic adds nothing" in line for line in v["summary"])


def test_a_critic_that_ranks_points_within_states_beats_every_baseline():
    pred, true, state, lift_of, noise_sd = _points()
    unrely = np.zeros(state.size, bool)
    acc = np.ones(state.size, bool)
    for s_id in range(5):  # drop the 20 % noisiest points of each state
        idx = np.flatnonzero(state == s_id)
        acc[idx[np.argsort(noise_sd[idx])[-idx.size // 5:]]] = False
    b = gating_baselines(pred, true, acc, state, unrely, lift_of, n_draws=200, n_boot=300)
    v = b["verdict"]
    assert v["beats_random"] and v["beats_state_matched_random"] and v["beats_every_whole_state_drop"]
    assert v["gain_significant"] and b["gain"]["pcc_mean_lo"] > 0
    assert b["gated"]["rmse_cm"] < b["random"]["rmse_cm_lo"]
