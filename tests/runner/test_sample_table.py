"""The monitor's record of the true hand: rows by sample index in a fixed-cost table, as a dict would hold them."""
import numpy as np

from pipeline.report import match_truth
from pipeline.sample_table import SampleTable


def test_it_holds_what_a_dict_of_rows_holds_in_any_order_with_rewrites():
    rng = np.random.default_rng(0)
    table, ref = SampleTable(3, capacity=16), {}
    starts = [1000, 1010, 1020, 980, 2000, 0, 1005, 1000]  # out of order, a jump, a restart at 0, rewrites
    for first in starts:
        rows = rng.normal(size=(10, 3)).astype(np.float32)
        table.put(first, rows)
        for i, r in enumerate(rows):
            ref[first + i] = r
    assert len(table) == len(ref)
    for k in range(-5, 2020):
        got = table.get(k)
        assert (got is None) == (k not in ref), k
        if got is not None:
            assert np.array_equal(got, ref[k]), k
    idx, rows = table.arrays()
    assert idx.tolist() == sorted(ref) and np.array_equal(rows, np.array([ref[k] for k in sorted(ref)]))
    # the report's matching reads it as it read the dict
    items = [dict(last=k - 100, delay_s=0.2, mid=(0.0, 0.0, 0.0)) for k in (1002, 1500, 2005)]
    assert [k for k in match_truth(items, table)[2]] == [k for k in match_truth(items, ref)[2]] == [0, 2]


def test_an_hour_at_500_hz_costs_megabytes_not_hundreds():
    table = SampleTable(3)
    rows = np.zeros((10, 3), np.float32)
    for first in range(0, 3600 * 500, 10):
        table.put(first, rows)
    assert len(table) == 1_800_000
    assert table.nbytes < 2 * 1_800_000 * 13 + 1  # 12 bytes of row and one of flag per sample, at most doubled
