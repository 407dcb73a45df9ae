"""benchmarks/pipeline_benchmark.py's machine figures: the CPUs' steal time (what makes the same code's latency
swing on a shared VM) and the soak's latency over time from a run's hops.csv."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import pipeline_benchmark as pb  # noqa: E402

STAT_BEFORE = "cpu  1000 10 500 8000 40 0 50 400 0 0\ncpu0 500 5 250 4000 20 0 25 200 0 0\n"
STAT_AFTER = "cpu  1600 10 700 8800 40 0 50 800 0 0\ncpu0 800 5 350 4400 20 0 25 400 0 0\n"


def test_steal_is_the_share_of_all_cpu_time_the_hypervisor_took():
    before, after = pb.cpu_times(STAT_BEFORE), pb.cpu_times(STAT_AFTER)
    assert before == (400, 10000) and after == (800, 12000)
    # 400 of the 2000 jiffies between the two readings were stolen
    assert pb.steal_pct(before, after) == pytest.approx(20.0)
    assert pb.steal_pct(after, before) is None  # time does not run backwards
    assert pb.cpu_times("intr 1 2 3\n") is None and pb.cpu_times("cpu  1 2 3\n") is None


def test_this_machine_reports_its_steal_time():
    now = pb.cpu_times()
    if now is None:
        pytest.skip("no /proc/stat steal column here")
    sampler = pb.StealSampler(period_s=0.05)
    time.sleep(0.3)
    mean = sampler.stop()
    assert mean is not None and 0.0 <= mean <= 100.0
    assert sampler.timeline and all(0.0 <= v <= 100.0 for _, v in sampler.timeline)
    assert [t for t, _ in sampler.timeline] == sorted(t for t, _ in sampler.timeline)


def test_latency_over_time_bins_the_verdicts_by_when_their_window_was_published(tmp_path):
    path = tmp_path / "hops.csv"
    lines = ["window_last_sample,accepted,batch_size,source_publish_ns,decoder_receive_ns,inference_start_ns,"
             "inference_end_ns,decoder_publish_ns,copilot_receive_ns,judge_start_ns,copilot_publish_ns"]
    t0 = 1_000_000_000_000
    for i in range(300):  # one verdict a second for five minutes; 10 ms late, then 40 ms from minute 4 on
        pub = t0 + i * 1_000_000_000
        late = 10_000_000 if i < 240 else 40_000_000
        lines.append(f"{i},1,1,{pub},0,0,0,0,0,0,{pub + late}")
    lines.append("300,0,0,0,0,0,0,0,0,0,0")  # a verdict without stamps is left out
    path.write_text("\n".join(lines) + "\n")
    bins = pb.latency_over_time(path, bin_s=120.0)
    assert [b[0] for b in bins] == [1.0, 3.0, 5.0]
    assert bins[0][1] == pytest.approx(10.0) and bins[1][2] == pytest.approx(10.0)
    assert bins[2][1] == pytest.approx(40.0)
    assert pb.latency_over_time(tmp_path / "missing.csv") == []
