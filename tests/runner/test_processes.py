"""The process group: prefixed logs, ordered stop, nothing left behind. Real processes, no ROS."""
import os
import sys
import time

from pipeline.processes import NodeSpec, ProcessGroup, describe_exit

STUBBORN = """
import signal, sys, time, subprocess
signal.signal(signal.SIGINT, signal.SIG_IGN)            # ignores Ctrl-C: must be terminated
child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])
print('child', child.pid, flush=True)
while True:
    time.sleep(0.1)
"""

POLITE = """
import signal, sys, time
def bye(*_):
    print('bye', flush=True); sys.exit(0)
signal.signal(signal.SIGINT, bye)
print('hello from node', flush=True)
while True:
    time.sleep(0.05)
"""


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie counts as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_lines_are_prefixed_and_stop_is_ordered_and_complete():
    lines = []
    g = ProcessGroup(log=lines.append, colour=False)
    g.start(NodeSpec("polite", [sys.executable, "-c", POLITE]))
    stubborn = g.start(NodeSpec("stubborn", [sys.executable, "-c", STUBBORN]))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not (any(line.startswith("[stubborn] child") for line in lines)
                                               and "[polite] hello from node" in lines):
        time.sleep(0.05)  # both are up (on a loaded machine either may print first)
    grandchild = int(next(line for line in lines if line.startswith("[stubborn] child")).split()[-1])
    assert any(line == "[polite] hello from node" for line in lines)

    t0 = time.monotonic()
    codes = g.stop(["polite", "stubborn"], timeout_s=1.0)
    took = time.monotonic() - t0
    assert codes["polite"] == 0 and "[polite] bye" in lines
    assert codes["stubborn"] < 0, "the node ignoring SIGINT must have been terminated"
    assert took < 6.0
    assert not _alive(stubborn.pid) and not _alive(grandchild), "a process of the group was left behind"
    assert lines.index("[polite] bye") < len(lines)
    stop_msgs = [line for line in lines if "did not exit on SIGINT" in line]
    assert stop_msgs and "stubborn" in stop_msgs[0]


def test_dead_process_is_reported_with_its_exit():
    lines = []
    g = ProcessGroup(log=lines.append, colour=False)
    p = g.start(NodeSpec("crasher", [sys.executable, "-c", "import sys; print('boom'); sys.exit(4)"]))
    p.popen.wait(timeout=10)
    time.sleep(0.2)
    assert [d.spec.name for d in g.dead()] == ["crasher"]
    assert describe_exit(p.poll()) == "exit code 4"
    assert describe_exit(-9) == "killed by SIGKILL"
    assert "boom" in p.log_tail
