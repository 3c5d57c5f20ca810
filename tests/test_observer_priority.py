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



IDLE_CHILD = """
import os, sys, threading, time
from musclenet.protocol.runtime import priority
priority.yield_cpu_to_control_loop(10)
threading.Thread(target=time.sleep, args=(60,), daemon=True).start()
print(len(os.listdir("/proc/self/task")), flush=True)
if sys.argv[1] == "self":
    print(priority.finish_here(), flush=True)
sys.stdin.read()  # until the parent closes our stdin
"""


def _threads(pid: int) -> list[int]:
    return [int(t) for t in os.listdir(f"/proc/{pid}/task")]


def _is_normal(pid: int, niceness: int) -> bool:
    return all(os.sched_getscheduler(t) == os.SCHED_OTHER and os.getpriority(os.PRIO_PROCESS, t) == niceness
               for t in _threads(pid))


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="no SCHED_IDLE on this platform")
@pytest.mark.parametrize("who", ["stopper", "self"])
def test_a_stopping_observer_gets_normal_priority_back(who: str) -> None:
    """Asked to stop on a busy machine, an idle-class niced observer would get no CPU to finish."""
    from musclenet.protocol.runtime.priority import let_finish

    child = subprocess.Popen([sys.executable, "-c", IDLE_CHILD, who], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    ours = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        assert child.stdout is not None
        n_threads = int(child.stdout.readline())
        assert n_threads >= 2
        if who == "self":
            assert int(child.stdout.readline()) == n_threads
        else:
            tids = _threads(child.pid)
            assert all(os.sched_getscheduler(t) == os.SCHED_IDLE for t in tids)
            assert all(os.getpriority(os.PRIO_PROCESS, t) > ours for t in tids)
            assert let_finish(child.pid) == len(tids)
        if os.geteuid() == 0:  # lowering a niceness needs the privilege
            assert _is_normal(child.pid, ours)
        else:
            assert all(os.sched_getscheduler(t) == os.SCHED_OTHER for t in _threads(child.pid))
        assert let_finish(child.pid) == 0  # nothing left to change
    finally:
        child.kill()
        child.wait()
    assert let_finish(child.pid) == 0  # a process that is gone is skipped


@pytest.mark.skipif(not hasattr(os, "SCHED_IDLE"), reason="no SCHED_IDLE on this platform")
def test_a_change_the_kernel_refuses_is_not_counted(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the privilege a niceness cannot be lowered: such a thread is skipped, not counted
    as changed (a second ``let_finish`` would otherwise report it again, every time)."""
    from musclenet.protocol.runtime import priority

    def refuse(*_: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(priority.os, "listdir", lambda _path: ["101", "102"])
    monkeypatch.setattr(priority.os, "sched_getscheduler",
                        lambda tid: os.SCHED_IDLE if tid == 101 else os.SCHED_OTHER)
    monkeypatch.setattr(priority.os, "sched_setscheduler", lambda *_: None)
    monkeypatch.setattr(priority.os, "getpriority", lambda *_: 10)
    monkeypatch.setattr(priority.os, "setpriority", refuse)
    assert priority._renice_threads(4242, 0) == 1  # 101's class changed; neither niceness could be
    monkeypatch.setattr(priority.os, "sched_setscheduler", refuse)
    assert priority._renice_threads(4242, 0) == 0
