"""Observers step aside for the control loop: the process niced, its main thread (and what
that thread starts later) in SCHED_IDLE, threads started before (Zenoh's I/O) not idle."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = """
import os, threading
from musclenet.nodes.runtime import idle_this_thread, yield_cpu_to_control_loop
def policy_of_new_thread():
    seen = []
    t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
    t.start(); t.join()
    return seen[0]
before = os.nice(0)
yield_cpu_to_control_loop({n})
io_policy = []
ready, go = threading.Event(), threading.Event()
def io_thread():  # started before idle_this_thread, like Zenoh's I/O threads
    ready.set(); go.wait(); io_policy.append(os.sched_getscheduler(0))
io = threading.Thread(target=io_thread); io.start(); ready.wait()
idle_this_thread({n})
go.set(); io.join()
print(before, os.nice(0) - before, os.sched_getscheduler(0), policy_of_new_thread(), io_policy[0])
"""


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="no SCHED_IDLE on this platform")
@pytest.mark.parametrize("niceness", [10, 0])
def test_observer_priority(niceness: int) -> None:
    out = subprocess.run([sys.executable, "-c", PROBE.format(n=niceness)], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    before, raised, main, later, earlier = (int(x) for x in out)
    idle = os.SCHED_IDLE if niceness else os.SCHED_OTHER
    assert raised == min(niceness, 19 - before)
    assert (main, later, earlier) == (idle, idle, os.SCHED_OTHER)
