"""A pure transmission delay for a reflex arc: a FIFO of time-stamped items.

A delay of d s means the arc acts, at sim time t, on what was sensed at t − d. Items (sensor
frames, or a stretch arc's triggers) are pushed with their sim time and released once
``t_item <= t − d`` (1 ns tolerance, ``TIME_EPS``). Sim time advances in ticks, so a delay
that is not a whole number of ticks is rounded *up* to the next tick (15 ms at 500 Hz acts
as 16 ms). Delay 0 releases every item on the tick it was pushed.

The line is immutable: ``push`` and ``release`` return new lines, so an arc's state that
holds one stays a value (same inputs, same outputs, bit for bit).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

from musclenet.nodes.reflex.ramp import TIME_EPS

T = TypeVar("T")


@dataclass(frozen=True)
class DelayLine(Generic[T]):
    """Items waiting to reach their arc, oldest first, each with the sim time it was sensed."""

    items: tuple[tuple[float, T], ...] = ()

    def push(self, t: float, item: T) -> DelayLine[T]:
        """The line with ``item`` (sensed at ``t``) appended; times must not decrease."""
        if self.items and t < self.items[-1][0]:
            raise ValueError(f"delay line: time {t} is before the newest item's {self.items[-1][0]}")
        return DelayLine(self.items + ((t, item),))

    def release(self, t: float, delay: float) -> tuple[tuple[T, ...], DelayLine[T]]:
        """(items due at ``t`` for a delay of ``delay`` s, oldest first; the rest of the line)."""
        cut = t - delay + TIME_EPS
        n = 0
        for t_item, _ in self.items:
            if t_item > cut:
                break
            n += 1
        if n == 0:
            return (), self
        return tuple(item for _, item in self.items[:n]), DelayLine(self.items[n:])

    def __len__(self) -> int:
        return len(self.items)
