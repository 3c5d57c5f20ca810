"""A timed wait on an inbox ends at its deadline, even when signals interrupt it.

CPython 3.11/3.12's ``queue.SimpleQueue.get(timeout)`` recomputes its remaining time after
an interrupted wait; when the getter resumes past its deadline the remaining time is negative,
which the C lock takes as "forever", so the get returns only at the next ``put``. A realtime
plant parked that way for good (issue 14). The technique here makes it happen often: a
producer puts one item every ``PUT_PERIOD_S``, the main thread loops on gets with a 0.5 ms
timeout, and an interval timer raises SIGALRM every 5 ms whose Python handler busy-waits 1 ms.
A correct wait is never late by more than scheduling noise; the faulty one is late by up to a
whole put period.
"""
from __future__ import annotations

import queue
import signal
import sys
import threading
import time
from collections.abc import Callable

import pytest

from musclenet.protocol.runtime.inbox import Inbox, Received

PUT_PERIOD_S = 1.0
GET_TIMEOUT_S = 0.0005
#: a get this late waited for a put, not for its timeout (scheduling noise is far below it,
#: even on a loaded 2-core machine)
LATE_S = 0.5


def _late_gets(put: Callable[[], None], get: Callable[[float], object], seconds: float) -> tuple[int, int]:
    """(gets that waited past LATE_S, gets made) in ``seconds`` of the signal storm."""
    done = threading.Event()

    def producer() -> None:
        while not done.wait(PUT_PERIOD_S):
            put()

    def busy(_signum: int, _frame: object) -> None:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 0.001:
            pass

    old = signal.signal(signal.SIGALRM, busy)
    signal.setitimer(signal.ITIMER_REAL, 0.005, 0.005)
    thread = threading.Thread(target=producer, daemon=True)
    thread.start()
    late = n = 0
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t0 = time.monotonic()
            get(GET_TIMEOUT_S)
            n += 1
            late += time.monotonic() - t0 > LATE_S
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0, 0)
        signal.signal(signal.SIGALRM, old)
        done.set()
        thread.join()
    return late, n


def test_inbox_get_never_waits_past_its_timeout_under_signals() -> None:
    box = Inbox("test/key")
    rx = Received("test/key", b"x", 0)
    late, n = _late_gets(lambda: box.put(rx), box.get, 3.0)
    assert n > 100, n  # the loop really ran many short gets
    assert late == 0, f"{late} of {n} gets waited for a put instead of their {GET_TIMEOUT_S} s timeout"


@pytest.mark.skipif(sys.version_info >= (3, 13), reason="CPython 3.13 fixed SimpleQueue's timed get")
def test_the_technique_catches_simplequeue_on_this_python() -> None:
    """The same storm against ``queue.SimpleQueue`` (what Inbox used): it must be caught, or
    the test above proves nothing."""
    q: queue.SimpleQueue[int] = queue.SimpleQueue()

    def get(timeout: float) -> object:
        try:
            return q.get(timeout=timeout)
        except queue.Empty:
            return None

    late, n = _late_gets(lambda: q.put(1), get, 5.0)
    assert late > 0, f"0 of {n} SimpleQueue gets were late: the storm no longer reproduces the hang"


def test_no_product_code_uses_simplequeue() -> None:
    """Every queue a node waits on must be one whose timed wait is correct (see above)."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    users = [str(p.relative_to(root)) for folder in ("nodes", "plant", "protocol")
             for p in (root / folder).rglob("*.py") if "SimpleQueue(" in p.read_text()]
    assert users == [], users
