"""What untrusted input may do to a recording: the recorder's side of issue 20.

``RecordLimits`` is asked by ``RecordLogger`` before it buffers a decoded message:

* a message that fails ``StreamFilter`` (key and body disagree, an undeclared limb, a time
  that is not its tick's, a stale or unconfirmed seq) is counted as ``rejected`` on its key
  and not logged, so a forged time never moves the timeline;
* a key whose limb segment is neither a declared limb nor a node (reserved, or seen alive)
  logs at most ``UNKNOWN_KEY_MESSAGES`` messages, and one key's NodeStatus messages create at
  most ``MAX_COUNTERS_PER_KEY`` counter entities (the rest is counted as ``capped``);
* a time a row is logged at without a tick of its own (events, status, disturbances,
  targets) must be within ``MAX_TIMELINE_S`` (Rerun's durations are int64 ns, ~9.2e9 s; a
  batch with a time beyond that is refused whole: "Invalid timeline sim_time").

A node's liveliness token appearing restarts the order of its streams (every stream for the
plant or the posture node). Pure: time is passed in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from musclenet.nodes.record.stream_stats import StreamStats
from musclenet.protocol import keys
from musclenet.protocol.messages import Message
from musclenet.protocol.stream_filter import MAX_SIM_TIME_S, StreamFilter

MAX_TIMELINE_S = MAX_SIM_TIME_S
UNKNOWN_KEY_MESSAGES = 100
MAX_COUNTERS_PER_KEY = 64
MAX_NODES = 1024  # node names remembered from liveliness tokens


@dataclass
class RecordLimits:
    """The checks and caps above, with their state (seq orders, nodes seen, counters made)."""

    checks: StreamFilter = field(default_factory=StreamFilter)
    nodes: set[str] = field(default_factory=set)
    counters: dict[str, set[str]] = field(default_factory=dict)  # status key -> counter paths

    def refuse(self, key: str, segment: str, msg: Message, s: StreamStats, taken: int,
               now: float) -> str | None:
        """Why ``msg`` on ``key`` must not be logged (counted on ``s``), or None.

        ``taken``: messages of this key logged so far."""
        why = self.checks.check(key, msg, now)
        if why is not None:
            s.rejected += 1
            s.last_error = f"rejected: {why}"
            return why
        if not self.known(segment) and taken >= UNKNOWN_KEY_MESSAGES:
            s.capped += 1
            return ""  # capped: refused, but not an error to report
        return None

    def known(self, segment: str) -> bool:
        """A declared limb, a reserved node segment, or a node seen alive."""
        return segment in self.checks.limbs or segment in keys.RESERVED_SEGMENTS or segment in self.nodes

    def counter_allowed(self, key: str, path: str, s: StreamStats) -> bool:
        """Whether one key's status may log counter entity ``path`` (else counted as capped)."""
        made = self.counters.setdefault(key, set())
        if path in made:
            return True
        if len(made) >= MAX_COUNTERS_PER_KEY:
            s.capped += 1
            return False
        made.add(path)
        return True

    def node_up(self, kind: str, name: str) -> None:
        """A liveliness token appeared: the node's streams start again."""
        if len(self.nodes) < MAX_NODES:
            self.nodes.add(name)
        self.checks.reset(None if kind in (keys.PLANT, "posture") else name)


def timeline_time(t: float, now_t: float) -> float:
    """``t`` if the timeline can hold it, else ``now_t``."""
    return t if math.isfinite(t) and abs(t) <= MAX_TIMELINE_S else now_t
