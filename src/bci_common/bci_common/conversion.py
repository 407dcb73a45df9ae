"""Message conversion: builtin_interfaces/Time and integer nanoseconds, NeuroFrame and numpy arrays."""
from __future__ import annotations

import array
import time
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg

__all__ = ["ns_to_time_msg", "time_msg_to_ns", "wall_time_msg", "neuroframe_to_array", "array_to_neuroframe"]


def ns_to_time_msg(t_ns: int) -> TimeMsg:
    """builtin_interfaces/Time from integer nanoseconds."""
    t_ns = int(t_ns)
    return TimeMsg(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def time_msg_to_ns(t: TimeMsg) -> int:
    """Integer nanoseconds from a builtin_interfaces/Time."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def wall_time_msg() -> TimeMsg:
    """The wall clock (system time) now, as builtin_interfaces/Time."""
    return ns_to_time_msg(time.time_ns())


def neuroframe_to_array(msg) -> np.ndarray:
    """The samples of a bci_interfaces/NeuroFrame as a float32 array (n_samples x n_channels).

    Raises ValueError when the data length does not match n_samples x len(channel_names).
    """
    n_ch = len(msg.channel_names)
    data = np.asarray(msg.data, dtype=np.float32)
    if n_ch == 0 or data.size != int(msg.n_samples) * n_ch:
        raise ValueError(f"NeuroFrame holds {data.size} values, expected n_samples ({msg.n_samples}) x "
                         f"channels ({n_ch})")
    return data.reshape(int(msg.n_samples), n_ch)


def array_to_neuroframe(data: np.ndarray, *, first_sample: int, sampling_rate: float,
                        channel_names: Sequence[str], unit: str, stamp_ns: int, frame_id: str = "",
                        source_wall_ns: int | None = None, stream_id: int = 0):
    """A bci_interfaces/NeuroFrame from samples (n x channels); non-finite rows are listed in flagged_samples.

    ``stream_id`` is the publishing source's identity (bci_common.stream_lock.draw_stream_id, drawn once
    when the source starts); subscribers keep the source they took first."""
    from bci_interfaces.msg import NeuroFrame

    data = np.ascontiguousarray(data, dtype=np.float32)
    if data.ndim != 2 or data.shape[1] != len(channel_names):
        raise ValueError(f"data has shape {data.shape}, expected (n_samples, {len(channel_names)})")
    msg = NeuroFrame()
    msg.header.stamp = ns_to_time_msg(stamp_ns)
    msg.header.frame_id = frame_id
    msg.sampling_rate = float(sampling_rate)
    msg.first_sample = int(first_sample)
    msg.n_samples = int(data.shape[0])
    msg.channel_names = list(channel_names)
    msg.unit = unit
    # an array.array('f') is taken as it is; a numpy array would be checked value by value (~20x slower)
    flat = array.array("f")
    flat.frombytes(data.tobytes())
    msg.data = flat
    bad = ~np.isfinite(data).all(axis=1)
    msg.flagged_samples = np.flatnonzero(bad).astype(np.uint32).tolist()
    msg.source_wall_time = ns_to_time_msg(time.time_ns() if source_wall_ns is None else source_wall_ns)
    msg.stream_id = int(stream_id)
    return msg
