"""Timing baselines: the cue-locked and event-warped templates, residual PCC, paired intervals."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bci_data.series import load_lifts
from bci_data.split import split_lifts
from bci_learning.metrics import (lift_statistics, midpoint, paired_bootstrap, residual_headline, split_by_lift,
                                  timing_headline)
from bci_learning.timing_baselines import (CueLockedTemplate, EventWarpedTemplate, TimingBaselines,
                                           target_times_since_cue_s, template_predictions)


@pytest.fixture(scope="module")
def records(standin_root):
    return load_lifts(standin_root, [1], use_emg=False, progress=False)


@pytest.fixture(scope="module")
def split(records):
    return split_lifts(records, n_val=6, n_test=8, seed=0)


def _by_key(records):
    return {r.key: r for r in records}


def _test_targets(template, recs):
    """The template's prediction of every 50th row of each lift, and the truth there."""
    rows = [np.arange(0, r.n_samples, 50) for r in recs]
    lift_of = np.concatenate([np.full(len(x), i) for i, x in enumerate(rows)])
    pred = template_predictions(template, recs, lift_of, np.concatenate(rows))
    true = np.concatenate([r.targets_m[x] for r, x in zip(recs, rows)])
    return split_by_lift(pred, lift_of), split_by_lift(true, lift_of)


def test_cue_template_is_fitted_on_training_lifts_only(records, split):
    """A test lift's trajectory cannot change the template: moving it 10 cm changes no prediction."""
    by = _by_key(records)
    train = [by[k] for k in split.train]
    test = [by[k] for k in split.test]
    tmpl = CueLockedTemplate.fit(train)
    before, _ = _test_targets(tmpl, test)
    moved = [dataclasses.replace(r, targets_m=r.targets_m + 0.10) for r in test]
    again = CueLockedTemplate.fit(train)  # fitted again with the test lifts changed
    after, _ = _test_targets(again, moved)
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)
    # and a training lift's trajectory does change it
    shifted = CueLockedTemplate.fit([dataclasses.replace(train[0], targets_m=train[0].targets_m + 0.10)] + train[1:])
    changed, _ = _test_targets(shifted, test)
    assert any(np.abs(a - b).max() > 1e-3 for a, b in zip(before, changed))
    assert tmpl.n_lifts == len(train) and set(tmpl.lift_keys) == set(split.train)


def test_cue_template_follows_the_stereotyped_trajectory(records, split):
    """On the stand-in's stereotyped lifts, timing alone predicts the test lifts' midpoint well: its
    PCC per axis is high and its RMSE far below the training mean's."""
    by = _by_key(records)
    tb = TimingBaselines.fit([by[k] for k in split.train])
    test = [by[k] for k in split.test]
    pred, true = _test_targets(tb.cue, test)
    h = residual_headline(true, pred, pred, n_boot=0)
    assert h["residual_pcc_mean"] == 0.0 and h["rmse_ratio_template"] == pytest.approx(1.0)
    s = lift_statistics(pred, true).sum(0)
    from bci_learning.metrics import figures_from_statistics

    f = figures_from_statistics(s)
    assert f["pcc_mean"] > 0.6
    mean = np.concatenate([by[k].targets_m for k in split.train]).mean(0)
    floor = figures_from_statistics(lift_statistics([np.broadcast_to(mean, t.shape) for t in true], true).sum(0))
    assert f["rmse_cm"] < 0.6 * floor["rmse_cm"]
    # the event-warped template, told each lift's own events, is closer still
    wpred, _ = _test_targets(tb.warped, test)
    fw = figures_from_statistics(lift_statistics(wpred, true).sum(0))
    assert fw["rmse_cm"] < f["rmse_cm"]


def test_template_reads_time_since_led_on(records):
    r = records[0]
    t = target_times_since_cue_s(r, np.array([0, 10]))
    assert t[1] - t[0] == pytest.approx(10 / r.eeg_rate_hz)
    assert t[0] == pytest.approx(r.eeg_t_s[0] - r.events.led_on_s)


def test_template_refuses_lifts_without_a_cue(records):
    r = dataclasses.replace(records[0], events=dataclasses.replace(records[0].events, led_on_s=float("nan")))
    with pytest.raises(ValueError, match="LED-on"):
        CueLockedTemplate.fit([r] + records[1:4])
    with pytest.raises(ValueError, match="at least one"):
        EventWarpedTemplate.fit([])


def _synthetic(n_lifts=24, seed=0):
    rng = np.random.default_rng(seed)
    base = np.cumsum(rng.normal(size=(60, 3)), axis=0) * 0.01
    true = [base + np.cumsum(rng.normal(size=base.shape), axis=0) * 0.004 for _ in range(n_lifts)]
    return base, true


def test_residual_pcc_sees_signal_beyond_the_template_and_none_without():
    base, true = _synthetic()
    tmpl = [np.broadcast_to(base, t.shape) for t in true]
    rng = np.random.default_rng(1)
    informed = [t + rng.normal(size=t.shape) * 0.003 for t in true]       # follows each lift's deviations
    timing_only = [b + rng.normal(size=b.shape) * 0.003 for b in tmpl]    # the template plus noise
    hi = residual_headline(true, informed, tmpl, n_boot=300)
    lo = residual_headline(true, timing_only, tmpl, n_boot=300)
    assert hi["residual_pcc_mean_lo"] > 0.5 and hi["rmse_ratio_template"] < 1.0
    assert lo["residual_pcc_mean_lo"] < 0.0 < lo["residual_pcc_mean_hi"]
    assert lo["rmse_ratio_template"] > 1.0


def test_paired_bootstrap_difference_and_its_interval():
    base, true = _synthetic(30)
    rng = np.random.default_rng(2)
    good = [t + rng.normal(size=t.shape) * 0.002 for t in true]
    bad = [t + rng.normal(size=t.shape) * 0.02 for t in true]
    sa, sb = lift_statistics(good, true), lift_statistics(bad, true)
    d = paired_bootstrap(sa, sb, n_boot=400)
    assert d["pcc_mean_diff"] > 0 and d["pcc_mean_diff_lo"] > 0 and d["pcc_mean_p_not_better"] == 0.0
    assert d["rmse_cm_diff"] < 0 and d["rmse_cm_diff_hi"] < 0
    same = paired_bootstrap(sa, sa, n_boot=100)
    assert same["pcc_mean_diff"] == 0.0
    assert same["pcc_mean_diff_lo"] == pytest.approx(0.0, abs=1e-12) == same["pcc_mean_diff_hi"]
    # B as several draws: its figures are their mean
    many = paired_bootstrap(sa, np.stack([sb, sb]), n_boot=50)
    assert many["pcc_mean_b"] == pytest.approx(d["pcc_mean_b"])
    with pytest.raises(ValueError, match="stats_b"):
        paired_bootstrap(sa, sb[:-1])


def test_timing_headline_names_every_figure():
    base, true = _synthetic(12)
    tmpl = [np.broadcast_to(base, t.shape) for t in true]
    h = timing_headline(true, true, {"cue": tmpl, "warped": tmpl}, n_boot=50)
    for k in ("cue_template_pcc_mean", "warped_template_rmse_cm", "residual_pcc_x", "residual_pcc_mean_lo",
              "rmse_ratio_template", "warped_residual_pcc_mean", "minus_cue_pcc_mean_diff",
              "minus_cue_pcc_mean_diff_lo", "warped_template_residual_pcc_mean"):
        assert k in h, k
    assert h["residual_pcc_mean"] == pytest.approx(1.0)  # the truth itself carries every residual
    assert len(h["per_lift_pcc_mean"]) == 12
    assert midpoint(np.zeros((1, 6))).shape == (1, 3)


def test_timing_baselines_saved_and_read_back(records, split, tmp_path):
    from bci_learning.timing_baselines import load_timing_baselines, save_timing_baselines

    by = _by_key(records)
    tb = TimingBaselines.fit([by[k] for k in split.train])
    back = load_timing_baselines(save_timing_baselines(tb, tmp_path / "tb.npz"))
    test = [by[k] for k in split.test]
    for a, b in ((tb.cue, back.cue), (tb.warped, back.warped)):
        for x, y in zip(_test_targets(a, test)[0], _test_targets(b, test)[0]):
            np.testing.assert_array_equal(x, y)
    assert back.cue.lift_keys == tb.cue.lift_keys
    (tmp_path / "bad.npz").write_bytes(b"not a file")
    with pytest.raises(ValueError, match="not a timing-baselines file"):
        load_timing_baselines(tmp_path / "bad.npz")


def test_pooled_figures_of_two_folds_equal_the_figures_of_all_their_lifts():
    from bci_learning.metrics import figures_from_statistics, pooled_timing_figures, timing_lift_statistics

    base, true = _synthetic(20)
    rng = np.random.default_rng(3)
    pred = [t + rng.normal(size=t.shape) * 0.004 for t in true]
    tmpl = [np.broadcast_to(base, t.shape) for t in true]
    mean = np.concatenate(true).mean(0)
    whole = timing_lift_statistics(true, pred, {"cue": tmpl, "warped": tmpl}, mean)
    halves = [timing_lift_statistics(true[a:b], pred[a:b], {"cue": tmpl[a:b], "warped": tmpl[a:b]}, mean)
              for a, b in ((0, 8), (8, 20))]
    pooled = pooled_timing_figures({k: np.concatenate([h[k] for h in halves]) for k in whole}, n_boot=200)
    direct = residual_headline(true, pred, tmpl, n_boot=0)
    assert pooled["residual_pcc_mean"] == pytest.approx(direct["residual_pcc_mean"])
    assert pooled["model_pcc_mean"] == pytest.approx(figures_from_statistics(whole["model"].sum(0))["pcc_mean"])
    assert pooled["floor_pcc_mean"] == 0.0 and pooled["model_pcc_mean_lo"] <= pooled["model_pcc_mean"]
    assert pooled["minus_cue_pcc_mean_diff_lo"] <= pooled["minus_cue_pcc_mean_diff"] <= pooled["minus_cue_pcc_mean_diff_hi"]
    assert pooled["n_lifts"] == 20
