"""Synthetic stand-in for the WAY-EEG-GAL dataset, written in exactly the distributed format.

For chosen participants and series it writes ``P{p}/WS_P{p}_S{s}.mat``, ``P{p}/HS_P{p}_S{s}.mat`` and
``P{p}/P{p}_AllLifts.mat`` (MATLAB 5 MAT-files, the same structs, fields, names and units as the real
files), deterministic by seed. :mod:`bci_data.dataset` reads them through the same code path as
the real dataset.

The model (``STANDIN.md`` beside this package: each mechanism, its physiological source and its
parameters) follows the published description of the task and the figures of one real participant:
each series one continuous recording with the real spacing of lifts by block type, windows cut from
it with the real files' conventions; minimum-jerk reach, grip aperture, lift, hold and replace on the
LED cue; grip and load forces by weight and surface; EEG with a 1/f background, alpha, mu/beta
desynchronisation over the left motor cortex, a weak movement-related component that leads the hand
by a lead varying from lift to lift, a visual evoked response to the LED, saccades to the object and
back, blinks, scalp muscle activity following the arm's muscles, and mains; EMG from what each muscle
must produce, with co-contraction, signal-dependent noise, gain drift and crosstalk.

Knobs of the movement component (``movement_dose``, ``movement_lead_s``, ``tuning``,
``mixing_drift``) and ``write_sources`` (its noiseless sources beside the MAT files) go through
:func:`generate_dataset`, :func:`standin_variant` and the command line, and into the folder's
``STANDIN_STAMP.json``.

Modules: :mod:`.participant`, :mod:`.plan`, :mod:`.kinematics`, :mod:`.forces`, :mod:`.eeg`,
:mod:`.emg`, :mod:`.series`, :mod:`.measures`, :mod:`.writer`, :mod:`.cache`, :mod:`.cli`.

Command line::

    python -m bci_data.standin --out DIR --participants 1 2 --series 1 2 3 --seed 0 \
        [--movement-dose 1] [--movement-lead-s S] [--tuning linear] [--mixing-drift 0] [--write-sources]
"""
from __future__ import annotations

from .cut import cut_ws_file
from ..dataset import ALL_LIFTS_COLUMNS
from .cache import (DEFAULT_PARTICIPANTS, DEFAULT_SERIES, default_dataset, generator_stamp,
                    standin_variant)
from .cli import main
from .eeg import EEG_COMPONENTS, SOURCE_NAMES
from .participant import TUNINGS, check_movement_knobs
from .plan import SERIES_MAKEUP
from .writer import (DEFAULT_SEED, STAMP_NAME, all_lifts_table, generate_dataset, generate_series,
                     read_movement_sources, sources_path)

__all__ = ["cut_ws_file", "generate_dataset", "generate_series", "all_lifts_table", "default_dataset",
           "standin_variant", "read_movement_sources", "sources_path", "check_movement_knobs",
           "DEFAULT_PARTICIPANTS", "DEFAULT_SERIES", "DEFAULT_SEED", "SERIES_MAKEUP", "STAMP_NAME",
           "EEG_COMPONENTS", "SOURCE_NAMES", "TUNINGS", "ALL_LIFTS_COLUMNS", "generator_stamp",
           "main"]
