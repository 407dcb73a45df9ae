"""The streaming copilot (ROS-free): the code path of the copilot node.

Chunks of /eeg/raw, /sensors/grasp and /trial/events go in as they arrive; decoded points
(/decoder/hand) are judged one by one, in order:

1. The EEG (and, for a copilot of an EEG+EMG decoder, the EMG, decimated to the EEG rate and
   aligned sample for sample) is filtered as it arrives with the decoder's causal preprocessing
   (``bci_data.preprocessing``, same filter settings as the decoder's checkpoint) into buffers
   indexed by absolute EEG sample index. A point's window is the rows ``window_first_sample ..
   window_last_sample`` of those buffers: matched by sample index, never by arrival time. A point whose
   window is not there (never received, gone from the buffer, across a gap, wrong length) or holds
   a non-finite sample is an *unmatched window*: it gets a verdict with ``accepted = False``, is
   counted and logged, and the stream goes on.
2. Before a point is judged, the state machine is fed every event and sensor sample up to the
   window's last sample (events at a sample before that sample's sensor values), so its state is the
   state at that sample whatever the arrival order. :meth:`CopilotStream.ready` says whether the
   buffers reach that far; the node waits for them up to its timeouts.
3. The label model classifies the window (its state probabilities go to the machine, which in
   label-model mode may move), the critic scores the point given the machine's state, and the
   threshold of the machine's state (or UNRELY's) for the machine's current mode decides.

A point from another decoder than the copilot's is not judged: verdict not accepted, counted.
Gaps in first_sample reset the EEG filter and buffer (no window spans a gap); a stream that starts
over (first_sample going back) resets everything.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .copilot import MODES, SENSOR_CHANNELS, Copilot
from .state_machine import MODE_LABEL_MODEL
from .states import N_STATES, STATE_NAMES

__all__ = ["DecodedPoint", "Verdict", "StreamCounters", "CopilotStream", "REASON_OK", "REASON_UNMATCHED",
           "REASON_NAN_WINDOW", "REASON_FOREIGN_DECODER"]

REASON_OK = "ok"
REASON_UNMATCHED = "unmatched_window"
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
        y = np.asarray(self.y_m, np.float64)
        return 0.5 * (y[:3] + y[3:])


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
class StreamCounters:
    """What the streaming copilot counts (published on /diagnostics)."""

    points: int = 0
    accepted: int = 0
    rejected: int = 0
    unmatched_windows: int = 0
    nan_windows: int = 0
    foreign_decoder_points: int = 0
    late_points: int = 0
    eeg_frames: int = 0
    eeg_samples: int = 0
    eeg_gaps: int = 0
    emg_frames: int = 0
    emg_samples: int = 0
    emg_gaps: int = 0
    stream_restarts: int = 0
    sensor_frames: int = 0
    sensor_samples: int = 0
    sensor_samples_dropped: int = 0
    sensor_timeouts: int = 0
    bad_frames: int = 0
    events: int = 0
    late_events: int = 0
    points_in_label_mode: int = 0

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class _RowBuffer:
    """Filtered EEG rows with absolute indices [start, end), trimmed to a maximum length."""

    def __init__(self, n_channels: int, max_rows: int):
        self.n_channels = n_channels
        self.max_rows = max_rows
        self.clear(0)

    def clear(self, start: int) -> None:
        self.start = int(start)
        self.data = np.zeros((0, self.n_channels), np.float32)

    @property
    def end(self) -> int:
        return self.start + self.data.shape[0]

    def append(self, rows: np.ndarray) -> None:
        self.data = np.concatenate([self.data, rows.astype(np.float32, copy=False)]) if self.data.size else \
            np.array(rows, np.float32)
        extra = self.data.shape[0] - self.max_rows
        if extra > 0:
            self.data = self.data[extra:]
            self.start += extra

    def get(self, first: int, last: int) -> np.ndarray | None:
        a, b = int(first) - self.start, int(last) + 1 - self.start
        if a < 0 or b > self.data.shape[0] or b <= a:
            return None
        return self.data[a:b]


class CopilotStream:
    """Causal streaming copilot for one :class:`~copilot_node.copilot.Copilot`.

    Parameters
    ----------
    copilot : Copilot
    use_sensors : bool
        Drive the state machine with /sensors/grasp and the LED events; False: label model alone.
    max_buffer_s : float
        EEG kept for matching windows (s); a point older than that is unmatched.
    log : callable(level, message), optional
        'info' / 'warn' / 'error' messages (the node passes its logger).
    """

    def __init__(self, copilot: Copilot, *, use_sensors: bool = True, max_buffer_s: float = 10.0,
                 log: Callable[[str, str], None] | None = None):
        from bci_data.preprocessing import FilterSettings, make_eeg_preprocessor, make_emg_preprocessor

        if not isinstance(copilot, Copilot):
            raise TypeError(f"copilot must be a Copilot, got {type(copilot).__name__}")
        if not (isinstance(max_buffer_s, (int, float)) and max_buffer_s * copilot.eeg_rate_hz > copilot.window):
            raise ValueError(f"max_buffer_s must hold at least one window ({copilot.window} samples), "
                             f"got {max_buffer_s!r}")
        self.copilot = copilot
        self.use_sensors = bool(use_sensors)
        self._log = log or (lambda level, msg: None)
        settings = FilterSettings.from_dict((copilot.meta.get("filters") or {}).get("settings"))
        self._make_pre = lambda: make_eeg_preprocessor(len(copilot.eeg_channels), copilot.eeg_rate_hz, settings)
        self.uses_emg = copilot.uses_emg
        if self.uses_emg:
            self._make_emg_pre = lambda: make_emg_preprocessor(len(copilot.emg_channels), copilot.emg_rate_hz,
                                                               copilot.eeg_rate_hz, settings)
            self._emg_factor = int(round(copilot.emg_rate_hz / copilot.eeg_rate_hz))
        self._max_rows = int(max_buffer_s * copilot.eeg_rate_hz)
        self.counters = StreamCounters()
        self.last_reason = ""
        self._reset_stream()

    # ------------------------------------------------------------------ state
    def _reset_stream(self) -> None:
        self._pre = self._make_pre()
        self._buf = _RowBuffer(len(self.copilot.eeg_channels), self._max_rows)
        self._eeg_next: int | None = None
        if self.uses_emg:
            self._emg_pre = self._make_emg_pre()
            self._emg_buf = _RowBuffer(len(self.copilot.emg_channels), self._max_rows)
            self._emg_next: int | None = None  # next expected EMG input sample (EMG rate)
        self.machine = self.copilot.new_machine(use_sensors=self.use_sensors, log=self._log, keep_history=True)
        self._sensor_q: collections.deque = collections.deque()  # (first_sample, float64 array (n, 3))
        self._sensor_next: int | None = None
        self._event_q: list = []  # (sample_index, order, name), kept sorted

    @property
    def eeg_end(self) -> int:
        """One past the newest EEG sample index received (0 before any)."""
        return self._buf.end if self._eeg_next is not None else 0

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
        eeg_ok = self._eeg_next is not None and self._eeg_next > last
        if self.uses_emg:
            eeg_ok = eeg_ok and self._emg_next is not None and self._emg_buf.end > last
        sens_ok = (not self.use_sensors) or (self._sensor_next is not None and self._sensor_next > last)
        return eeg_ok, sens_ok

    # ------------------------------------------------------------------ inputs
    def push_eeg(self, first_sample: int, data_uv: np.ndarray, channel_names: Sequence[str] | None = None,
                 rate_hz: float | None = None) -> None:
        """An EEG chunk (n x C, uV) starting at absolute sample ``first_sample``."""
        data = np.asarray(data_uv, dtype=np.float32)
        if channel_names is not None and tuple(channel_names) != self.copilot.eeg_channels:
            self._bad(f"EEG frame channels {list(channel_names)[:4]}... differ from the copilot's "
                      f"{list(self.copilot.eeg_channels)[:4]}... ({len(self.copilot.eeg_channels)} channels)")
            return
        if rate_hz is not None and abs(float(rate_hz) - self.copilot.eeg_rate_hz) > 1e-6:
            self._bad(f"EEG frame at {rate_hz} Hz, the copilot expects {self.copilot.eeg_rate_hz} Hz")
            return
        if data.ndim != 2 or data.shape[1] != len(self.copilot.eeg_channels):
            self._bad(f"EEG frame has shape {data.shape}, expected (n, {len(self.copilot.eeg_channels)})")
            return
        first_sample = int(first_sample)
        if self._eeg_next is not None and first_sample != self._eeg_next:
            if first_sample < self._eeg_next:
                self.counters.stream_restarts += 1
                self._log("warn", f"EEG first_sample went back from {self._eeg_next} to {first_sample}: "
                          "the stream started over; copilot state reset")
                self._reset_stream()
            else:
                self.counters.eeg_gaps += 1
                self._log("warn", f"EEG gap: expected sample {self._eeg_next}, got {first_sample} "
                          f"({first_sample - self._eeg_next} samples missing); filter and buffer reset")
                self._pre = self._make_pre()
                self._buf.clear(first_sample)
        if self._eeg_next is None or self._buf.data.shape[0] == 0:
            self._buf.clear(first_sample)
        self.counters.eeg_frames += 1
        self.counters.eeg_samples += data.shape[0]
        if data.shape[0]:
            self._buf.append(self._pre.process(data))
        self._eeg_next = first_sample + data.shape[0]

    def push_emg(self, first_sample: int, data: np.ndarray, channel_names: Sequence[str] | None = None,
                 rate_hz: float | None = None) -> None:
        """An EMG chunk (m x C_emg, as recorded) starting at ``first_sample`` counted at the EMG rate.

        Ignored by a copilot whose networks read no EMG.
        """
        if not self.uses_emg:
            return
        c = self.copilot
        data = np.asarray(data, dtype=np.float32)
        if channel_names is not None and tuple(channel_names) != c.emg_channels:
            self._bad(f"EMG frame channels {list(channel_names)} differ from the copilot's {list(c.emg_channels)}")
            return
        if rate_hz is not None and abs(float(rate_hz) - c.emg_rate_hz) > 1e-6:
            self._bad(f"EMG frame at {rate_hz} Hz, the copilot expects {c.emg_rate_hz} Hz")
            return
        if data.ndim != 2 or data.shape[1] != len(c.emg_channels):
            self._bad(f"EMG frame has shape {data.shape}, expected (n, {len(c.emg_channels)})")
            return
        first_sample = int(first_sample)
        if self._emg_next is None or first_sample != self._emg_next:
            if self._emg_next is not None:
                self.counters.emg_gaps += 1
                self._log("warn", f"EMG gap: expected sample {self._emg_next}, got {first_sample}; EMG filter and "
                          "buffer reset")
            self._emg_pre = self._make_emg_pre()
            self._emg_buf.clear(-(-first_sample // self._emg_factor))
        self.counters.emg_frames += 1
        self.counters.emg_samples += data.shape[0]
        first_out, rows = self._emg_pre.process_indexed(data, first_sample)
        if rows.shape[0]:
            if self._emg_buf.data.shape[0] == 0:
                self._emg_buf.clear(first_out)
            self._emg_buf.append(rows)
        self._emg_next = first_sample + data.shape[0]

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
        arr = arr[:, [names.index(c) for c in SENSOR_CHANNELS]]
        first_sample = int(first_sample)
        if self._sensor_next is not None and first_sample < self._sensor_next:
            skip = self._sensor_next - first_sample
            if skip >= arr.shape[0]:
                self.counters.sensor_samples_dropped += arr.shape[0]
                return
            self.counters.sensor_samples_dropped += skip
            arr, first_sample = arr[skip:], self._sensor_next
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
        sample_index = int(sample_index)
        order = {"trial_start": 0, "led_on": 1, "led_off": 2, "trial_end": 3}[name]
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
            for i in range(n_feed):
                row = arr[i]
                m.on_sensor_sample(first + i, {SENSOR_CHANNELS[0]: row[0], SENSOR_CHANNELS[1]: row[1],
                                               SENSOR_CHANNELS[2]: row[2]})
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
        c = self.copilot
        self.counters.points += 1
        last = int(point.window_last_sample)
        first = int(point.window_first_sample)
        if last < self.machine.last_sample:
            self.counters.late_points += 1
        # everything received up to the point's last sample goes in first (with the sensors still
        # live), so that only samples that arrive after a silence bring the sensors back
        self._advance(last)
        if sensors_stale and self.use_sensors and self.machine.sensors_live:
            self.counters.sensor_timeouts += 1
            self.machine.set_sensors_live(False, f"no sensor sample up to {last} in time; newest is "
                                          f"{self.sensor_end - 1}", last)
        if self.mode == MODE_LABEL_MODEL:
            self.counters.points_in_label_mode += 1
        if str(point.model_id) != c.decoder_id:
            self.counters.foreign_decoder_points += 1
            return self._reject(point, REASON_FOREIGN_DECODER,
                                f"point from decoder {point.model_id}, but this copilot belongs to decoder "
                                f"{c.decoder_id}: not judged, not accepted")
        win = self._buf.get(first, last) if last - first + 1 == c.window else None
        ewin = None
        if win is not None and self.uses_emg:
            ewin = self._emg_buf.get(first, last)
            if ewin is None:
                win = None
        if win is None:
            self.counters.unmatched_windows += 1
            return self._reject(point, REASON_UNMATCHED,
                                f"no EEG window {first}..{last} ({last - first + 1} samples; copilot window "
                                f"{c.window}) in the EEG{'/EMG' if self.uses_emg else ''} buffer "
                                f"[{self._buf.start}, {self._buf.end}): not accepted")
        if not np.isfinite(win).all() or (ewin is not None and not np.isfinite(ewin).all()):
            self.counters.nan_windows += 1
            return self._reject(point, REASON_NAN_WINDOW,
                                f"EEG window {first}..{last} holds non-finite samples: not accepted")
        x = np.ascontiguousarray(win.T[None])  # (1, C, T)
        xe = None if ewin is None else np.ascontiguousarray(ewin.T[None])  # (1, C_emg, T)
        probs = c.label_probabilities(x, xe)[0]
        cls = self.machine.on_label(last, probs)
        state = self.machine.state
        y = np.asarray(point.y_m, np.float64).reshape(1, 6)
        conf = float(c.confidence(x, xe, y, np.array([state]))[0])
        unrely, thr, acc = c.decide(np.array([conf]), np.array([state]), np.array([cls]), [self.mode])
        v = Verdict(point, int(state), int(cls), probs, bool(unrely[0]), conf, float(thr[0]), bool(acc[0]),
                    self.mode)
        if v.accepted:
            self.counters.accepted += 1
        else:
            self.counters.rejected += 1
        self.last_reason = REASON_OK
        return v

    def _reject(self, point: DecodedPoint, reason: str, message: str) -> Verdict:
        self.counters.rejected += 1
        self.last_reason = reason
        self._log("warn", message)
        state = self.machine.state
        thr = self.copilot.thresholds[self.mode].for_point(state, False)
        return Verdict(point, int(state), int(state), np.full(N_STATES, np.nan), False, float("nan"), float(thr),
                       False, self.mode, reason)

    def _bad(self, message: str) -> None:
        self.counters.bad_frames += 1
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
                  "decoder_id": self.copilot.decoder_id, "copilot_id": self.copilot.copilot_id})
        for m in MODES:
            d[f"thresholds_{m}"] = " ".join(f"{k}={v:.3f}" for k, v in self.copilot.thresholds[m].to_dict().items())
        return d
