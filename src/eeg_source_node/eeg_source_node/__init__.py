"""WAY-EEG-GAL reader, synthetic stand-in, replay node and Lab Streaming Layer acquisition node."""
