"""The launcher as a process: SIGTERM/SIGINT stop every child (and grandchild), no orphans."""
from __future__ import annotations

import re
import signal
import subprocess
import time
from pathlib import Path

from launch_helpers import PY, kill_all, pid_alive, wait_gone, write_launch

# Prints its pid and the pid of a grandchild in its process group, then waits for SIGINT.
PARENT = '''import os, signal, subprocess, sys, time
kid = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
print("PIDS", os.getpid(), kid.pid, flush=True)
signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
time.sleep(60)'''

STUBBORN = '''import os, signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print("PIDS", os.getpid(), flush=True)
time.sleep(60)'''


def start_launcher(path: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([PY, "-m", "musclenet.nodes.cli", "launch", str(path), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def read_pids(launcher: subprocess.Popen[str], count: int, timeout: float = 10.0) -> list[int]:
    """Read launcher output until ``count`` processes have printed their PIDS line."""
    assert launcher.stdout is not None
    pids: list[int] = []
    seen = 0
    deadline = time.monotonic() + timeout
    while seen < count and time.monotonic() < deadline:
        line = launcher.stdout.readline()
        if not line:
            break
        m = re.search(r"\| PIDS ([\d ]+)$", line.rstrip("\n"))
        if m:
            pids += [int(p) for p in m.group(1).split()]
            seen += 1
    assert seen == count, f"only {seen} of {count} processes reported their pids"
    return pids


def process_block(name: str, code: str) -> str:
    return f'[[process]]\nname = "{name}"\nargv = ["{{python}}", "-c", \'\'\'{code}\'\'\']\n' \
           f'wait_ready = "PIDS"\n'


def test_sigterm_stops_all_children_and_grandchildren(tmp_path: Path) -> None:
    path = write_launch(tmp_path, process_block("one", PARENT) + process_block("two", PARENT))
    launcher = start_launcher(path)
    pids: list[int] = []
    try:
        pids = read_pids(launcher, 2)
        assert len(pids) == 4 and all(pid_alive(p) for p in pids)
        t0 = time.monotonic()
        launcher.send_signal(signal.SIGTERM)
        out, _ = launcher.communicate(timeout=10)
        elapsed = time.monotonic() - t0
        assert launcher.returncode == 0, out
        assert elapsed < 2.0, f"took {elapsed:.2f} s"  # well inside the 5 s grace
        assert wait_gone(pids, 1.0) == [], "orphans left"
        assert "received SIGTERM" in out
    finally:
        launcher.kill()
        kill_all(pids)


def test_sigint_ignorer_is_killed_after_grace(tmp_path: Path) -> None:
    text = "[launch]\ngrace_period = 0.6\n" + process_block("stubborn", STUBBORN) \
        + process_block("nice", PARENT)
    launcher = start_launcher(write_launch(tmp_path, text))
    pids: list[int] = []
    try:
        pids = read_pids(launcher, 2)
        t0 = time.monotonic()
        launcher.send_signal(signal.SIGINT)
        out, _ = launcher.communicate(timeout=10)
        elapsed = time.monotonic() - t0
        assert 0.6 <= elapsed < 2.5, f"took {elapsed:.2f} s"
        assert launcher.returncode == 1
        assert "stubborn still running after 0.6 s: SIGKILL" in out
        assert "FAILED" in out.splitlines()[-1] and "stubborn" in out.splitlines()[-1]
        assert wait_gone(pids, 1.0) == []
    finally:
        launcher.kill()
        kill_all(pids)


def test_second_sigint_kills_at_once_but_a_duplicate_does_not(tmp_path: Path) -> None:
    text = "[launch]\ngrace_period = 30\n" + process_block("stubborn", STUBBORN)
    launcher = start_launcher(write_launch(tmp_path, text))
    pids: list[int] = []
    try:
        pids = read_pids(launcher, 1)
        t0 = time.monotonic()
        launcher.send_signal(signal.SIGINT)
        time.sleep(0.1)
        launcher.send_signal(signal.SIGINT)  # a duplicate (uv run forwards Ctrl-C): not forced
        time.sleep(1.2)
        assert launcher.poll() is None
        launcher.send_signal(signal.SIGINT)
        out, _ = launcher.communicate(timeout=10)
        assert time.monotonic() - t0 < 3.0  # not the 30 s grace
        assert "stubborn second signal: SIGKILL" in out
        assert wait_gone(pids, 1.0) == []
    finally:
        launcher.kill()
        kill_all(pids)


def test_launcher_exit_leaves_no_process_group_behind(tmp_path: Path) -> None:
    """A child that exits on its own has its leftover group members killed."""
    leaver = '''import os, subprocess, sys
kid = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
print("PIDS", os.getpid(), kid.pid, flush=True)'''
    launcher = start_launcher(write_launch(tmp_path, process_block("leaver", leaver)))
    pids: list[int] = []
    try:
        pids = read_pids(launcher, 1)
        launcher.communicate(timeout=10)
        assert launcher.returncode == 0
        assert wait_gone(pids, 1.0) == []
    finally:
        launcher.kill()
        kill_all(pids)
