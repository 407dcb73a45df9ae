"""The decoder node as a separate process over DDS.

Fed by the replay node (another process) or by this test's own publisher, its /decoder/hand output,
captured here, equals the offline streaming prediction of the same checkpoint: same windows, values to
float tolerance, no window lost at 1x or as fast as the replay goes. Bad input (a gap, a NaN window,
frames with the wrong channel count or rate) is counted and explained, and the node keeps decoding.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from bci_data.standin import cut_ws_file

from decoder_node.online_decoder import StreamingDecoder, decode_offline

from decoder_testlib import EEG_NAMES, build_decoder

START_TIME_S = 1000.0  # replay clock of the first sample: stamps become predictable


# ------------------------------------------------------------------------------------------ helpers

@pytest.fixture(scope="module")
def two_lifts(standin_root, tmp_path_factory) -> Iterator[Path]:
    root = tmp_path_factory.mktemp("two_lifts")
    cut_ws_file(standin_root / "P1" / "WS_P1_S1.mat", root / "P1" / "WS_P1_S1.mat", 2)
    yield root
    shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("ckpt")
    return {"eeg_emg": build_decoder(use_emg=True, seed=1).save(d / "eeg_emg.pt"),
            "eeg": build_decoder(use_emg=False, seed=2).save(d / "eeg.pt")}


def _decoder_cmd(python_exe, checkpoint, *params):
    cmd = [python_exe, "-m", "decoder_node.decoder_node", "--ros-args", "-p", f"checkpoint:={checkpoint}",
           "-p", "threads:=1", "-p", "diagnostics_period_s:=0.5"]
    for p in params:
        cmd += ["-p", p]
    return cmd


class _Listener:
    """An rclpy node in this process capturing /decoder/hand and the decoder's /diagnostics."""

    def __init__(self, eeg_pub: bool = False):
        import rclpy
        from bci_interfaces.msg import HandEstimate, NeuroFrame
        from diagnostic_msgs.msg import DiagnosticArray

        from bci_common.ros_common import RESULT_QOS, SIGNAL_QOS, STATE_QOS

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node("decoder_test_listener")
        self.hands, self.diags = [], []
        self.node.create_subscription(HandEstimate, "decoder/hand", self.hands.append, RESULT_QOS)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diag, STATE_QOS)
        self.eeg_pub = self.node.create_publisher(NeuroFrame, "eeg/raw", SIGNAL_QOS) if eeg_pub else None

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == "decoder_node":
                self.diags.append((st.level, st.message, {kv.key: kv.value for kv in st.values}))

    def spin_until(self, cond, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if cond():
                return True
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
        return cond()

    def wait_for_decoder(self, proc, timeout_s: float = 60.0) -> None:
        ok = self.spin_until(lambda: self.node.count_publishers("/decoder/hand") > 0 or proc.poll() is not None,
                             timeout_s)
        assert ok and proc.poll() is None, "the decoder node did not come up"

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()


@contextmanager
def _listener(**kw):
    lst = _Listener(**kw)
    try:
        yield lst
    finally:
        lst.close()


def _hand_arrays(hands):
    last = np.array([h.window_last_sample for h in hands], np.int64)
    y = np.array([[h.index.x, h.index.y, h.index.z, h.thumb.x, h.thumb.y, h.thumb.z] for h in hands])
    mid = np.array([[h.midpoint.x, h.midpoint.y, h.midpoint.z] for h in hands])
    stamp = np.array([h.header.stamp.sec * 1_000_000_000 + h.header.stamp.nanosec for h in hands], np.int64)
    return last, y, mid, stamp


def _offline(checkpoint, root, lifts):
    from bci_learning.checkpoint import load_decoder
    from bci_data.dataset import WayEegGal

    from bci_data.series import recording

    dec = load_decoder(checkpoint)
    rec = recording(WayEegGal(root), 1, 1, lifts)  # the stretch of the series the replay streams
    return decode_offline(dec, rec.eeg_uv, rec.emg if dec.uses_emg else None, eeg_chunk=10)


# ------------------------------------------------------------------------------------------ tests
@pytest.mark.ros
@pytest.mark.slow
def test_node_output_equals_offline_prediction_at_1x_and_fastest(two_lifts, checkpoints, python_exe, tmp_path,
                                                                 node_processes):
    ck = checkpoints["eeg_emg"]
    with _listener() as lst:
        dec_proc = node_processes.start("decoder", _decoder_cmd(python_exe, ck, "use_emg:=true"))
        lst.wait_for_decoder(dec_proc)
        total = 0
        for run, (speed, lifts) in enumerate((("1.0", [1]), ("0.0", [1, 2]))):
            expected = _offline(ck, two_lifts, lifts)
            total += len(expected.last_sample)
            lst.hands.clear()
            replay = [python_exe, "-m", "eeg_source_node.replay_node", "--ros-args",
                      "-p", f"data_folder:={two_lifts}", "-p", "participant:=1", "-p", "series:=[1]",
                      "-p", f"lifts:={json.dumps(lifts).replace(' ', '')}", "-p", f"speed:={speed}",
                      "-p", f"start_time_s:={START_TIME_S}", "-p", "wait_for_topics:=[eeg/raw,emg/raw]",
                      "-p", "wait_timeout_s:=60.0", "-p", "publish_clock:=false"]
            rp = node_processes.start(f"replay{run}", replay)
            n = len(expected.last_sample)
            got_all = lst.spin_until(lambda: len(lst.hands) >= n, 90.0)
            node_processes.wait(f"replay{run}", 60)
            lst.spin_until(lambda: False, 1.0)  # anything extra would arrive now
            assert got_all, f"speed {speed}: {len(lst.hands)} of {n} windows arrived\n" + \
                (tmp_path / "decoder.log").read_text()[-3000:]
            assert rp.returncode == 0, (tmp_path / f"replay{run}.log").read_text()[-3000:]
            last, y, mid, stamp = _hand_arrays(lst.hands)
            assert len(last) == n  # no window lost, none repeated
            np.testing.assert_array_equal(last, expected.last_sample)
            np.testing.assert_allclose(y, expected.y_m, rtol=0, atol=2e-6)
            np.testing.assert_allclose(mid, expected.midpoint_m, rtol=0, atol=2e-6)
            # stamped for the time the estimate refers to: the window's last sample + 200 ms
            want = int(START_TIME_S * 1e9) + last * 2_000_000 + 200_000_000
            assert np.abs(stamp - want).max() <= 1000
            h = lst.hands[0]
            assert h.header.frame_id == "way_eeg_gal" and h.uses_emg and h.delay_s == pytest.approx(0.2)
            assert h.window_first_sample == h.window_last_sample - 249
            assert all(0.0 < x.latency_s < 60.0 for x in lst.hands)
            assert all(x.source_wall_time.sec > 0 for x in lst.hands)
        # the second replay began again at sample 0: one restart of the source (whichever of EEG and EMG
        # came back first; the other stream starts afresh with it), state reset, no gap, nothing else lost
        assert lst.spin_until(lambda: lst.diags and int(lst.diags[-1][2]["windows"]) == total, 5.0)
        values = lst.diags[-1][2]
        assert values["stream_restarts"] == "1" and values["eeg_gaps"] == "0" and values["emg_gaps"] == "0"
        assert values["windows_nan_skipped"] == "0" and values["rejected_frames"] == "0"
        assert float(values["latency_p50_ms"]) > 0 and float(values["latency_p99_ms"]) >= float(values["latency_p50_ms"])
        assert dec_proc.poll() is None


def _frames(eeg, first, chunk=10):
    for a in range(0, eeg.shape[0], chunk):
        yield first + a, eeg[a:a + chunk]


@pytest.mark.ros
def test_bad_input_is_counted_and_explained_and_the_node_keeps_decoding(checkpoints, python_exe, node_processes):
    from bci_common.ros_common import array_to_neuroframe, wait_for_subscribers

    from bci_learning.checkpoint import load_decoder

    ck = checkpoints["eeg"]
    rng = np.random.default_rng(0)
    eeg = (rng.normal(0, 15, (2500, 32)) + 50).astype(np.float32)
    eeg[1500, 4] = np.nan  # in the 5 windows ending 1549 .. 1749
    # the frame sequence: 0..999, wrong channel count, wrong rate, [gap] 1100..2499
    plan = []
    plan += [(f, d, EEG_NAMES, 500.0) for f, d in _frames(eeg[:1000], 0)]
    plan.append((1000, eeg[1000:1010, :31], EEG_NAMES[:31], 500.0))
    plan.append((1010, eeg[1010:1020], EEG_NAMES, 512.0))
    plan += [(f, d, EEG_NAMES, 500.0) for f, d in _frames(eeg[1100:], 1100)]
    # what the same code path makes of it (refused frames raise there, and are skipped)
    sd = StreamingDecoder(load_decoder(ck))
    jobs = []
    for f, d, names, rate in plan:
        try:
            jobs += sd.push_eeg(d, f, stamp_ns=0, source_wall_ns=0, channel_names=names, fs_hz=rate)
        except ValueError:
            pass
    expected = sd.infer(jobs)
    exp_last = np.array([e.job.last_sample for e in expected])
    assert sd.counters.windows_nan_skipped == 5 and sd.counters.eeg_gaps == 1
    with _listener(eeg_pub=True) as lst:
        proc = node_processes.start("decoder", _decoder_cmd(python_exe, ck))
        lst.wait_for_decoder(proc)
        assert wait_for_subscribers(lst.node, [lst.eeg_pub], 30.0)
        for f, d, names, rate in plan:
            lst.eeg_pub.publish(array_to_neuroframe(d, first_sample=f, sampling_rate=rate, channel_names=names,
                                                    unit="uV", stamp_ns=int(f * 2e6)))
            lst.rclpy.spin_once(lst.node, timeout_sec=0.0)
        assert lst.spin_until(lambda: len(lst.hands) >= len(exp_last), 60.0), f"{len(lst.hands)} of {len(exp_last)}"
        assert lst.spin_until(lambda: any(int(v["windows"]) == len(exp_last) for _, _, v in lst.diags), 5.0)
        assert proc.poll() is None  # still running
        last, y, _, _ = _hand_arrays(lst.hands)
        np.testing.assert_array_equal(last, exp_last)
        np.testing.assert_allclose(y, np.array([e.y_m for e in expected]), rtol=0, atol=2e-6)
        assert (last > 1500).any() and (last > 2400).any()  # decoding went on after every bad input
        level, message, values = lst.diags[-1]
        assert values["gaps"] == "1" and values["eeg_gaps"] == "1" and values["eeg_samples_missing"] == "100"
        assert values["windows_nan_skipped"] == "5" and values["rejected_frames"] == "2"
        assert "EEG sampling rate: stream has 512.0 Hz, checkpoint expects 500.0 Hz" in values["last_rejection"]
        assert any(lvl == b"\x02" and m.startswith("frames refused") for lvl, m, _ in lst.diags)
    node_processes.stop("decoder")
    text = node_processes.text("decoder")
    assert "EEG channel count: stream has 31, checkpoint expects 32" in text
    assert "EEG sampling rate: stream has 512.0 Hz" in text


@pytest.mark.ros
def test_checkpoint_that_does_not_fit_is_refused_at_start(checkpoints, ros_env, python_exe, tmp_path):
    for params, message in ((("use_emg:=true",), "parameter use_emg is true but checkpoint"),
                            ((), "does not exist")):
        ck = checkpoints["eeg"] if params else tmp_path / "missing.pt"
        p = subprocess.run(_decoder_cmd(python_exe, ck, *params), env=ros_env, capture_output=True, text=True,
                           timeout=120)
        assert p.returncode == 1
        assert message in p.stderr, p.stderr[-2000:]
