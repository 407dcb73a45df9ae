"""The ingestion shared by the decoder and the copilot: filtered rows by absolute sample, one gap/restart
policy, one set of counters, refused frames that change nothing. Milliseconds each."""
from __future__ import annotations

import numpy as np
import pytest

from bci_data.ingest import (CONTIGUOUS, GAP, RESTART, START, FrameRejected, SampleBuffer, StreamIngest,
                             stream_mismatches)
from bci_data.preprocessing import FilterSettings, preprocess_arrays

EEG = tuple(f"E{i}" for i in range(4))
EMG = ("M0", "M1")


def _signal(n, seed=0, channels=4):
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 10, (n, channels)) + rng.uniform(-50, 50, channels)).astype(np.float32)


def _ingest(**kw):
    return StreamIngest(EEG, 500.0, FilterSettings(), **kw)


def test_chunked_ingestion_equals_filtering_the_whole_recording():
    eeg, emg = _signal(900), _signal(8 * 900, 1, channels=2)
    ref_eeg, ref_emg = preprocess_arrays(eeg, 500.0, emg, 4000.0, FilterSettings())
    for eeg_chunk, emg_chunk in ((10, 80), (7, 13), (900, 7200)):
        ing = _ingest(emg_channels=EMG, emg_rate_hz=4000.0)
        for a in range(0, 900, eeg_chunk):
            ing.push_eeg(eeg[a:a + eeg_chunk], 1000 + a)
        for a in range(0, 7200, emg_chunk):
            ing.push_emg(emg[a:a + emg_chunk], 8000 + a)
        assert ing.end == 1900 and ing.segment_start == 1000
        x, xe = ing.window(1000, 1899)
        np.testing.assert_allclose(x, ref_eeg, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(xe, ref_emg, rtol=1e-5, atol=1e-4)
        assert ing.counters.eeg_samples == 900 and ing.counters.emg_samples == 7200


def test_a_jump_forward_is_a_gap_a_jump_back_a_restart_and_each_resets_its_stream():
    eeg = _signal(400)
    ing = _ingest()
    assert ing.push_eeg(eeg[:100], 0) == START
    assert ing.push_eeg(eeg[100:200], 100) == CONTIGUOUS
    assert ing.push_eeg(eeg[250:300], 250) == GAP  # 50 samples never came
    c = ing.counters
    assert (c.eeg_gaps, c.eeg_samples_missing, c.stream_restarts) == (1, 50, 0)
    assert ing.segment_start == 250 and ing.eeg_buffer.start == 250  # nothing before the gap is kept
    assert ing.window(150, 260) is None  # no window across the gap
    # after the gap: exactly a fresh stream (filter state reset)
    fresh = _ingest()
    fresh.push_eeg(eeg[250:300], 250)
    np.testing.assert_array_equal(ing.window(250, 299)[0], fresh.window(250, 299)[0])
    assert ing.push_eeg(eeg[:40], 0) == RESTART  # the source started over
    assert (c.eeg_gaps, c.stream_restarts) == (1, 1)
    assert ing.segment_start == 0 and ing.end == 40
    np.testing.assert_array_equal(ing.window(0, 39)[0], _fresh_rows(eeg[:40]))


def _fresh_rows(rows):
    ing = _ingest()
    ing.push_eeg(rows, 0)
    return ing.window(0, rows.shape[0] - 1)[0]


def test_emg_gap_resets_only_the_emg_and_windows_wait_for_both_streams():
    eeg, emg = _signal(300), _signal(2400, 1, channels=2)
    ing = _ingest(emg_channels=EMG, emg_rate_hz=4000.0)
    ing.push_eeg(eeg, 0)
    assert ing.end == 0  # no EMG yet: nothing is complete
    ing.push_emg(emg[:800], 0)
    assert ing.end == 100
    assert ing.push_emg(emg[1600:], 1600) == GAP
    assert ing.counters.emg_gaps == 1 and ing.counters.emg_samples_missing == 800 and ing.counters.eeg_gaps == 0
    assert ing.segment_start == 200 and ing.window(150, 250) is None and ing.window(200, 299) is not None


def test_a_restart_of_one_stream_starts_the_other_afresh_and_counts_once():
    """A source that starts over sends EEG and EMG from sample 0 again, in whichever order they arrive:
    the rows of the stream that ended must not stand in for the new one (nor block its windows)."""
    eeg, emg = _signal(1000), _signal(8000, 1, channels=2)
    ing = _ingest(emg_channels=EMG, emg_rate_hz=4000.0)
    ing.push_eeg(eeg, 0)
    ing.push_emg(emg, 0)
    assert ing.end == 1000
    assert ing.push_eeg(eeg[:500], 0) == RESTART  # EEG of the new stream first, a large chunk
    assert ing.end == 0 and ing.emg_buffer.end <= 500  # no old EMG row stands beside the new EEG
    assert ing.push_eeg(eeg[500:], 500) == CONTIGUOUS
    assert ing.push_emg(emg[:4000], 0) == START  # the EMG's new segment, not a second restart
    assert ing.counters.stream_restarts == 1 and ing.counters.emg_gaps == 0
    assert ing.segment_start == 0 and ing.buffered_start == 0 and ing.end == 500
    fresh = _ingest(emg_channels=EMG, emg_rate_hz=4000.0)
    fresh.push_eeg(eeg, 0)
    fresh.push_emg(emg[:4000], 0)
    for a, b in zip(ing.window(0, 499), fresh.window(0, 499)):
        np.testing.assert_array_equal(a, b)


def test_nan_samples_come_out_as_nan_rows_and_do_not_spoil_the_filter():
    eeg = _signal(300)
    eeg[100, 2] = np.nan
    ing = _ingest()
    for a in range(0, 300, 10):
        ing.push_eeg(eeg[a:a + 10], a)
    x, _ = ing.window(0, 299)
    assert np.isnan(x[100]).all() and np.isfinite(np.delete(x, 100, axis=0)).all()


def test_frames_that_do_not_fit_are_refused_counted_and_change_nothing():
    eeg = _signal(200)
    ing = _ingest(owner="decoder X")
    ing.push_eeg(eeg[:100], 0)
    with pytest.raises(FrameRejected, match="decoder X does not fit the EEG stream: EEG channel count: stream has 3, "
                                            "checkpoint expects 4"):
        ing.push_eeg(eeg[100:110, :3], 100, channel_names=EEG[:3], rate_hz=500.0)
    with pytest.raises(FrameRejected, match="EEG sampling rate: stream has 512.0 Hz, checkpoint expects 500.0 Hz"):
        ing.push_eeg(eeg[100:110], 100, channel_names=EEG, rate_hz=512.0)
    with pytest.raises(FrameRejected, match="#1: stream 'X' vs checkpoint 'E1'"):
        ing.push_eeg(eeg[100:110], 100, channel_names=("E0", "X", "E2", "E3"))
    with pytest.raises(FrameRejected, match="EEG unit: stream has 'mV', checkpoint expects 'uV'"):
        ing.push_eeg(eeg[100:110], 100, unit="mV")
    with pytest.raises(FrameRejected, match=r"EEG chunk has shape \(10, 2\), expected \(n_samples, 4\)"):
        ing.push_eeg(eeg[100:110, :2], 100)
    with pytest.raises(FrameRejected, match="first_sample must be an integer >= 0, got -5"):
        ing.push_eeg(eeg[100:110], -5)
    with pytest.raises(FrameRejected, match="decoder X is EEG-only: it takes no EMG stream"):
        ing.push_emg(np.zeros((8, 2), np.float32), 0)
    c = ing.counters
    assert c.rejected_frames == 7 and "EEG-only" in c.last_rejection and c.eeg_frames == 1
    assert ing.push_eeg(eeg[100:], 100) == CONTIGUOUS  # the refused frames left no trace
    np.testing.assert_array_equal(ing.window(0, 199)[0], _fresh_rows(eeg))


def test_consumer_error_class_and_reset():
    class Mismatch(ValueError):
        pass

    ing = _ingest(mismatch_error=Mismatch, expected_by="copilot")
    with pytest.raises(Mismatch, match="copilot expects 4"):
        ing.push_eeg(_signal(10)[:, :3], 0, channel_names=EEG[:3])
    ing.push_eeg(_signal(10), 500)
    ing.reset()
    assert ing.push_eeg(_signal(10), 0) == START and ing.counters.stream_restarts == 0  # reset counts nothing


def test_sample_buffer_is_indexed_by_absolute_sample_and_bounded():
    buf = SampleBuffer(2, max_rows=5)
    buf.append(100, np.arange(8, dtype=np.float32).reshape(4, 2))
    buf.append(104, np.arange(8, 12, dtype=np.float32).reshape(2, 2))
    assert (buf.start, buf.end, len(buf)) == (101, 106, 5)
    np.testing.assert_array_equal(buf.get(104, 105), [[8, 9], [10, 11]])
    assert buf.get(100, 102) is None and buf.get(105, 106) is None
    with pytest.raises(ValueError, match="appended at sample 110, the buffer ends at 106"):
        buf.append(110, np.zeros((1, 2), np.float32))
    buf.trim_before(104)
    assert buf.start == 104 and len(buf) == 2


def test_mismatch_phrases_name_what_differs():
    assert stream_mismatches("EEG", EEG, EEG, 500.0, 500.0) == []
    got = stream_mismatches("EMG", EMG, EMG, float("nan"), 4000.0, expected_by="copilot")
    assert got == ["EMG sampling rate: stream has nan Hz, copilot expects 4000.0 Hz"]


def test_sample_buffer_appends_in_time_proportional_to_the_chunk_and_keeps_returned_rows():
    # a minute of 32-channel EEG held, chunks of 10 rows: appending must not copy what is held each time
    buf = SampleBuffer(32, max_rows=30_000)
    chunk = np.ones((10, 32), np.float32)
    held_views = []
    copies = 0
    for k in range(6000):  # 60 000 rows: the buffer fills, then drops its oldest rows
        block = buf._block
        buf.append(10 * k, chunk * k)
        copies += buf._block is not block
        if k % 997 == 0:
            held_views.append((10 * k, buf.get(10 * k, 10 * k + 9)))
    assert (buf.start, buf.end, len(buf)) == (30_000, 60_000, 30_000)
    assert copies <= 4  # the rows move to a new block once per max_rows rows appended, not per chunk
    for first, view in held_views:  # what get() returned was never written over
        assert np.all(view == first // 10) and not view.flags.writeable
    np.testing.assert_array_equal(buf.get(59_990, 59_999), chunk * 5999)
    # a chunk longer than the buffer keeps its newest rows
    buf.append(60_000, np.arange(2 * 30_001 * 32, dtype=np.float32).reshape(-1, 32)[:30_001])
    assert (buf.start, buf.end, len(buf)) == (60_001, 90_001, 30_000)


def test_sample_buffer_memory_stays_flat_over_many_blocks():
    # two minutes of 32-channel EEG held, as the copilot at 1x: a new 15 MB block every two minutes of
    # signal; an hour of it must leave the process's memory where the first blocks left it (from the
    # heap, glibc's allocator kept some 30 MB more after 20 minutes)
    import subprocess
    import sys
    import textwrap
    code = textwrap.dedent("""
        import numpy as np
        from bci_data.ingest import SampleBuffer
        def rss():
            return int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20
        buf, chunk, s, marks = SampleBuffer(32, max_rows=60_000), np.ones((10, 32), np.float32), 0, []
        for minute in range(60):
            for _ in range(3000):
                buf.append(s, chunk)
                s += 10
            marks.append(rss())
        print(sum(marks[:10]) / 10, sum(marks[-10:]) / 10)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    early, late = map(float, out.stdout.split())
    # the soak's measure: the mean over the first ten minutes against the last ten's (one block is 15 MB)
    assert late - early < 6.0, f"RSS grew from {early:.1f} MiB (first 10 minutes) to {late:.1f} MiB (last 10)"
