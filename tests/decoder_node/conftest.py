"""Fixtures of the decoder node tests: one torch thread, and decoders built without training."""
from __future__ import annotations

from decoder_testlib import make_decoder, one_torch_thread  # noqa: F401  (fixtures, by name)
