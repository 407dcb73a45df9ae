"""The online copilot (ROS-free): the code path of the copilot node.

Chunks of /eeg/raw, /sensors/grasp and /trial/events go in as they arrive; decoded points
(/decoder/hand) are judged one by one, in order:

1. The EEG (and, for a copilot of an EEG+EMG decoder, the EMG, decimated to the EEG rate and
   aligned sample for sample) goes into :class:`bci_data.ingest.StreamIngest`, the ingestion the
   decoder uses too: filtered as it arrives with the decoder's causal preprocessing (same filter
   settings as the decoder's checkpoint) into buffers indexed by absolute EEG sample index. A point's window is the rows
   ``window_first_sample ..
   window_last_sample`` of those buffers: matched by sample index, never by arrival time. A point whose
   window is not there (never received, gone from the buffer, across a gap, wrong length) or holds
   a non-finite sample is an *unmatched window*: it gets a verdict with ``accepted = False``, is
   counted and logged, and the stream goes on.
2. Before a point is judged, the state machine is fed every event and sensor sample up to the
   window's last sample (events at a sample before that sample's sensor values), so its state is the
   state at that sample whatever the arrival order. The trial events come with the samples: the
   /sensors/grasp stream carries the sample-aligned trigger channel ``trial_marker``
   (:data:`bci_common.graph.MARKER_CHANNEL`), so once the sensors reach a window's last sample every
   event up to it is in, and nothing waits on a clock. From a sensor stream without that channel (a
   live source without triggers) the events of /trial/events are used as they arrive; one that comes
   after points past it were judged is applied then and counted (``late_events``).
   :meth:`CopilotStream.ready` says whether the buffers reach that far; the node judges a point as
   soon as they do (or its timeouts pass).
3. The label model classifies the window (its state probabilities go to the machine, which in
   label-model mode may move), the critic scores the point given the machine's state, and the
   threshold of the machine's state (or UNRELY's) for the machine's current mode decides.
   :meth:`CopilotStream.judge_batch` judges several ready points with one forward pass of each
   network (the machine still steps through them one by one, in order), so a copilot that fell
   behind catches up.
4. What the networks compute from a window alone (the label model's probabilities, the critic's
   window embedding) does not wait for the point: :meth:`CopilotStream.prescore` computes it for the
   scheduled windows (:func:`bci_data.windows.first_scheduled_last_sample`, the decoder's schedule) as
   soon as the EEG reaches their last sample, while the decoder decodes the same window, so judging a
   point that comes takes the critic's last layers and the machine's step only. It starts once a
   judged point lay on the schedule and only scores windows after the newest judged point; a point
   whose window was not prescored is scored when judged, with the same result. The state machine's part
   that needs only the streams does not wait either: :meth:`CopilotStream.catch_up` feeds it the events
   and sensor samples up to the next scheduled point's last sample, so judging applies the label alone.
   A scheduled window about to leave the EEG buffer (``max_buffer_s``) before its point came is scored
   then, whatever the bound on prescoring: its features are kept (``max_backlog_s`` of signal, a few
   hundred bytes a window) and its point, however late, is judged with them. A decoder that falls
   behind at a fast replay therefore costs latency, not verdicts.

A point from another decoder than the copilot's is not judged: verdict not accepted, counted.
The ingestion's one policy applies: a gap in first_sample resets that stream's filter and buffer (no
window spans a gap); an EEG stream that starts over (first_sample going back) is a restart, and the
copilot resets its state machine, sensor and event queues as well. A frame that does not fit is
refused, counted (``rejected_frames``) and logged; the stream goes on.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from bci_common.graph import EVENT_ORDER, MARKER_CHANNEL, SENSOR_CHANNELS, marker_events
from bci_data.kinematics import midpoint
from bci_data.ingest import CONTIGUOUS, GAP, RESTART, START, IngestCounters, StreamIngest
from bci_data.windows import first_scheduled_last_sample

from .copilot import Copilot
from .sensor_modes import uses_sensors
from .state_machine import MODE_LABEL_MODEL
from .states import N_STATES, STATE_NAMES

__all__ = ["DecodedPoint", "Verdict", "CopilotCounters", "CopilotStream", "REASON_OK", "REASON_UNMATCHED",
           "REASON_NAN_WINDOW", "REASON_FOREIGN_DECODER"]

REASON_OK = "ok"
REASON_UNMATCHED = "unmatched_window"
_PRESCORED = (None, None)  # a point's window that left the buffer after it was scored: its features stand for it
REASON_NAN_WINDOW = "nan_window"
REASON_FOREIGN_DECODER = "foreign_decoder"


@dataclass
class DecodedPoint:
    """One decoded point, as /decoder/hand carries it.

    Attributes
    ----------
    window_first_sample, window_last_sample : int
        EEG sample indices (since the stream began) of the decoded window.
    y_m : ndarray (6,)
        Index then thumb position, m.
    model_id : str
        The decoder checkpoint's id.
    stamp_ns : int
        Time the point refers to (the HandEstimate's stamp), ns.
    source_wall_ns : int
        Wall-clock time the source published the window's last sample, ns.
    """

    window_first_sample: int
    window_last_sample: int
    y_m: np.ndarray
    model_id: str
    stamp_ns: int = 0
    source_wall_ns: int = 0

    @property
    def midpoint_m(self) -> np.ndarray:
        return midpoint(self.y_m)


@dataclass
class Verdict:
    """The copilot's verdict on one point (what /copilot/verdict carries)."""

    point: DecodedPoint
    state: int
    classifier_state: int
    probabilities: np.ndarray
    unrely: bool
    confidence: float
    threshold: float
    accepted: bool
    mode: str
    reason: str = REASON_OK

    @property
    def state_name(self) -> str:
        return STATE_NAMES[self.state]


@dataclass
class CopilotCounters(IngestCounters):
    """What the online copilot counts (published on /diagnostics): the ingestion's counters
    (:class:`bci_data.ingest.IngestCounters`) and the points', sensors' and events'."""

    points: int = 0
    accepted: int = 0
    rejected: int = 0
    unmatched_windows: int = 0
    nan_windows: int = 0
    foreign_decoder_points: int = 0
    late_points: int = 0
    sensor_frames: int = 0
    sensor_samples: int = 0
    sensor_samples_dropped: int = 0
    sensor_timeouts: int = 0
    events: int = 0
    marker_events: int = 0
    topic_events_superseded: int = 0
    late_events: int = 0
    batches: int = 0
    max_batch: int = 0
    points_in_label_mode: int = 0
    windows_prescored: int = 0        # windows scored ahead of their point (prescore)
    scored_before_eviction: int = 0   # ... of them, scored as their EEG was about to leave the buffer
    backlog_dropped: int = 0          # prescored windows forgotten unjudged (more than max_backlog_s behind)
    prescored_used: int = 0           # points judged with their window's features prescored


class _FeatureStore:
    """The prescored windows' features, oldest first: one preallocated ring of rows, filled in ascending order
    of last sample and emptied from the oldest end. (A row per window kept as its own small array would pin
    the heap among the networks' large temporary buffers: glibc could not give it back, and a backlog of
    ten thousand windows held gigabytes.)"""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._slot: dict[int, int] = {}  # last sample -> row, in ascending order of last sample
        self._probs: np.ndarray | None = None
        self._emb: np.ndarray | None = None
        self._next = 0

    def __len__(self) -> int:
        return len(self._slot)

    def __contains__(self, last: int) -> bool:
        return last in self._slot

    def put(self, last: int, probs: np.ndarray, emb: np.ndarray) -> bool:
        """Keep the features of the window ending at ``last`` (newer than any kept); True when the oldest
        had to go to make room."""
        if self._probs is None:
            self._probs = np.empty((self.capacity, probs.shape[-1]), np.float64)
            self._emb = np.empty((self.capacity, emb.shape[-1]), np.float32)
        dropped = len(self._slot) >= self.capacity
        if dropped:
            self.pop_oldest()
        row = self._next
        self._next = (row + 1) % self.capacity
        self._probs[row], self._emb[row] = probs, emb
        self._slot[last] = row
        return dropped

    def get(self, last: int):
        """(probabilities, embedding) of the window ending at ``last`` (copies), or None."""
        row = self._slot.get(last)
        return None if row is None else (self._probs[row].copy(), self._emb[row].copy())

    def pop_oldest(self) -> None:
        del self._slot[next(iter(self._slot))]

    def drop_through(self, last: int) -> None:
        """Forget every window ending at or before ``last``."""
        while self._slot and next(iter(self._slot)) <= last:
            self.pop_oldest()


class CopilotStream:
    """Causal streaming copilot for one :class:`~copilot_node.copilot.Copilot`.

    Parameters
    ----------
    copilot : Copilot
    use_sensors : bool, optional
        Drive the state machine with /sensors/grasp and the LED events; False: label model alone.
        Default: as the copilot's sensor mode (``Copilot.sensor_mode``: ``none`` takes no sensors).
    max_buffer_s : float
        EEG kept for matching windows (s of signal).
    max_backlog_s : float
        Features of the scheduled windows kept for points still to come (s of signal): a window about to
        leave the EEG buffer is scored first, so a point is unmatched only when it comes more than this
        after its window (or off the schedule and older than ``max_buffer_s``).
    log : callable(level, message), optional
        'info' / 'warn' / 'error' messages (the node passes its logger).
    """

    def __init__(self, copilot: Copilot, *, use_sensors: bool | None = None, max_buffer_s: float = 10.0,
                 max_backlog_s: float = 3600.0, log: Callable[[str, str], None] | None = None):
        from bci_data.preprocessing import FilterSettings

        if not isinstance(copilot, Copilot):
            raise TypeError(f"copilot must be a Copilot, got {type(copilot).__name__}")
        if not (isinstance(max_buffer_s, (int, float)) and max_buffer_s * copilot.eeg_rate_hz > copilot.window):
            raise ValueError(f"max_buffer_s must hold at least one window ({copilot.window} samples), "
                             f"got {max_buffer_s!r}")
        if not (isinstance(max_backlog_s, (int, float)) and max_backlog_s >= 0):
            raise ValueError(f"max_backlog_s must be >= 0 s, got {max_backlog_s!r}")
        self.copilot = copilot
        self.use_sensors = uses_sensors(copilot.sensor_mode) if use_sensors is None else bool(use_sensors)
        self._log = log or (lambda level, msg: None)
        settings = FilterSettings.from_dict((copilot.meta.get("filters") or {}).get("settings"))
        self.uses_emg = copilot.uses_emg
        self._max_rows = int(max_buffer_s * copilot.eeg_rate_hz)
        self._max_features = max(1, int(max_backlog_s * copilot.eeg_rate_hz) // copilot.step)
        # a window is scored before eviction once it is this close to the buffer's start (more than a chunk)
        self._evict_margin = min(self._max_rows // 4, int(10 * copilot.eeg_rate_hz))
        self.counters = CopilotCounters()
        self.ingest = StreamIngest(copilot.eeg_channels, copilot.eeg_rate_hz, settings,
                                   emg_channels=copilot.emg_channels if self.uses_emg else (),
                                   emg_rate_hz=copilot.emg_rate_hz if self.uses_emg else None,
                                   max_rows=self._max_rows, owner=f"copilot {copilot.copilot_id}",
                                   expected_by="copilot")
        self.ingest.counters = self.counters  # one set of counters
        self.last_reason = ""
        self._features = _FeatureStore(self._max_features)  # last sample -> (probs, embedding)
        self._scored_last: int | None = None  # the newest prescored window's last sample
        self._judged_last: int | None = None   # the newest judged point's last sample
        self._on_schedule = False              # ... and it lay on the schedule (prescoring pays)
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        """Forget the state machine, the queued sensor samples and events (a stream that started over)."""
        self.machine = self.copilot.new_machine(use_sensors=self.use_sensors, log=self._log, keep_history=1000)
        self._forget_features()
        self._sensor_q: collections.deque = collections.deque()  # (first_sample, float64 array (n, 3))
        self._sensor_next: int | None = None
        self._event_q: list = []  # (sample_index, order, name), kept sorted
        self.markers_live = False  # the sensor stream carries the trial marker channel: events come from it

    @property
    def eeg_end(self) -> int:
        """One past the newest EEG sample index received (0 before any)."""
        return self.ingest.eeg_buffer.end if self.ingest.eeg.next is not None else 0

    @property
    def sensor_end(self) -> int:
        """One past the newest sensor sample index received (0 before any)."""
        return self._sensor_next or 0

    @property
    def mode(self) -> str:
        return self.machine.mode

    def ready(self, point: DecodedPoint) -> tuple[bool, bool]:
        """(EEG (and EMG) reach the point's window, sensors reach it or are not needed)."""
        last = int(point.window_last_sample)
        eeg_ok = self.ingest.end > last
        sens_ok = (not self.use_sensors) or (self._sensor_next is not None and self._sensor_next > last)
        return eeg_ok, sens_ok

    # ------------------------------------------------------------------ inputs
    def push_eeg(self, data_uv: np.ndarray, first_sample: int, channel_names: Sequence[str] | None = None,
                 rate_hz: float | None = None) -> None:
        """An EEG chunk (n x C, uV) starting at absolute sample ``first_sample``.

        A chunk that does not fit is refused, counted and logged (nothing else changes).
        """
        kind = self._take(self.ingest.push_eeg, data_uv, first_sample, channel_names, rate_hz)
        if kind == RESTART:
            self._log("warn", f"EEG first_sample went back to {first_sample}: the stream started over; copilot "
                      "state reset")
            self._reset_state()
        elif kind == GAP:
            self._log("warn", f"EEG gap before sample {first_sample}: filter and buffer reset")
        if kind is not None:
            self._score_before_eviction()

    def push_emg(self, data: np.ndarray, first_sample: int, channel_names: Sequence[str] | None = None,
                 rate_hz: float | None = None) -> None:
        """An EMG chunk (m x C_emg, as recorded) starting at ``first_sample`` counted at the EMG rate.

        Ignored by a copilot whose networks read no EMG.
        """
        if not self.uses_emg:
            return
        kind = self._take(self.ingest.push_emg, data, first_sample, channel_names, rate_hz)
        if kind == RESTART:  # the source started over (the EMG came back first; the EEG starts afresh too)
            self._log("warn", f"EMG first_sample went back to {first_sample}: the stream started over; copilot "
                      "state reset")
            self._reset_state()
        elif kind not in (None, CONTIGUOUS, START):
            self._log("warn", f"EMG {kind} at sample {first_sample}: EMG filter and buffer reset")
        if kind is not None:
            self._score_before_eviction()

    def _take(self, push, data, first_sample, channel_names, rate_hz) -> str | None:
        """Push a chunk into the ingestion; None (logged; counted there) when it is refused."""
        try:
            kind = push(data, first_sample, channel_names=channel_names, rate_hz=rate_hz)
        except ValueError as e:
            self._log("error", str(e))
            self.last_reason = "bad_frame"
            return None
        if kind not in (None, CONTIGUOUS):  # a filter reset or a restart: rows may come again, new
            self._forget_features()
        return kind

    def _forget_features(self) -> None:
        self._features = _FeatureStore(self._max_features)
        self._scored_last = None
        self._judged_last, self._on_schedule = None, False

    # ------------------------------------------------------------------ prescoring
    def prescore(self, max_windows: int = 64, max_ahead: int = 64) -> int:
        """Score the scheduled windows the streams have completed since the newest judged point, ahead of
        their points (at most ``max_windows`` per call, oldest first, and none more than ``max_ahead``
        steps past the newest judged point: a decoder that stopped costs nothing); returns how many were
        scored.

        Nothing is scored until a judged point lay on the schedule (a decoder run with another step
        gets its windows scored when they are judged). The result of judging does not change: the
        features are those :meth:`judge_batch` would compute.
        """
        if not self._on_schedule or self._judged_last is None:
            return 0
        c = self.copilot
        ing = self.ingest
        nxt = self._next_unscored()
        lasts = []
        horizon = self._judged_last + max_ahead * c.step
        while nxt < ing.end and nxt <= horizon and len(lasts) < max_windows:
            lasts.append(nxt)
            nxt += c.step
        return self._score(lasts)

    def _next_unscored(self) -> int:
        """The last sample of the oldest scheduled window after the newest judged point that is neither
        prescored nor gone from the buffer."""
        c, ing = self.copilot, self.ingest
        nxt = max(self._judged_last + c.step, ing.buffered_start + c.window - 1)
        if self._scored_last is not None:
            nxt = max(nxt, self._scored_last + c.step)
        return first_scheduled_last_sample(nxt, c.step)

    def _score_before_eviction(self, batch: int = 32) -> None:
        """Score the scheduled windows (after the newest judged point) that are about to leave the EEG
        buffer, whatever the bound on prescoring, so that their points are judged however late they come
        (the store keeps ``max_backlog_s`` of them: the oldest go first)."""
        if not self._on_schedule or self._judged_last is None:
            return
        c, ing = self.copilot, self.ingest
        # a window leaves once a stream holds max_rows rows past its first sample: score those within the margin
        newest = ing.eeg.buf.end if ing.emg is None else max(ing.eeg.buf.end, ing.emg.buf.end)
        bound = newest + self._evict_margin - self._max_rows + c.window - 2
        nxt = self._next_unscored()
        while nxt <= bound and nxt < ing.end:
            lasts = []
            while nxt <= bound and nxt < ing.end and len(lasts) < batch:
                lasts.append(nxt)
                nxt += c.step
            self.counters.scored_before_eviction += self._score(lasts)

    def _score(self, lasts: list[int]) -> int:
        """Score the windows ending at ``lasts`` (ascending) into the features; returns how many were scored."""
        c, ing = self.copilot, self.ingest
        if lasts:  # (a non-finite window is not scored: judged, and counted, when its point comes)
            self._scored_last = lasts[-1]
        wins = []
        for last in lasts:
            got = ing.window(last - c.window + 1, last)
            if got is None or got[0] is None or not np.isfinite(got[0]).all() or \
                    (got[1] is not None and not np.isfinite(got[1]).all()):
                continue  # judged (and counted) when its point comes
            wins.append((last, got))
        if not wins:
            return 0
        x = np.ascontiguousarray(np.stack([w[0].T for _, w in wins]))
        xe = None if wins[0][1][1] is None else np.ascontiguousarray(np.stack([w[1].T for _, w in wins]))
        probs, emb = c.window_features(x, xe)
        for i, (last, _) in enumerate(wins):
            if self._features.put(last, probs[i], emb[i]):
                self.counters.backlog_dropped += 1  # more than max_backlog_s behind: its point will be unmatched
        self.counters.windows_prescored += len(wins)
        return len(wins)

    def catch_up(self) -> bool:
        """Feed the state machine the queued events and sensor samples up to the next scheduled point's
        last sample, ahead of that point (the part of judging that needs only the streams, done in the
        copilot's idle time as :meth:`prescore` does the networks' part); returns whether anything was
        fed. Judging then takes what came since and the point's label, in the same order as without.

        Nothing is fed until a judged point lay on the schedule, and never past the next scheduled last
        sample after the newest judged point: a point still to come has its label applied after exactly
        the samples up to its last one, as :meth:`judge_batch` applies it.
        """
        if not self._on_schedule or self._judged_last is None:
            return False
        bound = self._judged_last + self.copilot.step
        pending = (self._sensor_q and self._sensor_q[0][0] <= bound) or (self._event_q and self._event_q[0][0] <= bound)
        if pending:
            self._advance(bound)
        return bool(pending)

    def push_sensors(self, first_sample: int, data: np.ndarray, channel_names: Sequence[str],
                     rate_hz: float | None = None) -> None:
        """A /sensors/grasp chunk (n x channels) starting at sample ``first_sample`` (EEG rate).

        Ignored when the copilot runs without sensors (``use_sensors=False``).
        """
        if not self.use_sensors:
            return
        names = list(channel_names)
        missing = [c for c in SENSOR_CHANNELS if c not in names]
        if missing:
            self._bad(f"sensor frame lacks channels {missing} (has {names})")
            return
        if rate_hz is not None and abs(float(rate_hz) - self.copilot.eeg_rate_hz) > 1e-6:
            self._bad(f"sensor frame at {rate_hz} Hz; /sensors/grasp must run at the EEG rate "
                      f"({self.copilot.eeg_rate_hz} Hz), its sample indices shared with /eeg/raw")
            return
        arr = np.asarray(data, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != len(names):
            self._bad(f"sensor frame has shape {arr.shape}, expected (n, {len(names)})")
            return
        marker = arr[:, names.index(MARKER_CHANNEL)] if MARKER_CHANNEL in names else None
        arr = arr[:, [names.index(c) for c in SENSOR_CHANNELS]]
        first_sample = int(first_sample)
        if self._sensor_next is not None and first_sample < self._sensor_next:
            skip = self._sensor_next - first_sample
            if skip >= arr.shape[0]:
                self.counters.sensor_samples_dropped += arr.shape[0]
                return
            self.counters.sensor_samples_dropped += skip
            arr, first_sample = arr[skip:], self._sensor_next
            marker = None if marker is None else marker[skip:]
        if marker is not None:
            if not self.markers_live:
                self.markers_live = True
                self._log("info", f"/sensors/grasp carries the {MARKER_CHANNEL} channel: trial events are taken "
                          "from it, sample-aligned; /trial/events is no longer needed to drive the machine")
            for i in np.flatnonzero(marker != 0):  # NaN != 0 too: marker_events reads it as no trigger
                for name in marker_events(marker[i]):
                    self.counters.marker_events += 1
                    self._queue_event(name, first_sample + int(i))
        self.counters.sensor_frames += 1
        self.counters.sensor_samples += arr.shape[0]
        if arr.shape[0]:
            self._sensor_q.append((first_sample, arr))
        self._sensor_next = first_sample + arr.shape[0]
        # bound the queue: samples far behind the newest are fed to the machine now
        limit = self._sensor_next - self._max_rows
        if self._sensor_q and self._sensor_q[0][0] < limit:
            self._advance(limit)

    def push_event(self, name: str, sample_index: int) -> None:
        """A /trial/events event (trial_start, led_on, led_off, trial_end) at its EEG sample index."""
        if name not in self.machine.graph.events:
            self._bad(f"unknown trial event {name!r}; expected one of {list(self.machine.graph.events)}")
            return
        self.counters.events += 1
        if self.markers_live:  # the same event comes (or came) with its sample on the trigger channel
            self.counters.topic_events_superseded += 1
            return
        self._queue_event(name, int(sample_index))

    def _queue_event(self, name: str, sample_index: int) -> None:
        order = EVENT_ORDER[name]
        if sample_index <= self.machine.last_sample:
            # the machine already judged points past this event: apply it now, count it
            self.counters.late_events += 1
            self._log("warn", f"trial event {name} at sample {sample_index} arrived after points up to sample "
                      f"{self.machine.last_sample} were judged; applied now")
            self.machine.on_event(name, max(sample_index, self.machine.last_sample))
            return
        self._event_q.append((sample_index, order, name))
        self._event_q.sort()

    # ------------------------------------------------------------------ judging
    def _advance(self, sample_index: int) -> None:
        """Feed the machine every queued event and sensor sample with index <= sample_index."""
        m = self.machine
        stop = int(sample_index)
        while True:
            next_ev = self._event_q[0][0] if self._event_q else math.inf
            next_s = self._sensor_q[0][0] if self._sensor_q else math.inf
            nxt = min(next_ev, next_s)
            if nxt > stop:
                break
            if next_ev <= next_s:
                s, _, name = self._event_q.pop(0)
                m.on_event(name, s)
                continue
            first, arr = self._sensor_q[0]
            # feed sensor rows up to the next event or stop, whichever comes first
            upto = min(stop, (next_ev - 1) if self._event_q else stop)
            n_feed = min(arr.shape[0], upto - first + 1)
            m.on_sensor_chunk(first, arr[:n_feed], SENSOR_CHANNELS)
            if n_feed >= arr.shape[0]:
                self._sensor_q.popleft()
            else:
                self._sensor_q[0] = (first + n_feed, arr[n_feed:])

    def judge(self, point: DecodedPoint, *, sensors_stale: bool = False) -> Verdict:
        """The verdict on one decoded point (call in the order the points were decoded).

        Parameters
        ----------
        point : DecodedPoint
        sensors_stale : bool
            The caller waited its sensor timeout for samples up to the point's window and none came:
            the machine follows the label model alone until sensor samples arrive again.
        """
        return self.judge_batch([point], sensors_stale=sensors_stale)[0]

    def judge_batch(self, points: Sequence[DecodedPoint], *, sensors_stale: bool = False) -> list[Verdict]:
        """The verdicts on ``points`` (in decoding order), each the same as :meth:`judge` would give it.

        The windows go through the label model in one batch and the points through the critic in
        another; between the two the state machine steps through the points in order (events and
        sensor samples up to each point's last sample, then that point's label), since the critic
        scores a point given the machine's state at it. ``sensors_stale`` applies to the first point.
        """
        points = list(points)
        if not points:
            return []
        self.counters.batches += 1
        self.counters.max_batch = max(self.counters.max_batch, len(points))
        windows = self._batch_windows(points)  # 1. the windows (the buffers do not depend on the machine)
        matched = [k for k, w in enumerate(windows) if isinstance(w, tuple)]
        probs_all, emb_all = self._batch_features(points, windows, matched)
        verdicts, steps = self._step_machine(points, windows, matched, probs_all, sensors_stale)  # 2. point by point
        if matched:  # 3. the critic and the thresholds, in one batch
            self._batch_decide(points, matched, probs_all, emb_all, steps, verdicts)
        self.last_reason = verdicts[-1].reason
        self._after_batch(points)
        return verdicts

    def _batch_windows(self, points: list[DecodedPoint]) -> list:
        """Each point's EEG (and EMG) window from the buffers: ``(eeg, emg)``, ``"nan"`` for a window holding
        a non-finite sample, or None (another decoder's point, or a window the buffers do not hold)."""
        c = self.copilot
        windows: list = [None] * len(points)
        for k, pt in enumerate(points):
            first, last = int(pt.window_first_sample), int(pt.window_last_sample)
            if str(pt.model_id) != c.decoder_id:
                continue
            got = self.ingest.window(first, last) if last - first + 1 == c.window else None
            if got is None or got[0] is None:
                if last - first + 1 == c.window and last in self._features:
                    windows[k] = _PRESCORED  # gone from the buffer, scored before it went
                continue
            win, ewin = got
            if not np.isfinite(win).all() or (ewin is not None and not np.isfinite(ewin).all()):
                windows[k] = "nan"
                continue
            windows[k] = (win, ewin)
        return windows

    def _batch_features(self, points: list[DecodedPoint], windows: list, matched: list[int]):
        """The label model's state probabilities and the critic's window embeddings of the matched points:
        prescored where the executor prescored them, the rest computed now in one batch."""
        c = self.copilot
        if not matched:
            return None, None
        feats = [self._features.get(int(points[k].window_last_sample))
                 if int(points[k].window_first_sample) == int(points[k].window_last_sample) - c.window + 1
                 else None for k in matched]
        todo = [i for i, f in enumerate(feats) if f is None]
        self.counters.prescored_used += len(matched) - len(todo)
        if todo:
            x = np.ascontiguousarray(np.stack([windows[matched[i]][0].T for i in todo]))  # (n, C, T)
            xe = None if windows[matched[todo[0]]][1] is None else \
                np.ascontiguousarray(np.stack([windows[matched[i]][1].T for i in todo]))  # (n, C_emg, T)
            p_new, e_new = c.window_features(x, xe)
            for j, i in enumerate(todo):
                feats[i] = (p_new[j], e_new[j])
        return np.stack([f[0] for f in feats]), np.stack([f[1] for f in feats])

    def _step_machine(self, points, windows, matched, probs_all, sensors_stale: bool):
        """Step the state machine through the points in order; the verdicts of the points it cannot judge
        (refused), and for the others the machine's state, the classifier's class and the mode at each."""
        c = self.copilot
        verdicts: list = [None] * len(points)
        steps: dict = {}  # k -> (state, class, mode)
        for k, pt in enumerate(points):
            self.counters.points += 1
            last, first = int(pt.window_last_sample), int(pt.window_first_sample)
            if last < self.machine.last_sample:
                self.counters.late_points += 1
            # everything received up to the point's last sample goes in first (with the sensors still
            # live), so that only samples that arrive after a silence bring the sensors back
            self._advance(last)
            if k == 0 and sensors_stale and self.use_sensors and self.machine.sensors_live:
                self.counters.sensor_timeouts += 1
                self.machine.set_sensors_live(False, f"no sensor sample up to {last} in time; newest is "
                                              f"{self.sensor_end - 1}", last)
            if self.mode == MODE_LABEL_MODEL:
                self.counters.points_in_label_mode += 1
            w = windows[k]
            if str(pt.model_id) != c.decoder_id:
                self.counters.foreign_decoder_points += 1
                verdicts[k] = self._reject(pt, REASON_FOREIGN_DECODER,
                                           f"point from decoder {pt.model_id}, but this copilot belongs to decoder "
                                           f"{c.decoder_id}: not judged, not accepted")
            elif w is None:
                self.counters.unmatched_windows += 1
                verdicts[k] = self._reject(pt, REASON_UNMATCHED,
                                           f"no EEG window {first}..{last} ({last - first + 1} samples; copilot "
                                           f"window {c.window}) in the EEG{'/EMG' if self.uses_emg else ''} buffer "
                                           f"[{self.ingest.eeg_buffer.start}, {self.ingest.eeg_buffer.end}) and "
                                           "none scored before it left: not accepted")
            elif isinstance(w, str):
                self.counters.nan_windows += 1
                verdicts[k] = self._reject(pt, REASON_NAN_WINDOW,
                                           f"EEG window {first}..{last} holds non-finite samples: not accepted")
            else:
                cls = self.machine.on_label(last, probs_all[matched.index(k)])
                steps[k] = (self.machine.state, cls, self.mode)
        return verdicts, steps

    def _batch_decide(self, points, matched, probs_all, emb_all, steps: dict, verdicts: list) -> None:
        """The critic's confidence and the thresholds for the matched points, in one batch, into `verdicts`."""
        c = self.copilot
        y = np.stack([np.asarray(points[k].y_m, np.float64).reshape(6) for k in matched])
        st = np.array([steps[k][0] for k in matched])
        cls = np.array([steps[k][1] for k in matched])
        conf = np.asarray(c.confidence_from_embedding(emb_all, y, st), np.float64).reshape(-1)
        unrely, thr, acc = c.decide(conf, st, cls, [steps[k][2] for k in matched])
        for i, k in enumerate(matched):
            v = Verdict(points[k], int(st[i]), int(cls[i]), probs_all[i], bool(unrely[i]), float(conf[i]),
                        float(thr[i]), bool(acc[i]), steps[k][2])
            if v.accepted:
                self.counters.accepted += 1
            else:
                self.counters.rejected += 1
            verdicts[k] = v

    def _after_batch(self, points: list[DecodedPoint]) -> None:
        """Prescoring follows the points: after the newest judged one, while they lie on the schedule."""
        c = self.copilot
        last = int(points[-1].window_last_sample)
        self._judged_last = last if self._judged_last is None else max(self._judged_last, last)
        self._on_schedule = (last + 1) % c.step == 0 and \
            last - int(points[-1].window_first_sample) + 1 == c.window
        self._features.drop_through(self._judged_last)

    def _reject(self, point: DecodedPoint, reason: str, message: str) -> Verdict:
        self.counters.rejected += 1
        self.last_reason = reason
        self._log("warn", message)
        state = self.machine.state
        thr = self.copilot.thresholds[self.mode].for_point(state, False)
        return Verdict(point, int(state), int(state), np.full(N_STATES, np.nan), False, float("nan"), float(thr),
                       False, self.mode, reason)

    def _bad(self, message: str) -> None:
        """Count a frame or event refused (the node's, or a sensor frame or event here) and log why."""
        self.ingest.reject(message)
        self.last_reason = "bad_frame"
        self._log("error", message)

    def diagnostics(self) -> dict:
        """Counters and state for /diagnostics."""
        d = self.counters.to_dict()
        d.update({"state": self.machine.state_name, "mode": self.mode,
                  "refused_transitions": self.machine.counters.refused_transitions,
                  "transitions": self.machine.counters.transitions, "resets": self.machine.counters.resets,
                  "table_height_m": self.machine.table_height_m if self.machine.table_height_m is not None else "",
                  "retained_fraction": (self.counters.accepted / self.counters.points) if self.counters.points else "",
                  "decoder_id": self.copilot.decoder_id, "copilot_id": self.copilot.copilot_id,
                  "sensor_mode": self.copilot.sensor_mode, "runtime": self.copilot.runtime})
        for m in self.copilot.machine_modes:
            d[f"thresholds_{m}"] = " ".join(f"{k}={v:.3f}" for k, v in self.copilot.thresholds[m].to_dict().items())
        return d
