"""Rewrite the README's result tables from the benchmarks' JSON (never typed by hand).

Reads ``benchmarks/results/decoder_tables.json`` (``decoder_benchmark.py --parts table``) and
``benchmarks/results/copilot_tables.json`` (``copilot_benchmark.py --parts table``) and replaces what
lies between the markers ``<!-- tables:begin -->`` and ``<!-- tables:end -->`` in README.md with
:func:`render`'s Markdown. ``--check`` changes nothing and exits 1 when the README differs from what
the JSON gives (``tests/benchmarks/test_readme_tables.py`` does the same in CI).

    python benchmarks/readme_tables.py [--check] [--readme README.md] [--results benchmarks/results]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
#: Row order of the decoder table: (model, inputs) -> label; the networks follow in the order met.
DECODER_ROWS = (("training mean", "-", "training mean (floor)"),
                ("cue-locked template", "time since LED-on", "cue-locked template (timing alone)"),
                ("event-warped template", "the lift's own events", "event-warped template (timing's upper bound)"),
                ("ridge", "EEG", "ridge"), ("ridge, EMG alone", "EMG", "ridge"), ("ridge, EEG+EMG", "EEG+EMG", "ridge"))
PROTOCOL_TEXT = {
    "loso": ("leave one series out", "each series held out in turn as the test lifts, {n_val} validation lifts "
             "drawn from the other series; test series {folds}"),
    "lifts": ("seeded shuffle of lifts", "{n_val} validation and {n_test} test lifts per split seed, seeds {folds}"),
}
MODE_ORDER = ("label_model", "sensors")


def _f(v, fmt="{:.3f}") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def _ci(d: dict, key: str, fmt="{:.3f}") -> str:
    if d.get(f"{key}_lo") is None:
        return _f(d.get(key), fmt)
    return f"{_f(d.get(key), fmt)} [{_f(d[key + '_lo'], fmt)}, {_f(d[key + '_hi'], fmt)}]"


def _sd(d: dict, key: str, fmt="{:.3f}") -> str:
    return f"{_f(d.get(key), fmt)} ± {_f(d.get(key + '_sd'), fmt)}"


def _mean(vals) -> float:
    v = [x for x in vals if x is not None and math.isfinite(x)]
    return sum(v) / len(v) if v else float("nan")


def _decoder_order(rows: list[dict]) -> list[tuple[str, str, str]]:
    order = list(DECODER_ROWS)
    for r in rows:  # the networks, after the baselines, in the order met
        key = (r["model"], r["inputs"])
        if not any((m, i) == key for m, i, _ in order):
            order.append((r["model"], r["inputs"], r["model"]))
    return order


def render_decoder(dec: dict, link_prefix: str = "../") -> list[str]:
    """One table per protocol (leave one series out first: the headline), each predictor's figures on the
    pooled test lifts of every fold with 95 % intervals over them, beside the timing baselines
    (`link_prefix`: the repository's root as seen from the page the tables go into)."""
    budget = (f"{dec.get('max_epochs')} epochs or {dec.get('max_time_s'):.0f} s per network"
              if dec.get("max_time_s") else f"{dec.get('max_epochs')} epochs per network")
    out = []
    for protocol in dec["protocols"]:
        rows = dec["pooled"][protocol]
        name, how = PROTOCOL_TEXT[protocol]
        folds = rows[0]["folds"] if rows else []
        how = how.format(n_val=dec["n_val"], n_test=dec["n_test"], folds=", ".join(map(str, folds)))
        out += [f"**Decoding, {name}**{' (the headline protocol)' if protocol == 'loso' else ''}: participant 1 "
                f"of the {dec['data']}; {how}; {'quick budgets: ' if dec.get('quick') else ''}{budget}. Index-thumb "
                "midpoint; figures on the pooled test lifts of every fold (one set, so a predictor whose mean shifts "
                "between folds has that shift counted), each with its 95 % bootstrap interval over them (lifts and folds "
                "together); each fold's own PCC mean beside. *Beyond timing*: the residual "
                "PCC (prediction minus the cue-locked template against truth minus it; 0 for timing alone) and "
                "the RMSE over the template's; *minus template*: the PCC mean's difference from the cue-locked "
                "template's, paired over lifts.", "",
                "| decoder | inputs | PCC x / y / z | PCC mean of x, y, z | per fold | RMSE cm | residual PCC x / y / z "
                "| residual PCC mean | RMSE / template's | minus template, PCC mean | concatenated PCC (paper's) |",
                "|---|---|---|---|---|---|---|---|---|---|---|"]
        if protocol == dec["protocols"][0]:
            out[-4] += (" Each test lift's PCC: [benchmarks/results/decoder_per_lift.png]"
                        f"({link_prefix}benchmarks/results/decoder_per_lift.png).")
        for model, inputs, label in _decoder_order(rows):
            r = next((x for x in rows if x["model"] == model and x["inputs"] == inputs), None)
            if r is None:
                continue
            m = {k[len("model_"):]: v for k, v in r.items() if k.startswith("model_")}
            axes = " / ".join(_f(m.get(f"pcc_{a}"), "{:.2f}") for a in "xyz")
            res = " / ".join(_f(r.get(f"residual_pcc_{a}"), "{:.2f}") for a in "xyz")
            diff = "-" if model in ("cue-locked template", "training mean") else _ci(
                {"d": r.get("minus_cue_pcc_mean_diff"), "d_lo": r.get("minus_cue_pcc_mean_diff_lo"),
                 "d_hi": r.get("minus_cue_pcc_mean_diff_hi")}, "d")
            pcc = _ci(m, "pcc_mean")
            if model == "training mean":  # a constant in each fold: PCC 0 by construction (pooled, the folds' differ)
                axes, pcc = "0 / 0 / 0", "0 (a constant)"
            out.append(f"| {label} | {inputs} | {axes} | {pcc} | "
                       f"{' / '.join(_f(v, '{:.2f}') for v in r.get('fold_pcc_mean', []))} | "
                       f"{_ci(m, 'rmse_cm', '{:.2f}')} | {res} | {_ci(r, 'residual_pcc_mean')} | "
                       f"{_ci(r, 'rmse_ratio_template', '{:.2f}')} | {diff} | {_f(m.get('pcc_concat_paper'), '{:.2f}')} |")
        out.append("")
        for d in (dec.get("paired") or {}).get(protocol, []):
            out.append(f"- {d['a']} minus {d['b']}, paired over the same test lifts: PCC mean "
                       f"{d['pcc_mean_diff']:+.3f} [{_f(d.get('pcc_mean_diff_lo'), '{:+.3f}')}, "
                       f"{_f(d.get('pcc_mean_diff_hi'), '{:+.3f}')}], RMSE {d['rmse_cm_diff']:+.2f} cm "
                       f"[{_f(d.get('rmse_cm_diff_lo'), '{:+.2f}')}, {_f(d.get('rmse_cm_diff_hi'), '{:+.2f}')}]")
        out.append("")
    return out


def _paired(p: dict | None) -> str:
    if not p or p.get("pcc_mean_diff") is None:
        return "-"
    return f"{p['pcc_mean_diff']:+.3f} [{_f(p.get('pcc_mean_diff_lo'), '{:+.3f}')}, {_f(p.get('pcc_mean_diff_hi'), '{:+.3f}')}]"


def render_copilot(cop: dict) -> list[str]:
    """One table per sensor mode: the copilot's accepted subset and executed trajectory on each fold's test
    lifts beside random, state-matched random and per-state drops, with the paired gain over the
    state-matched random drop."""
    folds = [e["split_seed"] for e in cop["seeds"]]
    loso = cop.get("protocol", "lifts") == "loso"
    fold_name = "test series" if loso else "split seed"
    version = list(cop["versions"])[-1]
    first = cop["seeds"][0]["versions"][version]
    out = []
    if not cop.get("complete", True):
        out += ["", f"*The copilot run stopped after {fold_name} {', '.join(map(str, folds))}: rerun "
                "benchmarks/run_tables.py.*"]
    for mode in MODE_ORDER:
        label = first["modes"][mode]["mode_label"]
        m_of = lambda e: e["versions"][version]["modes"][mode]  # noqa: E731
        out += ["", f"**Copilot, {label}**, on each {fold_name}'s EEG decoder ({', '.join(map(str, folds))}), its test "
                f"lifts, target {cop['target_retained_fraction']:.0%} kept. PCC (mean of x, y, z) per {fold_name} "
                f"({' / '.join(map(str, folds))}) with its 95 % interval over test lifts, or ± the standard deviation "
                f"over {cop['n_draws']} random draws. The accepted subset rewards selection; the executed "
                "trajectory (the last accepted point held, from the training-mean midpoint) is what the arm follows. "
                "*Gain*: the copilot minus the random drop within the same states at the same kept fraction, "
                "paired over test lifts (95 %).", "",
                "| gating | kept | PCC mean of x, y, z | RMSE cm | gain over the state-matched random drop |",
                "|---|---|---|---|---|"]

        def row(name, get, fmt="ci", gain=None):
            ks, ps, rs, gs = [], [], [], []
            for e in cop["seeds"]:
                d, kept = get(m_of(e))
                if d is None:
                    ks.append("-"), ps.append("-"), rs.append("-"), gs.append("-")
                    continue
                ks.append(_f(kept, "{:.2f}"))
                ps.append(_sd(d, "pcc_mean") if fmt == "sd" else _ci(d, "pcc_mean"))
                rs.append(_sd(d, "rmse_cm", "{:.2f}") if fmt == "sd" else _ci(d, "rmse_cm", "{:.2f}"))
                gs.append(_paired(gain(m_of(e))) if gain else "-")
            out.append(f"| {name} | {' / '.join(ks)} | {' / '.join(ps)} | {' / '.join(rs)} | {' / '.join(gs)} |")

        paired = lambda m, k: (m.get("paired") or {}).get(k)  # noqa: E731
        row("none (every decoded point)", lambda m: (m["ungated"], 1.0))
        row("copilot, accepted subset", lambda m: (m["gated"], m["retained_fraction"]),
            gain=lambda m: paired(m, "accepted_minus_state_matched_random"))
        row("random drop, same fraction", lambda m: (m["random"], m["retained_fraction"]), "sd")
        row("random drop within the same states", lambda m: (m["state_matched_random"], m["retained_fraction"]), "sd")
        row("copilot, executed trajectory", lambda m: ((m.get("executed") or {}).get("gated"), m["retained_fraction"]),
            gain=lambda m: paired(m, "executed_minus_state_matched_random"))
        row("random drop within the same states, executed", lambda m: (
            (m.get("executed") or {}).get("state_matched_random"), m["retained_fraction"]), "sd")
        for state in ("SEARCHING", "LIFTING", "HOLDING", "PUTTING", "RETURNING"):
            def get(m, s=state):
                d = m["whole_state"].get(s)
                return (d, (d or {}).get("retained_fraction"))
            matched = all((m_of(e)["whole_state"].get(state) or {}).get("fraction_matched", False) for e in cop["seeds"])
            row(f"drop a random share of the {state} points" if matched else
                f"drop {state} points: a random share, or all of them where the state has fewer points than the "
                "copilot dropped (unmatched fraction)", get, "sd" if matched else "ci")
        out.append("")
        verdicts = [m_of(e)["verdict"] for e in cop["seeds"]]
        yes = lambda k: sum(bool(x.get(k)) for x in verdicts)  # noqa: E731
        n = len(verdicts)
        out.append(f"- the accepted subset beats the random drop within the same states (paired interval over lifts "
                   f"above 0) in {yes('beats_state_matched_random')} of {n} "
                   f"{fold_name if n == 1 else ('test series' if loso else 'split seeds')}; the executed trajectory in "
                   f"{yes('executed_beats_state_matched_random')} of {n}.")
    return out


def _dose_verdict(label: str, pts: list[tuple[float, float, float, float]],
                  claim: str = "it reads the movement beyond the trial's timing") -> str:
    """One sentence: is the figure not above 0 at dose 0 (nothing without the signal), and above 0 and
    above its dose-0 value at the highest dose (it grows with the signal)? `pts`: (dose, value, lo, hi)
    sorted by dose."""
    zero = next((p for p in pts if p[0] == 0.0), None)
    if zero is None or len(pts) < 2:
        return f"- {label}: too few doses measured to say."
    top = pts[-1]
    if zero[2] > 0.0:
        at_zero = "above 0 without any movement signal: an artefact of selection, of the metric or of the cue-locked components"
    elif zero[3] < 0.0:
        at_zero = ("below 0: a predictor that follows the trial's timing alone, shrunk toward the mean, scores below 0 "
                   "on this figure")
    else:
        at_zero = "indistinguishable from 0"
    grows = top[2] > max(zero[1], 0.0)
    holds = zero[2] <= 0.0 and grows
    return (f"- {label}: at dose 0 {zero[1]:+.3f} [{zero[2]:+.3f}, {zero[3]:+.3f}] ({at_zero}); at dose {top[0]:g} "
            f"{top[1]:+.3f} [{top[2]:+.3f}, {top[3]:+.3f}] "
            f"({'above 0 and above its dose-0 value' if grows else 'not above 0 and its dose-0 value'}): the claim "
            f"that {claim} {'holds' if holds else 'does not hold'} on the stand-in.")


def render_dose(doc: dict) -> list[str]:
    """The dose-response table and what it shows, from ``dose_response.json``."""
    res = doc["results"]
    budget = (f"quick budgets: {doc['max_time_s']:.0f} s per network" if doc.get("quick") else "the default recipe")
    out = [f"**Dose-response**: the stand-in generated anew with its EEG movement component scaled (dose 0: none), "
           f"its lead set off the decoder's 200 ms, and with a non-linear tuning and a mixing that drifts between "
           f"series; participant 1, test series {doc['test_series']} (leave one series out), "
           f"{budget}. "
           "Residual PCC and the RMSE ratio are against the cue-locked template fitted on the same training lifts; "
           "the copilot's gain is its PCC mean minus that of dropping the same fraction at random within the same "
           "states, paired over the test lifts.", "",
           "| condition | decoder | PCC mean of x, y, z | cue-locked template's | residual PCC mean | RMSE / template's "
           "| copilot gain over the state-matched random drop | kept |", "|---|---|---|---|---|---|---|---|"]
    for r in res:
        for model in ("ridge", "cnn_attention"):
            f = r.get(model)
            if not f or "error" in f:
                continue
            cg = r.get("copilot") if model == "cnn_attention" else None
            gain = "-" if not cg else f"{cg['gain']:+.3f} [{cg['gain_lo']:+.3f}, {cg['gain_hi']:+.3f}]"
            out.append(f"| {r['condition']} | {model} | {_ci(f, 'pcc_mean')} | {_f(f.get('cue_template_pcc_mean'))} | "
                       f"{_ci(f, 'residual_pcc_mean')} | {_ci(f, 'rmse_ratio_template', '{:.2f}')} | {gain} | "
                       f"{_f(cg['kept'], '{:.2f}') if cg else '-'} |")
    out.append("")
    doses = sorted((r for r in res if list(r.get("knobs", {})) == ["movement_dose"]),
                   key=lambda r: r["knobs"]["movement_dose"])
    for model, name in (("ridge", "ridge on EEG, residual PCC"), ("cnn_attention", "CNN-attention on EEG, residual PCC")):
        pts = [(r["knobs"]["movement_dose"], r[model]["residual_pcc_mean"], r[model]["residual_pcc_mean_lo"],
                r[model]["residual_pcc_mean_hi"]) for r in doses if r.get(model) and "error" not in r[model]]
        out.append(_dose_verdict(name, pts))
    pts = [(r["knobs"]["movement_dose"], r["copilot"]["gain"], r["copilot"]["gain_lo"], r["copilot"]["gain_hi"])
           for r in doses if r.get("copilot")]
    if pts:
        out.append(_dose_verdict("the EEG-only copilot's gain over the state-matched random drop", pts,
                                 "its second thought keeps better points than chance, growing with the signal"))
    ceiling = next((r for r in res if str(r.get("condition", "")).startswith("ceiling")), None)
    if ceiling and ceiling.get("ridge"):
        c = ceiling["ridge"]
        out.append(f"- the generator's ceiling (ridge on its noiseless movement sources): PCC mean {_ci(c, 'pcc_mean')}, "
                   f"residual PCC {_ci(c, 'residual_pcc_mean')}: what a decoder could reach if the scalp added nothing.")
    return out + [""]


#: The task table's sources in order, with what each is ({inputs}: what the decoder reads).
TASK_SOURCES = {"recorded": "recorded hand (the ceiling: mapping, IK and gripper)",
                "template": "cue-locked template (timing alone)", "decoder": "decoder ({inputs})",
                "decoder+copilot": "decoder ({inputs}) + copilot, EEG only",
                "decoder+copilot(recorded)": "decoder ({inputs}) + copilot, recorded grasp",
                "decoder+copilot(robot)": "decoder ({inputs}) + copilot, robot touch (loop closed)",
                "random": "decoder ({inputs}), the copilot's fraction dropped at random"}
TASK_OUTCOMES = ("reached", "grasped", "lifted", "replaced", "dropped")


def _task_rows(doc: dict, inputs: str) -> list[str]:
    rows = []
    for src, label in TASK_SOURCES.items():
        r = doc["rates"].get(src)
        if not r:
            continue
        cells = [f"{100 * r[o]['rate']:.0f} % [{100 * r[o]['lo']:.0f}, {100 * r[o]['hi']:.0f}]"
                 if math.isfinite(r[o]["rate"]) else "-" for o in TASK_OUTCOMES]
        rows.append(f"| {label.format(inputs=inputs)} | {r['n_simulated']} | " + " | ".join(cells) + " |")
    return rows


def render_task(doc: dict, emg_doc: dict | None = None) -> list[str]:
    """The task outcome per target source (``mujoco_sim_node.task_eval``'s JSON; `emg_doc`: the same with
    the EEG+EMG decoder)."""
    n = len(doc.get("evaluated_lifts", []))
    out = [f"**Task outcome** in the simulation with physics (1 kHz), participant {doc.get('participant', 1)}'s "
           f"{n} test lifts of the default decoders, each target source driving the arm (`python -m "
           "mujoco_sim_node.task_eval --lifts test`): the share of lifts in which the robot reached the grasp point, "
           "grasped the object, lifted it, replaced it, or dropped it, with 95 % bootstrap intervals over lifts.", "",
           "| target source | lifts | " + " | ".join(TASK_OUTCOMES) + " |", "|---|---|" + "---|" * len(TASK_OUTCOMES)]
    out += _task_rows(doc, "EEG")
    if emg_doc:
        out += _task_rows({"rates": {k: v for k, v in emg_doc["rates"].items() if k.startswith(("decoder", "random"))}},
                          "EEG+EMG")
    return out + [""]


#: The hops of a window's way through the graph, as the pipeline benchmark names them.
HOPS = (("source_to_decoder_transport", "source -> decoder"), ("decoder_window_and_queue", "decoder window and queue"),
        ("decoder_inference", "inference"), ("decoder_publish", "publish"),
        ("decoder_to_copilot_transport", "decoder -> copilot"), ("copilot_wait_for_streams", "copilot waiting for its streams"),
        ("copilot_judgement", "judging"), ("copilot_to_sim_transport", "copilot -> simulator"),
        ("sim_ik_and_command", "IK and command"))
NODES = ("source", "decoder", "copilot", "sim", "monitor")


def _machine(meta: dict) -> str:
    """One line on the machine and the hour a benchmark ran, from what its JSON recorded."""
    parts = []
    if meta.get("cpus"):
        parts.append(f"{meta['cpus']} CPUs")
    if meta.get("platform"):
        parts.append(meta["platform"])
    elif meta.get("machine"):
        parts.append({"vm": "a virtual machine"}.get(meta["machine"], meta["machine"]))
    if meta.get("torch"):
        parts.append(f"torch {meta['torch']}")
    if meta.get("date"):
        parts.append(f"ended {meta['date']}")
    load = meta.get("load_avg", meta.get("load_1min_after", meta.get("load_1min", meta.get("load_avg_1min_at_end"))))
    if isinstance(load, list):
        load = load[0]
    if load is not None:
        parts.append(f"load average {load:.1f} (other work on the machine when above its CPUs)")
    ref = (meta.get("reference_forward_ms_before"), meta.get("reference_forward_ms_after"))
    if None not in ref:
        parts.append(f"machine reference (the default network's forward pass, one window, one thread) {ref[0]:.2f} ms "
                     f"before and {ref[1]:.2f} ms after")
    return "; ".join(parts) or "not recorded"


def _about(meta: dict, command: str) -> list[str]:
    return [f"*Machine*: {_machine(meta)}. *Command*: `{meta.get('command') or command}`.", ""]


def _lat(r: dict, key: str) -> str:
    p50, p99 = r.get(f"{key}_p50_ms"), r.get(f"{key}_p99_ms")
    return f"{_f(p50, '{:.1f}')} / {_f(p99, '{:.1f}')}"


def _speed_row(r: dict, label: str) -> str:
    cpu = "/".join(f"{(r.get('cpu_mean_pct') or {}).get(n, float('nan')):.0f}" for n in NODES)
    physics = 100 * r["physics_fraction"] if r.get("physics_fraction") is not None else None
    arm = (f"{_f(r.get('real_time_factor'), '{:.1f}')}, {_f(physics, '{:.0f}')} %, "
           f"{_f(r.get('target_lead_p50_s'), '{:.2f}')} s")
    return (f"| {label} | {r['windows_decoded']} / {r['windows_expected']} | {r['windows_expected'] - r['verdicts']} | "
            f"{r['copilot_unmatched']} | {r['eeg_samples_lost']} | {_lat(r, 'decoded')} | {_lat(r, 'verdict')} | "
            f"{_lat(r, 'command')} | {cpu} | {_f(r.get('cpu_steal_pct'), '{:.1f}')} | {arm} |")


def _sustained(r: dict) -> float | None:
    """The replay speed a run of the whole stand-in sustained, where its verdicts came with a backlog (a p99
    over 1 s): its signal's duration over the time to the p99 verdict; None without a backlog."""
    lag = (r.get("verdict_p99_ms") or 0) / 1000
    if lag <= 1.0 or not r.get("eeg_samples"):
        return None
    signal_s = r["eeg_samples"] / 500.0
    return signal_s / (signal_s / r["speed"] + lag)


def render_pipeline(doc: dict) -> list[str]:
    """The whole graph against the replay speed (``pipeline_benchmark.py``'s JSON)."""
    meta = doc.get("meta", {})
    speeds = ",".join(f"{r['speed']:g}" for r in doc["sweep"])
    whole = ",".join(f"{r['speed']:g}" for r in doc.get("whole_standin_runs", []))
    out = ["## The whole graph against the replay speed", "",
           f"Every node in its own process, the lifts {meta.get('lifts', '1-12')} of participant 1 series 1 and the whole "
           "stand-in (participant 1, series 1-3); at 1x the data path under SCHED_FIFO 40-43 (source, simulator, "
           "copilot, decoder) where the machine allows it, "
           "faster replays time-shared. Latency in ms from the source's publication of a window's last sample, "
           "p50 / p99. *Without verdict*: decoded points the copilot never answered; *unmatched*: points judged "
           "without their window (gone from the copilot's buffer, unscored). CPU in % of one core per process (the monitor is "
           "the runner's own). The arm: its real-time factor on the replay's clock, the share of that time simulated "
           "with physics (the rest placed on the planned path above `max_physics_rtf`, 2x) and the targets' lead "
           "(due time minus the arm's time when planned).", ""]
    out += _about(meta, f"python benchmarks/pipeline_benchmark.py --speeds {speeds} --lifts {meta.get('lifts', '1-12')}"
                  + (f" --whole-speeds {whole}" if whole else ""))
    out += ["| run | windows decoded | without verdict | unmatched | EEG samples lost | -> decoded | -> verdict | "
            "-> joint command | CPU % source/decoder/copilot/sim/monitor | CPU steal % | arm: RTF, physics, lead |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    out += [_speed_row(r, f"{r['speed']:g}x, lifts {meta.get('lifts', '1-12')}"
                       + (f" (median of {r['repeats']} runs)" if r.get("repeats") else "")) for r in doc["sweep"]]
    out += [_speed_row(r, f"{r['speed']:g}x, the whole stand-in") for r in doc.get("whole_standin_runs", [])]
    whole_max = doc.get("whole_standin_lossless_max_speed")
    tried = ", ".join(f"{r['speed']:g}x" for r in doc.get("whole_standin_runs", []))
    out += ["", f"- Lossless (every window decoded, every point judged with its window, no sample lost) up to "
            f"{_f(doc.get('lossless_max_speed'), '{:g}')}x on the lifts {meta.get('lifts', '1-12')}; "
            + (f"up to {whole_max:g}x on the whole stand-in." if whole_max else
               f"on the whole stand-in at none of the speeds tried ({tried or 'none'}).")]
    for r in doc.get("whole_standin_runs", []):
        if _sustained(r):  # a backlog: what the graph sustained, not what it was sent
            lag, signal_s = r["verdict_p99_ms"] / 1000, r["eeg_samples"] / 500.0
            out.append(f"- {r['speed']:g}x, the whole stand-in: a verdict p99 of {lag:.1f} s is a backlog, not a "
                       f"delay per window; {signal_s:.0f} s of signal in {signal_s / r['speed']:.1f} s, judged "
                       f"(to the p99) {lag:.1f} s later: the graph sustained about {_sustained(r):.0f}x.")
    for r in doc["sweep"]:
        if r.get("repeats"):
            runs = ", ".join(_f(v, "{:.1f}") for v in r["runs"]["command_p99_ms"])
            out.append(f"- {r['speed']:g}x, {r['repeats']} runs: p99 to the joint command {runs} ms; the row is the run "
                       f"with the median, {_f(r['command_p99_ms'], '{:.1f}')} ms; "
                       f"{sum(bool(v) for v in r['runs']['lossless'])} of {r['repeats']} runs lossless.")
    one = next((r for r in doc["sweep"] if r["speed"] == 1.0), None)
    if one and one.get("breakdown"):
        hops = ", ".join(f"{name} {_f(one['breakdown'][k]['p50_ms'], '{:.2f}')} / {_f(one['breakdown'][k]['p99_ms'], '{:.2f}')}"
                         for k, name in HOPS if k in one["breakdown"])
        out.append(f"- Where a window's time goes at 1x, per hop, p50 / p99 ms: {hops}.")
    return out + [""]


def render_path_floor(doc: dict) -> list[str]:
    """The latency floor of four processes passing a point on (``path_floor.py``'s JSON)."""
    meta = doc.get("meta", {})
    work = ", ".join(f"{k} {v:g} ms" for k, v in (meta.get("work_ms") or {}).items())
    out = ["## The path's floor", "",
           "Four processes that only pass a stamped point on, source -> decoder -> copilot -> simulator, on the "
           "graph's executor, QoS, Fast DDS profile and SCHED_FIFO priorities, at a 1x replay's rate of windows "
           f"({meta.get('rate_hz', 10):g} a second); each row adds one part of what the nodes do: the decoder and "
           f"the copilot handing the point to a worker thread, a busy loop as long as each hop's compute on a warm "
           f"CPU ({work}), the simulator's physics tick ({meta.get('tick_ms', 2):g} ms every 10 ms), then the tick "
           "taking a point that comes meanwhile between two of its steps, as the simulator node does. Nothing "
           "but less compute, or fewer processes on the path, gets the graph's p99 below the last row's.", ""]
    out += _about(meta, "python benchmarks/path_floor.py")
    steps = doc["steps"]
    hops = list(steps[0]["hops"]) if steps else []
    out += ["| step | messages | path p50 / p99 ms | " + " | ".join(hops) + " |", "|---" * (3 + len(hops)) + "|"]
    for r in steps:
        cells = " | ".join(f"{r['hops'][h]['p50_ms']:.2f} / {r['hops'][h]['p99_ms']:.2f}" for h in hops)
        out.append(f"| {r['step']} | {r['messages']} | {r['path_p50_ms']:.2f} / {r['path_p99_ms']:.2f} | {cells} |")
    if steps:
        last = steps[-1]
        worst = max(last["hops"], key=lambda h: last["hops"][h]["p99_ms"] - last["hops"][h]["p50_ms"])
        out += ["", f"- With every part ({last['step']}): p99 {last['path_p99_ms']:.2f} ms from the source's publish "
                f"to the simulator's command; the widest tail is {worst} "
                f"({last['hops'][worst]['p50_ms']:.2f} / {last['hops'][worst]['p99_ms']:.2f} ms). The graph adds the "
                "window's cut and copy, and its compute runs on CPUs that woke up cold."]
    return out + [""]


def render_soak(doc: dict) -> list[str]:
    """The one-hour soak at 1x (``pipeline_benchmark.py --soak-minutes``'s JSON)."""
    meta, run = doc.get("meta", {}), doc["run"]
    out = ["## An hour at 1x", "",
           f"The replay looping over the lifts for {meta.get('minutes', 60):g} minutes; each process's resident memory "
           f"as the mean over the first and the last {meta.get('window_s', 600) / 60:g} minutes, and the latency over "
           "the whole run.", ""]
    out += _about(meta, f"python benchmarks/pipeline_benchmark.py --soak-minutes {meta.get('minutes', 60):g} --lifts 1-12")
    out += ["| process | RSS first, MiB | RSS last, MiB | growth | peak, MiB | CPU % of a core |", "|---|---|---|---|---|---|"]
    for name, n in doc["nodes"].items():
        out.append(f"| {name} | {n['rss_first_mib']:.1f} | {n['rss_last_mib']:.1f} | {n['growth_pct']:+.2f} % | "
                   f"{_f(n.get('rss_max_mib'), '{:.1f}')} | {_f(n.get('cpu_mean_pct'), '{:.0f}')} |")
    out += ["", f"- {run['windows_decoded']} of {run['windows_expected']} windows decoded, {run['verdicts']} verdicts, "
            f"{run['copilot_unmatched']} unmatched, {run['eeg_samples_lost']} EEG samples lost; CPU steal "
            f"{_f(run.get('cpu_steal_pct'), '{:.1f}')} %.",
            f"- Latency over the hour, p50 / p99 ms: decoded {_lat(run, 'decoded')}, verdict {_lat(run, 'verdict')}, "
            f"joint command {_lat(run, 'command')}."]
    bins = doc.get("verdict_latency_by_minute") or []
    if bins:
        worst = max(bins, key=lambda b: b[2])
        out.append(f"- The verdict's p99 per {bins[1][0] - bins[0][0] if len(bins) > 1 else 1:g} minutes: "
                   f"{min(b[2] for b in bins):.1f}-{worst[2]:.1f} ms, the highest at minute {worst[0]:g} "
                   "(the CPUs' steal time is in the plot, benchmarks/results/pipeline_soak.png).")
    return out + [""]


def render_hosts(doc: dict) -> list[str]:
    """Two hosts joined by a link, and the link cut (``hosts_benchmark.py``'s JSON)."""
    meta, res = doc.get("meta", {}), doc["results"]
    out = ["## Across hosts", "",
           "Two network namespaces joined by a veth pair stand for two hosts: the source on one, the decoder and "
           "the copilot on the other (no simulator), the stream crossing the link; then the link cut for about 2 s "
           "mid-run. Latency in ms, p50 / p99.", ""]
    out += _about(meta, f"sudo python benchmarks/hosts_benchmark.py --lifts {meta.get('lifts', '1')}")
    out += ["| run | windows decoded | -> decoded | -> verdict | samples lost | gaps | longest pause of /eeg/raw, s | "
            "resumed after the link came back, s |", "|---|---|---|---|---|---|---|---|"]
    names = {"one_host": "one host", "two_hosts": "two hosts", "two_hosts_cut": "two hosts, link cut"}
    for key, r in res.items():
        label = names.get(key, key) + (f" {r['cut_s']:.1f} s" if r.get("cut_s") else "")
        out.append(f"| {label} | {r['windows_decoded']} / {r['windows_expected']} | {_lat(r, 'decoded')} | "
                   f"{_lat(r, 'verdict')} | {r['samples_lost']} | {r['gaps']} | {_f(r.get('longest_pause_s'), '{:.2f}')} | "
                   f"{_f(r.get('resumed_after_restore_s'), '{:.2f}')} |")
    return out + [""]


def render_grid_timing(doc: dict) -> list[str]:
    """Serial against Ray on one grid (``grid_benchmark.py``'s JSON)."""
    out = ["## The experiment grid, serially and on Ray", "",
           f"The `{doc['grid']}` grid ({doc['cells']} cells) in this process and on a local Ray instance; the same "
           f"figures either way (largest difference of a cell's PCC {doc['max_abs_diff_pcc_mean_axis']:.1e}).", ""]
    out += _about({"cpus": doc.get("cpus"), "machine": doc.get("machine"), "load_1min": doc.get("load_avg_1min_at_end")},
                  f"python benchmarks/grid_benchmark.py --grid {doc['grid']}")
    out += ["| how | cells | wall s | threads per cell |", "|---|---|---|---|"]
    for how in ("serial", "ray"):
        r = doc[how]
        out.append(f"| {how} | {r['ok']} of {r['cells']} | {r['wall_s']:.1f} | {r['threads_per_cell']} |")
    return out + ["", f"- Ray over serial: {doc['speedup_ray_over_serial']:.2f}x (cells side by side gain only on idle "
                  "cores or a cluster).", ""]


def render_inference(doc: dict) -> list[str]:
    """The networks' CPU time per window on each inference runtime (``inference_benchmark.py``'s JSON)."""
    meta = doc.get("meta", {})
    ref = meta.get("machine_reference_ms") or {}
    about = {"cpus": meta.get("cpus"), "machine": meta.get("machine"), "torch": meta.get("torch"),
             "date": meta.get("when"), "load_avg": meta.get("load_average"),
             "reference_forward_ms_before": ref.get("before"), "reference_forward_ms_after": ref.get("after")}
    out = ["## Inference per window", "",
           "CPU time of one window (process time, median over the rounds) of each network on each runtime, the "
           "runtimes interleaved in one process on one thread; the nodes run ONNX Runtime by default (`runtime`).", ""]
    out += _about(about, "python benchmarks/inference_benchmark.py")
    batches = meta.get("batches") or sorted({r["batch"] for r in doc["rows"]})
    out += ["| network | batch | ONNX Runtime ms | TorchScript ms | eager ms | TorchScript / ONNX |", "|---|---|---|---|---|---|"]
    for r in doc["rows"]:
        if r["batch"] in (batches[0], batches[-1]):
            out.append(f"| {r['network']} | {r['batch']} | {r['onnx']['median_ms']:.2f} | {r['torchscript']['median_ms']:.2f} | "
                       f"{r['eager']['median_ms']:.2f} | {r['torchscript_over_onnx']:.2f}x |")
    for g in doc.get("graph_per_window", []):
        if g["batch"] in (batches[0], batches[-1]):
            out.append(f"| decoder + label model + critic | {g['batch']} | {g['onnx_ms']:.2f} | {g['torchscript_ms']:.2f} | "
                       f"{g['eager_ms']:.2f} | {g['torchscript_over_onnx']:.2f}x |")
    return out + [""]


def _load(results_dir: Path, name: str) -> dict | None:
    f = results_dir / name
    return json.loads(f.read_text()) if f.is_file() else None


def render_headline(results_dir: Path) -> str:
    """The README's few current figures (between its markers), each linking to the results page."""
    dec = _load(results_dir, "decoder_tables.json")
    pooled = {(r["model"], r["inputs"]): r for r in dec["pooled"][dec["protocols"][0]]}
    cue = pooled[("cue-locked template", "time since LED-on")]["model_pcc_mean"]
    nets = [r for (m, i), r in pooled.items() if m == "cnn_attention"]
    lines = ["<!-- generated by benchmarks/readme_tables.py from benchmarks/results/*.json; do not edit by hand -->", "",
             "On the embedded stand-in (participant 1, each series held out in turn, short training budgets; "
             "[every table, its machine and its command](docs/results.md)):", "",
             f"- Timing alone, the cue-locked template, scores PCC {cue:.3f} (mean of x, y, z): the floor any decoder's "
             "PCC stands beside."]
    for r in nets:
        model = {k[len("model_"):]: v for k, v in r.items() if k.startswith("model_")}
        lines.append(f"- The CNN-attention network on {r['inputs']}: PCC {_ci(model, 'pcc_mean')}, "
                     f"residual PCC beyond timing {_ci(r, 'residual_pcc_mean')}.")
    cop = _load(results_dir, "copilot_tables.json")
    if cop:
        version = list(cop["versions"])[-1]
        v = [e["versions"][version]["modes"]["label_model"]["verdict"] for e in cop["seeds"]]
        lines.append(f"- The EEG-only copilot keeps better points than the state-matched random drop in "
                     f"{sum(bool(x.get('beats_state_matched_random')) for x in v)} of {len(v)} test series.")
    task = _load(results_dir, "task_eval.json")
    emg = _load(results_dir, "task_eval_emg.json")
    if task:
        parts = [f"the recorded hand grasps in {100 * task['rates']['recorded']['grasped']['rate']:.0f} %"]
        parts.append(f"the EEG decoder in {100 * task['rates']['decoder']['grasped']['rate']:.0f} %")
        if emg:
            parts.append(f"the EEG+EMG decoder in {100 * emg['rates']['decoder']['grasped']['rate']:.0f} %")
        lines.append(f"- In the simulated task (the arm driven by each source, test lifts): {', '.join(parts)}.")
    pipe = _load(results_dir, "pipeline_benchmark.json")
    if pipe:
        one = next((r for r in pipe["sweep"] if r["speed"] == 1.0), None)
        whole_max = pipe.get("whole_standin_lossless_max_speed")
        tried = ", ".join(f"{r['speed']:g}x" for r in pipe.get("whole_standin_runs", []))
        whole = (f"lossless to {whole_max:g}x on the whole stand-in" if whole_max else
                 f"lossless to {_f(pipe.get('lossless_max_speed'), '{:g}')}x on the lifts {pipe['meta'].get('lifts')}, "
                 f"and not lossless on the whole stand-in at {tried} (points judged without their window)")
        sustained = [_sustained(r) for r in pipe.get("whole_standin_runs", []) if _sustained(r)]
        if whole_max and sustained:
            whole += f" (faster than about {min(sustained):.0f}x it finishes with a backlog)"
        lines.append(f"- The graph on {pipe['meta'].get('cpus', 2)} CPUs: {whole}"
                     + (f"; at 1x a window's last sample reaches the joint command in {one['command_p50_ms']:.1f} ms "
                        f"(p50), {one['command_p99_ms']:.1f} ms (p99"
                        + (f", the median of {one['repeats']} runs" if one.get("repeats") else "") + ")." if one else "."))
    return "\n".join(lines).rstrip() + "\n"


RESULTS_INTRO = """# Results

Generated by `python benchmarks/readme_tables.py` from the JSON in `benchmarks/results/` (which
`python benchmarks/run_tables.py [--quick]` and the benchmark scripts named under each table write);
never edited by hand, and checked against that JSON by the tests. Every figure is from the synthetic
stand-in of WAY-EEG-GAL that the project generates (`src/bci_data/STANDIN.md`), on the machine named
under its table: none of it says what the methods do on the real recordings.

How to read the decoding figures: the grasp-and-lift task is stereotyped, so the *cue-locked template*
(the training lifts' mean midpoint against time since LED-on; it reads no signal) already scores a high
PCC. What a decoder adds beyond the task's timing is its *residual PCC* (the prediction minus the
template against the truth minus it; 0 for timing alone). The paper's x-y-z concatenated PCC is shown
under that name only: the axes' different means make it high for any predictor, a constant included.
A copilot's gain is shown beside dropping the same fraction of points at random within the same states.
Intervals are 95 % bootstrap intervals over test lifts, paired where two figures are compared.
"""


def render_results_page(results_dir: Path) -> str:
    """docs/results.md: every generated table, each with its machine and its command."""
    dec = _load(results_dir, "decoder_tables.json")
    cop = _load(results_dir, "copilot_tables.json")
    lines = [RESULTS_INTRO, "## Decoding", ""]
    lines += _about(dec.get("machine", {}), "python benchmarks/decoder_benchmark.py --parts table"
                    + (" --quick" if dec.get("quick") else ""))
    lines += render_decoder(dec)
    if cop:
        lines += ["## The copilot", ""]
        lines += _about(cop.get("machine", {}), "python benchmarks/copilot_benchmark.py --parts table --protocol "
                        f"{cop.get('protocol', 'lifts')}" + (" --quick" if cop.get("quick") else ""))
        lines += render_copilot(cop)[1:] + [""]
    dose = _load(results_dir, "dose_response.json")
    if dose:
        lines += ["## Dose-response: does a method need the signal?", ""]
        lines += _about(dose.get("machine", {}), "python benchmarks/dose_response_benchmark.py"
                        + (" --quick" if dose.get("quick") else ""))
        lines += render_dose(dose)
    task = _load(results_dir, "task_eval.json")
    if task:
        lines += ["## The task in the loop", ""]
        lines += _about(task.get("machine", {}), "python -m mujoco_sim_node.task_eval --lifts test (and --decoder "
                        "with the EEG+EMG default decoder)")
        lines += render_task(task, _load(results_dir, "task_eval_emg.json"))
    for name, fn in (("inference.json", render_inference), ("pipeline_benchmark.json", render_pipeline),
                     ("path_floor.json", render_path_floor), ("pipeline_soak.json", render_soak),
                     ("hosts_benchmark.json", render_hosts), ("grid_benchmark.json", render_grid_timing)):
        doc = _load(results_dir, name)
        if doc:
            lines += fn(doc)
    return "\n".join(lines).rstrip() + "\n"


#: What the generator writes: the README's block between its markers, and the whole results page.
RESULTS_PAGE = REPO / "docs" / "results.md"


def rewrite(readme: str, body: str) -> str:
    """`readme` with the text between the markers replaced by `body`."""
    if readme.count(BEGIN) != 1 or readme.count(END) != 1 or readme.index(BEGIN) > readme.index(END):
        raise ValueError(f"README must hold the markers {BEGIN} and {END} once each, in that order")
    head, rest = readme.split(BEGIN)
    _, tail = rest.split(END)
    return f"{head}{BEGIN}\n{body}{END}{tail}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readme", type=Path, default=REPO / "README.md")
    ap.add_argument("--page", type=Path, default=RESULTS_PAGE, help="the results page (default docs/results.md)")
    ap.add_argument("--results", type=Path, default=REPO / "benchmarks" / "results")
    ap.add_argument("--check", action="store_true", help="exit 1 if README or the page differ from the JSON's tables")
    a = ap.parse_args(argv)
    want = {a.readme: rewrite(a.readme.read_text(), render_headline(a.results)),
            a.page: render_results_page(a.results)}
    stale = [f for f, text in want.items() if not f.is_file() or f.read_text() != text]
    if a.check:
        for f in stale:
            print(f"{f}: differs from {a.results}/*.json; run python benchmarks/readme_tables.py", file=sys.stderr)
        return 1 if stale else 0
    for f in stale:
        f.write_text(want[f])
        print(f"rewrote {f}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
