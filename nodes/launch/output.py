"""The launcher's output: every process's lines, prefixed with its name and aligned."""
from __future__ import annotations

import os
import threading
from typing import TextIO

from musclenet.nodes.launch.config import LAUNCHER_LABEL

_COLORS = ("36", "33", "32", "35", "34", "91", "92", "93", "94", "95", "96")


class Output:
    """Writes prefixed, aligned lines (``plant     | ...``) from many threads to one stream."""

    def __init__(self, stream: TextIO, names: list[str], color: bool | None = None) -> None:
        self.stream = stream
        self.width = max(len(n) for n in [*names, LAUNCHER_LABEL])
        if color is None:
            color = (hasattr(stream, "isatty") and stream.isatty()
                     and "NO_COLOR" not in os.environ)
        self.colors = ({n: _COLORS[i % len(_COLORS)] for i, n in enumerate(names)}
                       if color else {})
        self.lock = threading.Lock()

    def line(self, name: str, text: str) -> None:
        """Write one line of ``name``'s output (or of the launcher's when name is 'launch')."""
        label = f"{name:<{self.width}} |"
        code = self.colors.get(name, "1" if self.colors else None)
        if code:
            label = f"\x1b[{code}m{label}\x1b[0m"
        with self.lock:
            try:
                self.stream.write(f"{label} {text}\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass  # a closed stdout (e.g. a pipe whose reader left) must not stop the launch

    def say(self, text: str) -> None:
        """A line of the launcher's own."""
        self.line(LAUNCHER_LABEL, text)
