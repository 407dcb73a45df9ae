"""bci_common.realtime: a node's SCHED_FIFO priority from its environment, taken or refused in words."""
import os
import subprocess
import sys

import pytest

from bci_common import realtime

_SHOW = """
import os, threading
from bci_common import realtime
go = threading.Event()
before = threading.Thread(target=go.wait)  # a thread that was there before (a library's pool)
before.start()
held, how = realtime.apply_priority(realtime.requested_priority())
seen = []
t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(threading.get_native_id())))
t.start(); t.join()
fifo = os.SCHED_FIFO
print(held, os.sched_getscheduler(0) == fifo, seen[0] == fifo, os.sched_getscheduler(before.native_id) == fifo,
      how, sep="|")
go.set()
"""


def _fifo_allowed() -> bool:
    return realtime.probe_priority(30)[0]


def _show(env_value: str, prefix=()) -> list[str]:
    env = dict(os.environ, **{realtime.ENV: env_value})
    r = subprocess.run([*prefix, sys.executable, "-c", _SHOW], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().split("|")


def test_the_priority_asked_for_is_read_and_a_wrong_one_named():
    assert realtime.requested_priority({}) == 0
    assert realtime.requested_priority({realtime.ENV: ""}) == 0
    assert realtime.requested_priority({realtime.ENV: " 40 "}) == 40
    for bad in ("fast", "120", "-1", "4.5"):
        with pytest.raises(ValueError, match=rf"{realtime.ENV} is '{bad}'; expected a SCHED_FIFO priority in 1..99"):
            realtime.requested_priority({realtime.ENV: bad})
    assert realtime.apply_priority(0) == (False, "time-shared (not asked for)")


@pytest.mark.skipif(not _fifo_allowed(), reason="this user may not take SCHED_FIFO")
def test_the_process_every_thread_it_has_and_every_thread_it_starts_after_run_fifo():
    held, main_fifo, thread_fifo, before_fifo, how = _show("30")
    assert (held, main_fifo, thread_fifo, before_fifo, how) == ("True", "True", "True", "True", "SCHED_FIFO priority 30")
    assert realtime.describe_process(os.getpid()).startswith("time-shared, nice ")  # this one untouched


def test_a_refusal_is_said_with_the_remedy_and_the_process_goes_on_time_shared(without_sys_nice):
    held, main_fifo, thread_fifo, before_fifo, how = _show("30", prefix=without_sys_nice)
    assert (held, main_fifo, thread_fifo, before_fifo) == ("False", "False", "False", "False")
    assert how.startswith("time-shared: SCHED_FIFO priority 30 refused (Operation not permitted); to allow it")
    assert "rtprio" in how and "SYS_NICE" in how


def test_a_probe_leaves_the_caller_as_it_was():
    held, how = realtime.probe_priority(30)
    assert how == ("SCHED_FIFO priority 30" if held else how) and how.startswith(("SCHED_FIFO", "time-shared: "))
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert realtime.describe_process(os.getpid()).startswith("time-shared, nice ")


def test_a_process_is_described_in_words():
    assert realtime.describe_process(os.getpid()) == f"time-shared, nice {os.getpriority(os.PRIO_PROCESS, 0)}"
    assert realtime.describe_process(2 ** 22 + 12345).startswith("unknown (")  # no such process


def test_a_node_given_a_wrong_priority_stops_at_start_naming_it():
    env = dict(os.environ, **{realtime.ENV: "fast"})
    r = subprocess.run([sys.executable, "-m", "eeg_source_node.replay_node"], env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
    assert f"fatal: {realtime.ENV} is 'fast'; expected a SCHED_FIFO priority in 1..99, or 0 (time-shared)" in r.stderr
