"""Helpers for the launcher tests: writing launch files and checking on pids."""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from pathlib import Path

PY = sys.executable


def write_launch(tmp_path: Path, text: str, name: str = "launch.toml") -> Path:
    """Write a launch file into the test's folder and return its path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def pid_alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z"


def wait_gone(pids: list[int], timeout: float) -> list[int]:
    """Wait up to ``timeout`` for every pid to end; return those still alive."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = [p for p in pids if pid_alive(p)]
        if not alive:
            return []
        time.sleep(0.02)
    return [p for p in pids if pid_alive(p)]


def kill_all(pids: list[int]) -> None:
    """Clean-up for a failed test: SIGKILL whatever is left of ``pids``."""
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGKILL)
