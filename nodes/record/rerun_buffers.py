"""Column buffers: rows accumulated per Rerun entity and sent with one ``send_columns`` each.

Logging one ``rr.Scalars`` per tick costs ~25 µs; sending a few hundred rows as columns costs
about the same per call, so the recorder appends rows here on the hot path and sends them
every N messages or ~100 ms (see ``RecordLogger.flush``).

Every row carries its two indexes: ``sim_time`` (duration, seconds of simulated time) and
``tick`` (the control tick sequence number).
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import rerun as rr

SIM_TIME = "sim_time"
TICK = "tick"

FloatArray = npt.NDArray[np.float64]


def time_columns(times: list[float], ticks: list[int]) -> list[rr.TimeColumn]:
    """The ``sim_time`` and ``tick`` index columns of a batch of rows."""
    return [rr.TimeColumn(SIM_TIME, duration=np.asarray(times, dtype=np.float64)),
            rr.TimeColumn(TICK, sequence=np.asarray(ticks, dtype=np.int64))]


@dataclass
class ScalarBuffer:
    """Rows of scalars for one entity (one series per column).

    ``extract`` maps a column index to a sub-entity name: that column is also sent alone to
    ``{path}/{name}``, so a blueprint can show one muscle or joint (a view picks entities,
    not series). Rows of a different width than the previous ones start a new segment, so a
    limb whose muscle count changes never corrupts a batch.
    """

    path: str
    extract: dict[int, str] = field(default_factory=dict)
    times: list[float] = field(default_factory=list)
    ticks: list[int] = field(default_factory=list)
    rows: list[FloatArray] = field(default_factory=list)

    def append(self, t: float, tick: int, values: FloatArray | list[float]) -> None:
        """Add one row at sim time ``t`` and tick ``tick``."""
        self.times.append(t)
        self.ticks.append(tick)
        self.rows.append(np.asarray(values, dtype=np.float64))

    def __len__(self) -> int:
        return len(self.rows)

    def segments(self) -> Iterator[tuple[list[float], list[int], FloatArray]]:
        """Pending rows as (times, ticks, matrix) runs of equal width, oldest first."""
        start = 0
        n = len(self.rows)
        while start < n:
            width = len(self.rows[start])
            end = start + 1
            while end < n and len(self.rows[end]) == width:
                end += 1
            yield self.times[start:end], self.ticks[start:end], np.vstack(self.rows[start:end])
            start = end

    def clear(self) -> None:
        """Forget the pending rows (after they were sent)."""
        self.times.clear()
        self.ticks.clear()
        self.rows.clear()

    def send(self, rec: rr.RecordingStream) -> int:
        """Send the pending rows with ``send_columns`` and clear them; return the row count."""
        n = len(self.rows)
        for times, ticks, matrix in self.segments():
            index = time_columns(times, ticks)
            rec.send_columns(self.path, indexes=index, columns=rr.Scalars.columns(scalars=matrix))
            for i, sub in self.extract.items():
                if i < matrix.shape[1]:
                    rec.send_columns(f"{self.path}/{sub}", indexes=index,
                                     columns=rr.Scalars.columns(scalars=matrix[:, i]))
        self.clear()
        return n


@dataclass
class TextBuffer:
    """``TextLog`` rows for one entity; ``level`` is a Rerun level name (INFO, WARN...)."""

    path: str
    times: list[float] = field(default_factory=list)
    ticks: list[int] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    levels: list[str] = field(default_factory=list)

    def append(self, t: float, tick: int, text: str, level: str = "INFO") -> None:
        """Add one log line at sim time ``t`` and tick ``tick``."""
        self.times.append(t)
        self.ticks.append(tick)
        self.texts.append(text)
        self.levels.append(level)

    def __len__(self) -> int:
        return len(self.texts)

    def send(self, rec: rr.RecordingStream) -> int:
        """Send the pending lines as columns and clear them; return the line count."""
        n = len(self.texts)
        if n:
            rec.send_columns(self.path, indexes=time_columns(self.times, self.ticks),
                             columns=rr.TextLog.columns(text=self.texts, level=self.levels))
        self.times.clear()
        self.ticks.clear()
        self.texts.clear()
        self.levels.clear()
        return n
