"""Whether a launched process still makes progress, as far as a supervisor can tell.

Two signs, neither needing a Zenoh session in the launcher:

* the process says so: a node's loop monitor prints ``loop_stalled`` (its loop has not
  ticked for over a second) and ``loop_resumed`` events on its output (``nodes/loop_monitor``);
* the kernel says so: ``/proc/PID/stat`` shows the process stopped (state ``T``, e.g.
  SIGSTOP) for longer than ``stopped_s``. (Linux only; elsewhere this sign is absent.)

A process frozen inside a wait that holds no thread of its own (no monitor) shows neither;
the plant's tick deadline and watchdog catch that from the network side.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

STALL_MARK, RESUME_MARK = ": loop_stalled: ", ": loop_resumed: "


def process_state(pid: int) -> str:
    """The one-letter state in ``/proc/PID/stat`` (``R``, ``S``, ``T``, ...), or "" if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    # "pid (comm) S ...": comm may hold spaces and parentheses; the state follows the last ")"
    rest = stat[stat.rfind(")") + 1:].split()
    return rest[0] if rest else ""


@dataclass
class ProgressWatch:
    """One child's progress; ``on_line`` and ``poll`` return a sentence to report, or None."""

    stopped_s: float = 1.0
    poll_s: float = 0.25  # /proc is read at most this often
    stalled: bool = False  # its own monitor said its loop stalled and has not said it resumed
    stalls: int = 0
    _stopped_since: float | None = None
    _stopped_reported: bool = False
    _next_poll: float = 0.0

    def on_line(self, text: str) -> str | None:
        if STALL_MARK in text:
            self.stalled, self.stalls = True, self.stalls + 1
            return f"stopped making progress ({text.split(STALL_MARK, 1)[1]})"
        if RESUME_MARK in text and self.stalled:
            self.stalled = False
            return f"makes progress again ({text.split(RESUME_MARK, 1)[1]})"
        return None

    def poll(self, pid: int, now: float) -> str | None:
        if now < self._next_poll:
            return None
        self._next_poll = now + self.poll_s
        if process_state(pid) != "T":
            was = self._stopped_reported
            self._stopped_since, self._stopped_reported = None, False
            return "runs again (no longer stopped)" if was else None
        if self._stopped_since is None:
            self._stopped_since = now
        if not self._stopped_reported and now - self._stopped_since > self.stopped_s:
            self._stopped_reported = True
            self.stalls += 1
            return (f"stopped making progress: the process has been stopped (state T, e.g. "
                    f"SIGSTOP) for {now - self._stopped_since:.1f} s")
        return None
