"""benchmarks/path_floor.py, the latency floor of four processes passing a point on: every message the
source sent arrives, the hops add up to the path, and the JSON and plot are written beside the table."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import path_floor  # noqa: E402


def test_the_floor_benchmark_times_every_hop_of_every_message(tmp_path, capsys):
    args = ["--seconds", "1", "--rate", "40", "--steps", "taken in the tick", "--work-ms", "decoder=0.5",
            "--priority", "0", "--out", str(tmp_path)]
    assert path_floor.main(args) == 0
    res = json.loads((tmp_path / "path_floor.json").read_text())
    (step,) = res["steps"]
    # every point, the ones that came during the simulator's tick too (the warm-up ones dropped)
    assert step["step"] == "taken in the tick" and step["messages"] == 40
    hops = step["hops"]
    assert list(hops) == ["-> decoder", "decoder work", "-> copilot", "copilot work", "-> sim", "sim work"]
    assert hops["decoder work"]["p50_ms"] >= 0.5  # the busy loop asked for, and the hand-off to its thread
    assert hops["copilot work"]["p50_ms"] < 0.5   # no work asked for: the hand-off alone
    assert 0 < step["path_p50_ms"] <= step["path_p99_ms"] <= step["path_max_ms"]
    assert sum(h["p50_ms"] for h in hops.values()) == pytest.approx(step["path_p50_ms"], rel=0.5)
    assert (tmp_path / "path_floor.png").stat().st_size > 0
    assert "taken in the tick" in capsys.readouterr().out


def test_an_unknown_stage_or_step_is_named():
    with pytest.raises(SystemExit, match="unknown stage 'planner'"):
        path_floor.parse_work("decoder=0.3,planner=1")
    with pytest.raises(SystemExit, match="unknown"):
        path_floor.main(["--steps", "bare,warm"])
