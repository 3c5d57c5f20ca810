"""The plant's queue of requested disturbances: what is due, and what is refused.

Pure (no Zenoh, no clock). A request is refused (``offer`` returns why) when it names a limb
the plant does not have, repeats one already taken (the same non-empty id, or the same kind,
limb, time and parameters: a replay or a copy with a flipped id would otherwise strike twice),
or when ``capacity`` requests already wait (a flood of well-formed far-future requests cannot
grow the plant's memory).
"""
from __future__ import annotations

import heapq
from collections.abc import Collection

from musclenet.protocol.messages import DisturbanceRequest

#: requests waiting for their time, at most
MAX_PENDING = 1024


class DisturbanceQueue:
    """Requests ordered by ``t_apply`` (then arrival), with the refusals above."""

    def __init__(self, limbs: Collection[str], capacity: int = MAX_PENDING) -> None:
        self.limbs = frozenset(limbs)
        self.capacity = capacity
        self._heap: list[tuple[float, int, DisturbanceRequest]] = []
        self._count = 0
        self._seen: set[object] = set()  # ids and contents taken (bounded: 8 × capacity)

    def __len__(self) -> int:
        return len(self._heap)

    def offer(self, req: DisturbanceRequest) -> str | None:
        """Queue ``req``; return None, or why it is refused."""
        content = (req.kind, req.limb, req.t_apply, tuple(sorted(req.params.items())))
        if req.limb and req.limb not in self.limbs:
            return f"no limb {req.limb!r}"
        if (req.id and ("id", req.id) in self._seen) or content in self._seen:
            return f"a copy of disturbance {req.id or content!r}, already taken"
        if len(self._heap) >= self.capacity:
            return f"{len(self._heap)} disturbances already wait"
        if len(self._seen) < 8 * self.capacity:
            self._seen.update({content, ("id", req.id)} if req.id else {content})
        self._count += 1
        heapq.heappush(self._heap, (req.t_apply, self._count, req))
        return None

    def due(self, t: float) -> list[DisturbanceRequest]:
        """The requests whose time has come by sim time ``t``, in order (removed)."""
        out = []
        while self._heap and self._heap[0][0] <= t + 1e-12:
            out.append(heapq.heappop(self._heap)[2])
        return out
