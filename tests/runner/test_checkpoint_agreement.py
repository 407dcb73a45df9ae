"""Checkpoints that disagree with the run are refused from their metadata, before anything is prepared
(pipeline.agreement): the decoder's EMG against --emg/--eeg-only, the copilot's decoder, and the
channels and rate either was trained on against what the source delivers."""
from __future__ import annotations

import copy
import json

import pytest

from bci_data.dataset import EEG_CHANNELS
from pipeline.agreement import CheckpointDisagreement, check_agreement

NODES = ["source", "decoder", "copilot"]


def _cfg(dec="", cop="", use_emg=False, kind="replay"):
    return {"decoder": {"checkpoint": str(dec), "use_emg": use_emg},
            "copilot": {"checkpoint": str(cop), "enabled": True}, "source": {"kind": kind}}


@pytest.fixture
def checkpoints(tmp_path):
    """A decoder's and its copilot's metadata, as the training writes them (the weights are not read)."""
    dec = {"model_id": "cnn-1", "uses_emg": False, "eeg_channels": list(EEG_CHANNELS), "eeg_rate_hz": 500.0}
    cop = {"decoder_id": "cnn-1", "decoder_uses_emg": False, "uses_emg": False,
           "eeg_channels": list(EEG_CHANNELS), "eeg_rate_hz": 500.0}

    def write(name, meta):
        (tmp_path / f"{name}.json").write_text(json.dumps(meta))
        return tmp_path / f"{name}.pt"

    return write, dec, cop


def test_checkpoints_that_agree_pass(checkpoints):
    write, dec, cop = checkpoints
    d, c = write("d", dec), write("c", cop)
    assert check_agreement(_cfg(d, c), NODES) is None
    assert check_agreement(_cfg(d, c, kind="lsl"), NODES) is None
    # the same files were read: one field of the copilot's changed, the same call refuses
    write("c", dict(cop, decoder_id="other"))
    with pytest.raises(CheckpointDisagreement, match="belongs to decoder other"):
        check_agreement(_cfg(d, c), NODES)


def test_each_disagreement_is_refused_naming_both_sides(checkpoints):
    write, dec, cop = checkpoints
    d, c = write("d", dec), write("c", cop)
    with pytest.raises(CheckpointDisagreement, match=r"is EEG-only, but the run asks for --emg"):
        check_agreement(_cfg(d, c, use_emg=True), NODES)
    emg = dict(dec, uses_emg=True)
    with pytest.raises(CheckpointDisagreement, match=r"fuses EEG and EMG, but the run asks for --eeg-only"):
        check_agreement(_cfg(write("e", emg), ""), NODES)
    with pytest.raises(CheckpointDisagreement, match=r"belongs to decoder other, but decoder.checkpoint .* is "
                                                     r"decoder cnn-1"):
        check_agreement(_cfg(d, write("c2", dict(cop, decoder_id="other"))), NODES)
    with pytest.raises(CheckpointDisagreement, match=r"EEG at 250 Hz, but the source delivers 500 Hz"):
        check_agreement(_cfg(write("d3", dict(dec, eeg_rate_hz=250.0)), ""), NODES)
    swapped = copy.copy(list(EEG_CHANNELS))
    swapped[0], swapped[1] = swapped[1], swapped[0]
    with pytest.raises(CheckpointDisagreement, match=r"#0 'Fp2' vs 'Fp1'"):
        check_agreement(_cfg("", write("c4", dict(cop, eeg_channels=swapped))), NODES)
