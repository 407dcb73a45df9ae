"""The copilot node in its own process, over DDS: verdicts equal offline gating; failures handled."""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros

FOREIGN_ID = "cnn_attention-ffffffffffff"


def _start_node(python_exe, procs, name, *params):
    """The copilot node as `name` (its output in `procs.log(name)`)."""
    args = [python_exe, "-m", "copilot_node.copilot_node", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return procs.start(name, args), procs.log(name)


class _Driver:
    """The test's own node: plays the source and the decoder, records what the copilot publishes."""

    def __init__(self):
        import rclpy
        from bci_interfaces.msg import CopilotVerdict, HandEstimate, NeuroFrame, TrialEvent
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped

        from bci_common.ros_common import EVENT_QOS, RESULT_QOS, SIGNAL_QOS, STATE_QOS

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node("copilot_test_driver")
        n = self.node
        self.pub = {"eeg": n.create_publisher(NeuroFrame, "/eeg/raw", SIGNAL_QOS),
                    "emg": n.create_publisher(NeuroFrame, "/emg/raw", SIGNAL_QOS),
                    "sensors": n.create_publisher(NeuroFrame, "/sensors/grasp", SIGNAL_QOS),
                    "events": n.create_publisher(TrialEvent, "/trial/events", EVENT_QOS),
                    "hand": n.create_publisher(HandEstimate, "/decoder/hand", RESULT_QOS)}
        self.verdicts, self.targets, self.diags = [], [], []
        n.create_subscription(CopilotVerdict, "/copilot/verdict", self.verdicts.append, RESULT_QOS)
        n.create_subscription(PointStamped, "/copilot/target", self.targets.append, RESULT_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATE_QOS)
        self.HandEstimate, self.TrialEvent = HandEstimate, TrialEvent

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == "copilot_node":
                self.diags.append((st.level, st.message, {kv.key: kv.value for kv in st.values}))

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.005)

    def spin_until(self, cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            self.rclpy.spin_once(self.node, timeout_sec=0.02)
        return cond()

    def frame(self, stream, chunk, names, rate, unit):
        from bci_common.ros_common import array_to_neuroframe

        msg = array_to_neuroframe(chunk.data, first_sample=chunk.first_sample, sampling_rate=rate,
                                  channel_names=names, unit=unit,
                                  stamp_ns=int(chunk.first_sample / rate * 1e9))
        self.pub[stream].publish(msg)

    def event(self, ev):
        m = self.TrialEvent()
        m.header.stamp.sec = int(ev.sample_index // 500)
        m.header.stamp.nanosec = int((ev.sample_index % 500) * 2_000_000)
        m.event, m.event_name, m.sample_index = ev.event, ev.event_name, ev.sample_index
        m.participant, m.series, m.lift = ev.participant, ev.series, ev.lift
        m.weight_id, m.weight_kg, m.surface_id = ev.weight_id, ev.weight_kg, ev.surface_id
        self.pub["events"].publish(m)

    def hand(self, first, last, y, model_id, delay=100):
        from bci_common.ros_common import ns_to_time_msg

        m = self.HandEstimate()
        t_ns = int((last + delay) * 2_000_000)
        m.header.stamp = ns_to_time_msg(t_ns)
        m.header.frame_id = "way_eeg_gal"
        m.index.x, m.index.y, m.index.z = (float(v) for v in y[:3])
        m.thumb.x, m.thumb.y, m.thumb.z = (float(v) for v in y[3:])
        mid = 0.5 * (np.asarray(y[:3]) + np.asarray(y[3:]))
        m.midpoint.x, m.midpoint.y, m.midpoint.z = (float(v) for v in mid)
        m.window_first_sample, m.window_last_sample = int(first), int(last)
        m.delay_s = delay / 500.0
        m.source_wall_time = ns_to_time_msg(time.time_ns())
        m.model_id = model_id
        m.uses_emg = True
        self.pub["hand"].publish(m)
        return t_ns

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def _play(driver, plan, points, model_id, *, sensors=True, start_samples=None, pace_s=0.005):
    """Publish a replay plan step by step, each decoded point after the step holding its last sample."""
    spec = plan.streams
    pi = 0
    stamps = []
    for step in plan.iter_steps(start_samples=start_samples):
        c = step.chunks
        driver.frame("eeg", c["eeg"], spec["eeg"].channel_names, 500.0, "uV")
        if "emg" in c:
            driver.frame("emg", c["emg"], spec["emg"].channel_names, 4000.0, "uV")
        if sensors:
            driver.frame("sensors", c["sensors"], spec["sensors"].channel_names, 500.0, "SI")
        for ev in step.events:
            driver.event(ev)
        end = step.eeg_first_sample + step.eeg_n_samples
        while pi < len(points) and points[pi][1] < end:
            f, lift, y = points[pi]
            stamps.append(driver.hand(f, lift, y, model_id))
            pi += 1
        driver.spin(pace_s)
    return stamps


def _diag(driver):
    return driver.diags[-1] if driver.diags else (None, "", {})


def test_node_verdicts_equal_offline_gating_and_failures_are_handled(bundle, python_exe, tmp_path, node_processes):
    from copilot_node.copilot_checkpoint import load_copilot
    from copilot_node.copilot_lifts import recording_of_lifts
    from copilot_node.offline_gating import gate_lift, lift_windows
    from bci_data.dataset import WayEegGal
    from bci_data.series import recording
    from eeg_source_node.replay_plan import ReplayPlan

    cop = load_copilot(bundle.copilot_path)
    ds = WayEegGal(bundle.root)
    p, s, lift = next(k for k in bundle.split.test if k[1] == 1 and k[2] < 34)
    span = [lift, lift + 1]
    rec = recording_of_lifts(ds, p, s, span, use_emg=True, settings=bundle.settings)
    ws = lift_windows(rec, cop.window, cop.delay_samples, cop.step)
    pred = bundle.decoder.predict_m(ws.eeg, ws.emg)
    offline = gate_lift(cop, rec, pred_m=pred)
    points = [(int(lift - cop.window + 1), int(lift), pred[i]) for i, lift in enumerate(ws.last_sample)]

    proc, log = _start_node(python_exe, node_processes, "copilot", f"checkpoint:={bundle.copilot_path}",
                            "sensor_mode:=recorded", "threads:=1", "max_buffer_s:=10.0", "sensor_timeout_s:=0.5",
                            "window_match_timeout_s:=0.5", "diagnostics_period_s:=0.25")
    driver = _Driver()
    try:
        from bci_common.ros_common import wait_for_subscribers

        assert wait_for_subscribers(driver.node, driver.pub.values(), 90.0), \
            f"copilot node did not subscribe: {log.read_text()[-3000:]}"
        # ---------------------------------------------------------------- 1. same verdicts as offline
        stamps = _play(driver, ReplayPlan(recording(ds, p, s, span), chunk_samples=10), points, cop.decoder_id)
        assert driver.spin_until(lambda: len(driver.verdicts) >= len(points), 60.0), \
            f"{len(driver.verdicts)} of {len(points)} verdicts; log: {log.read_text()[-3000:]}"
        v = driver.verdicts[:len(points)]
        assert [m.window_last_sample for m in v] == [p[1] for p in points]
        assert [m.state for m in v] == offline.state.tolist()
        assert [m.state_name for m in v][0] == "RETURNING"
        assert [m.classifier_state for m in v] == offline.classifier_state.tolist()
        conf = np.array([m.confidence for m in v])
        assert np.allclose(conf, offline.confidence, atol=1e-4)
        assert np.allclose([m.threshold for m in v], offline.threshold, atol=1e-6)
        acc = np.array([m.accepted for m in v])
        near = np.abs(offline.confidence - offline.threshold) < 1e-4
        assert np.array_equal(acc[~near], offline.accepted[~near]) and 0.5 < acc.mean() < 1.0
        assert np.array_equal([m.unrely for m in v], offline.unrely)
        assert np.allclose(np.array([list(m.state_probabilities) for m in v]), offline.probabilities, atol=1e-4)
        # accepted points only on /copilot/target, stamped as the HandEstimate they judge
        assert driver.spin_until(lambda: len(driver.targets) >= int(acc.sum()), 10.0)
        acc_stamps = [stamps[i] for i in np.flatnonzero(acc)]
        got = [t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec for t in driver.targets]
        assert got == acc_stamps and all(t.header.frame_id == "way_eeg_gal" for t in driver.targets)
        mid = np.array([[t.point.x, t.point.y, t.point.z] for t in driver.targets])
        assert np.allclose(mid, offline.pred_mid_m[acc], atol=1e-6)
        assert all(0 < m.latency_s < 5.0 for m in v)
        driver.spin(0.6)
        level, message, d = _diag(driver)
        assert d["points"] == str(len(points)) and d["accepted"] == str(int(acc.sum()))
        assert d["unmatched_windows"] == "0" and d["late_events"] == "0" and d["mode"] == "sensors"
        assert level == b"\x00"
        # the sensor mode in the start-up line and on /diagnostics
        assert d["sensor_mode"] == "recorded" and message.startswith("sensor mode recorded")
        assert "sensor mode recorded: recorded grasp" in log.read_text() and "on /sensors/grasp" in log.read_text()
        assert float(d["latency_copilot_s_p50"]) < 0.5

        # ---------------------------------------------------------------- 2. a point with no matching window
        n0 = len(driver.verdicts)
        # 15 s old: left the 10 s buffer long ago (window 0..249 was judged already: sent again, it is skipped)
        driver.hand(1, cop.window, pred[0], cop.decoder_id)
        assert driver.spin_until(lambda: len(driver.verdicts) > n0, 10.0)
        bad = driver.verdicts[n0]
        assert not bad.accepted and math.isnan(bad.confidence) and list(bad.state_probabilities) == []
        driver.spin(0.6)
        assert _diag(driver)[2]["unmatched_windows"] == "1"
        assert "no EEG window 1..250" in log.read_text()

        # ---------------------------------------------------------------- 3. points from a second decoder
        # the stream is locked to the decoder taken first: the other's points are refused, not judged
        n0 = len(driver.verdicts)
        f, lift, y = points[-1]
        driver.hand(f, lift + 1, y, FOREIGN_ID)
        driver.spin(1.0)
        assert len(driver.verdicts) == n0
        level, message, d = _diag(driver)
        assert level == b"\x02" and FOREIGN_ID in message and cop.decoder_id in message
        assert d["hand_refused_by_reason"] == "foreign_source=1" and FOREIGN_ID in d["hand_foreign_sources"]
        text = log.read_text()
        assert FOREIGN_ID in text and "second source" in text

        # ---------------------------------------------------------------- 4. sensors stop: the label model alone
        k3 = bundle.split.test[2]
        plan3 = ReplayPlan(recording(ds, k3[0], k3[1], [k3[2]]), chunk_samples=10)
        from bci_data.windows import window_last_samples

        n_rec = rec.n_samples
        n3 = plan3.samples_per_pass()["eeg"]
        last3 = window_last_samples(n_rec + n3, window=cop.window, step=cop.step,
                                    limit=n_rec + n3 - cop.delay_samples)
        last3 = last3[last3 >= n_rec + cop.window]  # windows inside the third lift
        pts3 = [(int(lift - cop.window + 1), int(lift), pred[0]) for lift in last3]
        n0 = len(driver.verdicts)
        _play(driver, plan3, pts3, cop.decoder_id, sensors=False,
              start_samples={"eeg": n_rec, "emg": 8 * n_rec})
        assert driver.spin_until(lambda: len(driver.verdicts) >= n0 + len(pts3), 60.0), \
            f"{len(driver.verdicts) - n0} of {len(pts3)} verdicts without sensors"
        v3 = driver.verdicts[n0:n0 + len(pts3)]
        assert [m.window_last_sample for m in v3] == [p[1] for p in pts3]
        lm_thr = cop.thresholds["label_model"]
        wrong = [(m.window_last_sample, m.state, m.unrely, m.threshold, lm_thr.for_point(m.state, m.unrely))
                 for m in v3 if abs(m.threshold - lm_thr.for_point(m.state, m.unrely)) > 1e-6]
        assert not wrong, wrong
        assert all(np.isfinite(m.confidence) for m in v3) and any(m.accepted for m in v3)
        assert len({m.state for m in v3}) >= 3  # the label model moved the machine on
        driver.spin(0.6)
        level, message, d = _diag(driver)
        assert d["mode"] == "label_model" and int(d["sensor_timeouts"]) == 1
        assert int(d["points"]) == len(points) + 1 + len(pts3)
        assert "sensors silent" in log.read_text() and "label model alone" in log.read_text()

        # ---------------------------------------------------------------- 5. sensors come back
        n_all = n_rec + n3
        k4 = bundle.split.test[3]
        plan4 = ReplayPlan(recording(ds, k4[0], k4[1], [k4[2]]), chunk_samples=10)
        n4 = plan4.samples_per_pass()["eeg"]
        last4 = window_last_samples(n_all + n4, window=cop.window, step=cop.step,
                                    limit=n_all + n4 - cop.delay_samples)
        pts4 = [(int(lift - cop.window + 1), int(lift), pred[0]) for lift in last4[last4 >= n_all + cop.window]]
        n0 = len(driver.verdicts)
        _play(driver, plan4, pts4, cop.decoder_id, start_samples={"eeg": n_all, "emg": 8 * n_all})
        assert driver.spin_until(lambda: len(driver.verdicts) >= n0 + len(pts4), 60.0)
        driver.spin(0.6)
        level, message, d = _diag(driver)
        assert d["mode"] == "sensors" and level == b"\x02"  # still ERROR: the foreign decoder's points
        assert "sensors back" in log.read_text()
        v4 = driver.verdicts[n0:n0 + len(pts4)]
        sens_thr = cop.thresholds["sensors"]
        assert all(abs(m.threshold - sens_thr.for_point(m.state, m.unrely)) < 1e-6 for m in v4[5:])
        assert [m.state_name for m in v4][-1] == "RETURNING" and "PUTTING" in {m.state_name for m in v4}
        assert proc.poll() is None  # the node ran on through all of it
    finally:
        driver.close()
        code = node_processes.stop("copilot", timeout_s=20)["copilot"]
    assert code == 0, node_processes.text("copilot")[-3000:]


def test_node_refuses_a_copilot_of_another_decoder_at_start(bundle, python_exe, tmp_path, node_processes):
    other = tmp_path / "other_decoder.pt"
    meta = json.loads(bundle.decoder_path.with_suffix(".json").read_text())
    meta["model_id"] = FOREIGN_ID
    other.with_suffix(".json").write_text(json.dumps(meta))
    proc, log = _start_node(python_exe, node_processes, "refuse", f"checkpoint:={bundle.copilot_path}",
                            "sensor_mode:=recorded", f"decoder_checkpoint:={other}")
    code = node_processes.wait("refuse", 90)
    text = node_processes.text("refuse")
    assert code == 1, text
    assert "DecoderMismatch" in text and FOREIGN_ID in text and bundle.decoder.model_id in text


def test_node_refuses_a_copilot_of_another_sensor_mode_at_start(bundle, python_exe, tmp_path, node_processes):
    """The bundle's copilot was trained on recorded-grasp states; the node's default mode is none (EEG only)."""
    proc, log = _start_node(python_exe, node_processes, "refuse_mode", f"checkpoint:={bundle.copilot_path}")
    code = node_processes.wait("refuse_mode", 90)
    text = node_processes.text("refuse_mode")
    assert code == 1, text
    assert "SensorModeMismatch" in text and "sensor mode 'recorded'" in text and "sensor mode 'none'" in text
