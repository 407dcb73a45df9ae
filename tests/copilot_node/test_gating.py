"""Gating and the calibration of its thresholds (copilot_node.gating)."""
from __future__ import annotations

import numpy as np
import pytest

from copilot_node.gating import (REJECT_ALL, CalibrationCurve, Thresholds, calibrate, gate, calibration_pcc,
                                 retained_by_state)


def _points(n=3000, seed=0):
    """Synthetic validation points: the error grows as confidence falls, and HOLDING is worse."""
    rng = np.random.default_rng(seed)
    true = rng.normal(size=(n, 3)) * [0.03, 0.12, 0.02] + [0.0, 0.3, 0.1]
    conf = rng.uniform(size=n)
    state = rng.integers(0, 5, n)
    unrely = rng.uniform(size=n) < 0.15
    scale = 0.08 * (1.1 - conf) * np.where(state == 2, 2.0, 1.0) * np.where(unrely, 3.0, 1.0)
    pred = true + rng.normal(size=(n, 3)) * scale[:, None]
    return conf, state, unrely, pred, true


def test_calibration_pcc_is_the_headline_pcc_not_the_concatenated_one():
    from bci_learning.metrics import headline_point, pcc

    _, _, _, pred, true = _points(500)
    assert calibration_pcc(pred, true) == pytest.approx(headline_point(pred, true)["pcc_mean"], abs=1e-12)
    assert calibration_pcc(pred, true) == pytest.approx(np.mean([pcc(pred, true)[a] for a in "xyz"]), abs=1e-12)
    # a constant prediction scores 0 (the training-mean floor), not the concatenated PCC's high value
    const = np.broadcast_to(true.mean(axis=0), true.shape)
    assert calibration_pcc(const, true) == 0.0 and pcc(const, true)["overall"] > 0.5
    assert np.isnan(calibration_pcc(pred[:2], true[:2]))


def test_gate_applies_the_state_and_unrely_thresholds():
    thr = Thresholds([0.1, 0.2, 0.3, 0.4, 0.7], 0.6)
    conf = np.array([0.15, 0.15, 0.35, 0.35, 0.65, 0.65, 0.75])
    state = np.array([0, 1, 2, 2, 4, 4, 4])
    unrely = np.array([False, False, False, True, False, True, True])
    # an UNRELY point must clear max(its state's threshold, UNRELY's)
    assert gate(conf, state, unrely, thr).tolist() == [True, False, True, False, False, False, True]
    assert thr.for_point(2, True) == 0.6 and thr.for_point(4, True) == 0.7 and thr.for_point(4, False) == 0.7
    r = retained_by_state(gate(conf, state, unrely, thr), state, unrely)
    assert r["HOLDING"] == {"points": 1, "accepted": 1, "retained_fraction": 1.0}
    assert r["UNRELY"]["points"] == 3 and r["UNRELY"]["accepted"] == 1
    with pytest.raises(ValueError, match="state ids must be 0..4"):
        gate(conf, state + 3, unrely, thr)


def test_unrely_is_never_laxer_than_the_state_it_overrides():
    """An UNRELY point is never accepted with a confidence its plain state's threshold would reject, for
    any thresholds (UNRELY's below, at or above the state's); at the state's threshold exactly it is
    rejected when UNRELY's is higher. UNRELY's threshold at 0 (as calibrations often leave it) adds
    nothing: the copilot's count of points rejected by UNRELY alone is then 0."""
    from copilot_node.training import unrely_only_rejections

    rng = np.random.default_rng(3)
    for _ in range(50):
        thr = Thresholds(rng.uniform(0, 1, 5), rng.choice([0.0, rng.uniform(0, 1), REJECT_ALL]))
        conf, state = rng.uniform(size=2000), rng.integers(0, 5, 2000)
        unrely = rng.uniform(size=2000) < 0.5
        acc = gate(conf, state, unrely, thr)
        plain = gate(conf, state, np.zeros_like(unrely), thr)
        assert not np.any(acc & ~plain)  # nothing the plain state rejects is accepted as UNRELY
        assert np.array_equal(acc[~unrely], plain[~unrely])
        only = unrely & plain & ~acc
        assert unrely_only_rejections(conf, state, unrely, thr) == int(only.sum())
        if thr.unrely == 0.0:
            assert not only.any()
    holding = 2
    thr = Thresholds([0.0, 0.0, 0.42, 0.0, 0.0], 0.5)
    at = np.array([0.42, 0.42, 0.44, 0.5])
    st = np.full(4, holding)
    un = np.array([False, True, True, True])
    assert gate(at, st, un, thr).tolist() == [True, False, False, True]  # at HOLDING's 0.42: plain in, UNRELY out
    assert unrely_only_rejections(at, st, un, thr) == 2
    lax = Thresholds([0.0, 0.0, 0.42, 0.0, 0.0], 0.0)  # UNRELY at 0: the state's threshold applies
    assert gate(at, st, un, lax).tolist() == [True, True, True, True]
    assert unrely_only_rejections(at, st, un, lax) == 0


def test_calibration_curve_is_monotone_and_meets_the_target():
    conf, state, unrely, pred, true = _points()
    curve = calibrate(conf, state, unrely, pred, true)
    assert curve.retained[0] == 1.0 and curve.pcc[0] == pytest.approx(calibration_pcc(pred, true))
    assert np.all(np.diff(curve.retained) < 0) and np.all(np.diff(curve.pcc) > 0)
    # every stored threshold set reproduces its (retained, PCC) point, and UNRELY is the strictest
    for r, p, tv in zip(curve.retained, curve.pcc, curve.thresholds):
        m = gate(conf, state, unrely, Thresholds.from_vector(tv))
        assert m.mean() == pytest.approx(r) and calibration_pcc(pred[m], true[m]) == pytest.approx(p)
        for s in range(5):  # no state is muted: each keeps at least a quarter of its agreeing points
            assert m[(state == s) & ~unrely].mean() >= 0.25 - 1e-9
    pccs = []
    for target in (1.0, 0.95, 0.9, 0.8, 0.7, 0.5, 0.3):
        thr, r, p = curve.select(target)
        m = gate(conf, state, unrely, thr)
        assert m.mean() >= target - 1e-12 and m.mean() == pytest.approx(r)
        pccs.append(calibration_pcc(pred[m], true[m]))
    assert np.all(np.diff(pccs) >= -1e-12)  # a lower target never gives a lower PCC
    assert pccs[3] > pccs[0] + 0.01
    # the bad state (HOLDING) gets the highest threshold at 80 %, and the worse UNRELY points lose more
    thr, _, _ = curve.select(0.8)
    assert thr.per_state[2] == thr.per_state.max()
    kept = gate(conf, state, unrely, thr)
    assert kept[unrely].mean() < kept[~unrely].mean() - 0.05
    # re-selection from the stored curve alone, after a JSON round trip
    again = CalibrationCurve.from_dict(curve.to_dict())
    for target in (0.9, 0.6):
        assert np.allclose(again.select(target)[0].vector(), curve.select(target)[0].vector())
    assert curve.select(0.8, margin=0.05)[1] >= 0.85


def test_calibration_rejects_bad_input():
    conf, state, unrely, pred, true = _points(100)
    with pytest.raises(ValueError, match=r"expected \(N, 3\)"):
        calibrate(conf, state, unrely, pred[:, :2], true)
    with pytest.raises(ValueError, match="finite"):
        calibrate(np.where(np.arange(100) == 3, np.nan, conf), state, unrely, pred, true)
    with pytest.raises(ValueError, match="min_retained"):
        calibrate(conf, state, unrely, pred, true, min_retained=1.5)
    curve = calibrate(conf, state, unrely, pred, true)
    with pytest.raises(ValueError, match="target_retained_fraction"):
        curve.select(0.0)
    assert Thresholds.from_dict(Thresholds([0.1] * 5, REJECT_ALL).to_dict()).unrely == REJECT_ALL
    with pytest.raises(ValueError, match="lack 'UNRELY'"):
        Thresholds.from_dict({"SEARCHING": 0, "LIFTING": 0, "HOLDING": 0, "PUTTING": 0, "RETURNING": 0})
