"""The copilot evaluation's baselines: random drop, random drop within the same states, whole-state drop."""
from __future__ import annotations

import numpy as np
import pytest

from copilot_node.evaluate import baseline_rows, gating_baselines
from copilot_node.states import STATE_NAMES
from bci_learning.metrics import headline_point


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
    acc = rng.uniform(size=state.size) < 0.9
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
    # state drops at the copilot's kept fraction: each state has 20 % of the points, more than the 10 %
    # dropped, so a random share of it is dropped (fraction-matched), mean over the draws
    assert set(b["whole_state"]) == set(STATE_NAMES)
    n_drop = int((~acc).sum())
    for s_id, name in enumerate(STATE_NAMES):
        w = b["whole_state"][name]
        assert w["fraction_matched"] and w["retained_fraction"] == pytest.approx(acc.mean())
        assert w["dropped_share_of_state"] == pytest.approx(n_drop / np.sum(state == s_id))
        assert w["pcc_mean_sd"] > 0
    assert b["verdict"]["best_whole_state_drop"] == "RETURNING"  # the worst-decoded state
    assert b["verdict"]["unmatched_state_drops"] == []
    rows = baseline_rows({"baselines": b})
    assert [row["gating"] for row in rows[:4]] == ["none (all points)", "copilot (critic + state thresholds)",
                                                   "random drop, same fraction",
                                                   "random drop within the same states"]
    assert len(rows) == 4 + 5 and rows[4]["gating"].endswith("(fraction-matched)")
    # dropping more than a state holds: the whole state is dropped and labelled as of another fraction
    acc30 = rng.uniform(size=state.size) < 0.7
    b30 = gating_baselines(pred, true, acc30, state, unrely, lift_of, n_draws=50, n_boot=0)
    for s_id, name in enumerate(STATE_NAMES):
        w = b30["whole_state"][name]
        keep = state != s_id
        assert not w["fraction_matched"] and w["retained_fraction"] == pytest.approx(keep.mean())
        assert w["pcc_mean"] == pytest.approx(headline_point(pred[keep], true[keep])["pcc_mean"], abs=1e-9)
    assert sorted(b30["verdict"]["unmatched_state_drops"]) == sorted(STATE_NAMES)
    assert b30["verdict"]["best_whole_state_drop"] is None
    assert any("unmatched fraction" in line for line in b30["verdict"]["summary"])
    assert all(r["gating"].endswith("(unmatched fraction)") for r in baseline_rows({"baselines": b30})[4:])


def test_executed_trajectory_holds_the_last_accepted_point():
    from copilot_node.evaluate import executed_midpoints

    pred = np.arange(18, dtype=float).reshape(6, 3)
    acc = np.array([False, True, False, False, True, False])
    lift_of = np.array([0, 0, 0, 1, 1, 1])
    start = [-1.0, -2.0, -3.0]
    ex = executed_midpoints(pred, acc, lift_of, start)
    # lift 0: the start until point 1, then point 1 held; lift 1 starts again from the start point
    assert ex.tolist() == [start, pred[1].tolist(), pred[1].tolist(), start, pred[4].tolist(), pred[4].tolist()]
    p2, true, state, lift_of2, _ = _points(n_lifts=6)
    unrely = np.zeros(state.size, bool)
    every = gating_baselines(p2, true, np.ones(state.size, bool), state, unrely, lift_of2, n_draws=20, n_boot=50,
                             hold_start_mid_m=true.mean(axis=0))
    # keeping every point, the executed trajectory is the decoded one
    for k in ("pcc_mean", "rmse_cm"):
        assert every["executed"]["gated"][k] == pytest.approx(every["ungated"][k], abs=1e-9)
    none_held = gating_baselines(p2, true, np.ones(state.size, bool), state, unrely, lift_of2, n_draws=5, n_boot=0)
    assert "executed" not in none_held and "paired" not in none_held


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
    # the paired interval over lifts of the copilot minus the state-matched random drop excludes 0
    pa = b["paired"]["accepted_minus_state_matched_random"]
    assert pa["n_lifts"] == 20 and pa["pcc_mean_diff_lo"] > 0 and pa["rmse_cm_diff_hi"] < 0
    assert pa["pcc_mean_b"] == pytest.approx(b["state_matched_random"]["pcc_mean"], abs=1e-9)
