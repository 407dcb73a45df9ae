"""The README's result tables are what benchmarks/readme_tables.py makes of the committed benchmark JSON."""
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


def test_readme_tables_equal_what_the_committed_json_gives():
    mod = _module()
    readme = (REPO / "README.md").read_text()
    expected = mod.rewrite(readme, mod.render(REPO / "benchmarks" / "results"))
    assert readme == expected, ("README.md's tables differ from benchmarks/results/*.json: run "
                                "python benchmarks/readme_tables.py (or benchmarks/run_tables.py to remeasure)")
    assert mod.main(["--check"]) == 0


def test_the_tables_show_baselines_intervals_and_seeds():
    body = _module().render(REPO / "benchmarks" / "results")
    dec = json.loads((REPO / "benchmarks" / "results" / "decoder_tables.json").read_text())
    assert len(dec["split_seeds"]) == 3
    for needed in ("training mean (floor)", "| ridge | EEG |", "| ridge | EMG |", "| ridge | EEG+EMG |",
                   "concatenated PCC (paper's)", "EEG only (classifier + critic)",
                   "external sensors (recorded grasp)", "random drop, same fraction", "drop every RETURNING point",
                   "random drop within the same states"):
        assert needed in body, needed


def test_rewrite_refuses_a_readme_without_its_markers(tmp_path):
    mod = _module()
    with pytest.raises(ValueError, match="markers"):
        mod.rewrite("# no markers here\n", "table\n")
    text = f"a\n{mod.BEGIN}\nold\n{mod.END}\nb\n"
    assert mod.rewrite(text, "new\n") == f"a\n{mod.BEGIN}\nnew\n{mod.END}\nb\n"
