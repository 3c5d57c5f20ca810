"""Compact a finished .rrd in place: fewer, larger chunks (``rerun rrd optimize``).

The recorder sends its rows every ~100 ms of wall time, one chunk per entity each time, so a
5 s demo leaves ~1,200 small chunks where Rerun's own estimate needs ~60; every chunk carries
its own schema. ``rerun rrd optimize`` (the binary in the rerun-sdk wheel) merges them. It
writes next to the file and replaces it only when it succeeded, so a compaction that fails or
is cut short (a recorder killed during it) leaves the original, complete recording.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def compact_recording(path: Path, timeout_s: float = 30.0) -> str:
    """Compact ``path`` in place; return one line saying what happened (sizes in bytes)."""
    tmp = path.with_name(f".{path.name}.compacting")
    before = path.stat().st_size
    try:
        done = subprocess.run([sys.executable, "-m", "rerun", "rrd", "optimize", str(path), "-o", str(tmp)],
                              capture_output=True, text=True, timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        tmp.unlink(missing_ok=True)
        return f"not compacted ({type(exc).__name__}: {exc}); {path} left as written"
    if done.returncode != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return f"not compacted (rerun rrd optimize exited {done.returncode}: {last}); {path} left as written"
    after = tmp.stat().st_size
    os.replace(tmp, path)
    return f"compacted {path}: {before} -> {after} bytes"
