"""The decoder node and its streaming core (causal ingestion, windows, inference on the checkpoint's network)."""
