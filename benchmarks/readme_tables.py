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
                "midpoint; figures on the pooled test lifts of every fold, each with its 95 % bootstrap interval "
                "over them (lifts and folds together); PCC mean per fold beside. *Beyond timing*: the residual "
                "PCC (prediction minus the cue-locked template against truth minus it; 0 for timing alone) and "
                "the RMSE over the template's; *minus template*: the PCC mean's difference from the cue-locked "
                "template's, paired over lifts.", "",
                "| decoder | inputs | PCC x / y / z | PCC mean of x, y, z | per fold | RMSE cm | residual PCC x / y / z "
                "| residual PCC mean | RMSE / template's | minus template, PCC mean | concatenated PCC (paper's) |",
                "|---|---|---|---|---|---|---|---|---|---|---|"]
        for model, inputs, label in _decoder_order(rows):
            r = next((x for x in rows if x["model"] == model and x["inputs"] == inputs), None)
            if r is None:
                continue
            m = {k[len("model_"):]: v for k, v in r.items() if k.startswith("model_")}
            axes = " / ".join(_f(m.get(f"pcc_{a}"), "{:.2f}") for a in "xyz")
            res = " / ".join(_f(r.get(f"residual_pcc_{a}"), "{:.2f}") for a in "xyz")
            diff = "-" if model in ("cue-locked template",) else _ci(
                {"d": r.get("minus_cue_pcc_mean_diff"), "d_lo": r.get("minus_cue_pcc_mean_diff_lo"),
                 "d_hi": r.get("minus_cue_pcc_mean_diff_hi")}, "d")
            out.append(f"| {label} | {inputs} | {axes} | {_ci(m, 'pcc_mean')} | "
                       f"{' / '.join(_f(v, '{:.2f}') for v in r.get('fold_pcc_mean', []))} | "
                       f"{_ci(m, 'rmse_cm', '{:.2f}')} | {res} | {_ci(r, 'residual_pcc_mean')} | "
                       f"{_ci(r, 'rmse_ratio_template', '{:.2f}')} | {diff} | {_f(m.get('pcc_concat_paper'), '{:.2f}')} |")
        out.append("")
    return out


def render_copilot(cop: dict) -> list[str]:
    seeds = [e["split_seed"] for e in cop["seeds"]]
    versions = list(cop["versions"])
    first = cop["seeds"][0]["versions"]
    out = []
    if not cop.get("complete", True):
        out += ["", f"*The copilot run stopped after split seed(s) {', '.join(map(str, seeds))} of "
                f"{', '.join(map(str, cop.get('split_seeds_asked', seeds)))}: rerun benchmarks/run_tables.py.*"]
    for mode in MODE_ORDER:
        label = first[versions[-1]]["modes"][mode]["mode_label"]
        out += ["", f"**Copilot, {label}**, on each seed's EEG decoder, test lifts, target "
                f"{cop['target_retained_fraction']:.0%} kept. PCC (mean of x, y, z) per split seed "
                f"({' / '.join(map(str, seeds))}) with its 95 % interval over test lifts, or ± the standard deviation "
                f"over {cop['n_draws']} random draws.", "",
                "| gating | kept | PCC mean of x, y, z | RMSE cm |", "|---|---|---|---|"]

        def row(name, get, key_fmt="ci"):
            cells_k, cells_p, cells_r = [], [], []
            for e in cop["seeds"]:
                d, kept = get(e)
                if d is None:
                    cells_k.append("-"), cells_p.append("-"), cells_r.append("-")
                    continue
                cells_k.append(_f(kept, "{:.2f}"))
                cells_p.append(_sd(d, "pcc_mean") if key_fmt == "sd" else _ci(d, "pcc_mean"))
                cells_r.append(_sd(d, "rmse_cm", "{:.2f}") if key_fmt == "sd" else _ci(d, "rmse_cm", "{:.2f}"))
            out.append(f"| {name} | {' / '.join(cells_k)} | {' / '.join(cells_p)} | {' / '.join(cells_r)} |")

        m_of = lambda e, v: e["versions"][v]["modes"][mode]  # noqa: E731
        row("none (every decoded point)", lambda e: (m_of(e, versions[-1])["ungated"], 1.0))
        for v in versions:
            cfgv = first[v]["config"]
            desc = (f"calibrated on {'the concatenated PCC' if cfgv['calibration_objective'] == 'pcc_concat_paper' else 'the mean of the axes'}"
                    f", {'per-state' if cfgv['tolerance_by_state'] else 'one'} critic tolerance")
            row(f"copilot, {v} ({desc})", lambda e, v=v: (m_of(e, v)["gated"], m_of(e, v)["retained_fraction"]))
            row(f"random drop, same fraction as {v}",
                lambda e, v=v: (m_of(e, v)["random"], m_of(e, v)["retained_fraction"]), "sd")
            row(f"random drop within the same states as {v}",
                lambda e, v=v: (m_of(e, v)["state_matched_random"], m_of(e, v)["retained_fraction"]), "sd")
        for state in ("SEARCHING", "LIFTING", "HOLDING", "PUTTING", "RETURNING"):
            row(f"drop every {state} point",
                lambda e, s=state: (m_of(e, versions[-1])["whole_state"].get(s),
                                    (m_of(e, versions[-1])["whole_state"].get(s) or {}).get("retained_fraction")))
        out.append("")
        for v in versions:
            verdicts = [m_of(e, v)["verdict"] for e in cop["seeds"]]
            yes = lambda k: sum(bool(x[k]) for x in verdicts)  # noqa: E731
            n = len(verdicts)
            out.append(f"- {v}: the gain beats random dropping of the same fraction in {yes('beats_random')} of {n} "
                       f"seeds, beats random dropping within the same states (i.e. the critic adds to the state "
                       f"thresholds) in {yes('beats_state_matched_random')} of {n}, beats every whole-state drop in "
                       f"{yes('beats_every_whole_state_drop')} of {n}; its interval over lifts excludes 0 in "
                       f"{yes('gain_significant')} of {n}.")
    return out


def _dose_verdict(label: str, pts: list[tuple[float, float, float, float]]) -> str:
    """One sentence: is the figure indistinguishable from 0 at dose 0, and does it grow with the dose?
    `pts`: (dose, value, lo, hi) sorted by dose."""
    zero = next((p for p in pts if p[0] == 0.0), None)
    if zero is None or len(pts) < 2:
        return f"- {label}: too few doses measured to say."
    null = zero[2] <= 0.0 <= zero[3]
    grows = all(b[1] >= a[1] for a, b in zip(pts, pts[1:]))
    top = pts[-1]
    above = top[2] > 0.0
    claim = "holds" if (null and above) else "does not hold"
    return (f"- {label}: at dose 0 {zero[1]:+.3f} [{zero[2]:+.3f}, {zero[3]:+.3f}] "
            f"({'indistinguishable from 0' if null else 'NOT 0: an artefact of selection or of the metric'}); at "
            f"dose {top[0]:g} {top[1]:+.3f} [{top[2]:+.3f}, {top[3]:+.3f}]; "
            f"{'it grows with every step of the dose' if grows else 'it does not grow with every step of the dose'}"
            f": the claim that it reads the movement {claim} on the stand-in.")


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
        out.append(_dose_verdict("the EEG-only copilot's gain over the state-matched random drop", pts))
    ceiling = next((r for r in res if str(r.get("condition", "")).startswith("ceiling")), None)
    if ceiling and ceiling.get("ridge"):
        c = ceiling["ridge"]
        out.append(f"- the generator's ceiling (ridge on its noiseless movement sources): PCC mean {_ci(c, 'pcc_mean')}, "
                   f"residual PCC {_ci(c, 'residual_pcc_mean')}: what a decoder could reach if the scalp added nothing.")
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
