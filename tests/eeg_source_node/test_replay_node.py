"""The replay node: sample-exact, paced without drift, and clear about bad input.

ROS tests run the node and a capturing subscriber (``python -m bci_tools.capture``) as separate
processes over DDS, in this test's own ROS domain.
"""
from __future__ import annotations

import json
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.stats

from bci_data.dataset import EEG_UNIT_UV, WayEegGal
from bci_data.series import read_series, recording
from bci_data.standin import cut_ws_file
from bci_common.graph import EVENT_CODES, SENSOR_STREAM_CHANNELS
from eeg_source_node.replay_plan import LED_OFF, LED_ON, TRIAL_END, TRIAL_START, ReplayPlan

SIGNAL_TOPICS = ["/eeg/raw", "/emg/raw", "/kinematics/true", "/sensors/grasp"]
WAIT_ALL = "wait_for_topics:=[eeg/raw,emg/raw,kinematics/true,sensors/grasp,trial/events]"
NAN_EEG_ROWS = (100, 101, 102, 2000)  # rows of the replayed span given a NaN in one EEG channel
NAN_EMG_ROWS = tuple(range(800, 810))  # rows of the replayed span given a NaN in one EMG channel
SPAN = [2, 3]  # consecutive lifts of the weight series, their windows overlapping


# ------------------------------------------------------------------------------------------ helpers

def _drop_field(name):
    def edit(win):
        names = [n for n in win.dtype.names if n != name]
        out = np.empty(win.shape, dtype=[(n, object) for n in names])
        for n in names:
            out[n] = win[n]
        return out
    return edit


def _eeg_31_channels(win):
    win[0, 0]["eeg"] = win[0, 0]["eeg"][:, :31]
    return win


def _write_hs_with_nan(src: Path, dst: Path, first_row: int) -> None:
    """A copy of HS file `src` with NaN in one EEG and one EMG channel at the span's NAN_*_ROWS."""
    hs = scipy.io.loadmat(src)["hs"]
    eeg = hs["eeg"][0, 0]["sig"][0, 0].astype(np.float64)
    eeg[[first_row + r for r in NAN_EEG_ROWS], 5] = np.nan
    hs["eeg"][0, 0]["sig"][0, 0] = eeg
    emg = hs["emg"][0, 0]["sig"][0, 0].astype(np.float64)
    emg[[8 * first_row + r for r in NAN_EMG_ROWS], 2] = np.nan
    hs["emg"][0, 0]["sig"][0, 0] = emg
    dst.parent.mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(dst, {"hs": hs}, do_compression=False)


@pytest.fixture(scope="module")
def datasets(standin_root, tmp_path_factory) -> Iterator[dict]:
    """Small dataset folders of two lifts each: one with NaN samples, and one per kind of bad file."""
    src = standin_root / "P1" / "WS_P1_S1.mat"
    base = tmp_path_factory.mktemp("replay_sets")
    out = {}
    for key, edit in (("ws_only", None), ("no_ledon", _drop_field("LEDon")), ("eeg31", _eeg_31_channels)):
        cut_ws_file(src, base / key / "P1" / "WS_P1_S1.mat", 2, edit=edit)
        out[key] = base / key
    # the whole series (HS and WS), NaN in the HS samples of the span
    nan = base / "nan" / "P1"
    nan.mkdir(parents=True)
    (nan / "WS_P1_S1.mat").write_bytes(src.read_bytes())
    span_start = recording(WayEegGal(standin_root), 1, 1, SPAN).pieces[0][1]
    _write_hs_with_nan(standin_root / "P1" / "HS_P1_S1.mat", nan / "HS_P1_S1.mat", span_start)
    out["nan"] = base / "nan"
    out["nan_span_start"] = span_start
    trunc = base / "truncated" / "P1" / "WS_P1_S1.mat"
    trunc.parent.mkdir(parents=True)
    data = (base / "ws_only" / "P1" / "WS_P1_S1.mat").read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    out["truncated"] = base / "truncated"
    yield out
    shutil.rmtree(base, ignore_errors=True)  # the module's copies (the suite's disk use stays small)


def _node_cmd(python_exe, *params) -> list[str]:
    cmd = [python_exe, "-m", "eeg_source_node.replay_node", "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return cmd


def _capture_cmd(python_exe, out: Path, *extra) -> list[str]:
    return [python_exe, "-m", "bci_tools.capture", "--out", str(out), *extra]


def _finish(procs, name: str, timeout_s: float) -> tuple[int, str]:
    """`name`'s exit code and output once it exits by itself."""
    return procs.wait(name, timeout_s), procs.text(name)


def _final_diagnostics(z) -> dict:
    finals = [json.loads(d) for d in z["diagnostics_json"]]
    finals = [d for d in finals if d["message"].startswith("done")]
    assert finals, "no final diagnostics"
    return finals[-1]


# ------------------------------------------------------------------------------------------ ROS-free plan
def _hs_file(folder: Path) -> dict:
    """The HS file's raw arrays: EEG in uV, EMG as stored."""
    hs = scipy.io.loadmat(folder / "P1" / "HS_P1_S1.mat")["hs"]
    return {"eeg": hs["eeg"][0, 0]["sig"][0, 0].astype(np.float64) * EEG_UNIT_UV,
            "emg": hs["emg"][0, 0]["sig"][0, 0].astype(np.float64)}


def test_plan_streams_a_span_of_overlapping_lifts_once_each_sample_as_in_the_hs_file(standin_root):
    ds = WayEegGal(standin_root)
    raw = read_series(ds, 1, 1)
    spans = {s.lift: s for s in raw.lifts}
    ws = {lf.lift: lf for lf in ds.lifts(1, 1, SPAN)}
    # the span's windows overlap: laid end to end they would play the shared samples twice
    assert ws[2].window_start_sample + ws[2].n_samples > ws[3].window_start_sample
    plan = ReplayPlan(recording(ds, 1, 1, SPAN), chunk_samples=13, repeat=2)
    steps = list(plan.iter_steps())
    assert len(steps) == 2 * plan.steps_per_pass()
    for stream in ("eeg", "emg", "kinematics", "sensors"):
        firsts = [s.chunks[stream].first_sample for s in steps]
        sizes = [s.chunks[stream].n_samples for s in steps]
        assert firsts[0] == 0
        assert all(b == a + k for a, b, k in zip(firsts, firsts[1:], sizes)), stream  # no jump, no repeat
    a, b = spans[2].owned_start, spans[3].owned_end
    n = b - a
    assert plan.samples_per_pass()["eeg"] == n
    eeg = np.concatenate([s.chunks["eeg"].data for s in steps])
    hs = _hs_file(standin_root)
    np.testing.assert_allclose(eeg, np.concatenate([hs["eeg"][a:b]] * 2), rtol=1e-6, atol=1e-6)
    emg = np.concatenate([s.chunks["emg"].data for s in steps])
    np.testing.assert_array_equal(emg, np.concatenate([hs["emg"][8 * a:8 * b]] * 2).astype(np.float32))
    # events on the series clock: LED on at round(trial_start_time * 500), trial start/end at the samples
    # each lift owns, never interleaved
    events = [e for s in steps for e in s.events]
    assert [e.event for e in events] == [TRIAL_START, LED_ON, LED_OFF, TRIAL_END] * 4
    on = [e for e in events if e.event == LED_ON]
    assert on[1].lift == 3 and on[1].sample_index == round(ws[3].led_on_series_s * 500) - a
    assert on[2].sample_index == on[0].sample_index + n  # the second pass
    off = [e for e in events if e.event == LED_OFF][0]
    assert off.sample_index - on[0].sample_index == round((ws[2].events.led_off_s - ws[2].events.led_on_s) * 500)
    ts = [e.sample_index for e in events if e.event == TRIAL_START]
    assert ts[:2] == [0, spans[3].owned_start - a]
    assert on[1].weight_kg == pytest.approx(ws[3].weight_kg)
    # start_samples continues the counters (a replay started again)
    again = next(plan.iter_steps({"eeg": 9644, "emg": 77152}))
    assert again.chunks["eeg"].first_sample == 9644 and again.chunks["emg"].first_sample == 77152
    with pytest.raises(ValueError, match="chunk_samples"):
        ReplayPlan(recording(ds, 1, 1, SPAN), chunk_samples=0)
    with pytest.raises(ValueError, match="not consecutive"):
        recording(ds, 1, 1, [1, 3])


def test_plan_of_a_ws_only_folder_merges_the_windows_on_the_series_clock(datasets, standin_root):
    ds = WayEegGal(datasets["ws_only"])
    lifts = ds.lifts(1, 1)
    assert len(lifts) == 2 and lifts[0].window_start_sample + lifts[0].n_samples > lifts[1].window_start_sample
    plan = ReplayPlan(recording(ds, 1, 1), chunk_samples=11)
    steps = list(plan.iter_steps())
    firsts = [s.chunks["eeg"].first_sample for s in steps]
    sizes = [s.chunks["eeg"].n_samples for s in steps]
    assert all(b == a + k for a, b, k in zip(firsts, firsts[1:], sizes))
    a = lifts[0].window_start_sample
    b = lifts[1].window_start_sample + lifts[1].n_samples
    eeg = np.concatenate([s.chunks["eeg"].data for s in steps])
    assert eeg.shape[0] == b - a  # the overlap once
    np.testing.assert_allclose(eeg, _hs_file(standin_root)["eeg"][a:b], rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------------------------------ ROS
@pytest.mark.ros
def test_replayed_span_equals_the_hs_file_sample_for_sample_and_nan_is_flagged(datasets, node_processes, python_exe,
                                                                               tmp_path):
    """A span of two overlapping lifts, twice, as fast as possible: chunk_ms 22 (11 samples) grown to
    max_chunk_ms 220 (110 samples), as chunks are at speed 0; the sensors carry the trial marker."""
    folder = datasets["nan"]
    rec = recording(WayEegGal(folder), 1, 1, SPAN)
    a = rec.pieces[0][1]
    n = rec.n_samples
    assert n % 110 and rec.segments() == [(0, n, 0)]
    n_eeg, n_emg = 2 * n, 2 * 8 * n
    out = tmp_path / "cap.npz"
    cap = _capture_cmd(python_exe, out, "--topics", *SIGNAL_TOPICS, "--events", "--until-done",
                       "--until-samples", f"/eeg/raw={n_eeg}", f"/emg/raw={n_emg}", "--timeout", "90")
    node = _node_cmd(python_exe, f"data_folder:={folder}", "participant:=1", "series:=[1]",
                     f"lifts:=[{','.join(map(str, SPAN))}]", "speed:=0.0", "chunk_ms:=22.0", "max_chunk_ms:=220.0",
                     "repeat:=2", WAIT_ALL, "wait_timeout_s:=60.0")
    node_processes.start("capture", cap)
    node_processes.start("replay", node)
    rc_node, out_node = _finish(node_processes, "replay", 120)
    rc_cap, out_cap = _finish(node_processes, "capture", 120)
    assert rc_node == 0, out_node
    assert rc_cap == 0, out_cap
    z = np.load(out)
    # every sample is the HS file's sample, once, in order (NaN compared as equal), nothing lost
    hs = _hs_file(folder)
    np.testing.assert_allclose(z["eeg_raw_data"], np.concatenate([hs["eeg"][a:a + n]] * 2), rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(z["emg_raw_data"],
                                  np.concatenate([hs["emg"][8 * a:8 * (a + n)]] * 2).astype(np.float32))
    np.testing.assert_array_equal(z["kinematics_true_data"], np.concatenate([rec.kin.astype(np.float32)] * 2))
    sensors = z["sensors_grasp_data"]
    assert tuple(z["sensors_grasp_channel_names"]) == SENSOR_STREAM_CHANNELS
    np.testing.assert_array_equal(sensors[:, :3], np.concatenate([rec.sensors.astype(np.float32)] * 2))
    # the trial marker: each event's code bit at its sample, on both passes, 0 elsewhere
    want_marker = np.zeros(2 * n, np.float32)
    for k in range(2):
        for e in rec.events:
            want_marker[e.sample_index + k * n] += 1 << EVENT_CODES[e.name]
    np.testing.assert_array_equal(sensors[:, 3], want_marker)
    # contiguous first_sample on every stream: no jump across the lifts' overlap or the repeat
    for key in ("eeg_raw", "emg_raw", "kinematics_true", "sensors_grasp"):
        first, size = z[f"{key}_first_sample"], z[f"{key}_n_samples"]
        assert first[0] == 0 and np.all(first[1:] == first[:-1] + size[:-1]), key
    assert z["eeg_raw_n_samples"].max() == 110 and set(z["emg_raw_n_samples"]) <= {880, 8 * (n % 110)}
    assert list(z["eeg_raw_channel_names"]) == list(rec.eeg_names)
    assert str(z["eeg_raw_unit"]) == "uV" and float(z["emg_raw_rate_hz"]) == 4000.0
    assert str(z["kinematics_true_frame_id"]) == "way_eeg_gal"
    # stamps: replay time of each chunk's first sample, 2 ms per EEG sample
    stamps = z["eeg_raw_stamp_ns"] - z["eeg_raw_stamp_ns"][0]
    np.testing.assert_allclose(stamps, z["eeg_raw_first_sample"] * 2_000_000, atol=1)
    # NaN samples: flagged at their sample index, counted in /diagnostics, and nothing else lost
    want_eeg = [r + k * n for k in range(2) for r in NAN_EEG_ROWS]
    want_emg = [r + k * 8 * n for k in range(2) for r in NAN_EMG_ROWS]
    assert sorted(z["eeg_raw_flagged"].tolist()) == want_eeg
    assert sorted(z["emg_raw_flagged"].tolist()) == want_emg
    final = _final_diagnostics(z)["values"]
    assert int(final["nan_flagged_eeg_samples"]) == len(want_eeg)
    assert int(final["nan_flagged_emg_samples"]) == len(want_emg)
    assert int(final["nan_flagged_samples"]) == len(want_eeg) + len(want_emg)
    assert int(final["eeg_samples"]) == n_eeg and int(final["emg_samples"]) == n_emg
    # trial events of the two lifts, twice, on the series clock, with their facts
    assert z["events_event"].tolist() == [TRIAL_START, LED_ON, LED_OFF, TRIAL_END] * 4
    assert z["events_lift"].tolist() == ([SPAN[0]] * 4 + [SPAN[1]] * 4) * 2
    want = [e.sample_index for e in rec.events]
    assert z["events_sample_index"].tolist() == want + [s + n for s in want]
    assert z["events_weight_id"][4] == rec.events[4].weight_id
    assert "NaN" in out_node or "NaN-flagged" in out_node


def _pacing_run(python_exe, node_processes, tmp_path, standin_root, speed, n_eeg, repeat, name):
    out = tmp_path / f"{name}.npz"
    cap = _capture_cmd(python_exe, out, "--topics", "/eeg/raw", "--until-samples", f"/eeg/raw={n_eeg}",
                       "--timeout", "90")
    node = _node_cmd(python_exe, f"data_folder:={standin_root}", "lifts:=[1,2]", f"speed:={speed}",
                     f"repeat:={repeat}", "wait_timeout_s:=60.0", "exit_when_done:=false")
    node_processes.start(f"capture_{name}", cap)
    node_processes.start(f"replay_{name}", node)
    rc_cap, out_cap = _finish(node_processes, f"capture_{name}", 120)
    rc_node = node_processes.stop(f"replay_{name}", timeout_s=30)[f"replay_{name}"]
    out_node = node_processes.text(f"replay_{name}")
    assert rc_cap == 0, out_cap
    assert rc_node == 0, out_node
    return np.load(out)


@pytest.mark.ros
def test_pacing_holds_real_time_without_drift_and_scales_with_speed(standin_root, node_processes, python_exe,
                                                                    tmp_path):
    # 1x: 11 s of EEG, received by a separate process, timed on its own clock
    z = _pacing_run(python_exe, node_processes, tmp_path, standin_root, 1.0, 5600, 1, "x1")
    first, size = z["eeg_raw_first_sample"], z["eeg_raw_n_samples"]
    recv_s = (z["eeg_raw_recv_wall_ns"] - z["eeg_raw_recv_wall_ns"][0]) / 1e9
    assert np.all(first[1:] == first[:-1] + size[:-1])
    assert size.max() == 10  # 20 ms chunks at 1x
    # samples that arrived within 10 s of the k-th chunk, for five starts (0.2 .. 1 s in: the median
    # of five is not thrown by one chunk that a loaded machine delivered late)
    counts = [int(size[(recv_s > recv_s[k]) & (recv_s <= recv_s[k] + 10.0)].sum()) for k in (10, 20, 30, 40, 50)]
    assert np.median(counts) == pytest.approx(5000, rel=0.01), counts
    # lateness of each chunk (arrival minus due time, relative to the first) does not grow
    due_s = (first + size - first[0] - size[0]) / 500.0
    late_s = recv_s - due_s
    third = len(late_s) // 3
    assert abs(np.median(late_s[-third:]) - np.median(late_s[:third])) < 0.005
    slope = scipy.stats.theilslopes(late_s, due_s).slope  # median of pairwise slopes: no one late chunk moves it
    assert abs(slope) < 1e-3  # under 1 ms of drift per second
    # header stamps advance by exactly the samples' time
    stamps_s = (z["eeg_raw_stamp_ns"] - z["eeg_raw_stamp_ns"][0]) / 1e9
    np.testing.assert_allclose(stamps_s, (first - first[0]) / 500.0, atol=1e-6)

    # 10x: ten times as many samples per second of wall time
    z10 = _pacing_run(python_exe, node_processes, tmp_path, standin_root, 10.0, 28000, 6, "x10")
    first10, size10 = z10["eeg_raw_first_sample"], z10["eeg_raw_n_samples"]
    recv10 = (z10["eeg_raw_recv_wall_ns"] - z10["eeg_raw_recv_wall_ns"][0]) / 1e9
    due10 = (first10 + size10 - first10[0] - size10[0]) / 500.0  # seconds of signal since the first chunk
    # wall seconds per second of signal, as the median of pairwise slopes: one chunk that a loaded machine
    # delivered late (the first, say) does not move it, where the end-to-end span did by 2 %
    wall_per_signal_s = scipy.stats.theilslopes(recv10, due10).slope
    rate10 = 500.0 / wall_per_signal_s
    assert rate10 == pytest.approx(10 * 500.0, rel=0.01), (rate10, recv10[-1], due10[-1])
    # in chunks ten times as long (200 ms of signal), so about 50 messages a second, not 500
    assert size10.max() == 100 and np.median(size10) == 100
    assert len(size10) / (wall_per_signal_s * due10[-1]) < 55


@pytest.mark.ros
def test_bad_input_exits_non_zero_naming_file_and_field(datasets, standin_root, node_processes, python_exe,
                                                        tmp_path):
    ws = "WS_P1_S1.mat"
    cases = {
        # (parameters, strings the error must contain)
        "missing folder": ([f"data_folder:={tmp_path / 'nowhere'}"], [str(tmp_path / "nowhere"), "root",
                                                                     "does not exist"]),
        "missing participant": ([f"data_folder:={standin_root}", "participant:=3"],
                                [str(standin_root), "P3", "participants present: [1]"]),
        "missing series": ([f"data_folder:={standin_root}", "series:=[7]"], ["WS_P1_S7.mat", "series present: [1]"]),
        "missing lift": ([f"data_folder:={datasets['ws_only']}", "lifts:=[5]"], [ws, "ws.win(5)", "1..2"]),
        "lifts not consecutive": ([f"data_folder:={standin_root}", "lifts:=[1,3]"], ["not consecutive", "1..3"]),
        "truncated file": ([f"data_folder:={datasets['truncated']}"], [ws]),
        "missing field": ([f"data_folder:={datasets['no_ledon']}"], [ws, "LEDon"]),
        "wrong channel count": ([f"data_folder:={datasets['eeg31']}"], [ws, "ws.win(1).eeg", "31", "32"]),
        "negative speed": ([f"data_folder:={datasets['nan']}", "speed:=-1.0"], ["speed", "-1"]),
        "zero chunk": ([f"data_folder:={datasets['nan']}", "chunk_ms:=0.0"], ["chunk_ms", "> 0"]),
        "max chunk below chunk": ([f"data_folder:={datasets['nan']}", "max_chunk_ms:=10.0"],
                                  ["max_chunk_ms", ">= chunk_ms (20 ms)", "10.0"]),
        "scaling not a bool": ([f"data_folder:={datasets['nan']}", "scale_chunks_with_speed:=1"],
                               ["scale_chunks_with_speed", "true or false"]),
    }
    cmds = {k: _node_cmd(python_exe, *params) for k, (params, _) in cases.items()}
    for k, cmd in cmds.items():
        node_processes.start(k, cmd)
    results = {k: _finish(node_processes, k, 120) for k in cmds}
    for k, (rc, out) in results.items():
        assert rc != 0, f"{k}: exit code {rc}\n{out}"
        for needle in cases[k][1]:
            assert needle in out, f"{k}: {needle!r} not in the error:\n{out}"
        assert "fatal" in out, out


@pytest.mark.ros
def test_start_pause_resume_stop_services(standin_root, node_processes, python_exe):
    """start_paused waits for ~/start; ~/pause holds the stream; ~/stop then ~/start continues the counters."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool, Trigger

    from bci_common.ros_common import SIGNAL_QOS

    node_cmd = _node_cmd(python_exe, f"data_folder:={standin_root}", "lifts:=[1]", "repeat:=0",
                         "start_paused:=true", "exit_when_done:=false")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    test_node = rclpy.create_node("replay_services_test", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(test_node)
    from bci_interfaces.msg import NeuroFrame
    chunks = []
    test_node.create_subscription(NeuroFrame, "/eeg/raw", lambda m: chunks.append((m.first_sample, m.n_samples)),
                                  SIGNAL_QOS)

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)

    def call(srv_type, name, **fields):
        cli = test_node.create_client(srv_type, f"/replay_node/{name}")
        assert cli.wait_for_service(timeout_sec=30.0), name
        fut = cli.call_async(srv_type.Request(**fields))
        end = time.monotonic() + 10.0
        while not fut.done() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert fut.done(), name
        return fut.result()

    try:
        pn = node_processes.start("replay", node_cmd)
        cli = test_node.create_client(Trigger, "/replay_node/start")
        assert cli.wait_for_service(timeout_sec=30.0)
        spin(1.0)
        assert chunks == []  # start_paused: nothing until ~/start
        assert call(Trigger, "start").success
        spin(1.0)
        n_started = len(chunks)
        assert 25 <= n_started <= 75  # about 50 chunks a second at 1x
        assert call(SetBool, "pause", data=True).success
        spin(0.3)
        n_paused = len(chunks)
        spin(1.0)
        assert len(chunks) == n_paused  # paused: nothing more
        assert call(SetBool, "pause", data=False).success
        spin(1.0)
        assert len(chunks) - n_paused >= 25
        assert call(Trigger, "stop").success
        spin(0.3)
        n_stopped = len(chunks)
        spin(0.7)
        assert len(chunks) == n_stopped
        assert call(Trigger, "start").success  # starts the selection again...
        spin(1.0)
        assert len(chunks) - n_stopped >= 25
        assert pn.poll() is None
    finally:
        test_node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    first = np.array([c[0] for c in chunks])
    size = np.array([c[1] for c in chunks])
    assert first[0] == 0 and np.all(first[1:] == first[:-1] + size[:-1])  # ...with the counters continuing
