"""The LSL acquisition node publishes what the test's own pylsl outlets push, and refuses what does not fit.

LSL runs on this machine only (ResolveScope = machine) in a session of its own (SessionID), set through
an lsl_api.cfg that this test writes and points LSLAPICFG at, for this process and the node's.
"""
from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

from bci_data.dataset import EEG_CHANNELS, EMG_CHANNELS
from eeg_source_node.lsl_inlet import LslStreamError, Rechunker, map_channels, unit_scale_to_uv


@pytest.fixture(scope="module")
def lsl_env(tmp_path_factory):
    """LSLAPICFG pointing at a machine-only configuration with a session of this test's own."""
    cfg = tmp_path_factory.mktemp("lsl") / "lsl_api.cfg"
    cfg.write_text(f"[multicast]\nResolveScope = machine\n[lab]\nSessionID = bci-test-{uuid.uuid4().hex}\n"
                   "KnownPeers = {127.0.0.1}\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LSLAPICFG", str(cfg))
        yield cfg


def _outlet(name, stype, labels, rate, unit="microvolts", fmt="float32"):
    import pylsl

    info = pylsl.StreamInfo(name, stype, len(labels), rate, fmt, f"{name}-src")
    chans = info.desc().append_child("channels")
    for lab in labels:
        ch = chans.append_child("channel")
        ch.append_child_value("label", lab)
        ch.append_child_value("unit", unit)
    return pylsl.StreamOutlet(info, chunk_size=0, max_buffered=60)


def _node(python_exe, *params):
    cmd = [python_exe, "-m", "eeg_source_node.lsl_source_node", "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return cmd




# ------------------------------------------------------------------------------------------ ROS-free
def test_channels_are_found_by_name_case_insensitively_and_missing_ones_named():
    labels = ["TRIG", "cz", "Fp1", "FP2"]
    np.testing.assert_array_equal(map_channels(labels, ["Fp1", "Fp2", "Cz"], what="s"), [2, 3, 1])
    with pytest.raises(LslStreamError, match=r"channels \['O1', 'O2'\] are missing.*the stream has 4"):
        map_channels(labels, ["Fp1", "O1", "O2"], what="s")
    with pytest.raises(LslStreamError, match="appear more than once"):
        map_channels(["Cz", "CZ", "cz"], ["cZ"], what="s")


def test_unit_scale_to_microvolts():
    assert unit_scale_to_uv(["volts"] * 3, what="s") == 1e6
    assert unit_scale_to_uv(["uV", "microvolts"], what="s") == 1.0
    assert unit_scale_to_uv(["", ""], what="s") == 1.0
    with pytest.raises(LslStreamError, match="not a voltage unit"):
        unit_scale_to_uv(["degC"], what="s")
    with pytest.raises(LslStreamError, match="different units"):
        unit_scale_to_uv(["V", "mV"], what="s")


def test_rechunker_keeps_samples_contiguous_flushes_late_partials_and_counts_gaps():
    rc = Rechunker(10, 500.0, gap_threshold_s=0.05, max_wait_s=0.04)
    data = np.arange(37 * 2, dtype=np.float32).reshape(37, 2)
    ts = 100.0 + np.arange(37) / 500.0
    out = rc.push(data[:7], ts[:7], now_s=0.0) + rc.push(data[7:30], ts[7:30], now_s=0.01)
    assert [(c.first_sample, c.data.shape[0]) for c in out] == [(0, 10), (10, 10), (20, 10)]
    assert out[1].first_timestamp_s == pytest.approx(ts[10])
    assert rc.flush_due(now_s=0.03) == []  # the 0 pending samples / not yet due
    out = rc.push(data[30:], ts[30:], now_s=0.05)
    assert out == []
    (late,) = rc.flush_due(now_s=0.1)  # a partial chunk older than max_wait_s goes out as it is
    assert (late.first_sample, late.data.shape[0]) == (30, 7)
    np.testing.assert_array_equal(np.concatenate([c.data for c in [*out, late]]), data[30:])
    # 0.2 s of silence in the timestamps = 100 missed samples: counted, and first_sample jumps
    gap_ts = ts[-1] + 0.2 + np.arange(10) / 500.0
    (after,) = rc.push(data[:10], gap_ts, now_s=0.2)
    assert rc.gaps == 1 and rc.missed_samples == 99
    assert after.first_sample == 37 + 99
    assert rc.sample_index_at(gap_ts[-1]) == after.first_sample + 9


# ------------------------------------------------------------------------------------------ ROS
@pytest.mark.ros
def test_lsl_node_publishes_what_the_outlet_pushed_sample_for_sample(lsl_env, ros_env, python_exe, tmp_path,
                                                                   node_processes):
    import pylsl

    tag = uuid.uuid4().hex[:8]
    # channels in another order than the graph's, plus an extra trigger channel; EMG in volts
    eeg_labels = list(reversed(EEG_CHANNELS[:16])) + ["TRIG"] + list(reversed(EEG_CHANNELS[16:]))
    # the EMG amplifier names its channels EMG1..EMG5: emg_stream_channels maps them onto the graph's names
    emg_labels = ["EMG4", "EMG1", "EMG5", "EMG2", "EMG3"]
    eeg_out = _outlet(f"eeg-{tag}", "EEG", eeg_labels, 500.0)
    emg_out = _outlet(f"emg-{tag}", "EMG", emg_labels, 4000.0, unit="volts")
    mk_info = pylsl.StreamInfo(f"mk-{tag}", "Markers", 1, 0.0, "string", f"mk-{tag}")
    mk_out = pylsl.StreamOutlet(mk_info)
    n_eeg, n_emg = 1507, 8 * 1507
    rng = np.random.default_rng(7)
    eeg = rng.normal(0, 20, (n_eeg, len(eeg_labels))).astype(np.float32)
    emg = rng.normal(0, 1e-4, (n_emg, 5)).astype(np.float32)
    out = tmp_path / "cap.npz"
    cap = [python_exe, "-m", "bci_tools.capture", "--out", str(out), "--topics", "/eeg/raw", "/emg/raw",
           "--events", "--until-samples", f"/eeg/raw={n_eeg}", f"/emg/raw={n_emg}", "--timeout", "90"]
    env = dict(ros_env, LSLAPICFG=str(lsl_env))
    node_processes.start("capture", cap, env=env)
    node_processes.start("lsl_source", _node(python_exe, f"eeg_stream_name:=eeg-{tag}", f"emg_stream_name:=emg-{tag}",
                                             "emg_stream_channels:=[EMG1,EMG2,EMG3,EMG4,EMG5]",
                                             f"markers_stream_name:=mk-{tag}", "wait_timeout_s:=60.0"), env=env)
    try:
        for o in (eeg_out, emg_out, mk_out):
            assert o.wait_for_consumers(60.0), "the node did not open the LSL streams"
        t0 = pylsl.local_clock()
        wall_minus_lsl = time.time() - pylsl.local_clock()
        mk_out.push_sample(["trial_start participant=4 series=2 lift=3 weight_id=2 surface_id=1"], t0)
        for a in range(0, n_eeg, 7):  # pushed in 7-sample chunks, timestamp = that of the last sample
            b = min(a + 7, n_eeg)
            eeg_out.push_chunk(eeg[a:b], t0 + (b - 1) / 500.0)
            emg_out.push_chunk(emg[8 * a:8 * b], t0 + (8 * b - 1) / 4000.0)
            if a == 1001:
                mk_out.push_sample(["led_on"], t0 + 1000 / 500.0)
        rc_cap = node_processes.wait("capture", 90)
        assert rc_cap == 0, node_processes.text("capture")
    finally:
        codes = node_processes.stop()
    node_out = node_processes.text("lsl_source")
    assert codes["lsl_source"] == 0, node_out
    z = np.load(out)
    cols = [eeg_labels.index(c) for c in EEG_CHANNELS]
    np.testing.assert_array_equal(z["eeg_raw_data"], eeg[:, cols])  # by name, in the graph's order
    emg_cols = [emg_labels.index(f"EMG{i + 1}") for i in range(len(EMG_CHANNELS))]
    np.testing.assert_array_equal(z["emg_raw_data"], emg[:, emg_cols] * np.float32(1e6))  # volts -> uV
    for key in ("eeg_raw", "emg_raw"):
        first, size = z[f"{key}_first_sample"], z[f"{key}_n_samples"]
        assert first[0] == 0 and np.all(first[1:] == first[:-1] + size[:-1]), key
    assert list(z["eeg_raw_channel_names"]) == list(EEG_CHANNELS)
    assert list(z["emg_raw_channel_names"]) == list(EMG_CHANNELS)
    assert str(z["emg_raw_unit"]) == "uV"
    # header stamps: the LSL timestamp of each chunk's first sample, on the wall clock
    want_s = t0 + z["eeg_raw_first_sample"] / 500.0 + wall_minus_lsl
    np.testing.assert_allclose(z["eeg_raw_stamp_ns"] / 1e9, want_s, atol=0.005)
    # markers became trial events at the EEG sample of their timestamp
    assert z["events_event"].tolist() == [0, 1]
    assert z["events_sample_index"].tolist() == [0, 1000]
    assert z["events_participant"][0] == 4 and z["events_lift"][0] == 3 and z["events_weight_id"][0] == 2
    assert "ignored: ['TRIG']" in node_out and "x1e+06 to uV" in node_out


@pytest.mark.ros
def test_lsl_node_refuses_a_stream_that_does_not_fit(lsl_env, ros_env, python_exe, node_processes):
    tag = uuid.uuid4().hex[:8]
    outlets = [_outlet(f"rate-{tag}", "EEG", list(EEG_CHANNELS), 250.0),
               _outlet(f"chan-{tag}", "EEG", [c for c in EEG_CHANNELS if c != "Cz"], 500.0),
               _outlet(f"nolabel-{tag}", "EEG", [""] * 32, 500.0)]
    env = dict(ros_env, LSLAPICFG=str(lsl_env))
    cases = {
        "rate": (["eeg_stream_name:=rate-" + tag], ["nominal rate is 250 Hz", "expected 500 Hz", f"rate-{tag}"]),
        "channel": (["eeg_stream_name:=chan-" + tag], ["channels ['Cz'] are missing", "the stream has 31"]),
        "labels": (["eeg_stream_name:=nolabel-" + tag], ["channel labels", "expected a label for each"]),
        "absent": (["eeg_stream_name:=absent-" + tag, "resolve_timeout_s:=1.0"],
                   [f"no LSL stream with name='absent-{tag}'", "visible streams"]),
    }
    for k, (params, _) in cases.items():
        node_processes.start(k, _node(python_exe, *params), env=env)
    try:
        results = {k: (node_processes.wait(k, 90), node_processes.text(k)) for k in cases}
    finally:
        node_processes.stop()
        del outlets
    for k, (code, out) in results.items():
        assert code == 1, f"{k}: exit {code}\n{out}"
        assert "fatal: LslStreamError" in out, out
        for needle in cases[k][1]:
            assert needle in out, f"{k}: {needle!r} not in:\n{out}"
