"""The user's main job: the whole graph as separate processes, end to end."""
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# the first test also prepares the embedded default (stand-in and models): allow it time
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(1800)]


def _pids(output: str) -> list[int]:
    return [int(p) for p in re.findall(r"started \w+ \(pid (\d+)\)", output)]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _start(args, env, out):
    return subprocess.Popen([sys.executable, str(ROOT / "run_pipeline.py"), "--out", str(out), *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)


def _stop_runner(proc) -> None:
    """A runner a test leaves running (an assertion failed under way) is stopped as a user would: Ctrl-C
    (the graph stopped in order), a second one (every node stopped at once), and only then SIGKILL, which
    would leave its nodes (in sessions of their own) running."""
    for sig, wait_s in ((signal.SIGINT, 20), (signal.SIGINT, 10)):
        if proc.poll() is not None:
            return
        proc.send_signal(sig)
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            pass
    if proc.poll() is None:
        proc.kill()


def _read_until(proc, pattern: str, timeout_s: float) -> str:
    """Read the runner's output until a line matches; returns what was read."""
    seen = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if re.search(pattern, line):
            return "".join(seen)
    raise AssertionError(f"no line matching {pattern!r} within {timeout_s} s:\n" + "".join(seen[-60:]))


def test_whole_graph_two_lifts_fast(prepared_env, tmp_path):
    out = tmp_path / "run"
    mcap = tmp_path / "graph.mcap"
    r = subprocess.run([sys.executable, str(ROOT / "run_pipeline.py"), "--lifts", "1-2", "--speed", "20",
                        "--out", str(out), "--record", str(mcap)], env=prepared_env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    rep = json.loads((out / "report.json").read_text())
    c = rep["counts"]
    assert c["windows_expected"] and c["windows_expected"] > 100
    assert c["windows_decoded"] == c["windows_expected"], "a window was lost"
    assert c["verdicts"] == c["windows_decoded"], (
        f"a decoded point got no verdict: {rep['node_failures']}; the copilot's log:\n"
        + "\n".join(lift for lift in (out / "graph.log").read_text().splitlines() if lift.startswith("[copilot]"))[-6000:])
    assert 0 < c["targets_accepted"] <= c["verdicts"]
    assert rep["arm"]["max_joint_displacement_rad"] > 0.05, "the arm did not move"
    # the arm on the replay's clock: its simulated time runs at the replay's speed (not the wall clock's),
    # what physics did not cover is said, and it ends on its last target
    assert rep["arm"]["clock"] == "replay", rep["arm"]
    assert 5 < rep["arm"]["real_time_factor"] < 40, rep["arm"]
    assert 0 < rep["arm"]["physics_fraction"] < 0.5, rep["arm"]
    assert "on the replay clock, physics for" in r.stdout
    for key in ("decoded", "accepted"):
        m = rep[key]
        assert -1 <= m["pcc_overall"] <= 1 and 0 < m["rmse_cm"] < 50
    assert 0 < rep["copilot"]["retained_fraction"] <= 1
    # the default copilot is EEG only, and the report says so; the demo replays test lifts of the default
    # models' split (leave-one-series-out: series 3), and the report says so lift by lift
    cop_diag = next(d for n, d in rep["diagnostics"].items() if "copilot" in n)
    assert rep["copilot"]["sensor_mode"] == "none" and cop_diag["sensor_mode"] == "none"
    assert "copilot sensor mode: none (EEG only (classifier + critic))" in r.stdout
    sp = rep["split"]
    assert sp["protocol"] == "leave-one-series-out (series 3)" and sp["all_test"] and sp["warning"] is None
    assert sp["lifts"] == [{"lift": f"P1-S3-L{k}", "decoder": "test", "copilot": "test"} for k in (1, 2)]
    assert "P1-S3-L1     decoder: test; copilot: test" in r.stdout and "WARNING" not in r.stdout
    assert "every replayed lift is a test lift" in r.stdout
    # the executed trajectory (the last accepted point held) is scored beside the accepted subset
    assert rep["executed"]["n"] == rep["decoded"]["n"] and 0 < rep["executed"]["rmse_cm"] < 50
    assert "executed (held)" in r.stdout
    # at 20x nothing is lost or judged without its window: every point matched, the arm on the replay's clock
    assert rep["losses"]["copilot_unmatched"] == 0, rep["losses"]
    assert rep["losses"]["windows_dropped"] == 0, rep["losses"]
    # at 20x the graph shares the CPUs fairly (real-time priority is for the recording's rate), and says so
    sch = rep["scheduling"]
    assert set(sch["nodes"]) == {"source", "decoder", "copilot", "sim", "recorder"}, sch
    assert all(v.startswith("time-shared") for v in sch["nodes"].values()), sch
    assert "this replay runs at 20x" in sch["why"] and "scheduling: " in r.stdout
    # the per-hop breakdown holds every hop, measured on every verdict (figures, not thresholds: timing
    # on a loaded 2-core machine is the benchmarks' business)
    br = rep["latency"]["breakdown"]
    for key in ("source_to_decoder_transport", "decoder_window_and_queue", "decoder_inference", "decoder_publish",
                "decoder_to_copilot_transport", "copilot_wait_for_streams", "copilot_judgement"):
        assert br[key]["n"] == c["verdicts"], key
        assert 0 <= br[key]["p50_ms"] <= br[key]["p99_ms"] <= br[key]["max_ms"], (key, br[key])
    for key in ("copilot_to_sim_transport", "sim_ik_and_command"):
        assert br[key]["p50_ms"] >= 0, (key, br[key])
    assert br["decoder_max_batch"] >= 1 and br["copilot_max_batch"] >= 1
    assert "source publishes -> decoder takes the frame" in r.stdout, "the report prints the breakdown"
    # hops.csv: a row per verdict with the stamps of its hops, in the order a point travels
    import csv

    rows = list(csv.DictReader((out / "hops.csv").open()))
    assert len(rows) == c["verdicts"]
    order = ("source_publish_ns", "decoder_receive_ns", "inference_start_ns", "inference_end_ns",
             "decoder_publish_ns", "copilot_receive_ns", "judge_start_ns", "copilot_publish_ns")
    assert all(0 < int(row[order[0]]) <= int(row[order[-1]]) for row in rows)
    assert sum(int(row["accepted"]) for row in rows) == c["targets_accepted"]
    for f in ("report.txt", "trajectories.png", "copilot_states.png", "graph.log", "parameters.yaml"):
        assert (out / f).stat().st_size > 0, f
    assert "Run report" in r.stdout
    # the networks ran on ONNX Runtime (exported at start, checked against PyTorch); the runner kept no
    # torch of its own (the models were prepared in a child) and its per-window record went to files
    dec_diag = next(d for n, d in rep["diagnostics"].items() if "decoder" in n)
    assert dec_diag["runtime"] == "onnx" and cop_diag["runtime"] == "onnx", (dec_diag, cop_diag)
    assert "on ONNX Runtime" in (out / "graph.log").read_text()
    peak = rep["peak_rss"]
    assert peak["runner_imports_torch"] is False
    assert set(peak["processes_mib"]) == {"source", "decoder", "copilot", "sim", "recorder", "runner", "preparation"}
    assert all(v is not None and v > 10 for v in peak["processes_mib"].values()), peak
    assert "peak RSS (MiB): " in r.stdout and "runner " in r.stdout
    from pipeline.window_record import HAND_DTYPE, VERDICT_DTYPE

    assert (out / "record" / "hands.bin").stat().st_size == c["windows_decoded"] * HAND_DTYPE.itemsize
    assert (out / "record" / "verdicts.bin").stat().st_size == c["verdicts"] * VERDICT_DTYPE.itemsize

    # the recording holds every topic of the graph, with the counts the monitor saw
    from mcap.reader import make_reader

    with open(mcap, "rb") as f:
        summary = make_reader(f).get_summary()
    per_topic = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    for topic in ("/eeg/raw", "/emg/raw", "/kinematics/true", "/sensors/grasp", "/trial/events", "/clock",
                  "/decoder/hand", "/decoder/midpoint", "/copilot/verdict", "/copilot/target",
                  "/joint_states", "/arm/ee_pose", "/diagnostics"):
        assert per_topic.get(topic, 0) > 0, f"{topic} missing from the recording ({sorted(per_topic)})"
    assert per_topic["/decoder/hand"] == c["windows_decoded"]
    assert per_topic["/copilot/verdict"] == c["verdicts"]
    assert per_topic["/copilot/target"] == c["targets_accepted"]


def test_whole_graph_at_100x_decodes_and_judges_every_window(prepared_env, tmp_path):
    # a fast replay on two cores: every window decoded, every point judged with its window, no sample lost
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, str(ROOT / "run_pipeline.py"), "--lifts", "1-4", "--speed", "100",
                        "--out", str(out)], env=prepared_env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    rep = json.loads((out / "report.json").read_text())
    c, losses = rep["counts"], rep["losses"]
    assert c["windows_expected"] > 400
    assert c["windows_decoded"] == c["windows_expected"], losses
    assert c["verdicts"] == c["windows_decoded"], losses
    assert losses["copilot_unmatched"] == 0 and losses["windows_dropped"] == 0, losses
    assert losses["eeg_samples_lost"] == 0 and losses["gaps_seen_by_monitor"] == 0, losses


def _fifo_allowed() -> bool:
    """Whether this test process could take SCHED_FIFO (asked in a thread that ends at once)."""
    from bci_common.realtime import probe_priority

    return probe_priority(40)[0]


def _policies(pid: int) -> dict:
    """The scheduling policy of every thread of `pid`, by the thread's name."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            name = open(f"/proc/{pid}/task/{tid}/comm").read().strip()
            out.setdefault(os.sched_getscheduler(int(tid)), set()).add(name)
        except (FileNotFoundError, ProcessLookupError):
            pass  # a thread that ended meanwhile
    return out


#: the data path's SCHED_FIFO priorities at 1x (run.realtime_priority 40 and the stages above it)
PRIO = {"source": 40, "sim": 41, "copilot": 42, "decoder": 43}


def test_ctrl_c_stops_every_process_within_seconds(prepared_env, tmp_path):
    proc = _start(["--lifts", "1-3", "--speed", "1"], prepared_env, tmp_path / "run")
    try:
        seen = _read_until(proc, r"graph up in", 120)
        # at 1x the data path's nodes run under SCHED_FIFO 40-43, every thread of them (the executor's, the
        # workers', the DDS threads), where the system allows it; the runner (and its monitor) time-shared
        started = dict(re.findall(r"started (\w+) \(pid (\d+)\)", seen))
        assert set(started) == {"source", "decoder", "copilot", "sim"}, seen
        if _fifo_allowed():
            for name, pid in started.items():
                pol = _policies(int(pid))
                assert set(pol) == {os.SCHED_FIFO}, (name, pol)
                assert os.sched_getparam(int(pid)).sched_priority == PRIO[name]
        assert os.sched_getscheduler(proc.pid) == os.SCHED_OTHER
        time.sleep(3.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=30)[0]
        took = time.monotonic() - t0
    finally:
        _stop_runner(proc)
    assert proc.returncode == 130, rest[-3000:]
    assert took < 15, f"shutdown took {took:.1f} s"
    pids = _pids(seen + rest)
    assert len(pids) >= 4
    left = [p for p in pids if _alive(p)]
    assert not left, f"processes left behind: {left}"
    assert "interrupted by SIGINT" in rest
    assert (tmp_path / "run" / "report.json").exists()
    sch = json.loads((tmp_path / "run" / "report.json").read_text())["scheduling"]
    assert sch["asked"] == "SCHED_FIFO 40"
    if _fifo_allowed():
        assert sch["nodes"] == {n: f"SCHED_FIFO {p}" for n, p in PRIO.items()}, sch


def test_a_refused_realtime_priority_is_said_and_the_graph_runs_time_shared(prepared_env, tmp_path, without_sys_nice):
    """A user who may not take SCHED_FIFO (here: root without CAP_SYS_NICE, as in a container without
    --cap-add=SYS_NICE) gets the graph time-shared, every window decoded, and the reason and the remedy."""
    out = tmp_path / "run"
    r = subprocess.run([*without_sys_nice, sys.executable, str(ROOT / "run_pipeline.py"),
                        "--lifts", "1", "--speed", "1", "--out", str(out)], env=prepared_env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    rep = json.loads((out / "report.json").read_text())
    assert rep["counts"]["windows_decoded"] == rep["counts"]["windows_expected"] > 0
    sch = rep["scheduling"]
    assert all(v == "time-shared, nice 0" for v in sch["nodes"].values()), sch
    assert "SCHED_FIFO priority 40 refused (Operation not permitted)" in sch["why"], sch
    assert "rtprio" in sch["why"] and "SYS_NICE" in sch["why"]
    log = (out / "graph.log").read_text()
    for node, prio in PRIO.items():  # each node said it once, in its own words, with its own priority
        assert f"[{node}] real-time scheduling: time-shared: SCHED_FIFO priority {prio} refused" in log, node
    assert "scheduling: " in r.stdout and "refused" in r.stdout


def test_a_killed_node_is_named_and_the_graph_stopped(prepared_env, tmp_path):
    """on_node_death: stop. The restart policy (a node killed and restarted, the graph resuming) is
    tests/e2e/test_faults.py's, for the source and the copilot."""
    proc = _start(["--lifts", "1-2", "--speed", "2", "--on-node-death", "stop"], prepared_env, tmp_path / "run")
    try:
        seen = _read_until(proc, r"graph up in", 120)
        decoder_pid = int(re.search(r"started decoder \(pid (\d+)\)", seen).group(1))
        time.sleep(2.0)
        os.kill(decoder_pid, signal.SIGKILL)
        rest = proc.communicate(timeout=300)[0]
    finally:
        _stop_runner(proc)
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    assert any(f.startswith("decoder") and "SIGKILL" in f for f in rep["node_failures"]), rep["node_failures"]
    assert proc.returncode == 3, rest[-3000:]
    assert "decoder died (killed by SIGKILL); stopping the graph" in rest
    left = [p for p in _pids(seen + rest) if _alive(p)]
    assert not left, f"processes left behind: {left}"


def test_readme_run_command_on_a_clean_clone(prepared_env, tmp_path):
    """As a new user: clone, then the README's run command (it sets itself up).

    The clone builds its own workspace and runs from its own files, with nothing of this shell's
    environment; it shares this checkout's virtual environment (BCI_VENV, the same requirements, so set-up
    finds it up to date) and trained models. Creating the virtual environment from nothing is what CI's
    own clean clone does before this suite runs.
    """
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True, timeout=120)
    readme = (clone / "README.md").read_text()
    m = re.search(r"^\s*(bash scripts/run\.sh[^\n]*)$", readme, re.M)
    assert m, "README has no run command"
    # a new user's shell: nothing of this session's environment (venv, ROS paths, library paths)
    env = {k: os.environ[k] for k in ("HOME", "USER", "LANG", "LC_ALL", "TMPDIR", "TERM") if k in os.environ}
    env["PATH"] = ":".join(p for p in os.environ["PATH"].split(":") if ".venv" not in p and "ros_ws" not in p)
    env["BCI_CACHE_DIR"] = prepared_env["BCI_CACHE_DIR"]  # the models trained by the first test
    env["BCI_VENV"] = sys.prefix
    cmd = m.group(1) + " --lifts 1 --speed 10 --out run"
    r = subprocess.run(["bash", "-c", cmd], cwd=clone, env=env, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    assert "Run report" in r.stdout
    assert "virtual environment up to date" in r.stderr and "building ros_ws" in r.stderr, r.stderr[-2000:]
    assert not (clone / ".venv").exists()
    rep = json.loads((clone / "run" / "report.json").read_text())
    assert rep["counts"]["windows_decoded"] == rep["counts"]["windows_expected"]
