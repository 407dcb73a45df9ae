"""The monitor's per-window record: on disk as it comes, read back as the same values, so the report gives
the figures it gave from lists in memory, while the record's own memory stays flat however long the run."""
from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest

from pipeline.monitor import HAND_FIELDS, VERDICT_FIELDS, Recording
from pipeline.report import build_report
from pipeline.sample_table import SampleTable
from pipeline.window_record import HAND_DTYPE, VERDICT_DTYPE, WindowRecord

STATES = ("SEARCHING", "LIFTING", "HOLDING", "PUTTING", "RETURNING")


def _rows(n: int, seed: int = 0):
    """n hands and their verdicts as the monitor's callbacks build them (tuples in field order)."""
    rng = np.random.default_rng(seed)
    hands, verdicts = [], []
    for k in range(n):
        last = 249 + 50 * k
        mid = tuple(float(x) for x in rng.normal([0.0, 0.25, 0.07], 0.03))
        hands.append((last, 0.2, mid, tuple(float(x) for x in rng.normal(size=3)), tuple(float(x) for x in rng.normal(size=3)),
                      float(rng.uniform(0.001, 0.02)), 10**18 + k, 10**18 + k - 5000, 10**18 + k + 7000, int(1 + k % 4)))
        state = int(rng.integers(0, 5))
        hops = tuple(int(10**18 + k * 100 + j * 1000) for j in range(8))
        verdicts.append((last, state, STATES[state], int(rng.integers(0, 5)), float(rng.uniform()), float(rng.uniform()),
                         bool(rng.uniform() < 0.6), bool(rng.uniform() < 0.3), mid, float(rng.uniform(0.002, 0.03)),
                         10**18 + k, 10**18 + k + 9000, hops, int(1 + k % 3)))
    return hands, verdicts


def test_field_orders_are_the_monitors():
    assert HAND_DTYPE.names == HAND_FIELDS and VERDICT_DTYPE.names == VERDICT_FIELDS


def test_rows_come_back_as_they_were_written_and_the_summary_counts_them(tmp_path):
    hands, verdicts = _rows(300)
    rec = WindowRecord(tmp_path / "record")
    for h, v in zip(hands, verdicts):
        rec.add_hand(h)
        rec.add_verdict(v)
    true = np.random.default_rng(1).normal(size=(20_000, 3)).astype(np.float32)
    rec.add_true_mid(0, true[:12_000])
    rec.add_true_mid(12_000, true[12_000:])
    rec.add_true_mid(500, np.zeros((10, 3)))  # a restarted source writes samples again: the last rows hold
    assert rec.read_hands() == [dict(zip(HAND_FIELDS, h)) for h in hands]
    assert rec.read_verdicts() == [dict(zip(VERDICT_FIELDS, v)) for v in verdicts]
    table = rec.read_true_mid()
    assert len(table) == 20_000
    np.testing.assert_array_equal(table.get(499), true[499])
    np.testing.assert_array_equal(table.get(505), np.zeros(3, np.float32))
    np.testing.assert_array_equal(table.get(19_999), true[19_999])
    s = rec.verdict_summary
    assert (s.n, s.accepted, s.max_batch) == (300, sum(v[6] for v in verdicts), 3)
    assert (rec.hand_summary.n, rec.hand_summary.max_batch, rec.hand_summary.last_last_sample) == (300, 4, hands[-1][0])
    rec.close()
    assert (tmp_path / "record" / "hands.bin").stat().st_size == 300 * HAND_DTYPE.itemsize


def _recording(hands, verdicts, true_mid) -> Recording:
    r = Recording(eeg_samples=len(hands) * 50, eeg_chunks=len(hands), true_mid=true_mid)
    r.hands = hands
    r.verdicts = verdicts
    return r


def test_the_report_from_the_record_is_the_report_from_lists_in_memory(tmp_path):
    hands, verdicts = _rows(400, seed=2)
    rng = np.random.default_rng(3)
    n_samples = 250 + 50 * 400 + 200
    true = (np.array([0.0, 0.25, 0.07]) + rng.normal(0, 0.03, (n_samples, 3))).astype(np.float32)
    in_memory = SampleTable()
    in_memory.put(0, true)
    rec = WindowRecord(tmp_path)
    for h, v in zip(hands, verdicts):
        rec.add_hand(h)
        rec.add_verdict(v)
    rec.add_true_mid(0, true)
    kw = dict(config={}, exit_codes={}, node_failures=[], wall_s=1.0, expected_windows=400,
              hold_start_mid_m=[0.0, 0.25, 0.07])
    want = build_report(_recording([dict(zip(HAND_FIELDS, h)) for h in hands],
                                   [dict(zip(VERDICT_FIELDS, v)) for v in verdicts], in_memory), **kw)
    got = build_report(_recording(rec.read_hands(), rec.read_verdicts(), rec.read_true_mid()), **kw)
    for key in ("counts", "decoded", "accepted", "executed", "copilot", "latency", "losses"):
        # as JSON: the same figures, NaN (no simulator here) the same NaN
        assert json.dumps(got[key], sort_keys=True) == json.dumps(want[key], sort_keys=True), key
    assert want["decoded"]["n"] == 400 and want["copilot"]["retained_fraction"] > 0


def test_the_records_memory_stays_flat_however_many_windows(tmp_path):
    hands, verdicts = _rows(50)
    rec = WindowRecord(tmp_path)
    kin = np.zeros((25, 3), np.float32)

    def one_minute_at_1x(start: int):  # 600 windows and 30,000 true-hand samples
        for k in range(600):
            rec.add_hand(hands[k % 50])
            rec.add_verdict(verdicts[k % 50])
        for j in range(1200):
            rec.add_true_mid(start + 25 * j, kin)

    one_minute_at_1x(0)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for minute in range(1, 11):
        one_minute_at_1x(30_000 * minute)
    grown = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    assert rec.hand_summary.n == 6600 and rec.true_mid.rows == 330_000
    # in lists, ten minutes at 1x held ~20 MB (6,000 hands and verdicts, 300,000 samples)
    assert grown < 64 * 1024, f"the record grew by {grown} bytes over ten minutes of windows"
    assert (tmp_path / "true_mid.bin").stat().st_size == pytest.approx(330_000 * 20, rel=0.01)

