"""A control loop watched from a thread of its own: stalls are reported, a stuck stop still ends.

A loop calls ``beat()`` at every iteration, including the short waits inside one (one store
of a float: free on the hot path). A daemon thread checks the last beat every ``check_s``:

* no beat for more than ``stall_s``: ``report("loop_stalled", ...)`` once, with the gap;
* beating again after that: ``report("loop_resumed", ...)`` with the stall's length;
* the stop flag set and still no beat ``stop_grace_s`` later (a main thread parked in a wait
  nothing will end): ``report("stop_forced", ...)``, then ``force_exit()`` (by default
  ``os._exit(EXIT_STUCK)``: the interpreter cannot unwind a thread that never returns, and a
  process that ignores its stop is worse than one that exits uncleanly).

The thread needs the GIL to run; every wait the loops make (queues, Zenoh receives, MuJoCo's
step) releases it.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable

#: exit code of a process whose stopped loop never returned (``stop_forced``)
EXIT_STUCK = 4

#: (kind, text, level, data) -> None: how the monitor reports, e.g. ``NodeRuntime.event``
Report = Callable[[str, str, str, dict[str, float]], None]


def _exit_stuck() -> None:
    sys.stdout.flush()
    os._exit(EXIT_STUCK)


class LoopMonitor:
    """Watches one loop's heartbeat (see the module docstring). A context manager."""

    def __init__(self, report: Report, stop_is_set: Callable[[], bool], *, stall_s: float = 1.0,
                 check_s: float = 0.1, stop_grace_s: float = 3.0,
                 force_exit: Callable[[], None] = _exit_stuck) -> None:
        if stall_s <= 0 or check_s <= 0 or stop_grace_s <= 0:
            raise ValueError("stall_s, check_s and stop_grace_s must be > 0")
        self._report = report
        self._stop_is_set = stop_is_set
        self.stall_s = stall_s
        self._check_s = check_s
        self._grace_s = stop_grace_s
        self._force_exit = force_exit
        self.last_beat = time.monotonic()
        self.stalls = 0  # stalls reported so far
        self.longest_stall_s = 0.0
        self._stalled_since: float | None = None
        self._stop_seen: float | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="loop-monitor", daemon=True)

    def beat(self) -> None:
        """The loop is alive now."""
        self.last_beat = time.monotonic()

    def start(self) -> None:
        """Begin watching (from now on the loop must beat)."""
        self.beat()
        self._thread.start()

    def __enter__(self) -> LoopMonitor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop watching (the loop has ended); idempotent."""
        self._done.set()

    def _watch(self) -> None:
        while not self._done.wait(self._check_s):
            self.check(time.monotonic())

    def check(self, now: float) -> None:
        """One look at the heartbeat (the thread calls it; tests may too, with their own now)."""
        last = self.last_beat
        gap = now - last
        if self._stalled_since is None:
            if gap > self.stall_s:
                self._stalled_since = last
                self.stalls += 1
                self._report("loop_stalled", f"the loop has not ticked for {gap:.2f} s", "error",
                             {"gap_s": round(gap, 4)})
        elif last > self._stalled_since:
            stall = last - self._stalled_since
            self.longest_stall_s = max(self.longest_stall_s, stall)
            self._stalled_since = None
            self._report("loop_resumed", f"the loop ticks again after a {stall:.2f} s stall", "warn",
                         {"stall_s": round(stall, 4)})
        if self._stop_is_set():
            if self._stop_seen is None:
                self._stop_seen = now
            elif now - self._stop_seen > self._grace_s and gap > self._grace_s:
                self._report("stop_forced", f"stop requested {now - self._stop_seen:.1f} s ago but "
                             f"the loop has not ticked for {gap:.1f} s; exiting with code "
                             f"{EXIT_STUCK}", "error", {"gap_s": round(gap, 4)})
                self._done.set()
                self._force_exit()
