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
BEGIN, END = "<!-- tables:begin -->", "<!-- tables:end -->"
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


def render_decoder(dec: dict) -> list[str]:
    """One table per protocol (leave one series out first: the headline), each predictor's figures on the
    pooled test lifts of every fold with 95 % intervals over them, beside the timing baselines."""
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
                        "(benchmarks/results/decoder_per_lift.png).")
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
    out = [f"**Dose-response**: the stand-in generated anew with its EEG movement component scaled (dose 0: none), "
           f"its lead set off the decoder's 200 ms, and with a non-linear tuning and a mixing that drifts between "
           f"series; participant 1, test series {doc['test_series']} (leave one series out), "
           f"{'quick budgets: ' + format(doc['max_time_s'], '.0f') + ' s per network' if doc.get('quick') else 'the default recipe'}. "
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


def render(results_dir: Path) -> str:
    """The Markdown between the markers, from the two JSON files in `results_dir`."""
    dec = json.loads((results_dir / "decoder_tables.json").read_text())
    cop = json.loads((results_dir / "copilot_tables.json").read_text())
    lines = ["<!-- generated by benchmarks/run_tables.py (benchmarks/readme_tables.py) from "
             "benchmarks/results/decoder_tables.json and copilot_tables.json; do not edit by hand -->", ""]
    lines += render_decoder(dec)
    lines += render_copilot(cop)
    dose = results_dir / "dose_response.json"
    if dose.is_file():
        lines += [""] + render_dose(json.loads(dose.read_text()))
    task, task_emg = results_dir / "task_eval.json", results_dir / "task_eval_emg.json"
    if task.is_file():
        lines += [""] + render_task(json.loads(task.read_text()),
                                    json.loads(task_emg.read_text()) if task_emg.is_file() else None)
    return "\n".join(lines).rstrip() + "\n"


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
    ap.add_argument("--results", type=Path, default=REPO / "benchmarks" / "results")
    ap.add_argument("--check", action="store_true", help="exit 1 if the README differs from the JSON's tables")
    a = ap.parse_args(argv)
    old = a.readme.read_text()
    new = rewrite(old, render(a.results))
    if a.check:
        if new != old:
            print(f"{a.readme}: the tables differ from {a.results}/*.json; run python benchmarks/readme_tables.py",
                  file=sys.stderr)
            return 1
        return 0
    a.readme.write_text(new)
    print(f"rewrote the tables in {a.readme}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
