"""SIGINT/SIGTERM for node processes, taken synchronously (stdlib only: import it first).

A node whose stop depended on a Python signal handler was seen to miss a SIGINT about once in
seven starts: the signal was consumed, but neither the Python handler nor its C-level wake-up
ran, so a native library's handler or thread (numpy, MuJoCo and Zenoh all start threads)
took it. ``block_stop_signals`` blocks the signals in the main thread before any of those
threads exist (they inherit the block); ``on_stop_signal`` then takes them with ``sigwait``
on a thread of its own, whatever handlers anyone else installs.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable

STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


def block_stop_signals() -> None:
    """Block SIGINT/SIGTERM in the calling thread; threads created later inherit the block.

    Only for processes that start no children (a child would inherit the blocked mask).
    """
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


def on_stop_signal(callback: Callable[[str], None]) -> None:
    """Call ``callback(signal_name)`` on every SIGINT/SIGTERM.

    With the signals blocked a daemon thread ``sigwait``s for them; otherwise (e.g. inside
    pytest) ordinary handlers are installed, which only the main thread may do.
    """
    if signal.pthread_sigmask(signal.SIG_BLOCK, []) >= STOP_SIGNALS:
        def watch() -> None:
            while True:
                callback(signal.Signals(signal.sigwait(STOP_SIGNALS)).name)

        threading.Thread(target=watch, name="stop-signals", daemon=True).start()
        return
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda signum, _frame: callback(signal.Signals(signum).name))
