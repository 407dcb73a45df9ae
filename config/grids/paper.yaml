# The paper's experiments as one grid:
#   python -m bci_learning.grid run --grid paper --out runs/paper [--data ~/data/WAY-EEG-GAL] [--address auto]
# Within-participant cells train and test on one participant (both protocols, every split seed);
# cross-participant cells train on `cross.train` and test on all lifts of each of `cross.test`.
# The grid is the union of the experiments below; a cell named by several is computed once.
name: paper
description: model comparison, modalities, window and delay sweeps, ablations; within and cross participant
data: standin            # a WAY-EEG-GAL folder (P1/ ..), or 'standin': generated for the participants below
standin: {series: [1, 2, 3], seed: 0}
participants: [3, 4, 5, 7, 9]
cross: {train: [3, 4, 5, 7, 9], test: [1]}
split_seeds: [0, 1, 2]
protocols: [lifts, loso]
defaults:                # every cell starts from these (bci_learning.grid_cell.CELL_FIELDS lists them all)
  model: cnn_attention   # 'paper' is the same network at the seed authors' sizes (34x slower to train on a CPU)
  modality: eeg
  window: 250            # samples at 500 Hz
  delay_ms: 200
  ablation: full
  seed: 0
  epochs: 30
  patience: 5
  batch_size: 64
  lr: 0.001
  weight_decay: 0.0001
  step: 50
  n_val: 30
  n_test: 30
  evals_per_epoch: 1
  n_boot: 1000
experiments:
  models:
    model: [cnn_attention, eegnet, deepconvnet, eegtcnet, transformer, ridge]
    modality: [eeg, emg, eeg+emg]
    scope: [within, cross]
  window:
    window: [50, 100, 250, 500, 1000]
  delay:
    delay_ms: [100, 200, 300, 400, 500, 600, 700]
  ablation:
    ablation: [full, no_se, no_attention, single_kernel]
