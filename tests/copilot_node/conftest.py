"""A small decoder and its copilot, trained once per session on the stand-in (participant 1, series 1-2)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

#: Split of the 68 stand-in lifts: 14 validation, 14 test, 40 training (fewer validation and test
#: lifts make the retained fraction on test swing by several percent from one split to another).
N_VAL = N_TEST = 14


@dataclass
class Bundle:
    lifts: list
    by_key: dict
    decoder: object
    decoder_path: Path
    copilot: object
    copilot_path: Path
    report: dict
    split: object
    root: Path
    settings: object


@pytest.fixture(scope="session")
def copilot_standin(tmp_path_factory) -> Path:
    """Stand-in participant 1, series 1 and 2 (68 lifts)."""
    from bci_data.standin import generate_dataset

    root = tmp_path_factory.mktemp("copilot_standin")
    generate_dataset(root, participants=[1], series=[1, 2], seed=1234, with_hs=False)
    return root


@pytest.fixture(scope="session")
def bundle(copilot_standin, tmp_path_factory) -> Bundle:
    """An EEG+EMG ridge decoder (closed form, seconds; EMG envelopes, which carry the stand-in's
    movement clearly) and its copilot, with a short training of the copilot's networks."""
    import torch

    torch.set_num_threads(1)
    from copilot_node.copilot_checkpoint import load_copilot, save_copilot
    from copilot_node.copilot_lifts import load_copilot_lifts
    from copilot_node.training import CopilotTrainConfig, train_copilot
    from bci_learning.checkpoint import load_decoder
    from bci_data.split import Split
    from bci_data.preprocessing import FilterSettings, filter_description
    from bci_learning.training import TrainConfig, train_decoder

    settings = FilterSettings(emg_rectify=True)
    lifts = load_copilot_lifts(copilot_standin, [1], use_emg=True, settings=settings, progress=False)
    decoder, _ = train_decoder([l.record for l in lifts],
                               TrainConfig(model="ridge", use_emg=True, n_val=N_VAL, n_test=N_TEST), progress=False,
                               filters=filter_description(settings, 500.0, 4000.0))
    d = tmp_path_factory.mktemp("copilot")
    dec_path = decoder.save(d / "decoder.pt")
    decoder = load_decoder(dec_path)
    # the recorded grasp drives the machine (sensor mode 'recorded'): both machine modes are calibrated
    cfg = CopilotTrainConfig(sensor_mode="recorded", n_folds=2, label_max_epochs=3, label_patience=3,
                             critic_max_epochs=12, critic_patience=4)
    copilot, report = train_copilot(lifts, decoder, cfg, progress=False)
    cop_path = save_copilot(d / "copilot.pt", copilot)
    return Bundle(lifts, {l.key: l for l in lifts}, decoder, dec_path, load_copilot(cop_path), cop_path, report,
                  Split.from_dict(decoder.meta["training"]["split"]), Path(copilot_standin), settings)


@pytest.fixture(scope="session")
def copilot_none(bundle, tmp_path_factory):
    """The bundle's decoder with a copilot of sensor mode 'none' (EEG+EMG label model reused from the
    bundle's copilot: the critic and the calibration are what differ), and its training report."""
    import torch

    torch.set_num_threads(1)
    from copilot_node.copilot_checkpoint import load_copilot, save_copilot
    from copilot_node.training import CopilotTrainConfig, train_copilot

    cfg = CopilotTrainConfig(sensor_mode="none", critic_data="validation", critic_max_epochs=8, critic_patience=3)
    copilot, report = train_copilot(bundle.lifts, bundle.decoder, cfg, progress=False, label_from=bundle.copilot)
    path = save_copilot(tmp_path_factory.mktemp("copilot_none") / "copilot_none.pt", copilot)
    return load_copilot(path), path, report
