"""Label model, critic, calibration, evaluation, checkpoints and the streaming core on the stand-in."""
from __future__ import annotations

import json

import numpy as np
import pytest

from copilot_node.copilot import CopilotError, DecoderMismatch, SensorModeMismatch
from copilot_node.copilot_checkpoint import load_copilot
from copilot_node.copilot_lifts import recording_of_lifts
from copilot_node.offline_gating import gate_lift, lift_windows
from copilot_node.gating import gate, calibration_pcc
from copilot_node.state_machine import MODE_LABEL_MODEL, MODE_SENSORS
from copilot_node.states import N_STATES

TARGET = 0.8


def test_training_report(bundle):
    rep = bundle.report
    assert rep["n_train_lifts"] == 40 and rep["n_val_lifts"] == 14
    lm = rep["label_model"]
    cm = np.asarray(lm["val_confusion"])
    assert cm.shape == (N_STATES, N_STATES) and cm.sum() > 800  # 14 lifts of their owned samples
    assert lm["val_balanced_accuracy"] > 0.5  # chance is 0.2
    assert lm["val_machine_agreement"] > 0.95  # the sensor-driven machine follows the labelled states
    # the critic learned from cross-fitted errors (folds never saw their held-out lifts)
    folds = rep["fold_decoders"]
    held = [k for f in folds for k in f["held_out"]]
    assert len(folds) == 2 and len(held) == len(set(held)) == 40
    assert not set(held) & {f"P{p}-S{s}-L{lift}" for p, s, lift in bundle.split.val + bundle.split.test}
    c = rep["critic"]
    assert c["train_fraction_under_tolerance"] == pytest.approx(0.5, abs=0.01)
    assert c["val_auc"] > 0.7
    meta = bundle.copilot.meta
    assert meta["decoder_id"] == bundle.decoder.model_id
    assert meta["critic_target"]["kind"] == "P(midpoint error < tolerance)"
    assert meta["critic_target"]["tolerance_m"] == pytest.approx(c["tolerance_m"])


def test_gating_raises_calibration_pcc_on_test_lifts_at_the_target(bundle, tmp_path):
    from copilot_node.evaluate import evaluate_copilot, format_table

    test_lifts = [bundle.by_key[k] for k in bundle.split.test]
    res = evaluate_copilot(bundle.copilot, bundle.decoder, test_lifts, out_dir=tmp_path, plot_lifts=3,
                           progress=False)
    s = res[MODE_SENSORS]
    print(format_table(res))
    assert s["n_lifts"] == 14 and s["n_points"] > 800
    assert s["retained_fraction"] >= TARGET
    assert s["after"]["pcc_mean_axis"] > s["before"]["pcc_mean_axis"] + 0.005
    assert s["after"]["rmse_cm_overall"] < s["before"]["rmse_cm_overall"]
    for axis in "xyz":  # every axis gains, not only the concatenation
        assert s["after"][f"pcc_{axis}"] > s["before"][f"pcc_{axis}"]
    # per state: every group reported, points add up
    groups = s["retained_by_machine_state"]
    assert sum(g["points"] for g in groups.values()) == s["n_points"]
    assert sum(g["accepted"] for g in groups.values()) == s["n_accepted"]
    # the label model alone also keeps the target, and does not lower the PCC
    lm = res[MODE_LABEL_MODEL]
    assert lm["retained_fraction"] >= TARGET and lm["after"]["pcc_mean_axis"] >= lm["before"]["pcc_mean_axis"]
    # the baselines the evaluation computes, on the same test points, for both modes
    for mode in (MODE_LABEL_MODEL, MODE_SENSORS):
        b = res[mode]["baselines"]
        assert b["retained_fraction"] == pytest.approx(res[mode]["retained_fraction"])
        assert b["gated"]["pcc_mean"] == pytest.approx(res[mode]["after"]["pcc_mean_axis"], abs=1e-9)
        assert b["random"]["pcc_mean_sd"] > 0 and b["n_draws"] == 200
        assert set(b["whole_state"]) <= {"SEARCHING", "LIFTING", "HOLDING", "PUTTING", "RETURNING"}
        assert len(b["whole_state"]) >= 4
        assert res[mode]["headline"]["ungated"]["floor_pcc_mean"] == 0.0
        assert res[mode]["verdict"]["summary"]
    # the copilot's sensor mode is named in the result and in every row of its tables
    assert res["sensor_mode"] == "recorded" and res["machine_modes"] == [MODE_SENSORS, MODE_LABEL_MODEL]
    assert res[MODE_SENSORS]["mode_label"] == "recorded grasp (sensors drive the machine)"
    assert res[MODE_LABEL_MODEL]["mode_label"] == "recorded grasp copilot, sensors silent (label model alone)"
    assert format_table(res).startswith("copilot sensor mode: recorded (recorded grasp")
    # the executed trajectory (last accepted point held) is scored beside the accepted subset, and the copilot
    # minus the state-matched random drop gets a paired interval over the test lifts
    e = s["baselines"]["executed"]
    assert 0.0 < e["gated"]["pcc_mean"] < 1.0 and e["gated"]["rmse_cm"] > 0
    assert e["gated"]["pcc_mean"] != pytest.approx(s["baselines"]["gated"]["pcc_mean"], abs=1e-6)
    pa = s["baselines"]["paired"]["accepted_minus_state_matched_random"]
    assert pa["n_lifts"] == 14 and pa["pcc_mean_diff_lo"] <= pa["pcc_mean_diff"] <= pa["pcc_mean_diff_hi"]
    assert pa["pcc_mean_a"] == pytest.approx(s["baselines"]["gated"]["pcc_mean"], abs=1e-9)
    assert "executed_minus_state_matched_random" in s["baselines"]["paired"]
    assert s["unrely_only_rejected"] >= 0
    # what the command writes
    for name in ("copilot_eval.json", "copilot_eval.csv", "per_state.csv", "curve.png", "curve_label_model.png",
                 "confusion.png", "trajectories.png"):
        assert (tmp_path / name).stat().st_size > 200, name
    table = json.loads((tmp_path / "copilot_eval.json").read_text())
    assert table["sensors"]["after"]["pcc_overall"] == pytest.approx(s["after"]["pcc_overall"])
    rows = (tmp_path / "copilot_eval.csv").read_text().splitlines()
    assert rows[0].startswith("sensor_mode,mode,gating,retained_fraction")
    assert len(rows) == 1 + sum(4 + len(res[m]["baselines"]["whole_state"]) + 3 for m in (MODE_LABEL_MODEL, MODE_SENSORS))
    assert rows[1].startswith("recorded,recorded grasp (sensors drive the machine),none (all points)")
    assert all(r.startswith("recorded,") for r in rows[1:])


def test_lower_target_never_gives_lower_pcc_on_validation(bundle):
    cop = load_copilot(bundle.copilot_path)
    val = [gate_lift(cop, bundle.by_key[k], decoder=bundle.decoder) for k in bundle.split.val]
    conf = np.concatenate([g.confidence for g in val])
    st = np.concatenate([g.state for g in val])
    un = np.concatenate([g.unrely for g in val])
    pm = np.concatenate([g.pred_mid_m for g in val])
    tm = np.concatenate([g.true_mid_m for g in val])
    pcc_at, kept_at = [], []
    targets = (1.0, 0.95, 0.9, 0.85, 0.8, 0.7, 0.6, 0.5, 0.4)
    for t in targets:
        sel = cop.set_target_retained_fraction(t)
        m = gate(conf, st, un, cop.thresholds[MODE_SENSORS])
        assert m.mean() == pytest.approx(sel[MODE_SENSORS]["val_retained"], abs=1e-9)
        assert m.mean() >= t
        pcc_at.append(calibration_pcc(pm[m], tm[m]))
        kept_at.append(m.mean())
    assert np.all(np.diff(pcc_at) >= -1e-12), list(zip(targets, pcc_at))
    assert np.all(np.diff(kept_at) <= 1e-12)
    assert pcc_at[-1] > pcc_at[0] + 0.01


def test_checkpoint_round_trip_and_refusals(bundle, tmp_path):
    import shutil

    cop = load_copilot(bundle.copilot_path)
    lift = bundle.by_key[bundle.split.test[0]]
    a = gate_lift(bundle.copilot, lift, decoder=bundle.decoder)
    b = gate_lift(cop, lift, decoder=bundle.decoder)
    assert np.array_equal(a.accepted, b.accepted) and np.allclose(a.confidence, b.confidence)
    meta = json.loads(bundle.copilot_path.with_suffix(".json").read_text())
    for key in ("decoder_id", "thresholds", "curves", "knowledge_graph", "label_model", "critic", "copilot_id"):
        assert key in meta
    assert set(meta["curves"]) == {"sensors", "label_model"} and meta["sensor_mode"] == "recorded"
    # a copilot used in another sensor mode than it was trained for is refused, naming both
    with pytest.raises(SensorModeMismatch) as e:
        cop.check_sensor_mode("none")
    assert "'recorded'" in str(e.value) and "'none'" in str(e.value)
    # a copilot from another decoder refuses that decoder's points, naming both ids
    with pytest.raises(DecoderMismatch) as e:
        cop.check_decoder("cnn_attention-0123456789ab")
    assert cop.decoder_id in str(e.value) and "cnn_attention-0123456789ab" in str(e.value)
    # a decoder checkpoint is not a copilot checkpoint
    with pytest.raises(CopilotError, match="lacks the fields"):
        load_copilot(bundle.decoder_path)
    # weights that do not fit the architecture
    bad = tmp_path / "bad.pt"
    shutil.copy(bundle.decoder_path, bad)
    shutil.copy(bundle.copilot_path.with_suffix(".json"), bad.with_suffix(".json"))
    with pytest.raises(CopilotError, match="cannot be loaded"):
        load_copilot(bad)
    with pytest.raises(CopilotError, match="does not exist"):
        load_copilot(tmp_path / "none.pt")


@pytest.mark.parametrize("events_from", ["marker", "topic"])
def test_streaming_core_equals_offline_gating(bundle, events_from):
    """A span of two lifts replayed in 20 ms (200 ms) chunks, the ready points judged in batches, gives the same
    verdicts as gating the recording at once, with the trial events taken from the sensor stream's
    trigger channel, or from /trial/events when the sensor stream has none; the state machine caught up
    with the streams between chunks (as the node does while idle) or not."""
    from bci_common.graph import SENSOR_CHANNELS
    from copilot_node.online_copilot import CopilotStream, DecodedPoint
    from bci_data.dataset import WayEegGal
    from bci_data.series import recording
    from eeg_source_node.replay_plan import ReplayPlan

    cop = load_copilot(bundle.copilot_path)
    p, s, lift = next(k for k in bundle.split.test if k[1] == 1 and k[2] < 34)
    rec = recording_of_lifts(bundle.root, p, s, [lift, lift + 1], use_emg=True, settings=bundle.settings)
    ws = lift_windows(rec, cop.window, cop.delay_samples, cop.step)
    pred = bundle.decoder.predict_m(ws.eeg, ws.emg)
    offline = gate_lift(cop, rec, pred_m=pred)
    core = CopilotStream(cop)
    points = [DecodedPoint(int(lift - cop.window + 1), int(lift), pred[i], cop.decoder_id) for i, lift in
              enumerate(ws.last_sample)]
    verdicts = []
    plan = ReplayPlan(recording(WayEegGal(bundle.root), p, s, [lift, lift + 1]),
                      chunk_samples=100 if events_from == "marker" else 10)
    names = list(plan.streams["sensors"].channel_names)
    caught_up = 0
    for k_step, step in enumerate(plan.iter_steps()):
        c = step.chunks
        # arrival order differs from sample order on purpose: sensors and events first, EEG last
        sens = c["sensors"].data
        if events_from == "marker":
            core.push_sensors(c["sensors"].first_sample, sens, names)
        else:
            core.push_sensors(c["sensors"].first_sample, sens[:, [names.index(n) for n in SENSOR_CHANNELS]],
                              SENSOR_CHANNELS)
        for ev in step.events:
            core.push_event(ev.event_name, ev.sample_index)
        if "emg" in c:
            core.push_emg(c["emg"].data, c["emg"].first_sample)
        core.push_eeg(c["eeg"].data, c["eeg"].first_sample)
        if k_step % 3:  # the machine fed up to the next point's window ahead of it, two chunks in three
            caught_up += core.catch_up()
        ready = []
        while len(verdicts) + len(ready) < len(points) and all(core.ready(points[len(verdicts) + len(ready)])):
            ready.append(points[len(verdicts) + len(ready)])
        verdicts += core.judge_batch(ready)
    if events_from == "marker":
        assert core.markers_live and core.counters.marker_events == core.counters.topic_events_superseded > 0
    else:
        assert not core.markers_live and core.counters.marker_events == 0
    assert core.counters.late_events == 0 and caught_up > 10
    if events_from == "marker":  # 100-sample chunks complete two windows each: judged two at a time
        assert core.counters.max_batch == 2 and core.counters.batches < len(points)
    assert len(verdicts) == len(points) == len(offline) > 100
    assert [v.state for v in verdicts] == offline.state.tolist()
    assert [v.classifier_state for v in verdicts] == offline.classifier_state.tolist()
    conf = np.array([v.confidence for v in verdicts])
    assert np.allclose(conf, offline.confidence, atol=1e-4)
    thr = np.array([v.threshold for v in verdicts])
    assert np.allclose(thr, offline.threshold)
    acc = np.array([v.accepted for v in verdicts])
    near = np.abs(offline.confidence - offline.threshold) < 1e-4
    assert np.array_equal(acc[~near], offline.accepted[~near])
    assert 0.5 < acc.mean() < 1.0
    assert core.counters.unmatched_windows == 0 and core.counters.points == len(points)
    assert core.machine.counters.refused_transitions == 0


def test_critic_from_validation_lifts(bundle):
    """critic_data='validation': no fold decoders; the critic learns the real decoder's errors on half
    of the validation lifts, the other half selects it and calibrates the thresholds."""
    import torch

    from copilot_node.training import CopilotTrainConfig, train_copilot

    torch.set_num_threads(1)
    # one tolerance for all points (the critic then ranks states, an easier task than the default
    # per-state tolerance's ranking within states): this test is about where the critic's data come from
    cfg = CopilotTrainConfig(sensor_mode="recorded", critic_data="validation", label_max_epochs=1, critic_max_epochs=6,
                             critic_patience=3,
                             tolerance_by_state=False,
                             label_overrides=dict(n_filters_time=4, branch_kernels=(3,), n_filters_branch=4,
                                                  n_filters_fusion=8, embed_dim=8, n_heads=2, n_hidden=8))
    cop, rep = train_copilot(bundle.lifts, bundle.decoder, cfg, progress=False)
    assert rep["fold_decoders"] == [] and rep["stage_seconds"]["decoder_errors"] < 30
    a, b = set(rep["critic_lifts"]), set(rep["calibration_lifts"])
    val = {f"P{p}-S{s}-L{lift}" for p, s, lift in bundle.split.val}
    assert len(a) == 7 and len(b) == 7 and not a & b and a | b == val
    assert rep["critic"]["train_fraction_under_tolerance"] == pytest.approx(0.5, abs=0.01)
    assert rep["critic"]["val_auc"] > 0.6
    assert cop.meta["critic_target"]["trained_on"].startswith("the decoder's predictions on 7 validation lifts")
    cal = rep["calibration"][MODE_SENSORS]
    assert cal["val_points"] < 700 and cal["val_retained"] >= TARGET and cal["val_pcc"] >= cal["val_ungated_pcc"]


def test_copilot_of_mode_none_learns_and_gates_without_sensors(bundle, copilot_none):
    """Sensor mode 'none' (EEG only): the critic learns the states of the machine that follows the label
    model alone, which is the machine it then gates with; only that machine mode is calibrated; the
    tables name the mode; no sensor-driven machine can be made from it."""
    from copilot_node.evaluate import evaluate_copilot, format_table
    from copilot_node.online_copilot import CopilotStream
    from copilot_node.training import machine_states

    cop, path, rep = copilot_none
    assert cop.sensor_mode == "none" and cop.machine_modes == (MODE_LABEL_MODEL,)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["sensor_mode"] == "none" and set(meta["curves"]) == set(meta["thresholds"]) == {MODE_LABEL_MODEL}
    assert rep["critic"]["sensor_mode"] == "none" and set(rep["calibration"]) == {MODE_LABEL_MODEL}
    # the states the critic learned from are those the copilot gates with, not the sensor-driven ones
    lift = bundle.by_key[bundle.split.val[0]]
    g = gate_lift(cop, lift, decoder=bundle.decoder)
    assert np.array_equal(machine_states(cop, lift, g.last_sample, "none"), g.state)
    sensed = machine_states(cop, lift, g.last_sample, "recorded")
    assert np.mean(sensed == g.state) < 0.95 and set(np.unique(g.mode)) == {MODE_LABEL_MODEL}
    res = evaluate_copilot(cop, bundle.decoder, [bundle.by_key[k] for k in bundle.split.test], progress=False,
                           n_draws=50, n_boot=100)
    assert res["sensor_mode"] == "none" and res["machine_modes"] == [MODE_LABEL_MODEL]
    assert res[MODE_LABEL_MODEL]["mode_label"] == "EEG only (classifier + critic)"
    assert format_table(res).startswith("copilot sensor mode: none (EEG only")
    assert not CopilotStream(cop).use_sensors
    with pytest.raises(SensorModeMismatch, match="sensor mode 'none'"):
        CopilotStream(cop, use_sensors=True)
    with pytest.raises(SensorModeMismatch) as e:
        cop.check_sensor_mode("recorded")
    assert "'none'" in str(e.value) and "'recorded'" in str(e.value) and cop.copilot_id in str(e.value)
