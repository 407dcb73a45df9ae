"""The stream gate (bci_common.stream_lock): one source per stream, every frame checked first, resends
skipped, a restarted source taken once the old one's endpoint is gone, and the source history
(bci_common.history) a restarted node is sent again."""
from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from bci_common.history import FrameHistory
from bci_common.stream_lock import HandGate, StreamGate, bounded_list

NAMES = ["C3", "Cz", "C4"]


def frame(first, n=10, *, sid=7, rate=500.0, names=NAMES, data=None, flagged=(), unit="uV", frame_id=""):
    values = np.arange(n * len(names), dtype=np.float32) if data is None else np.asarray(data, np.float32).ravel()
    return SimpleNamespace(first_sample=first, n_samples=n, sampling_rate=rate, channel_names=list(names),
                           data=values, flagged_samples=list(flagged), unit=unit, stream_id=sid,
                           header=SimpleNamespace(frame_id=frame_id),
                           source_wall_time=SimpleNamespace(sec=0, nanosec=0))


class Graph:
    """The publishers a gate sees on its topic: (node name, gid)."""

    def __init__(self, *pubs):
        self.pubs = list(pubs)

    def __call__(self, topic):
        return list(self.pubs)


def test_malformed_frames_are_refused_by_reason_and_change_nothing():
    g = StreamGate("eeg/raw", rate_hz=500.0, unit="uV")
    assert g.admit(frame(0)).kind == "start"
    bad = [frame(10, data=np.zeros(5)),                         # data_length
           frame(10, n=2 ** 31, data=np.zeros(30)),              # data_length (n_samples 2^31)
           frame(10, names=[]),                                  # no_channels
           frame(10, rate=float("nan")), frame(10, rate=0.0), frame(10, rate=-500.0),  # rate
           frame(10, data=np.full(30, np.nan)),                  # unflagged_nonfinite
           frame(10, flagged=[10]),                              # flagged_rows
           frame(10, unit="V"),                                  # unit
           frame(10, rate=250.0),                                # rate_mismatch
           frame(10, names=["C3", "Cz", "Pz"]),                  # channels_mismatch
           frame(10, frame_id="map"),                            # frame (the source's is '')
           frame(2 ** 63 - 5),                                   # first_sample_range
           frame(10 + 500 * 60)]                                 # first_sample_jump
    for f in bad:
        assert g.admit(f) is None
    assert dict(g.lock.refused) == {"data_length": 2, "no_channels": 1, "rate": 3, "unflagged_nonfinite": 1,
                                    "flagged_rows": 1, "unit": 1, "rate_mismatch": 1, "channels_mismatch": 1, "frame": 1,
                                    "first_sample_range": 1, "first_sample_jump": 1}
    assert g.next == 10 and g.admit(frame(10)).kind == "contiguous"  # the stream goes on where it was


def test_a_second_source_is_refused_and_named_the_first_is_kept():
    graph = Graph(("/eeg_source", b"a"))
    g = StreamGate("eeg/raw", publishers=graph)
    assert g.admit(frame(0, sid=1)) is not None
    graph.pubs.append(("/intruder", b"b"))
    for k in range(5):
        assert g.admit(frame(0, sid=2)) is None  # its own sample counter, well formed
        assert g.admit(frame(10 + 10 * k, sid=1)).kind == "contiguous"
    assert g.lock.refused["foreign_source"] == 5 and g.next == 60
    assert g.lock.foreign[2].publishers == ("/intruder",) and g.lock.foreign[2].frames == 5
    assert "/intruder" in g.lock.new_foreign[0] and "second source" in g.lock.new_foreign[0]


def test_a_restarted_source_is_taken_once_its_old_endpoint_is_gone():
    graph = Graph(("/eeg_source", b"a"))
    g = StreamGate("eeg/raw", publishers=graph, restart_silence_s=0.05)
    g.admit(frame(0, sid=1))
    graph.pubs = [("/eeg_source", b"c")]  # the old process's writer went with it; a new one came
    assert g.admit(frame(0, sid=3)) is None  # too soon after the last frame of the source taken
    time.sleep(0.06)
    taken = g.admit(frame(0, sid=3))
    assert taken is not None and taken.kind == "restart" and g.lock.restarts == 1


def test_resent_frames_are_skipped_and_an_overlap_cut():
    g = StreamGate("eeg/raw")
    for k in range(5):
        g.admit(frame(10 * k))
    assert g.admit(frame(20)) is None and g.lock.resent_skipped == 1
    cut = g.admit(frame(45))  # rows 45..54: 50..54 are new
    assert cut.first_sample == 50 and cut.data.shape == (5, 3) and cut.row_offset == 5
    assert not g.lock.refused


def test_a_source_that_really_jumped_is_followed_after_reanchor_s():
    g = StreamGate("eeg/raw", max_jump_s=1.0, reanchor_s=0.1)
    g.admit(frame(0))
    far = 10_000
    kinds = [g.admit(frame(far + 10 * k)) for k in range(6)]
    assert [k is None for k in kinds] == [True] * 4 + [False, False]
    assert kinds[4].kind == "reanchor" and g.lock.refused["first_sample_jump"] == 4


def hand(last, *, model="cnn-1", frame_id="way_eeg_gal", x=0.1):
    p = SimpleNamespace(x=x, y=0.2, z=0.3)
    return SimpleNamespace(index=p, thumb=p, midpoint=p, header=SimpleNamespace(frame_id=frame_id),
                           window_first_sample=last - 249, window_last_sample=last, model_id=model)


def test_hand_gate_refuses_nan_unknown_frames_other_decoders_and_skips_resends():
    g = HandGate("decoder/hand", ("way_eeg_gal", "panda_link0"))
    assert g.admit(hand(249))
    assert not g.admit(hand(299, x=float("nan")))
    assert not g.admit(hand(299, frame_id="map"))
    assert not g.admit(hand(299, model="other"))
    assert not g.admit(hand(249))  # already had
    assert g.admit(hand(299))
    assert dict(g.lock.refused) == {"nonfinite_point": 1, "frame": 1, "foreign_source": 1}
    assert g.lock.resent_skipped == 1
    g.forget()  # the EEG stream restarted: the same window ends are new windows
    assert g.admit(hand(249))


def test_history_resends_from_a_sample_and_counts_what_it_no_longer_holds():
    h = FrameHistory(500.0, hold_s=1.0)
    for k in range(200):  # 4 s of 10-sample frames: the last second is held
        h.add("eeg", frame(10 * k))
    sent = []
    r = h.resend(1500, lambda s, m: sent.append(m.first_sample))
    assert sent[0] == 1500 and sent[-1] == 1990 and r.not_held == 0 and r.messages == 50
    r = h.resend(0, lambda s, m: None)
    assert r.not_held == 1500  # samples 0..1499 are gone


def test_bounded_list():
    assert bounded_list(range(8), 3) == "0, 1, 2 and 5 more"
    with pytest.raises(TypeError):
        bounded_list(None)
