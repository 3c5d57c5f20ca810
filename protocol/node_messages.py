"""Node-level messages every process publishes about itself: ``NodeInfo`` (its ``info``
answer), ``NodeEvent`` (its events) and ``NodeStatus`` (its counters). Re-exported by
``messages.py``, the wire API.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from musclenet.protocol.errors import SchemaError
from musclenet.protocol.keys import is_name
from musclenet.protocol.message_base import Message, wire

LEVELS = ("debug", "info", "warn", "error")


@dataclass(frozen=True, eq=False)
class NodeInfo(Message):
    """Answer of a node's ``info`` queryable; how lockstep controllers register.

    ``answers``: the streams this node publishes once per answered tick, as
    "stream:limb" strings (e.g. "command:left_arm", "base:right_arm"); ``period_ticks``:
    it answers ticks k with k % period_ticks == 0 (1 = every tick, 0 = none).
    """

    TYPE: ClassVar[str] = "NodeInfo"
    kind: str = wire("name")
    name: str = wire("name")
    answers: tuple[str, ...] = wire("str[]", ())
    period_ticks: int = wire("int", 0)
    version: str = wire("str", "")
    pid: int = wire("int", 0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "answers", tuple(self.answers))
        self._nonneg("period_ticks")
        for entry in self.answers:
            stream, _, limb = str(entry).partition(":")
            if not (is_name(stream) and is_name(limb)):
                raise SchemaError(f"NodeInfo.answers entries must be 'stream:limb', got {entry!r}")


@dataclass(frozen=True, eq=False)
class NodeEvent(Message):
    """Node -> anyone: something happened (watchdog hold, params applied, bad input, up/down)."""

    TYPE: ClassVar[str] = "NodeEvent"
    node: str = wire("str")
    kind: str = wire("name")
    text: str = wire("str")
    level: str = wire("name", "info")
    seq: int = wire("int", -1)
    t: float = wire("float", 0.0)
    stamp_ns: int = wire("int", 0)
    limb: str = wire("str", "")
    data: dict[str, float] = wire("dict[str,float]", None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", dict(self.data or {}))
        self._seq_or_none("seq")
        if self.level not in LEVELS:
            raise SchemaError(f"NodeEvent.level must be one of {LEVELS}, not {self.level!r}")


@dataclass(frozen=True, eq=False)
class NodeStatus(Message):
    """Node -> anyone, about once a second: counters (received, published, dropped...)."""

    TYPE: ClassVar[str] = "NodeStatus"
    node: str = wire("str")
    stamp_ns: int = wire("int")
    t: float = wire("float", 0.0)
    counters: dict[str, float] = wire("dict[str,float]", None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "counters", dict(self.counters or {}))
