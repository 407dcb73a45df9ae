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


def _run_figures(p99: float, lossless: bool = True) -> dict:
    row = {k: p99 / 2 for k in pb.REPEATED}
    row.update(command_p99_ms=p99, copilot_unmatched=0 if lossless else 3, lossless=lossless, cpu_steal_pct=1.0,
               speed=1.0)
    return row


def test_repeated_runs_are_reported_as_the_median_run_with_every_run_beside_it():
    runs = [_run_figures(v) for v in (9.0, 4.0, 12.0, 5.0, 6.0)]
    row = pb.median_run(runs)
    assert row["command_p99_ms"] == 6.0 and row["repeats"] == 5
    assert row["runs"]["command_p99_ms"] == [9.0, 4.0, 12.0, 5.0, 6.0]  # in the order they ran
    assert row["lossless"]
    # one run with losses makes the row lossy, whichever run is the median
    assert not pb.median_run([_run_figures(4.0), _run_figures(5.0, lossless=False), _run_figures(6.0)])["lossless"]
    # an even count takes the lower median; a single run is itself
    assert pb.median_run([_run_figures(8.0), _run_figures(3.0)])["command_p99_ms"] == 3.0
    one = _run_figures(7.0)
    assert pb.median_run([one]) is one


def test_a_repeat_below_one_is_refused(capsys):
    with pytest.raises(SystemExit) as e:
        pb.main(["--repeat", "0"])
    assert e.value.code == 2 and "--repeat must be at least 1" in capsys.readouterr().err


def test_the_soak_reports_every_process_the_runner_included(tmp_path):
    def timeline(start_mib, end_mib):  # one sample a minute over 30 minutes
        return [[60.0 * i, start_mib + (end_mib - start_mib) * i / 30] for i in range(31)]

    resources = {name: dict(rss_timeline_mib=timeline(100.0, 100.0), rss_max_mib=101.0, cpu_mean_pct=10.0)
                 for name in pb.NODES}
    resources["monitor"] = dict(rss_timeline_mib=timeline(200.0, 260.0), rss_max_mib=261.0, cpu_mean_pct=5.0)
    rep = dict(resources=resources, diagnostics={}, _steal_timeline=[], _command_exit=0, _command_wall_s=1800.0,
               wall_time_s=1800.0, arm={},
               counts=dict(windows_expected=10, windows_decoded=10, verdicts=10, eeg_samples=5000),
               losses=dict(copilot_unmatched=0, eeg_samples_lost=0),
               latency={k: dict(p50_ms=1.0, p99_ms=2.0) for k in ("source_to_decoder", "source_to_copilot",
                                                                   "source_to_joint_command")})
    out = pb.soak_figures(rep, 30.0, tmp_path / "hops.csv", 1.0, 1.1)
    assert set(out["nodes"]) == set(pb.CPU_COLUMNS)  # the runner's own process (the monitor) as well
    assert out["nodes"]["source"]["within_5pct"] and out["nodes"]["source"]["growth_pct"] == pytest.approx(0.0)
    mon = out["nodes"]["monitor"]  # means over the first and the last ten minutes: 210 -> 250 MiB
    assert mon["rss_first_mib"] == pytest.approx(210.0) and mon["rss_last_mib"] == pytest.approx(250.0)
    assert not mon["within_5pct"]
