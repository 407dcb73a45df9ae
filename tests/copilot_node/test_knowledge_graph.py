"""The knowledge graph: data, validation, DOT and PNG (copilot_node.knowledge_graph)."""
from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from copilot_node.knowledge_graph import DEFAULT_GRAPH_PATH, KnowledgeGraphError, load_knowledge_graph
from copilot_node.states import MotionState as S


def test_packaged_graph_is_a_cycle_with_sensor_evidence():
    g = load_knowledge_graph()
    moves = {(t.src, t.dst) for t in g.transitions}
    assert moves == {(S.RETURNING, S.SEARCHING), (S.SEARCHING, S.LIFTING), (S.LIFTING, S.HOLDING),
                     (S.HOLDING, S.PUTTING), (S.PUTTING, S.RETURNING)}
    assert g.allowed(S.SEARCHING, S.LIFTING) and not g.allowed(S.SEARCHING, S.HOLDING)
    assert g.path(S.SEARCHING, S.HOLDING) == [S.SEARCHING, S.LIFTING, S.HOLDING]
    # the evidence the task offers: grip contact, load rising, object above the table, LED off, release
    ev = g.evidence
    assert ev["grip_contact"].sensor == "grip_force_n" and ev["grip_contact"].test == "above"
    assert ev["load_rising"].sensor == "load_force_n" and ev["load_rising"].test == "slope_above"
    assert ev["object_above_table"].sensor == "object_height_m" and ev["object_above_table"].test == "above_table"
    assert ev["led_off"].events == ("led_off",) and ev["led_off"].until == "trial_start"
    assert ev["release"].sensor == "grip_force_n" and ev["release"].test == "below"
    assert ev["release"].level < ev["grip_contact"].level  # hysteresis
    assert g.sensor_channels() == ("grip_force_n", "load_force_n", "object_height_m")
    text = g.describe()
    assert g.state_mean_duration_s[S.LIFTING] == pytest.approx(0.28)
    for name in ("SEARCHING -> LIFTING", "grip_force_n > 0.1 N", "any other move is refused", "hidden Markov"):
        assert name in text


def test_dot_and_png(tmp_path):
    g = load_knowledge_graph()
    dot = g.to_dot()
    assert dot.startswith('digraph "way_eeg_gal_grasp_and_lift"')
    for src, dst in (("RETURNING", "SEARCHING"), ("SEARCHING", "LIFTING"), ("LIFTING", "HOLDING"),
                     ("HOLDING", "PUTTING"), ("PUTTING", "RETURNING")):
        assert f"{src} -> {dst} [label=" in dot
    assert dot.count("->") == 6  # five moves and the reset
    # the command line prints the graph and writes both files
    out = subprocess.run([sys.executable, "-m", "copilot_node.knowledge_graph", "--dot", str(tmp_path / "kg.dot"),
                          "--png", str(tmp_path / "kg.png")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "PUTTING -> RETURNING" in out.stdout
    assert (tmp_path / "kg.dot").read_text() == dot
    png = (tmp_path / "kg.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["transitions"].append({"from": "HOLDING", "to": "FLYING", "all_of": ["led_off"]}),
     "transitions[5].to' is 'FLYING'"),
    (lambda d: d["transitions"].append({"from": "HOLDING", "to": "RETURNING", "all_of": ["telepathy"]}),
     "one of the evidence names"),
    (lambda d: d["evidence"]["grip_contact"].update(test="around"), "evidence.grip_contact.test"),
    (lambda d: d["evidence"]["release"].update(sensor="heart_rate"), "evidence.release.sensor"),
    (lambda d: d["states"].pop(), "field 'states'"),
])
def test_bad_graph_files_name_the_file_and_field(tmp_path, edit, message):
    d = yaml.safe_load(DEFAULT_GRAPH_PATH.read_text())
    edit(d)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(KnowledgeGraphError) as e:
        load_knowledge_graph(p)
    assert str(p) in str(e.value) and message in str(e.value)
    with pytest.raises(KnowledgeGraphError, match="no such knowledge-graph file"):
        load_knowledge_graph(tmp_path / "missing.yaml")
