"""Node processes take SIGINT/SIGTERM with sigwait on signals blocked before threads start."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

CHILD = r"""
import sys, threading, time
from musclenet.protocol.runtime.stop_signals import block_stop_signals, on_stop_signal
block_stop_signals()
import numpy  # noqa: F401 - libraries that start threads of their own come after the block
got = threading.Event()
names = []
on_stop_signal(lambda name: (names.append(name), got.set()))
workers = [threading.Thread(target=time.sleep, args=(30,), daemon=True) for _ in range(4)]
for w in workers:
    w.start()
print("ready", flush=True)
got.wait(20)
print("stopped by", names[0] if names else "nothing", flush=True)
sys.exit(0 if names else 1)
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_blocked_stop_signal_reaches_the_sigwait_thread(sig: signal.Signals) -> None:
    for _ in range(3):
        proc = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout is not None
            assert proc.stdout.readline().strip() == "ready"
            t0 = time.monotonic()
            proc.send_signal(sig)
            out, _ = proc.communicate(timeout=10)
            assert proc.returncode == 0, out
            assert out.strip() == f"stopped by {sig.name}"
            assert time.monotonic() - t0 < 5
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_node_commands_block_the_stop_signals_and_others_do_not() -> None:
    from musclenet.nodes import cli

    assert {"plant", "limb", "posture", "scenario", "record", "router"} <= cli.NODE_COMMANDS
    assert not {"launch", "demo", "experiment", "tune", "bench"} & cli.NODE_COMMANDS
