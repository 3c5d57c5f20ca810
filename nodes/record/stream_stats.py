"""Per-stream counters of the recorder: what arrived, what decoded, what reached Rerun.

One ``StreamStats`` per Zenoh key. ``seq`` gaps are tracked only for streams whose
messages carry consecutive tick numbers (SensorFrame, MuscleCommand): a jump from k to
k + n (n > 1) is one gap of n - 1 missing messages; a seq at or below the last one is
counted as ``seq_backwards`` (a restart or reordering) and restarts the tracking.
``first_seq`` > 0 means the stream had started before the recorder heard it.
``rejected`` counts decoded messages the logger refused (``StreamFilter``: a forged or
replayed copy), ``capped`` what a key sent beyond what one key may add. At most
``MAX_STREAMS`` keys get counters of their own; further keys share ``OTHER_KEYS``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

MAX_STREAMS = 512
OTHER_KEYS = "(other keys)"


@dataclass
class StreamStats:
    """Counters of one key; ``type`` is the message type last decoded on it."""

    key: str
    type: str = ""
    received: int = 0
    decoded: int = 0
    logged: int = 0
    malformed: int = 0
    rejected: int = 0
    capped: int = 0
    seq_gaps: int = 0
    seq_missing: int = 0
    seq_backwards: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    last_error: str = ""

    def track_seq(self, seq: int) -> None:
        """Update the gap counters with the next message's ``seq``."""
        last = self.last_seq
        if self.first_seq is None:
            self.first_seq = seq  # > 0: the stream started before we listened
        if last is not None:
            if seq > last + 1:
                self.seq_gaps += 1
                self.seq_missing += seq - last - 1
            elif seq <= last:
                self.seq_backwards += 1
        self.last_seq = seq

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready counters (without the bookkeeping ``last_seq``)."""
        d = asdict(self)
        d.pop("last_seq")
        return d


@dataclass
class RecorderStats:
    """All streams' counters, keyed by Zenoh key, plus the totals."""

    streams: dict[str, StreamStats] = field(default_factory=dict)

    def stream(self, key: str) -> StreamStats:
        """The counters of ``key``, created on first use."""
        s = self.streams.get(key)
        if s is None:
            if len(self.streams) >= MAX_STREAMS:
                key = OTHER_KEYS
                s = self.streams.get(key)
            if s is None:
                s = self.streams[key] = StreamStats(key)
        return s

    def totals(self) -> dict[str, int]:
        """Sums of every counter over all streams."""
        names = ("received", "decoded", "logged", "malformed", "rejected", "capped", "seq_gaps",
                 "seq_missing", "seq_backwards")
        return {n: sum(getattr(s, n) for s in self.streams.values()) for n in names}

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"totals": {...}, "streams": {key: {...}}}``."""
        return {"totals": self.totals(),
                "streams": {k: s.as_dict() for k, s in sorted(self.streams.items())}}

    def table(self) -> str:
        """A plain-text table, one line per stream, for the exit report."""
        head = (f"{'stream':<44} {'type':<16} {'received':>9} {'logged':>9} {'malformed':>9} "
                f"{'gaps':>6} {'missing':>8}")
        lines = [head, "-" * len(head)]
        for k, s in sorted(self.streams.items()):
            lines.append(f"{k:<44} {s.type:<16} {s.received:>9} {s.logged:>9} {s.malformed:>9} "
                         f"{s.seq_gaps:>6} {s.seq_missing:>8}")
        t = self.totals()
        lines.append(f"{'total':<44} {'':<16} {t['received']:>9} {t['logged']:>9} {t['malformed']:>9} "
                     f"{t['seq_gaps']:>6} {t['seq_missing']:>8}")
        return "\n".join(lines)
