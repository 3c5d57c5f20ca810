"""Observers step aside for the control loop: niceness up and, on Linux, SCHED_IDLE."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

PROBE = """
import os, threading
from musclenet.protocol.runtime.priority import yield_cpu_to_control_loop
before = os.nice(0)
yield_cpu_to_control_loop({n})
seen = []
t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))  # threads inherit it
t.start(); t.join()
print(before, os.nice(0) - before, os.sched_getscheduler(0), seen[0])
"""


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="no SCHED_IDLE on this platform")
@pytest.mark.parametrize("niceness", [10, 0])
def test_observer_priority(niceness: int) -> None:
    out = subprocess.run([sys.executable, "-c", PROBE.format(n=niceness)], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    before, raised, policy, thread_policy = (int(x) for x in out)
    expected = os.SCHED_IDLE if niceness else os.SCHED_OTHER
    assert (raised, policy, thread_policy) == (min(niceness, 19 - before), expected, expected)
