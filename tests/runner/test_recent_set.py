"""The monitor's memory of judged windows is bounded and forgets on a restart of the source."""
from pipeline.monitor import RecentSet


def test_recent_windows_are_remembered_up_to_the_bound_and_cleared_on_a_restart():
    seen = RecentSet(3)
    for w in (49, 99, 149, 99):  # a window judged again is not added twice
        seen.add(w)
    assert 49 in seen and 99 in seen and 149 in seen
    seen.add(199)  # the oldest goes: constant memory over a run of any length
    assert 49 not in seen and 199 in seen
    seen.clear()  # a restarted source: its windows' ends come again as new windows
    assert 99 not in seen and 199 not in seen
    seen.add(49)
    assert 49 in seen
