"""The README's figures and docs/results.md are what benchmarks/readme_tables.py makes of the committed JSON."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _module():
    spec = importlib.util.spec_from_file_location("readme_tables", REPO / "benchmarks" / "readme_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_and_results_page_equal_what_the_committed_json_gives():
    mod = _module()
    results = REPO / "benchmarks" / "results"
    readme = (REPO / "README.md").read_text()
    assert readme == mod.rewrite(readme, mod.render_headline(results)), (
        "README.md's figures differ from benchmarks/results/*.json: run python benchmarks/readme_tables.py "
        "(or benchmarks/run_tables.py to remeasure)")
    assert (REPO / "docs" / "results.md").read_text() == mod.render_results_page(results), (
        "docs/results.md differs from benchmarks/results/*.json: run python benchmarks/readme_tables.py")
    assert mod.main(["--check"]) == 0


def test_check_fails_on_a_stale_page(tmp_path):
    mod = _module()
    readme, page = tmp_path / "README.md", tmp_path / "results.md"
    readme.write_text(f"# x\n{mod.BEGIN}\nold figures\n{mod.END}\n")
    page.write_text("old page\n")
    args = ["--readme", str(readme), "--page", str(page)]
    assert mod.main(args + ["--check"]) == 1
    assert mod.main(args) == 0 and mod.main(args + ["--check"]) == 0
    assert "cue-locked template" in readme.read_text() and page.read_text().startswith("# Results")


def test_the_tables_show_baselines_intervals_and_folds():
    body = _module().render_results_page(REPO / "benchmarks" / "results")
    dec = json.loads((REPO / "benchmarks" / "results" / "decoder_tables.json").read_text())
    assert dec["protocols"][0] == "loso" and len(dec["test_series"]) >= 3  # leave one series out leads
    for protocol in dec["protocols"]:
        models = [r["model"] for r in dec["pooled"][protocol]]
        assert models[:3] == ["training mean", "cue-locked template", "event-warped template"], models
        cue = dec["pooled"][protocol][1]
        assert cue["residual_pcc_mean"] == 0.0  # timing alone carries nothing beyond timing
    for needed in ("Decoding, leave one series out", "Decoding, seeded shuffle of lifts", "training mean (floor)",
                   "cue-locked template (timing alone)", "event-warped template", "| ridge | EEG |",
                   "| ridge | EMG |", "| ridge | EEG+EMG |", "residual PCC mean", "concatenated PCC (paper's)",
                   "EEG only (classifier + critic)", "recorded grasp", "random drop, same fraction",
                   "random drop within the same states", "copilot, executed trajectory",
                   "gain over the state-matched random drop", "Dose-response", "at dose 0", "Task outcome",
                   "The whole graph against the replay speed", "An hour at 1x", "Across hosts", "*Machine*", "*Command*"):
        assert needed in body, needed


def test_rewrite_refuses_a_readme_without_its_markers(tmp_path):
    mod = _module()
    with pytest.raises(ValueError, match="markers"):
        mod.rewrite("# no markers here\n", "table\n")
    text = f"a\n{mod.BEGIN}\nold\n{mod.END}\nb\n"
    assert mod.rewrite(text, "new\n") == f"a\n{mod.BEGIN}\nnew\n{mod.END}\nb\n"


def test_a_gain_at_dose_0_is_called_an_artefact_and_a_growing_one_a_claim_that_holds():
    verdict = _module()._dose_verdict
    holds = verdict("x", [(0.0, 0.01, -0.02, 0.04), (1.0, 0.2, 0.1, 0.3), (4.0, 0.5, 0.4, 0.6)])
    assert "indistinguishable from 0" in holds and "beyond the trial's timing holds" in holds
    artefact = verdict("x", [(0.0, 0.1, 0.05, 0.15), (1.0, 0.2, 0.1, 0.3)])
    assert "an artefact" in artefact and "does not hold" in artefact
    flat = verdict("x", [(0.0, 0.0, -0.1, 0.1), (4.0, 0.01, -0.1, 0.1)])
    assert "not above 0" in flat and "does not hold" in flat
    shrunk = verdict("x", [(0.0, -0.1, -0.16, -0.04), (4.0, -0.01, -0.06, 0.04)])
    assert "below 0" in shrunk and "does not hold" in shrunk
