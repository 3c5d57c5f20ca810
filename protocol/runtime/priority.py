"""How observer processes (recorder, scenario trace) step aside for the control loop."""
from __future__ import annotations

import argparse
import contextlib
import os

#: would otherwise compete with the plant and the limbs, which are on every tick's critical
#: path; observers only have to keep up on average (their queues absorb bursts).
OBSERVER_NICENESS = 10


#: this process's niceness before ``yield_cpu_to_control_loop`` raised it (None: not raised)
_niceness_before: int | None = None


def yield_cpu_to_control_loop(niceness: int) -> None:
    """Step aside for the control loop (call before any thread starts: threads inherit it).

    ``niceness`` > 0 raises this process's niceness by that much and, on Linux, moves it to
    the ``SCHED_IDLE`` class, which a waking plant or limb preempts at once; with nice 10
    alone the recorder doubled the realtime reflex latency's p99 (see docs/performance.md).
    Zenoh's I/O threads go idle too: keeping them at normal scheduling (tried) gave worse
    tails and no fewer drops. 0 changes nothing. A failure (no permission, no such class)
    is ignored.
    """
    global _niceness_before
    if niceness > 0:
        with contextlib.suppress(OSError):
            before = os.getpriority(os.PRIO_PROCESS, 0)
            os.nice(niceness)
            _niceness_before = before
        if hasattr(os, "SCHED_IDLE"):
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def let_finish(pid: int) -> int:
    """Before asking observer ``pid`` to stop: give its threads normal scheduling at our niceness.

    An idle-class (or niced) process gets next to no CPU while other work keeps the cores busy,
    so an observer told to stop there could not even run its signal handler, let alone drain,
    flush and close within the grace period (seen: a recorder killed after 10 s at load 24,
    and, still at nice 10, after 20 s at load 38). Once stopping, it no longer competes with a
    control loop. Returns the number of threads changed; a thread that is gone, a process we
    may not change (lowering a niceness needs the privilege), or a platform without the class
    is skipped.
    """
    return _renice_threads(pid, os.getpriority(os.PRIO_PROCESS, 0))


def finish_here() -> int:
    """``let_finish`` for this process, at the niceness it had before it stepped aside."""
    if _niceness_before is None:
        return 0
    return _renice_threads(os.getpid(), _niceness_before)


def _renice_threads(pid: int, niceness: int) -> int:
    if not hasattr(os, "SCHED_IDLE"):
        return 0
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return 0
    changed = 0
    for tid in tids:  # each change on its own: a refused one (no privilege) is not counted
        done = False
        with contextlib.suppress(OSError):
            if os.sched_getscheduler(tid) == os.SCHED_IDLE:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                done = True
        with contextlib.suppress(OSError):
            if os.getpriority(os.PRIO_PROCESS, tid) > niceness:
                os.setpriority(os.PRIO_PROCESS, tid, niceness)
                done = True
        changed += done
    return changed


def add_observer_priority_argument(parser: argparse.ArgumentParser) -> None:
    """``--nice``: how an observer process steps aside (``yield_cpu_to_control_loop``)."""
    parser.add_argument("--nice", type=int, default=OBSERVER_NICENESS,
                        help="raise this observer's niceness by this much and use the idle "
                             "scheduling class, so the plant and limbs get the CPU first "
                             f"(default {OBSERVER_NICENESS}; 0 keeps normal priority)")
