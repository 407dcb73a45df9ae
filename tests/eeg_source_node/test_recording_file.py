"""A lab's own recording (XDF, EDF) read as the replay plays it, and the files it refuses (ROS-free)."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from bci_data.dataset import EEG_CHANNELS, EEG_RATE_HZ, EMG_CHANNELS, EMG_RATE_HZ
from eeg_source_node.recording_file import RecordingError, load_channel_map, read_recording_file
from eeg_source_node.replay_plan import ReplayPlan
from tests.eeg_source_node.lab_recordings import write_channel_map, write_lab_edf, write_lab_xdf

SECONDS = 3.0
EXPECT = dict(eeg_channels=EEG_CHANNELS, eeg_rate_hz=EEG_RATE_HZ, emg_channels=EMG_CHANNELS, emg_rate_hz=EMG_RATE_HZ)


def test_xdf_plays_its_eeg_and_markers_as_the_replay_streams(tmp_path):
    path, events, eeg = write_lab_xdf(tmp_path / "s.xdf", SECONDS)
    rec = read_recording_file(path, load_channel_map(write_channel_map(tmp_path / "m.yaml", xdf=True)), **EXPECT)
    assert rec.n_samples == int(SECONDS * EEG_RATE_HZ)
    np.testing.assert_array_equal(rec.eeg_uv, eeg.astype(np.float32))  # microvolts in the file: as they are
    assert [(e.sample_index, e.name) for e in rec.events] == events and events  # the lab's texts mapped
    assert {e.participant for e in rec.events} == {3} and {e.lift for e in rec.events} == {1}
    plan = ReplayPlan(rec, 10)
    # no kinematics, sensors or EMG in the file: only the EEG is played (and the events)
    assert sorted(plan.streams) == ["eeg"]
    steps = list(plan.iter_steps())
    assert sum(s.eeg_n_samples for s in steps) == rec.n_samples and len(steps) == rec.n_samples // 10
    assert [e.name for s in steps for e in s.events] == [name for _, name in events]


def test_edf_through_mne_scaled_from_volts_with_its_annotations(tmp_path):
    path, events, eeg = write_lab_edf(tmp_path / "s.edf", SECONDS)
    rec = read_recording_file(path, load_channel_map(write_channel_map(tmp_path / "m.yaml", prefix="EEG ")),
                              **EXPECT)
    # EDF stores 16-bit integers over each channel's range (here about +-150 uV: steps of 0.005 uV)
    assert np.abs(rec.eeg_uv - eeg).max() < 0.01 and np.abs(eeg).max() > 50
    assert [(e.sample_index, e.name) for e in rec.events] == events


def test_a_missing_channel_is_named_with_what_was_expected(tmp_path):
    path, _, _ = write_lab_xdf(tmp_path / "s.xdf", SECONDS, drop_channel="Cz")
    with pytest.raises(RecordingError, match=r"EEG: 1 of the decoder's 32 inputs are not in the file: 'Cz'") as e:
        read_recording_file(path, load_channel_map(write_channel_map(tmp_path / "m.yaml", xdf=True)), **EXPECT)
    assert "expected the file's channels" in str(e.value) and "s.xdf" in str(e.value)


def test_a_rate_other_than_the_checkpoints_is_refused(tmp_path):
    path, _, _ = write_lab_xdf(tmp_path / "s.xdf", SECONDS, rate_hz=250.0)
    with pytest.raises(RecordingError, match=r"EEG sampled at 250 Hz; expected 500 Hz, the decoder's checkpoint"):
        read_recording_file(path, load_channel_map(write_channel_map(tmp_path / "m.yaml", xdf=True)), **EXPECT)


def test_an_eeg_emg_decoder_refuses_a_file_without_emg(tmp_path):
    path, _, _ = write_lab_xdf(tmp_path / "s.xdf", SECONDS)
    with pytest.raises(RecordingError, match=r"no EMG stream; expected 5 EMG channels at 4000 Hz"):
        read_recording_file(path, load_channel_map(write_channel_map(tmp_path / "m.yaml", xdf=True)),
                            need_emg=True, **EXPECT)


@pytest.mark.parametrize("suffix", [".xdf", ".edf"])
def test_a_truncated_file_is_refused(tmp_path, suffix):
    write = write_lab_xdf if suffix == ".xdf" else write_lab_edf
    path, _, _ = write(tmp_path / f"s{suffix}", SECONDS)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    cmap = load_channel_map(write_channel_map(tmp_path / "m.yaml", xdf=suffix == ".xdf",
                                              prefix="" if suffix == ".xdf" else "EEG "))
    with pytest.raises(RecordingError, match=r"cannot be read|truncated"):
        read_recording_file(path, cmap, **EXPECT)


def test_a_channel_map_with_an_unknown_event_name_is_refused(tmp_path):
    bad = tmp_path / "m.yaml"
    bad.write_text(yaml.safe_dump({"events": {"S 1": "lift_off"}}))
    with pytest.raises(RecordingError, match=r"events: \{'S 1': 'lift_off'\}; expected .*led_on"):
        load_channel_map(bad)
