"""One stream, one source: every subscriber keeps the source it took first. ROS-free core, rclpy helpers.

A NeuroFrame carries its source's identity, ``stream_id``, drawn at random when the source starts. A
:class:`StreamGate` (one per subscribed signal topic) validates each frame (:mod:`bci_common.validation`),
then locks the stream to the first source it takes: a frame of another id is refused and counted
(``foreign_source``), and the publishers of the topic that were not there when the lock was taken are
named (node names from the graph, :func:`graph_publishers`). A source that restarts draws a new id: its
frames are taken as the stream's restart once the source taken has been silent for ``restart_silence_s``
and one of the topic's publishers of lock time is gone from the graph (its endpoint died with it).

Relative to the source taken, a frame must have the stream's rate, channels and unit, and its
``first_sample`` must lie within ``max_jump_s`` of the expected next: a jump beyond it is refused, not
taken as a gap (unless the source keeps going from there for ``reanchor_s``: it really jumped). A frame
wholly before the expected next is a resend (a source's history, sent again for a restarted node):
skipped and counted, not refused; one that overlaps the next is cut to its new rows.

:class:`HandGate` does the same for /decoder/hand: valid points (finite, a known frame), one model
(``model_id``), each window once (a window already taken is a resend, skipped).

A forged identity (a peer that sends the taken source's id) is what DDS security (SROS2: authenticated
participants, signed or encrypted topics, per-topic permissions) is for; this lock stops a misconfigured
second machine, a stale process or a careless peer, not an attacker holding the domain's keys.
"""
from __future__ import annotations

import collections
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from .validation import check_hand, check_neuroframe, frame_array

__all__ = ["Admitted", "StreamGate", "HandGate", "GateSet", "graph_publishers", "bounded_list",
           "draw_stream_id"]

#: most foreign sources (and refusal texts) a gate keeps by name; the rest are counted
_MAX_NAMED = 8


def draw_stream_id() -> int:
    """A source's identity for its lifetime: 64 random bits, never 0 (0 = a frame with no identity)."""
    import secrets

    return secrets.randbits(64) or 1


def bounded_list(items, first: int = 5) -> str:
    """``a, b, c, d, e and N more``: a long list as its first few items and a count."""
    items = list(items)
    head = ", ".join(str(i) for i in items[:first])
    return head + (f" and {len(items) - first} more" if len(items) > first else "")


def graph_publishers(node) -> Callable[[str], list[tuple[str, bytes]]]:
    """``publishers(topic) -> [(node's full name, endpoint gid)]`` from `node`'s view of the ROS graph."""
    def publishers(topic: str) -> list[tuple[str, bytes]]:
        name = node.resolve_topic_name(topic) if hasattr(node, "resolve_topic_name") else topic
        out = []
        for i in node.get_publishers_info_by_topic(name):
            ns = i.node_namespace.rstrip("/")
            out.append((f"{ns}/{i.node_name}", bytes(i.endpoint_gid)))
        return out
    return publishers


@dataclass
class Admitted:
    """A frame let through: its rows (n x C float32, already cut to the new ones), where they start, and
    whether the gate took it as the start of the stream, a restart of its source, or a re-anchoring jump."""

    data: np.ndarray
    first_sample: int
    row_offset: int = 0
    kind: str = "contiguous"  # "start", "contiguous", "restart", "reanchor", "gap"


@dataclass
class _Foreign:
    frames: int = 0
    publishers: tuple = ()
    first_wall_s: float = 0.0


class _Lock:
    """The source-lock state shared by :class:`StreamGate` and :class:`HandGate`."""

    def __init__(self, topic: str, publishers: Callable | None, restart_silence_s: float,
                 on_refuse: Callable[[str], None] | None = None):
        self.topic = topic
        self.on_refuse = on_refuse
        self.publishers = publishers
        self.restart_silence_s = float(restart_silence_s)
        self.locked = None  # the identity taken
        self.lock_gids: set[bytes] = set()
        self.lock_nodes: set[str] = set()
        self.last_taken_mono = 0.0
        self.refused: collections.Counter = collections.Counter()
        self.last_refusal = ""
        self.foreign: dict = {}  # identity -> _Foreign (the first _MAX_NAMED)
        self.foreign_unnamed = 0  # frames of further foreign identities
        self.restarts = 0
        self.resent_skipped = 0
        self.new_foreign: list[str] = []  # lines not yet logged by the node
        self._pub_cache = (0.0, [])

    def _publishers_now(self) -> list[tuple[str, bytes]]:
        if self.publishers is None:
            return []
        t, cached = self._pub_cache
        now = time.monotonic()
        if now - t > 0.25:
            try:
                cached = list(self.publishers(self.topic))
            except Exception:
                cached = []
            self._pub_cache = (now, cached)
        return cached

    def take(self, ident) -> None:
        self.locked = ident
        self._pub_cache = (0.0, [])
        pubs = self._publishers_now()
        self.lock_gids, self.lock_nodes = {g for _, g in pubs}, {n for n, _ in pubs}
        self.last_taken_mono = time.monotonic()

    def is_restart(self, ident) -> bool:
        """A new identity after the source taken went silent, and one of lock time's endpoints is gone or a
        lock-time publisher's node has a new endpoint (the same node started again, its old endpoint not yet
        timed out of the graph)."""
        if time.monotonic() - self.last_taken_mono < self.restart_silence_s or self.publishers is None:
            return False
        self._pub_cache = (0.0, [])
        now = self._publishers_now()
        gone = self.lock_gids - {g for _, g in now}
        renewed = any(n in self.lock_nodes and g not in self.lock_gids for n, g in now)
        return bool(gone) or renewed

    def refuse(self, reason: str, text: str) -> None:
        self.refused[reason] += 1
        self.last_refusal = f"{self.topic}: {reason}: {text}"
        if self.on_refuse is not None:
            self.on_refuse(self.last_refusal)

    def refuse_foreign(self, ident, label: str) -> None:
        self.refuse("foreign_source", f"{label} while the stream is locked to {self._label(self.locked)}")
        f = self.foreign.get(ident)
        if f is None:
            if len(self.foreign) >= _MAX_NAMED:
                self.foreign_unnamed += 1
                return
            self._pub_cache = (0.0, [])  # who is there now
            joined = sorted({n for n, g in self._publishers_now() if g not in self.lock_gids})
            f = self.foreign[ident] = _Foreign(0, tuple(joined), time.time())
            self.new_foreign.append(f"{self.topic}: a second source ({label}) is publishing; its frames are "
                                    f"refused (the stream keeps {self._label(self.locked)}); publishers that "
                                    f"joined since: {bounded_list(joined) or 'not in the graph (another host?)'}")
        f.frames += 1

    @staticmethod
    def _label(ident) -> str:
        return f"stream_id {ident:#018x}" if isinstance(ident, int) else f"model_id '{ident}'"

    def diagnostics(self, key: str) -> dict:
        """The counters as /diagnostics values, under ``<key>_...``."""
        out = {f"{key}_refused": int(sum(self.refused.values())),
               f"{key}_refused_by_reason": ", ".join(f"{r}={c}" for r, c in sorted(self.refused.items())),
               f"{key}_source": "" if self.locked is None else self._label(self.locked),
               f"{key}_source_restarts": self.restarts, f"{key}_resent_skipped": self.resent_skipped}
        if self.foreign:
            out[f"{key}_foreign_sources"] = "; ".join(
                f"{self._label(i)} from {bounded_list(f.publishers, 3) or 'unknown'} ({f.frames} frames)"
                for i, f in self.foreign.items()) + (f"; and {self.foreign_unnamed} frames of further sources"
                                                     if self.foreign_unnamed else "")
        return out


class StreamGate:
    """The gate of one NeuroFrame topic (see the module docstring).

    Parameters
    ----------
    topic : str
        The topic's name, for messages and the graph query.
    rate_hz : float, optional
        The rate the subscriber expects (a checkpoint's); default: the rate of the source taken.
    unit : str, optional
        The unit the subscriber expects; default: the source's.
    frame_id : str, optional
        The frame the subscriber expects (kinematics); default: any.
    publishers : callable, optional
        ``publishers(topic) -> [(node name, gid)]`` (:func:`graph_publishers`); without it a new identity
        is never taken as a restart and nobody is named.
    max_jump_s, reanchor_s, restart_silence_s : float
        See the module docstring.
    expect : callable, optional
        ``expect(msg) -> None or (reason, text)``: the subscriber's own check of a well-formed frame (a
        checkpoint's channels and rate), before the source lock.
    on_refuse : callable, optional
        ``on_refuse(text)`` for each refusal (a node's own counter and log).
    """

    def __init__(self, topic: str, *, rate_hz: float | None = None, unit: str | None = None,
                 frame_id: str | None = None, publishers: Callable | None = None, max_jump_s: float = 30.0,
                 reanchor_s: float = 1.0, restart_silence_s: float = 0.5, expect: Callable | None = None,
                 on_refuse: Callable[[str], None] | None = None):
        self.topic = topic
        self.expect = expect
        self.rate_hz, self.unit, self.frame_id = rate_hz, unit, frame_id
        self.max_jump_s, self.reanchor_s = float(max_jump_s), float(reanchor_s)
        self.lock = _Lock(topic, publishers, restart_silence_s, on_refuse)
        self.channels: tuple | None = None
        self.next: int | None = None
        self._anchor: tuple[int, int] | None = None  # (end of the last refused jump, samples since it began)
        self._source_rate: float = float(rate_hz or 0.0)
        self._source_unit: str | None = unit
        self._source_frame: str | None = frame_id

    def admit(self, msg) -> Admitted | None:
        """The frame's rows when it may touch the stream's state; None when refused or a resend (counted)."""
        lk = self.lock
        bad = check_neuroframe(msg)
        data = None
        if bad is None:
            data, bad = frame_array(msg)
        if bad is None and self.expect is not None:
            bad = self.expect(msg)
        if bad is not None:
            lk.refuse(*bad)
            return None
        ident = int(msg.stream_id)
        kind = None
        if lk.locked is None:
            kind = "start"
        elif ident != lk.locked:
            if not lk.is_restart(ident):
                lk.refuse_foreign(ident, lk._label(ident))
                return None
            kind = "restart"
            lk.restarts += 1
        bad = self._stream_mismatch(msg, first_take=kind is not None)
        if bad is not None:
            lk.refuse(*bad)
            return None
        if kind is not None:
            lk.take(ident)
            self.channels = tuple(msg.channel_names)
            self.next, self._anchor = None, None
        return self._place(msg, data, kind)

    def _stream_mismatch(self, msg, first_take: bool) -> tuple[str, str] | None:
        rate = float(msg.sampling_rate)
        want = self.rate_hz if (self.rate_hz is not None or first_take) else self._source_rate
        if want is not None and abs(rate - want) > 1e-6 * want:
            return "rate_mismatch", f"{rate} Hz: the stream's rate is {want} Hz"
        if not first_take and tuple(msg.channel_names) != self.channels:
            return "channels_mismatch", f"{len(msg.channel_names)} channels {bounded_list(msg.channel_names, 3)}: " \
                                        f"the stream has {len(self.channels)} ({bounded_list(self.channels, 3)})"
        want_unit = self.unit if (self.unit is not None or first_take) else self._source_unit
        if want_unit is not None and msg.unit != want_unit:
            return "unit", f"unit '{msg.unit}': the stream's is '{want_unit}'"
        frame = msg.header.frame_id
        want_frame = self.frame_id if (self.frame_id is not None or first_take) else self._source_frame
        if want_frame is not None and frame != want_frame:
            return "frame", f"frame_id '{frame}': the stream's is '{want_frame}'"
        if first_take:
            self._source_rate, self._source_unit, self._source_frame = rate, msg.unit, frame
        return None

    def _place(self, msg, data: np.ndarray, kind: str | None) -> Admitted | None:
        """Where the frame's rows go relative to the expected next sample (see the module docstring)."""
        lk, first, n = self.lock, int(msg.first_sample), int(msg.n_samples)
        if kind is None and self.next is not None and first != self.next:
            bound = self.max_jump_s * self._source_rate
            if first + n <= self.next:
                if self.next - first > bound:
                    lk.refuse("first_sample_back", f"{first}: expected {self.next} (at most {bound:.0f} behind "
                                                   f"for a resend)")
                    return None
                lk.resent_skipped += 1
                return None
            if first < self.next:  # overlaps the next: its new rows only
                k = self.next - first
                self.next = first + n
                lk.last_taken_mono = time.monotonic()
                return Admitted(data[k:], first + k, k, "contiguous")
            if first - self.next > bound:
                return self._jump(first, n, data, bound)
            kind = "gap"
        self._anchor = None
        self.next = first + n
        lk.last_taken_mono = time.monotonic()
        return Admitted(data, first, 0, kind or "contiguous")

    def _jump(self, first: int, n: int, data: np.ndarray, bound: float) -> Admitted | None:
        """A jump beyond the bound: refused, unless the source has kept going from there for reanchor_s."""
        lk = self.lock
        if self._anchor is not None and self._anchor[0] == first:
            self._anchor = (first + n, self._anchor[1] + n)
        else:
            self._anchor = (first + n, n)
        if self._anchor[1] < self.reanchor_s * self._source_rate:
            lk.refuse("first_sample_jump", f"{first}: expected {self.next} (a jump of {first - self.next} samples, "
                                           f"beyond the bound of {bound:.0f})")
            return None
        self._anchor = None
        self.next = first + n
        lk.last_taken_mono = time.monotonic()
        return Admitted(data, first, 0, "reanchor")


class HandGate:
    """The gate of /decoder/hand (see the module docstring)."""

    def __init__(self, topic: str, frames: Iterable[str], *, publishers: Callable | None = None,
                 restart_silence_s: float = 0.5, on_refuse: Callable[[str], None] | None = None):
        self.topic = topic
        self.frames = tuple(frames)
        self.lock = _Lock(topic, publishers, restart_silence_s, on_refuse)
        self.last: int | None = None
        self._seen: collections.deque = collections.deque(maxlen=4096)  # the window ends taken lately
        self._seen_set: set[int] = set()

    def forget(self) -> None:
        """Forget the windows taken: the EEG stream restarted (its window ends come again, new windows)."""
        self._seen.clear()
        self._seen_set.clear()
        self.last = None

    def admit(self, msg) -> bool:
        """True when the estimate may be used; False when refused or a resend (counted)."""
        lk = self.lock
        bad = check_hand(msg, self.frames)
        if bad is not None:
            lk.refuse(*bad)
            return False
        ident = str(msg.model_id)
        if lk.locked is None:
            lk.take(ident)
        elif ident != lk.locked:
            if not lk.is_restart(ident):
                lk.refuse_foreign(ident, lk._label(ident))
                return False
            lk.restarts += 1
            lk.take(ident)
            self.forget()
        last = int(msg.window_last_sample)
        if last in self._seen_set:  # a window already taken: sent again for a restarted node
            lk.resent_skipped += 1
            return False
        if len(self._seen) == self._seen.maxlen:
            self._seen_set.discard(self._seen[0])
        self._seen.append(last)
        self._seen_set.add(last)
        self.last = last if self.last is None else max(self.last, last)
        lk.last_taken_mono = time.monotonic()
        return True


@dataclass
class GateSet:
    """A node's gates by topic, with what they say on /diagnostics and in its log.

    ``log(level, text)`` gets one ERROR line per foreign source that joins a stream.
    """

    gates: dict = field(default_factory=dict)
    log: Callable | None = None
    _refused_at_last: int = 0

    def add(self, key: str, gate) -> None:
        self.gates[key] = gate

    def __getitem__(self, key: str):
        return self.gates[key]

    @property
    def has_foreign(self) -> bool:
        """Whether a second source has published on any of the gates' topics."""
        return any(g.lock.foreign or g.lock.foreign_unnamed for g in self.gates.values())

    def flush_log(self) -> None:
        """Log (at ERROR) each second source that joined since the last call."""
        for g in self.gates.values():
            while g.lock.new_foreign:
                line = g.lock.new_foreign.pop(0)
                if self.log is not None:
                    self.log("error", line)

    def diagnostics(self) -> tuple[dict, str | None]:
        """({key: value} of every gate, the ERROR message when a frame was refused since the last call)."""
        self.flush_log()
        values: dict = {}
        total = 0
        last = ""
        for key, g in self.gates.items():
            values.update(g.lock.diagnostics(key))
            n = int(sum(g.lock.refused.values()))
            total += n
            if n:
                last = last or g.lock.last_refusal
        message = None
        foreign = [k for k, g in self.gates.items() if g.lock.foreign or g.lock.foreign_unnamed]
        if total > self._refused_at_last or foreign:  # a second source keeps the status at ERROR
            message = (f"a second source on {', '.join(foreign)}; " if foreign else "") + \
                f"messages refused: {total - self._refused_at_last} since the last report (last: {last})"
        self._refused_at_last = total
        return values, message

