"""Causal EEG/EMG preprocessing, CNN-attention hand-motion decoder, baselines, training, evaluation and the decoder node."""
