"""The run's report: online accuracy, copilot retention, latency and counters; text, JSON and plots. ROS-free."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bci_data.files import write_json

EEG_RATE_HZ = 500.0


def accuracy(pred: np.ndarray, true: np.ndarray) -> dict:
    """Midpoints (N, 3) in m: PCC per axis, their mean, RMSE in cm and the paper's concatenated PCC,
    beside a constant predictor's floor (bci_learning.metrics.run_accuracy, so offline and online agree)."""
    from bci_learning.metrics import run_accuracy

    return run_accuracy(pred, true)


def percentiles_ms(values_s) -> dict:
    v = np.asarray([x for x in values_s if np.isfinite(x)], float) * 1000.0
    if v.size == 0:
        return dict(n=0, p50_ms=float("nan"), p99_ms=float("nan"), max_ms=float("nan"))
    return dict(n=int(v.size), p50_ms=float(np.percentile(v, 50)), p99_ms=float(np.percentile(v, 99)),
                max_ms=float(v.max()))


#: The hops of the latency breakdown, in the order a point travels: (key, label, from, to), the
#: stamps being the verdict's (indices into the monitor's ``hops_ns``: source publication, decoder
#: receipt, inference start, inference end, decoder publication, copilot receipt, judgement start,
#: copilot publication); the simulator's two hops come from its diagnostics.
HOPS = (
    ("source_to_decoder_transport", "source publishes -> decoder takes the frame", 0, 1),
    ("decoder_window_and_queue", "decoder: filter, cut the window, queue", 1, 2),
    ("decoder_inference", "decoder: inference (batch)", 2, 3),
    ("decoder_publish", "decoder: build and publish the estimate", 3, 4),
    ("decoder_to_copilot_transport", "decoder publishes -> copilot takes it", 4, 5),
    ("copilot_wait_for_streams", "copilot: until its streams reach the window", 5, 6),
    ("copilot_judgement", "copilot: judge (batch) and publish", 6, 7),
)
SIM_HOPS = (
    ("copilot_to_sim_transport", "copilot publishes -> simulator takes it", "copilot_to_sim_latency_s"),
    ("sim_ik_and_command", "simulator: IK and joint command", "command_latency_s"),
)


def latency_breakdown(verdicts: list[dict], sim_diag: dict) -> dict:
    """Per-hop latency (p50/p99/max ms) from the stamps the verdicts carry and the simulator's diagnostics."""
    rows = np.asarray([v["hops_ns"] for v in verdicts if "hops_ns" in v and min(v["hops_ns"]) > 0], np.int64)
    out = {}
    for key, label, a, b in HOPS:
        out[key] = dict(label=label, **percentiles_ms(((rows[:, b] - rows[:, a]) * 1e-9) if len(rows) else []))
    for key, label, name in SIM_HOPS:
        vals = {}
        for q in ("p50", "p99", "max"):
            # the whole run's (a simulator of this version), else its newest 20,000
            key_q = f"{name}_run_{q}" if f"{name}_run_{q}" in sim_diag else f"{name}_{q}"
            try:
                vals[f"{q}_ms"] = float(sim_diag[key_q]) * 1e3
            except (KeyError, TypeError, ValueError):
                vals[f"{q}_ms"] = float("nan")
        out[key] = dict(label=label, n=None, **vals)
    batches = [v.get("batch_size", 0) for v in verdicts]
    out["copilot_max_batch"] = int(max(batches)) if batches else 0
    return out


def match_truth(items: list[dict], true_mid) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Decoded midpoints and the true midpoint at the sample each refers to (last sample + delay)."""
    pred, true, keep = [], [], []
    for k, it in enumerate(items):
        delay = int(round(it.get("delay_s", 0.2) * EEG_RATE_HZ))
        t = true_mid.get(it["last"] + delay)
        if t is None:
            continue
        pred.append(it["mid"])
        true.append(t)
        keep.append(k)
    return np.asarray(pred, float).reshape(-1, 3), np.asarray(true, float).reshape(-1, 3), keep


#: A lift owns the samples from this long before its LED-on (the series' convention, bci_data.series).
_OWNED_BEFORE_LED_S = 0.8


def timing_comparison(hands: list[dict], true_mid: dict, events: list[dict], timing) -> dict | None:
    """The decoded points against the cue-locked template (``timing``: bci_learning.timing_baselines
    TimingBaselines of the decoder's training lifts) on the same points: the template's own figures and
    the residual PCC (decoded minus template against true minus template). None without a template or
    without LED-on events."""
    from bci_learning.metrics import midpoint, residual_headline

    led = np.array(sorted(e["sample"] for e in events if e.get("event") == "led_on"), np.int64)
    if timing is None or led.size == 0:
        return None
    pred, true, keep = match_truth(hands, true_mid)
    if not keep:
        return None
    targets = np.array([hands[k]["last"] + int(round(hands[k].get("delay_s", 0.2) * EEG_RATE_HZ)) for k in keep])
    owner = np.searchsorted(led - int(round(_OWNED_BEFORE_LED_S * EEG_RATE_HZ)), targets, side="right") - 1
    ok = owner >= 0
    if ok.sum() < 3:
        return None
    since_cue_s = (targets[ok] - led[owner[ok]]) / EEG_RATE_HZ
    tmpl = midpoint(timing.cue.binned(since_cue_s))
    out = {"template": accuracy(tmpl, true[ok]), "n_lifts_fitted": timing.cue.n_lifts}
    res = residual_headline([true[ok]], [pred[ok]], [tmpl], n_boot=0)
    out.update({k: float(v) for k, v in res.items()})
    return out


def executed_items(verdicts: list[dict], start_mid_m) -> list[dict]:
    """The executed trajectory on the verdicts' timeline: at each verdict, the last accepted midpoint up
    to it (the arm holds it until the next accepted one); before the first, ``start_mid_m`` (the decoder's
    training-mean midpoint, m). Empty without a start point."""
    if start_mid_m is None:
        return []
    held = [float(x) for x in start_mid_m]
    out = []
    for v in verdicts:
        if v["accepted"]:
            held = list(v["mid"])
        out.append(dict(v, mid=held))
    return out


#: What each part of a split is to the decoder, and to its copilot (by its critic's data).
_DECODER_ROLES = {"train": "training", "val": "validation", "test": "test"}


def split_membership(replayed: list[str], decoder_meta: dict, copilot_meta: dict | None = None, *,
                     data_folder: str | None = None) -> dict:
    """Which part of the decoder's split (and what to the copilot) each replayed lift is.

    Parameters
    ----------
    replayed : lift keys ('P1-S3-L1') the replay plays
    decoder_meta : the decoder checkpoint's metadata (``training.split``, ``training.data.root``)
    copilot_meta : the copilot checkpoint's metadata, optional (``metrics.val.critic_lifts`` and
        ``calibration_lifts`` where its critic learned from half the validation lifts)
    data_folder : the replayed folder; a decoder trained on another folder has none of its lifts

    Returns
    -------
    dict: ``protocol``, ``lifts`` (one entry per lift: ``lift``, ``decoder``, ``copilot``), ``all_test``,
    ``warning`` (a sentence where a lift is not a test lift, else None).
    """
    from pathlib import Path as _P

    tr = decoder_meta.get("training") or {}
    split = tr.get("split") or {}
    role = {k: _DECODER_ROLES[part] for part in ("train", "val", "test") for k in split.get(part, [])}
    root = (tr.get("data") or {}).get("root")
    same_data = root is None or data_folder is None or _P(root).resolve() == _P(data_folder).resolve()
    val = (copilot_meta or {}).get("metrics", {}).get("val", {})
    critic, calib = set(val.get("critic_lifts") or []), set(val.get("calibration_lifts") or [])
    lifts = []
    for key in replayed:
        d = role.get(key, "not in the split") if same_data else "another dataset"
        c = None
        if copilot_meta is not None:
            c = {"training": "label model training" + ("" if critic else ", critic training (cross-fitted)"),
                 "test": "test"}.get(d, d)
            if d == "validation":
                c = ("critic training" if key in critic else "calibration and critic selection" if key in calib
                     else "selection and calibration")
        lifts.append({"lift": key, "decoder": d, "copilot": c})
    not_test = [x for x in lifts if x["decoder"] != "test"]
    warning = None
    if not_test:
        warning = ("replayed lift(s) " + ", ".join(f"{x['lift']} ({x['decoder']})" for x in not_test)
                   + " are not test lifts of the decoder's split: their figures are in-sample or of unscored data, "
                     "not a test result")
    return {"protocol": split.get("protocol", "lifts"), "lifts": lifts, "all_test": not not_test and bool(lifts),
            "warning": warning}


def task_table(sim_diag: dict) -> dict:
    """The task outcome per lift the simulator scored (its ``task_lifts`` diagnostic) and the rates over the
    lifts simulated with physics, with 95 % bootstrap intervals (mujoco_sim_node.task_outcome)."""
    import json

    from mujoco_sim_node.task_outcome import OUTCOMES, LiftOutcome, outcome_rates

    try:
        rows = json.loads(sim_diag.get("task_lifts", "[]"))
    except (TypeError, ValueError):
        rows = []
    outs = []
    for r in rows:
        times = {k: v for k, v in (("grasped", r[9]), ("lifted", r[10])) if v is not None}
        delays = {k: v for k, v in zip(("grasped", "lifted"), r[12:14]) if v is not None}
        outs.append(LiftOutcome(key=tuple(r[:3]), simulated=bool(r[3]), physics_fraction=r[11], times_s=times,
                                delay_s=delays, **{n: bool(v) for n, v in zip(OUTCOMES, r[4:9])}))
    rates = outcome_rates(outs) if outs else {"n_lifts": 0, "n_simulated": 0}
    return dict(source=str(sim_diag.get("task_source", "")), rates=rates,
                lifts=[dict(key=list(o.key), simulated=o.simulated, physics_fraction=o.physics_fraction,
                            **{n: o.flag(n) for n in OUTCOMES}, t_grasp_s=o.times_s.get("grasped"),
                            t_lift_s=o.times_s.get("lifted"), grasp_delay_s=o.delay_s.get("grasped"),
                            lift_delay_s=o.delay_s.get("lifted")) for o in outs])


def format_task_table(task: dict) -> list[str]:
    """The report's task lines: rates with intervals, then one line per lift."""
    from mujoco_sim_node.task_outcome import OUTCOMES

    r = task.get("rates") or {}
    if not r.get("n_lifts"):
        return ["task outcome: no lift scored (the simulator saw no /trial/events lift, or is off)"]
    lines = [f"task outcome (simulator, physics; the arm following {task.get('source') or 'copilot/target'}): "
             f"{r['n_simulated']} of {r['n_lifts']} lifts simulated"
             + ("" if r["n_simulated"] == r["n_lifts"] else
                f" ({r['n_lifts'] - r['n_simulated']} not simulated: the arm was placed on its path, the replay "
                "outran the physics)")]
    if r["n_simulated"]:
        lines.append("  " + ", ".join(f"{n} {100 * r[n]['rate']:.0f} % [{100 * r[n]['lo']:.0f}-{100 * r[n]['hi']:.0f}]"
                                      for n in OUTCOMES) + " (95 % bootstrap over lifts)")
    for lift in task.get("lifts", [])[:60]:
        key = "/".join(str(k) for k in lift["key"])
        if not lift["simulated"]:
            frac = lift.get("physics_fraction")  # none where the lift passed without a physics step
            lines.append(f"    lift {key:<9} not simulated (physics "
                         f"{_f(None if frac is None else 100 * frac, '{:.0f}')} %)")
            continue
        got = " ".join(n for n in OUTCOMES if lift[n]) or "nothing reached"
        t, dt = lift.get("t_grasp_s"), lift.get("grasp_delay_s")
        lines.append(f"    lift {key:<9} {got}" + (f" (grasp {t:.2f} s after LED-on" if t is not None else "")
                     + (f", {dt:+.2f} s from the participant's" if t is not None and dt is not None else "")
                     + (")" if t is not None else ""))
    return lines


def build_report(rec, *, config: dict, exit_codes: dict, node_failures: list[str], wall_s: float,
                 expected_windows: int | None, hold_start_mid_m=None, timing=None) -> dict:
    """The report's figures from a monitor Recording (``hold_start_mid_m``: where the executed trajectory
    starts before the first accepted point, the decoder's training-mean midpoint in m; ``timing``: the
    timing baselines of the decoder's training lifts, for the cue-locked template beside the decoded
    points)."""
    hands = rec.hands
    delays = {h["last"]: h["delay_s"] for h in hands}
    verdicts = [dict(v, delay_s=delays.get(v["last"], 0.2)) for v in rec.verdicts]
    pred, true, _ = match_truth(hands, rec.true_mid)
    decoded = accuracy(pred, true)
    accepted_items = [v for v in verdicts if v["accepted"]]
    apred, atrue, _ = match_truth(accepted_items, rec.true_mid)
    accepted = accuracy(apred, atrue)
    epred, etrue, _ = match_truth(executed_items(verdicts, hold_start_mid_m), rec.true_mid)
    executed = accuracy(epred, etrue)
    per_state = {}
    for v in verdicts:
        s = per_state.setdefault(v["state_name"] or str(v["state"]), dict(points=0, accepted=0))
        s["points"] += 1
        s["accepted"] += int(v["accepted"])
    for s in per_state.values():
        s["retained_fraction"] = s["accepted"] / s["points"] if s["points"] else float("nan")

    diag = rec.diagnostics
    sim_diag = next((d for n, d in diag.items() if "sim" in n), {})
    dec_diag = next((d for n, d in diag.items() if "decoder" in n), {})
    cop_diag = next((d for n, d in diag.items() if "copilot" in n), {})
    src_diag = next((d for n, d in diag.items() if "source" in n or "replay" in n or "lsl" in n), {})

    def num(d, *keys):
        for k in keys:
            if k in d:
                try:
                    return float(d[k])
                except ValueError:
                    pass
        return float("nan")

    arm_motion_rad = num(sim_diag, "max_joint_displacement_rad")  # from the start posture, any arm joint

    report = dict(
        config=config,
        wall_time_s=wall_s,
        counts=dict(eeg_samples=rec.eeg_samples, eeg_chunks=rec.eeg_chunks, windows_expected=expected_windows,
                    windows_decoded=len(hands), verdicts=len(verdicts), targets_accepted=rec.targets,
                    trial_events=len(rec.events)),
        decoded=decoded,
        timing=timing_comparison(hands, rec.true_mid, rec.events, timing),
        accepted=accepted,
        executed=executed,
        copilot=dict(retained_fraction=(len(accepted_items) / len(verdicts)) if verdicts else float("nan"),
                     per_state=per_state, sensor_mode=_sensor_mode(config, cop_diag),
                     executed_start="the decoder's training-mean midpoint"),
        latency=dict(source_to_decoder=percentiles_ms([h["latency_s"] for h in hands]),
                     source_to_copilot=percentiles_ms([v["latency_s"] for v in verdicts]),
                     source_to_joint_command={
                         f"{q}_ms": num(sim_diag, f"end_to_end_latency_s_run_{q}", f"end_to_end_latency_s_{q}") * 1e3
                         for q in ("p50", "p99", "max")},
                     breakdown=dict(latency_breakdown(verdicts, sim_diag),
                                    decoder_max_batch=int(max((h.get("batch_size", 0) for h in hands), default=0)))),
        losses=dict(windows_dropped=(expected_windows - len(hands)) if expected_windows is not None else None,
                    gaps_seen_by_monitor=rec.eeg_gaps,
                    eeg_samples_lost=getattr(rec, "eeg_samples_lost", 0),
                    decoder_gaps=num(dec_diag, "gaps"),
                    decoder_stream_restarts=num(dec_diag, "stream_restarts"),
                    decoder_eeg_samples_missing=num(dec_diag, "eeg_samples_missing"),
                    decoder_nan_windows=num(dec_diag, "nan_windows"),
                    copilot_unmatched=num(cop_diag, "unmatched_windows", "unmatched"),
                    copilot_refused_transitions=num(cop_diag, "refused_transitions"),
                    sim_rejected_nan=num(sim_diag, "rejected_nan"),
                    sim_rejected_wrong_frame=num(sim_diag, "rejected_wrong_frame"),
                    sim_unreachable=num(sim_diag, "unreachable"),
                    source_nan_samples=num(src_diag, "nan_samples", "flagged_samples")),
        gaps=[dict(after_s=None if a is None else b - a) for a, b in getattr(rec, "eeg_gap_wall_s", [])[:1000]],
        stream=dict(eeg_segments=[list(map(int, g)) for g in getattr(rec, "eeg_segments", [])[:100]],
                    longest_silence_s=getattr(rec, "eeg_longest_silence_s", (0.0, None))[0],
                    longest_silence_ended_wall_s=getattr(rec, "eeg_longest_silence_s", (0.0, None))[1]),
        arm=dict(max_joint_displacement_rad=arm_motion_rad,
                 tracking_error_cm=num(sim_diag, "tracking_error_m") * 100.0,
                 real_time_factor=num(sim_diag, "real_time_factor_run", "real_time_factor"),
                 clock=str(sim_diag.get("clock", "")).split(" ")[0],
                 physics_fraction=num(sim_diag, "physics_fraction"),
                 target_lead_p50_s=num(sim_diag, "target_lead_s_p50")),
        task=task_table(sim_diag) if sim_diag else {},
        diagnostics=diag,
        exit_codes=exit_codes,
        node_failures=node_failures,
    )
    return report


def _sensor_mode(config: dict, cop_diag: dict) -> str | None:
    """The copilot's sensor mode: as its /diagnostics say, else as configured; None without a copilot."""
    cop = (config or {}).get("copilot") or {}
    if not cop.get("enabled", True):
        return None
    return str(cop_diag.get("sensor_mode") or cop.get("sensors") or "") or None


def _split_lines(sp: dict | None) -> list[str]:
    if not sp:
        return []
    lines = [f"replayed lifts and the default models' split ({sp['protocol']}):"]
    for x in sp["lifts"]:
        lines.append(f"    {x['lift']:<12} decoder: {x['decoder']}"
                     + (f"; copilot: {x['copilot']}" if x.get("copilot") else ""))
    if sp.get("warning"):
        lines.append(f"WARNING: {sp['warning']}")
    elif sp.get("all_test"):
        lines.append("    every replayed lift is a test lift (the decoder and the copilot never saw it)")
    return lines


def _f(x, fmt="{:.3f}"):
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def format_report(rep: dict) -> str:
    """The report as the console prints it: each section in turn."""
    lines = _accuracy_lines(rep) + _timing_lines(rep.get("timing"))
    lines += _copilot_lines(rep) + _latency_lines(rep["latency"]) + _loss_and_arm_lines(rep)
    if rep.get("task"):
        lines += [""] + format_task_table(rep["task"])
    lines += _resource_lines(rep) + _stream_lines(rep)
    if rep["node_failures"]:
        lines += ["", "node failures:"] + [f"    {f}" for f in rep["node_failures"]]
    lines.append("exit codes: " + ", ".join(f"{k} {v}" for k, v in rep["exit_codes"].items()))
    return "\n".join(lines)


def _accuracy_row(label: str, m: dict) -> str:
    return (f"{label:<22}{m['n']:>6}{_f(m['pcc_x']):>9}{_f(m['pcc_y']):>9}{_f(m['pcc_z']):>9}"
            f"{_f(m['pcc_mean_axes']):>9}{_f(m['rmse_cm'], '{:.2f}'):>9}"
            f"{_f(m.get('floor_rmse_cm'), '{:.2f}'):>9}{_f(m['pcc_overall']):>9}")


def _accuracy_lines(rep: dict) -> list[str]:
    """The header, the counts, and the decoded, accepted and executed midpoint against the true one."""
    c, d = rep["counts"], rep["decoded"]
    expected = c["windows_expected"] if c["windows_expected"] is not None else "?"
    lines = ["=" * 72, "Run report", "=" * 72,
             f"wall time {rep['wall_time_s']:.1f} s;  EEG samples {c['eeg_samples']};  windows decoded "
             f"{c['windows_decoded']} of {expected} expected;  verdicts {c['verdicts']};  accepted targets "
             f"{c['targets_accepted']}", "",
             f"{'midpoint vs true':<22}{'n':>6}{'PCC x':>9}{'PCC y':>9}{'PCC z':>9}{'mean xyz':>9}{'RMSE cm':>9}"
             f"{'floor cm':>9}{'concat.':>9}"]
    rows = [("decoded", d), ("accepted (copilot)", rep["accepted"])]
    executed = (rep.get("executed") or {}).get("n")
    if executed:
        rows.append(("executed (held)", rep["executed"]))
    lines += [_accuracy_row(label, m) for label, m in rows]
    lines.append(f"(mean xyz: the mean of the per-axis PCCs, the headline; floor: RMSE of a constant predictor, the "
                 f"{d.get('floor', 'recorded mean')}, whose PCC is 0; concat.: x, y and z concatenated, the paper's "
                 f"figure, {_f(d.get('floor_pcc_concat_paper'))} for that constant; no interval: a run holds few lifts)")
    if executed:
        lines.append("(executed: at every verdict the last accepted midpoint, held until the next accepted one, as the "
                     "arm is driven; before the first, the decoder's training-mean midpoint)")
    return lines


def _timing_lines(tc: dict | None) -> list[str]:
    """The cue-locked template's row and the residual PCC beyond timing."""
    if not tc:
        return []
    return [_accuracy_row("cue-locked template", tc["template"]),
            f"beyond timing: residual PCC (decoded minus the template against true minus it) x "
            f"{_f(tc['residual_pcc_x'])}, y {_f(tc['residual_pcc_y'])}, z {_f(tc['residual_pcc_z'])}, mean "
            f"{_f(tc['residual_pcc_mean'])}; RMSE over the template's {_f(tc['rmse_ratio_template'], '{:.2f}')}",
            f"(the template reads no signal: the mean midpoint of the decoder's {tc['n_lifts_fitted']} training "
            "lifts at each time since LED-on; the task is stereotyped, so timing alone scores high)"]


def _copilot_lines(rep: dict) -> list[str]:
    """The copilot's sensor mode, the split the lifts belong to, and its retained fraction per state."""
    cp = rep["copilot"]
    lines = []
    if cp.get("sensor_mode"):
        from copilot_node.sensor_modes import SENSOR_MODE_LABELS

        lines += ["", f"copilot sensor mode: {cp['sensor_mode']} "
                      f"({SENSOR_MODE_LABELS.get(cp['sensor_mode'], 'unknown mode')})"]
    lines += _split_lines(rep.get("split"))
    lines += ["", f"copilot retained fraction: {_f(cp['retained_fraction'])}"]
    for s, v in cp["per_state"].items():
        lines.append(f"    {s:<12} {v['accepted']:>5} / {v['points']:<5} retained {_f(v['retained_fraction'])}")
    return lines


def _latency_lines(lat: dict) -> list[str]:
    """End-to-end latency, and per hop where the verdicts carried their stamps."""
    lines = ["", f"{'latency (wall clock)':<36}{'p50 ms':>10}{'p99 ms':>10}"]
    for k, label in (("source_to_decoder", "window's last sample -> decoded"),
                     ("source_to_copilot", "window's last sample -> verdict"),
                     ("source_to_joint_command", "window's last sample -> joint command")):
        lines.append(f"{label:<36}{_f(lat[k]['p50_ms'], '{:.1f}'):>10}{_f(lat[k]['p99_ms'], '{:.1f}'):>10}")
    br = lat.get("breakdown") or {}
    if br:
        lines += ["", f"{'per hop (wall clock)':<46}{'p50 ms':>10}{'p99 ms':>10}"]
        for key, *_ in HOPS + SIM_HOPS:
            h = br.get(key) or {}
            lines.append(f"{h.get('label', key):<46}{_f(h.get('p50_ms'), '{:.2f}'):>10}"
                         f"{_f(h.get('p99_ms'), '{:.2f}'):>10}")
        lines.append(f"largest batch: decoder {br.get('decoder_max_batch', 0)} windows, copilot "
                     f"{br.get('copilot_max_batch', 0)} points")
    return lines


def _loss_and_arm_lines(rep: dict) -> list[str]:
    """Losses and rejects, and how the arm followed."""
    arm = rep["arm"]
    physics = arm.get("physics_fraction", float("nan"))
    lines = ["", "losses and rejects: " + ", ".join(f"{k} {_f(v, '{:g}') if not isinstance(v, int) else v}"
                                                  for k, v in rep["losses"].items())]
    lines.append(f"arm: max joint displacement {_f(arm['max_joint_displacement_rad'])} rad, "
                 f"tracking error at the end {_f(arm['tracking_error_cm'], '{:.2f}')} cm, "
                 f"real-time factor {_f(arm['real_time_factor'], '{:.2f}')}"
                 + (f" on the {arm['clock']} clock" if arm.get("clock") else "")
                 + (f", physics for {100 * physics:.0f} % of the time (the rest on the planned path)"
                    if math.isfinite(physics) and physics < 0.995 else ""))
    return lines


def _resource_lines(rep: dict) -> list[str]:
    """Each process's CPU and memory, their peaks, where the nodes ran and how they were scheduled."""
    lines = []
    res = rep.get("resources") or {}
    if res:
        lines += ["", f"{'node':<10}{'CPU mean %':>12}{'CPU max %':>11}{'RSS first MiB':>15}{'RSS last MiB':>14}"
                      f"{'RSS max MiB':>13}"]
        for name, r in res.items():
            lines.append(f"{name:<10}{r['cpu_mean_pct']:>12.1f}{r['cpu_max_pct']:>11.1f}{r['rss_first_mib']:>15.1f}"
                         f"{r['rss_last_mib']:>14.1f}{r['rss_max_mib']:>13.1f}")
    peak = rep.get("peak_rss") or {}
    if peak.get("processes_mib"):
        lines.append("peak RSS (MiB): " + ", ".join(f"{name} {_f(mib, '{:.0f}')}" for name, mib in
                                                    peak["processes_mib"].items())
                     + ("" if peak.get("runner_imports_torch") is False else "; the runner has torch loaded"))
    if rep.get("hosts"):
        h = rep["hosts"]
        lines.append(f"this host ran {', '.join(h['nodes_here']) or 'no node'}"
                     f"{' and the monitor' if h['monitor_here'] else ''}; discovery {h['discovery']}")
        if h.get("cpu_wakeup_latency"):
            lines.append(f"CPU wake-up latency: {h['cpu_wakeup_latency']}")
    sch = rep.get("scheduling")
    if sch:
        by: dict = {}
        for name, how in sch["nodes"].items():
            by.setdefault(how, []).append(name)
        lines.append("scheduling: " + "; ".join(f"{', '.join(n)} {how}" for how, n in by.items())
                     + (f" ({sch['why']})" if sch.get("why") else ""))
    return lines


def _stream_lines(rep: dict) -> list[str]:
    """The EEG stream's pauses and gaps as the monitor saw them, and what the subscribers refused."""
    from bci_common.stream_lock import bounded_list
    from pipeline.integrity import format_integrity

    lines = []
    if rep.get("stream"):
        lines.append(f"longest pause of /eeg/raw at the monitor: {_f(rep['stream']['longest_silence_s'], '{:.2f}')} s")
    if rep.get("gaps"):  # the first few, then a count
        lines.append(f"gaps in /eeg/raw: {rep['losses']['gaps_seen_by_monitor']} (wall s between the chunks either side): "
                     + bounded_list([_f(g["after_s"], "{:.2f}") for g in rep["gaps"]]))
    return lines + format_integrity(rep.get("stream_integrity"))


#: columns of hops.csv after the window's last sample: the stamps a verdict carries (wall clock, ns)
HOP_STAMPS = ("source_publish_ns", "decoder_receive_ns", "inference_start_ns", "inference_end_ns",
              "decoder_publish_ns", "copilot_receive_ns", "judge_start_ns", "copilot_publish_ns")


def write_hops_csv(verdicts: list[dict], path: Path) -> Path:
    """One row per verdict: the window's last sample, whether it was accepted, and the eight stamps it
    carries (HOP_STAMPS; 0 where a node did not stamp), for a look at single windows (which hop a slow
    one lost its time in, and when in the run)."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("window_last_sample", "accepted", "batch_size") + HOP_STAMPS)
        for v in verdicts:
            hops = list(v.get("hops_ns") or ())
            hops = (hops + [0] * len(HOP_STAMPS))[:len(HOP_STAMPS)]
            w.writerow([int(v["last"]), int(bool(v["accepted"])), int(v.get("batch_size", 0))] + [int(h) for h in hops])
    return path


def write_artifacts(rep: dict, rec, out_dir: Path) -> list[Path]:
    """report.txt, report.json, hops.csv (per verdict, the stamps of its hops), trajectories.png,
    copilot_states.png in out_dir."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    (out_dir / "report.txt").write_text(format_report(rep) + "\n")
    write_json(out_dir / "report.json", rep, indent=2, default=str)
    written += [out_dir / "report.txt", out_dir / "report.json"]
    if rec.verdicts:
        written.append(write_hops_csv(rec.verdicts, out_dir / "hops.csv"))
    try:
        written += _plots(rec, out_dir)
    except Exception as e:
        (out_dir / "plot_error.txt").write_text(f"{type(e).__name__}: {e}\n")
    return written


def _plots(rec, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    hands = rec.hands
    if hands:
        delays = {h["last"]: h["delay_s"] for h in hands}
        t_h = np.array([(h["last"] + h["delay_s"] * EEG_RATE_HZ) / EEG_RATE_HZ for h in hands])
        m_h = np.array([h["mid"] for h in hands])
        acc = [v for v in rec.verdicts if v["accepted"]]
        t_a = np.array([(v["last"] + delays.get(v["last"], 0.2) * EEG_RATE_HZ) / EEG_RATE_HZ for v in acc])
        m_a = np.array([v["mid"] for v in acc]).reshape(-1, 3)
        if hasattr(rec.true_mid, "arrays"):
            ks, m_t = rec.true_mid.arrays()
        else:  # a plain dict of rows
            ks = np.array(sorted(rec.true_mid), dtype=np.int64)
            m_t = np.array([rec.true_mid[k] for k in ks]).reshape(-1, 3)
        t_t = np.asarray(ks) / EEG_RATE_HZ
        fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
        for i, ax in enumerate(axes):
            if len(m_t):
                ax.plot(t_t, m_t[:, i] * 100, color="0.2", lw=1.2, label="true")
            ax.plot(t_h, m_h[:, i] * 100, color="tab:blue", lw=0.9, alpha=0.8, label="decoded")
            if len(m_a):
                ax.plot(t_a, m_a[:, i] * 100, "o", ms=2.5, color="tab:orange", label="accepted by copilot")
            ax.set_ylabel(f"midpoint {'xyz'[i]} (cm)")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=8, ncol=3)
        axes[-1].set_xlabel("stream time (s)")
        fig.suptitle("Index-thumb midpoint: true, decoded and accepted")
        fig.tight_layout()
        p = out_dir / "trajectories.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    if rec.verdicts:
        v = rec.verdicts
        delays = {h["last"]: h["delay_s"] for h in hands}
        t = np.array([(x["last"] + delays.get(x["last"], 0.2) * EEG_RATE_HZ) / EEG_RATE_HZ for x in v])
        names = ["SEARCHING", "LIFTING", "HOLDING", "PUTTING", "RETURNING"]
        fig, axes = plt.subplots(2, 1, figsize=(11, 5), sharex=True)
        axes[0].step(t, [x["state"] for x in v], where="post", label="state machine", color="tab:blue")
        axes[0].plot(t, [x["classifier_state"] for x in v], ".", ms=3, color="tab:green", label="classifier")
        axes[0].set_yticks(range(5), names)
        axes[0].legend(fontsize=8, loc="upper right")
        axes[0].grid(alpha=0.3)
        conf = np.array([x["confidence"] for x in v])
        thr = np.array([x["threshold"] for x in v])
        ok = np.array([x["accepted"] for x in v])
        axes[1].plot(t, conf, color="0.3", lw=0.8, label="confidence")
        axes[1].step(t, thr, where="post", color="tab:red", lw=0.8, label="threshold")
        axes[1].plot(t[ok], conf[ok], ".", ms=3, color="tab:orange", label="accepted")
        axes[1].set_ylabel("confidence")
        axes[1].set_xlabel("stream time (s)")
        axes[1].legend(fontsize=8, loc="upper right", ncol=3)
        axes[1].grid(alpha=0.3)
        fig.suptitle("Copilot: motion state and confidence over time")
        fig.tight_layout()
        p = out_dir / "copilot_states.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
