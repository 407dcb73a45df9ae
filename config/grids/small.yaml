# A small grid (the CI's): two models, two participants of a small stand-in, one seed, short training.
#   python -m bci_learning.grid run --grid small --out runs/grid-small [--serial]
name: small
description: ridge and a CNN-attention network trained one epoch, within participants 1 and 2, and ridge across
data: standin
standin: {series: [1], seed: 0, lifts: 14}   # the first 14 lifts of series 1
participants: [1, 2]
cross: {train: [2], test: [1]}
split_seeds: [0]
protocols: [lifts]
defaults:
  window: 250
  delay_ms: 200
  epochs: 1
  patience: 1
  batch_size: 64
  n_val: 3
  n_test: 4
  n_boot: 500
experiments:
  models:
    model: [ridge, cnn_attention]
  cross:
    model: ridge
    scope: cross
