"""What a node needs from the network, as one narrow interface, and its Zenoh implementation.

``NodeRuntime`` and the node classes reach the network only through a ``Transport``: publish
(a cached ``Publisher`` per key), subscribe (into an inbox, or a callback), liveliness tokens
and their subscriptions, queryables and queries. Two implementations exist:

* ``ZenohTransport`` (here): one Zenoh session, what every node process uses.
* ``LocalTransport`` (``local_bus.py``): direct in-process delivery on a ``LocalBus``, for
  the composed runner (``nodes/launch/compose.py``), which runs a lockstep network's nodes
  in one process and one thread.

The node classes do not know which one they have: the plant's lockstep handshake, the limb's
reflex, the posture law and the scenario's trace are the same code on either.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import zenoh

from musclenet.protocol.runtime.inbox import ChannelInbox, Inbox, Received

MSGPACK = zenoh.Encoding("application/msgpack")


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...
    def undeclare(self) -> None: ...


class Handle(Protocol):
    """A declared subscription, token or queryable."""

    def undeclare(self) -> None: ...


class Transport(Protocol):
    """The network as a node sees it (see the module docstring)."""

    #: whether a stopping node should wait for its goodbye to travel before its token goes
    needs_goodbye_pause: bool
    #: whether publishers also take messages (``put_message``: an in-process bus hands the
    #: message itself to its receivers); else ``NodeRuntime`` encodes and ``put``s bytes
    carries_messages: bool

    def publisher(self, key_expr: str, realtime: bool, drop: bool) -> Publisher: ...
    def inbox(self, key_exprs: tuple[str, ...], wakes: ChannelInbox | None) -> Inbox: ...
    def channel_inbox(self, key_expr: str, wake_key: str | None) -> ChannelInbox: ...
    def liveliness_inbox(self, key_expr: str, history: bool) -> Inbox: ...
    def subscribe(self, key_expr: str, on_rx: Callable[[Received], None]) -> Handle: ...
    def subscribe_liveliness(self, key_expr: str, on_rx: Callable[[Received], None],
                             history: bool) -> Handle: ...
    def declare_token(self, key_expr: str) -> Handle: ...
    def declare_queryable(self, key_expr: str, answer: Callable[[], bytes]) -> Handle: ...
    def get(self, key_expr: str, timeout: float) -> list[bytes]: ...
    def flush(self, key_expr: str, timeout: float) -> int: ...
    def close(self) -> None: ...


def _received(sample: zenoh.Sample) -> Received:
    return Received(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())


def _token_change(sample: zenoh.Sample) -> Received:
    kind = b"DELETE" if sample.kind == zenoh.SampleKind.DELETE else b"PUT"
    return Received(str(sample.key_expr), kind, time.time_ns())


class ZenohTransport:
    """A ``Transport`` on one Zenoh session (``session`` stays reachable for Zenoh-only tools)."""

    needs_goodbye_pause = True
    carries_messages = False

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session

    def publisher(self, key_expr: str, realtime: bool, drop: bool) -> Publisher:
        """``realtime``: REAL_TIME priority, sent at once (express). Congestion: BLOCK, or with
        ``drop`` DROP."""
        congestion = zenoh.CongestionControl.DROP if drop else zenoh.CongestionControl.BLOCK
        kw: dict = {"encoding": MSGPACK, "congestion_control": congestion}
        if realtime:
            kw.update(priority=zenoh.Priority.REAL_TIME, express=True)
        return self.session.declare_publisher(key_expr, **kw)

    def inbox(self, key_exprs: tuple[str, ...], wakes: ChannelInbox | None) -> Inbox:
        box = Inbox(",".join(key_exprs), wakes)
        box._subs = [self.session.declare_subscriber(k, box.on_sample) for k in key_exprs]
        return box

    def channel_inbox(self, key_expr: str, wake_key: str | None) -> ChannelInbox:
        return ChannelInbox(self.session, key_expr, wake_key)

    def liveliness_inbox(self, key_expr: str, history: bool) -> Inbox:
        box = Inbox(key_expr)
        box._subs = [self.session.liveliness().declare_subscriber(key_expr, box.on_token, history=history)]
        return box

    def subscribe(self, key_expr: str, on_rx: Callable[[Received], None]) -> Handle:
        return self.session.declare_subscriber(key_expr, lambda s: on_rx(_received(s)))

    def subscribe_liveliness(self, key_expr: str, on_rx: Callable[[Received], None],
                             history: bool) -> Handle:
        return self.session.liveliness().declare_subscriber(
            key_expr, lambda s: on_rx(_token_change(s)), history=history)

    def declare_token(self, key_expr: str) -> Handle:
        return self.session.liveliness().declare_token(key_expr)

    def declare_queryable(self, key_expr: str, answer: Callable[[], bytes]) -> Handle:
        return self.session.declare_queryable(
            key_expr, lambda q: q.reply(q.key_expr, answer(), encoding=MSGPACK))

    def get(self, key_expr: str, timeout: float) -> list[bytes]:
        return [r.ok.payload.to_bytes() for r in self.session.get(key_expr, timeout=timeout)
                if r.ok is not None]

    def flush(self, key_expr: str, timeout: float) -> int:
        """Wait until what this session sent has reached every remote queryable on ``key_expr``
        (at most ``timeout`` s); returns how many answered.

        Closing a Zenoh session drops what is still queued for a peer that is not reading
        (its Close message overtakes the queued data): a lockstep plant that finished while an
        observer was starved of CPU lost the observer hundreds of frames (measured: 110-120 of
        1000 delivered; with this flush first, 1000 of 1000). The query goes at the lowest
        priority any node sends at (``DATA_LOW``), so the link sends it only after everything
        queued before it at a higher one; its answer comes after the peer has taken all that.
        """
        replies = self.session.get(key_expr, timeout=timeout, target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.ConsolidationMode.NONE,
                                   priority=zenoh.Priority.DATA_LOW,
                                   congestion_control=zenoh.CongestionControl.BLOCK,
                                   allowed_destination=zenoh.Locality.REMOTE)
        return sum(1 for _ in replies)

    def close(self) -> None:
        self.session.close()
