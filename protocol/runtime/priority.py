"""How observer processes (recorder, scenario trace) step aside for the control loop."""
from __future__ import annotations

import argparse
import contextlib
import os

#: would otherwise compete with the plant and the limbs, which are on every tick's critical
#: path; observers only have to keep up on average (their queues absorb bursts).
OBSERVER_NICENESS = 10


def yield_cpu_to_control_loop(niceness: int) -> None:
    """Step aside for the control loop (call before any thread starts: threads inherit it).

    ``niceness`` > 0 raises this process's niceness by that much and, on Linux, moves it to
    the ``SCHED_IDLE`` class, which a waking plant or limb preempts at once; with nice 10
    alone the recorder doubled the realtime reflex latency's p99 (see docs/performance.md).
    Zenoh's I/O threads go idle too: keeping them at normal scheduling (tried) gave worse
    tails and no fewer drops. 0 changes nothing. A failure (no permission, no such class)
    is ignored.
    """
    if niceness > 0:
        with contextlib.suppress(OSError):
            os.nice(niceness)
        if hasattr(os, "SCHED_IDLE"):
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def add_observer_priority_argument(parser: argparse.ArgumentParser) -> None:
    """``--nice``: how an observer process steps aside (``yield_cpu_to_control_loop``)."""
    parser.add_argument("--nice", type=int, default=OBSERVER_NICENESS,
                        help="raise this observer's niceness by this much and use the idle "
                             "scheduling class, so the plant and limbs get the CPU first "
                             f"(default {OBSERVER_NICENESS}; 0 keeps normal priority)")
