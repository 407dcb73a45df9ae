"""The streaming decoder (the node's code path, ROS-free): same windows and values as offline batch
decoding, whatever the chunking; gaps, NaN windows and frames that do not fit are counted."""
from __future__ import annotations

import numpy as np
import pytest

from bci_learning.checkpoint import CheckpointMismatch
from bci_data.preprocessing import FilterSettings, preprocess_arrays
from decoder_node.online_decoder import StreamingDecoder, decode_offline
from bci_data.windows import make_windows

from decoder_testlib import EEG_NAMES, EMG_NAMES


def _recording(n=2600, seed=0):
    rng = np.random.default_rng(seed)
    eeg = (rng.normal(0, 15, (n, 32)) + rng.uniform(-200, 200, 32)).astype(np.float32)
    emg = (rng.normal(0, 30, (8 * n, 5)) * (1 + (np.arange(8 * n) % 4000 > 2000))[:, None]).astype(np.float32)
    return eeg, emg


def _batch_reference(decoder, eeg, emg, step=None):
    """Offline batch path: whole-recording preprocessing, make_windows, one predict."""
    settings = FilterSettings.from_dict(decoder.meta["filters"]["settings"])
    e, m = preprocess_arrays(eeg, 500.0, emg if decoder.uses_emg else None, 4000.0, settings)
    ws = make_windows(e, None, window=decoder.window, step=step or decoder.step, emg=m, require_target=False)
    return ws.last_sample, decoder.predict_m(ws.eeg, ws.emg)


@pytest.mark.parametrize("use_emg", [False, True])
def test_streaming_equals_batch_decoding(make_decoder, use_emg):
    dec = make_decoder(use_emg=use_emg)
    eeg, emg = _recording()
    last_ref, y_ref = _batch_reference(dec, eeg, emg)
    out = decode_offline(dec, eeg, emg if use_emg else None, eeg_chunk=10)
    np.testing.assert_array_equal(out.last_sample, last_ref)
    assert len(last_ref) == (2600 - 249 + 49) // 50
    np.testing.assert_allclose(out.y_m, y_ref, rtol=1e-5, atol=1e-6)
    # stamps: time of the window's last sample + 200 ms
    np.testing.assert_array_equal(out.stamp_ns, (out.last_sample * 2_000_000) + 200_000_000)
    for chunk, emg_chunk in ((7, 13), (333, 2000)):
        other = decode_offline(dec, eeg, emg if use_emg else None, eeg_chunk=chunk, emg_chunk=emg_chunk)
        np.testing.assert_array_equal(other.last_sample, out.last_sample)
        np.testing.assert_allclose(other.y_m, out.y_m, rtol=1e-5, atol=1e-6)


def test_step_parameter_and_stream_offset(make_decoder):
    dec = make_decoder()
    eeg, _ = _recording(1200)
    out = decode_offline(dec, eeg, step=25, first_sample=10_000)
    assert ((out.last_sample + 1) % 25 == 0).all() and out.last_sample[0] == 10_000 + 249
    assert np.all(np.diff(out.last_sample) == 25)


def test_emg_arriving_late_delays_windows_but_loses_none(make_decoder):
    dec = make_decoder(use_emg=True)
    eeg, emg = _recording(1500)
    ref = decode_offline(dec, eeg, emg)
    sd = StreamingDecoder(dec)
    jobs = []
    for a in range(0, 1500, 10):  # all EEG first: nothing can be decoded without its EMG
        jobs += sd.push_eeg(eeg[a:a + 10], a, stamp_ns=a * 2_000_000, source_wall_ns=0)
    assert jobs == []
    for a in range(0, 12000, 80):
        jobs += sd.push_emg(emg[a:a + 80], a)
    est = sd.infer(jobs)
    np.testing.assert_array_equal([e.job.last_sample for e in est], ref.last_sample)
    np.testing.assert_allclose(np.array([e.y_m for e in est]), ref.y_m, rtol=1e-5, atol=1e-6)


def test_a_restarted_source_loses_no_window_whichever_stream_comes_back_first(make_decoder):
    """The replay restarted (a second run, a source restarted mid-run): its first large EEG chunks may
    arrive before its EMG; every window of the new stream is decoded, as from a fresh decoder."""
    dec = make_decoder(use_emg=True)
    eeg, emg = _recording(1500)
    ref = decode_offline(dec, eeg, emg)
    sd = StreamingDecoder(dec)
    for a in range(0, 1500, 500):
        sd.push_eeg(eeg[a:a + 500], a, stamp_ns=a * 2_000_000, source_wall_ns=0)
        sd.push_emg(emg[8 * a:8 * a + 4000], 8 * a)
    jobs = []
    for a in (0, 500):  # the new stream: two EEG chunks before its first EMG chunk
        jobs += sd.push_eeg(eeg[a:a + 500], a, stamp_ns=a * 2_000_000, source_wall_ns=0)
    for a in range(0, 12000, 4000):
        jobs += sd.push_emg(emg[a:a + 4000], a)
    jobs += sd.push_eeg(eeg[1000:], 1000, stamp_ns=2_000_000_000, source_wall_ns=0)
    est = sd.infer(jobs)
    np.testing.assert_array_equal([e.job.last_sample for e in est], ref.last_sample)
    np.testing.assert_allclose(np.array([e.y_m for e in est]), ref.y_m, rtol=1e-5, atol=1e-6)
    assert sd.counters.stream_restarts == 1 and sd.counters.windows_dropped_overflow == 0


def test_gap_resets_state_and_is_counted(make_decoder):
    dec = make_decoder()
    eeg, _ = _recording(3000)
    sd = StreamingDecoder(dec)
    jobs = []
    for a in range(0, 3000, 10):
        if 1000 <= a < 1100:
            continue  # 100 samples never arrive
        jobs += sd.push_eeg(eeg[a:a + 10], a, stamp_ns=a * 2_000_000, source_wall_ns=a)
    est = sd.infer(jobs)
    assert sd.counters.eeg_gaps == 1 and sd.counters.eeg_samples_missing == 100
    last = np.array([e.job.last_sample for e in est])
    assert not ((last >= 1000) & (last - 249 < 1100)).any()  # no window spans the gap
    # after the gap: exactly a fresh stream starting at sample 1100
    after = decode_offline(dec, eeg[1100:], first_sample=1100)
    sel = last >= 1100
    np.testing.assert_array_equal(last[sel], after.last_sample)
    np.testing.assert_allclose(np.array([e.y_m for e in est])[sel], after.y_m, rtol=1e-5, atol=1e-6)
    # before it: the uninterrupted stream's windows
    ref = decode_offline(dec, eeg[:1000])
    np.testing.assert_allclose(np.array([e.y_m for e in est])[last < 1000], ref.y_m, rtol=1e-5, atol=1e-6)
    # the source wall time is the one of the chunk holding the window's last sample
    assert all(e.job.source_wall_ns == (e.job.last_sample // 10) * 10 for e in est)


def test_nan_windows_are_skipped_and_counted(make_decoder):
    dec = make_decoder()
    eeg, _ = _recording(2000)
    eeg[1000, 7] = np.nan  # in the 5 windows ending 1049 .. 1249
    out = decode_offline(dec, eeg)
    assert out.counters.windows_nan_skipped == 5
    assert not set(out.last_sample.tolist()) & {1049, 1099, 1149, 1199, 1249}
    last_ref, y_ref = _batch_reference(dec, eeg, None)  # same rule offline: NaN windows left out
    np.testing.assert_array_equal(out.last_sample, last_ref)
    np.testing.assert_allclose(out.y_m, y_ref, rtol=1e-5, atol=1e-6)
    assert np.isfinite(out.y_m).all()


def test_frames_that_do_not_fit_are_refused_with_the_reason(make_decoder):
    dec = make_decoder(use_emg=True)
    eeg, emg = _recording(600)
    sd = StreamingDecoder(dec)
    with pytest.raises(CheckpointMismatch, match="EEG channel count: stream has 31, checkpoint expects 32"):
        sd.push_eeg(eeg[:10, :31], 0, stamp_ns=0, source_wall_ns=0, channel_names=EEG_NAMES[:31], fs_hz=500.0)
    with pytest.raises(CheckpointMismatch, match="EEG sampling rate: stream has 512.0 Hz, checkpoint expects 500.0 Hz"):
        sd.push_eeg(eeg[:10], 0, stamp_ns=0, source_wall_ns=0, channel_names=EEG_NAMES, fs_hz=512.0)
    with pytest.raises(CheckpointMismatch, match="EMG channel count: stream has 4"):
        sd.push_emg(emg[:80, :4], 0, channel_names=EMG_NAMES[:4], fs_hz=4000.0)
    with pytest.raises(ValueError, match="EEG chunk has shape \\(10, 30\\), expected \\(n_samples, 32\\)"):
        sd.push_eeg(eeg[:10, :30], 0, stamp_ns=0, source_wall_ns=0)
    with pytest.raises(CheckpointMismatch, match="EEG unit: stream has 'mV', checkpoint expects 'uV'"):
        sd.push_eeg(eeg[:10], 0, stamp_ns=0, source_wall_ns=0, unit="mV")
    assert sd.counters.rejected_frames == 5 and "EEG unit" in sd.counters.last_rejection
    # refused frames changed nothing: the stream decodes as if they had never come
    jobs = []
    for a in range(0, 600, 10):
        jobs += sd.push_eeg(eeg[a:a + 10], a, stamp_ns=a * 2_000_000, source_wall_ns=0, channel_names=EEG_NAMES,
                            fs_hz=500.0)
        jobs += sd.push_emg(emg[8 * a:8 * a + 80], 8 * a, channel_names=EMG_NAMES, fs_hz=4000.0)
    ref = decode_offline(dec, eeg, emg)
    np.testing.assert_allclose(np.array([e.y_m for e in sd.infer(jobs)]), ref.y_m, rtol=1e-5, atol=1e-6)
    eeg_only = StreamingDecoder(make_decoder())
    with pytest.raises(CheckpointMismatch, match="is EEG-only: it takes no EMG stream"):
        eeg_only.push_emg(emg[:80], 0)


def test_a_stream_waiting_for_the_other_is_bounded(make_decoder):
    dec = make_decoder(use_emg=True)
    sd = StreamingDecoder(dec, max_buffer_s=2.0)
    eeg, emg = _recording(3000)
    for a in range(0, 3000, 10):  # 6 s of EEG, no EMG at all
        sd.push_eeg(eeg[a:a + 10], a, stamp_ns=0, source_wall_ns=0)
    assert len(sd.ingest.eeg_buffer) <= 2.0 * 500 + 250 + 10
    assert sd.counters.windows_dropped_overflow > 0


def test_reset_starts_afresh_without_counting_a_gap(make_decoder):
    dec = make_decoder()
    eeg, _ = _recording(1200)
    sd = StreamingDecoder(dec)
    for a in range(0, 600, 10):
        sd.push_eeg(eeg[a:a + 10], 5000 + a, stamp_ns=0, source_wall_ns=0)
    sd.reset()
    jobs = []
    for a in range(0, 1200, 10):
        jobs += sd.push_eeg(eeg[a:a + 10], a, stamp_ns=a * 2_000_000, source_wall_ns=0)
    ref = decode_offline(dec, eeg)
    np.testing.assert_allclose(np.array([e.y_m for e in sd.infer(jobs)]), ref.y_m, rtol=1e-5, atol=1e-6)
    assert sd.counters.eeg_gaps == 0
