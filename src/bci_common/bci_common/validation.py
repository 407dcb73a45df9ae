"""What a message must be before any node lets it touch its state. ROS-free (duck-typed messages).

Each check returns None for a message that passes, or ``(reason, text)``: ``reason`` a short fixed key
(counted per reason on /diagnostics and in the run report, :data:`REASONS`), ``text`` what was wrong and
what was expected. The checks look only at the message itself; what a message must be *relative to its
stream* (the source taken, its rate and channels, the next sample) is :mod:`bci_common.stream_lock`'s.
"""
from __future__ import annotations

import math
from typing import Iterable

import numpy as np

__all__ = ["REASONS", "MAX_FIRST_SAMPLE", "MAX_FRAME_S", "check_neuroframe", "frame_array",
           "check_point", "check_hand"]

#: every refusal reason, with what it means (the run report's legend)
REASONS = {
    "data_length": "data length disagrees with n_samples x channels",
    "no_channels": "no channel names, or an empty or repeated one",
    "rate": "sampling rate not a finite positive number",
    "rate_mismatch": "sampling rate differs from the stream's",
    "channels_mismatch": "channel names differ from the stream's",
    "too_long": "more samples in one frame than the bound allows",
    "first_sample_range": "first_sample beyond any stream's reach",
    "first_sample_jump": "first_sample jumps beyond the bound from the expected next",
    "first_sample_back": "first_sample far behind the expected next (not a resend)",
    "flagged_rows": "flagged rows out of range or unordered",
    "unflagged_nonfinite": "non-finite values in rows not flagged",
    "unit": "unit differs from the stream's",
    "frame": "frame_id differs from the stream's",
    "nonfinite_point": "a coordinate is NaN or infinite",
    "window": "window indices inconsistent",
    "foreign_source": "from another source than the one taken first",
    "checkpoint_mismatch": "channels or rate do not fit the subscriber's checkpoint",
}

#: the largest first_sample + n_samples a stream can reach: 2^53 (exact in a double; ~570,000 years at 500 Hz)
MAX_FIRST_SAMPLE = 1 << 53
#: the longest frame (s of the stream) a subscriber takes
MAX_FRAME_S = 10.0


def check_neuroframe(msg, *, max_frame_s: float = MAX_FRAME_S) -> tuple[str, str] | None:
    """The intrinsic checks of a bci_interfaces/NeuroFrame: channels, rate, shape, flagged rows, range.

    Parameters
    ----------
    msg : NeuroFrame (or anything with its fields)
    max_frame_s : float
        Most seconds of samples one frame may hold.

    Returns
    -------
    None, or (reason, text).
    """
    names = list(msg.channel_names)
    if not names or any(not n for n in names) or len(set(names)) != len(names):
        return "no_channels", f"channel names {names[:5]}{'...' if len(names) > 5 else ''}: expected one distinct " \
                              f"non-empty name per column"
    rate = float(msg.sampling_rate)
    if not (math.isfinite(rate) and rate > 0):
        return "rate", f"sampling rate {rate} Hz: expected a finite rate > 0"
    n = int(msg.n_samples)
    if len(msg.data) != n * len(names):
        return "data_length", f"{len(msg.data)} values, expected n_samples ({n}) x channels ({len(names)})"
    if n > max_frame_s * rate:
        return "too_long", f"{n} samples in one frame ({n / rate:.1f} s): expected at most {max_frame_s:g} s"
    first = int(msg.first_sample)
    if first + n > MAX_FIRST_SAMPLE:
        return "first_sample_range", f"first_sample {first}: beyond 2^53, no stream reaches it"
    flagged = msg.flagged_samples
    if len(flagged) and (int(max(flagged)) >= n or any(b <= a for a, b in zip(flagged, flagged[1:]))):
        return "flagged_rows", f"flagged rows {list(flagged[:5])}{'...' if len(flagged) > 5 else ''}: expected " \
                               f"increasing row indices below n_samples ({n})"
    return None


def frame_array(msg) -> tuple[np.ndarray | None, tuple[str, str] | None]:
    """The samples of a checked NeuroFrame (n x C float32) and, when a row holding a non-finite value is
    not among its flagged rows, the refusal ("unflagged_nonfinite", text)."""
    data = np.asarray(msg.data, dtype=np.float32).reshape(int(msg.n_samples), len(msg.channel_names))
    bad = ~np.isfinite(data).all(axis=1)
    if bad.any():
        flagged = np.zeros(bad.shape[0], bool)
        flagged[np.asarray(msg.flagged_samples, np.int64)] = True
        unflagged = np.flatnonzero(bad & ~flagged)
        if unflagged.size:
            return None, ("unflagged_nonfinite", f"{unflagged.size} rows hold non-finite values but are not among "
                                                 f"flagged_samples (first row {int(unflagged[0])})")
    return data, None


def check_point(point, frame_id: str, frames: Iterable[str]) -> tuple[str, str] | None:
    """A geometry_msgs/Point (x, y, z) in `frame_id`: finite coordinates, a frame among `frames`."""
    frames = tuple(frames)
    if frame_id not in frames:
        return "frame", f"frame_id '{frame_id}': expected one of {list(frames)}"
    xyz = (point.x, point.y, point.z)
    if not all(math.isfinite(v) for v in xyz):
        return "nonfinite_point", f"coordinates {xyz}: expected finite metres"
    return None


def check_hand(msg, frames: Iterable[str]) -> tuple[str, str] | None:
    """A bci_interfaces/HandEstimate: its frame, finite index, thumb and midpoint, a window first <= last."""
    frames = tuple(frames)
    for p in (msg.index, msg.thumb, msg.midpoint):
        bad = check_point(p, msg.header.frame_id, frames)
        if bad is not None:
            return bad
    if int(msg.window_first_sample) > int(msg.window_last_sample) or int(msg.window_last_sample) >= MAX_FIRST_SAMPLE:
        return "window", f"window {int(msg.window_first_sample)}..{int(msg.window_last_sample)}: expected first <= " \
                         f"last < 2^53"
    return None
