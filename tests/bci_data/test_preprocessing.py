"""Causal preprocessing: MNE-designed filters, chunked streaming equals whole-recording processing."""
from __future__ import annotations

import mne
import numpy as np
import pytest
from scipy import signal

from bci_data.preprocessing import (EEGPreprocessor, EMGPreprocessor, FilterSettings, SOSStream,
                                        design_antialias_sos, design_eeg_sos, design_emg_sos, preprocess_arrays)

CHUNK_SIZES = (1, 7, 20, 333)


def _eeg(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    # raw EEG-like: per-channel DC offsets of hundreds of uV, a slow drift, noise, 50 Hz mains
    t = np.arange(n) / 500.0
    x = rng.normal(0, 20, (n, 32)) + rng.uniform(-300, 300, 32)
    x += 30 * np.sin(2 * np.pi * 0.05 * t)[:, None] + 5 * np.sin(2 * np.pi * 50 * t)[:, None]
    return x.astype(np.float32)


def _emg(n=24000, seed=1):
    rng = np.random.default_rng(seed)
    env = 1 + 20 * (np.arange(n) > n // 2)
    return (rng.normal(0, 1, (n, 5)) * env[:, None] * 10 + rng.uniform(-50, 50, 5)).astype(np.float32)


def _stream(proc, x, chunk):
    outs = [proc.process(x[a:a + chunk]) for a in range(0, x.shape[0], chunk)]
    return np.concatenate(outs)


def test_filters_are_the_mne_designs_with_the_documented_band():
    ref = mne.filter.create_filter(None, 500.0, 0.1, 40.0, method="iir", phase="forward", verbose=False,
                                   iir_params=dict(order=4, ftype="butter", output="sos"))["sos"]
    sos = design_eeg_sos()
    np.testing.assert_allclose(sos, ref)
    w, h = signal.sosfreqz(sos, worN=[0.1, 10.0, 40.0, 50.0, 100.0], fs=500.0)
    gain_db = 20 * np.log10(np.abs(h))
    assert abs(gain_db[0] + 3.0) < 0.1 and abs(gain_db[2] + 3.0) < 0.1  # -3 dB at both edges
    assert abs(gain_db[1]) < 0.1  # flat in the pass band
    assert gain_db[3] < -8 and gain_db[4] < -30  # mains (-8.8 dB) and above attenuated
    emg = design_emg_sos()
    _, h = signal.sosfreqz(emg, worN=[20.0, 100.0, 450.0], fs=4000.0)
    np.testing.assert_allclose(20 * np.log10(np.abs(h)), [-3.0, 0.0, -3.0], atol=0.1)
    aa = design_antialias_sos(4000.0, 500.0)
    _, h = signal.sosfreqz(aa, worN=[100.0, 300.0, 1000.0], fs=4000.0)
    g = 20 * np.log10(np.abs(h))
    assert g[0] > -0.1 and g[1] < -40 and g[2] < -80  # what would fold below 250 Hz is removed


@pytest.mark.parametrize("chunk", CHUNK_SIZES)
def test_eeg_streaming_in_chunks_equals_whole_recording(chunk):
    x = _eeg(2000 if chunk == 1 else 6000)
    whole = EEGPreprocessor().process(x)
    streamed = _stream(EEGPreprocessor(), x, chunk)
    assert streamed.dtype == np.float32 and streamed.shape == x.shape
    np.testing.assert_allclose(streamed, whole, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("chunk", CHUNK_SIZES)
def test_emg_streaming_in_chunks_equals_whole_recording(chunk):
    x = _emg(8 * 1000 if chunk == 1 else 8 * 3000)
    whole = EMGPreprocessor().process(x)
    streamed = _stream(EMGPreprocessor(), x, chunk)
    assert whole.shape == (x.shape[0] // 8, 5)
    assert streamed.shape == whole.shape
    np.testing.assert_allclose(streamed, whole, rtol=1e-6, atol=1e-5)


def test_eeg_is_band_passed_and_re_referenced():
    x = _eeg(10000)
    y = EEGPreprocessor().process(x)
    np.testing.assert_allclose(y.mean(axis=1), 0.0, atol=1e-3)  # common average reference
    # DC offsets of hundreds of uV are gone from the first sample on (steady-state start) ...
    assert np.abs(y[:50]).max() < 100.0
    assert np.abs(y[:, :].mean(axis=0)).max() < 2.0
    # ... and the 50 Hz mains is attenuated (5 uV in, a fraction out)
    f, p = signal.welch(y[2000:, 0], fs=500.0, nperseg=1000)
    f_in, p_in = signal.welch(x[2000:, 0] - x[2000:].mean(axis=1), fs=500.0, nperseg=1000)
    k50 = np.argmin(abs(f - 50.0))
    assert p[k50] < 0.25 * p_in[k50]


def test_first_chunk_starts_from_steady_state():
    # a constant input is the filter's steady state: a band-pass gives zero from sample 0 (no step transient)
    x = np.full((500, 32), 123.0, np.float32) + np.arange(32, dtype=np.float32)
    y = EEGPreprocessor(car=False).process(x)
    assert np.abs(y).max() < 1e-3
    f = SOSStream(design_eeg_sos(), 32)
    f.process(x[:10])
    assert f.initialised
    f.reset()
    assert not f.initialised


def test_emg_output_i_is_the_filtered_input_8i():
    x = _emg(8 * 500)
    proc = EMGPreprocessor(rectify=False)
    out = proc.process(x)
    band = SOSStream(design_emg_sos(), 5).process(x)
    full = SOSStream(design_antialias_sos(), 5).process(band)
    np.testing.assert_allclose(out, full[::8].astype(np.float32), rtol=1e-6, atol=1e-5)


def test_emg_rectified_output_is_the_activation_envelope():
    x = _emg(8 * 4000)  # amplitude x21 in the second half
    out = EMGPreprocessor().process(x)  # default: rectified
    assert out.shape == (4000, 5)
    first, second = out[500:1900].mean(), out[2500:].mean()
    assert first > 0 and 15 < second / first < 27


def test_emg_indexed_chunks_follow_absolute_sample_indices():
    x = _emg(8 * 100)
    ref = EMGPreprocessor().process(x)
    proc = EMGPreprocessor()
    # the stream began 8 * 37 + 3 samples before this recording's row 0: outputs at absolute 8i
    first_out, out = proc.process_indexed(x[5:], 8 * 37 + 3 + 5)
    assert first_out == 38  # first absolute index divisible by 8 at or after 8*37+8 = 304
    assert out.shape[0] == len(range(304 - (8 * 37 + 8), 795, 8))
    with pytest.raises(ValueError, match="expected 1099"):
        proc.process_indexed(x[:10], 0)  # not contiguous with the previous chunk
    assert ref.shape == (100, 5)


def test_nan_rows_are_skipped_with_state_held():
    x = _eeg(1500)
    bad = x.copy()
    bad[700:705, 3] = np.nan
    y = EEGPreprocessor().process(bad)
    assert np.isnan(y[700:705]).all() and np.isfinite(np.delete(y, range(700, 705), axis=0)).all()
    # the finite rows equal filtering the recording with the bad rows removed
    ref = EEGPreprocessor().process(np.delete(bad, range(700, 705), axis=0))
    np.testing.assert_allclose(np.delete(y, range(700, 705), axis=0), ref, atol=1e-5)
    # streaming gives the same with NaN rows split across chunks
    np.testing.assert_allclose(_stream(EEGPreprocessor(), bad, 7), y, atol=1e-5)
    e = _emg(8 * 300)
    e[1001, 2] = np.nan
    out = EMGPreprocessor().process(e)
    nan_rows = np.flatnonzero(np.isnan(out).any(axis=1))
    assert nan_rows.tolist() == [126]  # inputs 1001..1008 feed output 126 (input 1008)
    np.testing.assert_array_equal(np.isnan(_stream(EMGPreprocessor(), e, 20)), np.isnan(out))


def test_preprocess_arrays_aligns_emg_rows_with_eeg():
    eeg, emg = preprocess_arrays(_eeg(1000), 500.0, _emg(8 * 1000 - 9), 4000.0)
    assert eeg.shape == (1000, 32) and emg.shape == (1000, 5)
    assert np.isfinite(emg[:-1]).all() and np.isnan(emg[-1]).all()  # EMG input 7992 (for row 999) is missing
    eeg2, none = preprocess_arrays(_eeg(1000), 500.0, None)
    assert none is None
    np.testing.assert_array_equal(eeg, eeg2)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="expected \\(n_samples, 32\\)"):
        EEGPreprocessor().process(np.zeros((10, 31)))
    with pytest.raises(ValueError, match="fs_in_hz / fs_out_hz must be a positive integer"):
        EMGPreprocessor(fs_in_hz=4000.0, fs_out_hz=300.0)
    with pytest.raises(ValueError, match="EEG band"):
        design_eeg_sos(500.0, 40.0, 0.1)
    with pytest.raises(ValueError, match="fs_hz must be a positive"):
        EEGPreprocessor(fs_hz=-1)
    assert FilterSettings.from_dict(FilterSettings(emg_rectify=False).to_dict()).emg_rectify is False
