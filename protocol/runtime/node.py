"""What every musclenet process shares: a session, a liveliness token, counters, events.

``NodeRuntime`` is the thin shell around a node's own logic: it opens the Zenoh session,
declares the node's liveliness token and ``info`` queryable, publishes ``NodeEvent`` and
``NodeStatus`` messages, counts bad input, and turns SIGINT/SIGTERM into a stop flag. It is a
context manager and always closes the session (a Zenoh session left open hangs the exit).

Its inboxes are in ``inbox.py``; how observers step aside for the control loop, in
``priority.py``.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from importlib.metadata import version

import zenoh

from musclenet.protocol import keys
from musclenet.protocol.codec import decode, encode
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import Message, NodeEvent, NodeInfo, NodeStatus
from musclenet.protocol.runtime.goodbye import GOODBYE, GOODBYE_S
from musclenet.protocol.runtime.inbox import ChannelInbox, Inbox, Received
from musclenet.protocol.runtime.stop_signals import on_stop_signal
from musclenet.protocol.session import NetworkOptions, open_session

MSGPACK = zenoh.Encoding("application/msgpack")
#: The GIL hand-off interval for node processes: Zenoh delivers samples on its own threads,
#: and CPython's default 5 ms switch interval would add up to 5 ms to every hand-off.
SWITCH_INTERVAL_S = 0.0002


class StopFlag:
    """Set by SIGINT/SIGTERM (or by code); the main loop polls it."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signal_name = ""
        self._installed = False
        self._hooks: list[Callable[[], None]] = []

    def on_set(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` (from whichever thread stops the node) when the flag is set."""
        self._hooks.append(hook)

    def install(self) -> None:
        """Route SIGINT and SIGTERM here (once; from the main thread)."""
        if not self._installed:
            self._installed = True
            on_stop_signal(self._trip)

    def _trip(self, name: str) -> None:
        if not self._event.is_set():
            self.signal_name = name
        self.set()

    def set(self) -> None:
        self._event.set()
        for hook in list(self._hooks):
            hook()

    def __bool__(self) -> bool:
        return self._event.is_set()

    def is_set(self) -> bool:
        """Whether the node was told to stop (as ``threading.Event.is_set``)."""
        return self._event.is_set()

    def wait(self, timeout: float) -> bool:
        return self._event.wait(timeout)


class NodeRuntime:
    """Session, token, info queryable, events, status and bad-input counters of one node."""

    def __init__(self, opts: NetworkOptions, kind: str, name: str,
                 info: Callable[[], Message] | None = None, status_period: float = 1.0) -> None:
        self.opts = opts
        self.kind = keys.validate_name(kind, "node kind")
        self.name = keys.validate_name(name, "node name")
        self.node = f"{kind}/{name}"
        self.counters: Counter[str] = Counter()
        self.stop = StopFlag()
        self._info = info
        self._status_period = status_period
        self._last_status = 0.0
        self._last_report: dict[str, float] = {}
        self.session: zenoh.Session | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._queryable: zenoh.Queryable | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._inboxes: list[Inbox | ChannelInbox] = []

    # -- lifecycle --------------------------------------------------------------------------
    def __enter__(self) -> NodeRuntime:
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self.stop.install()  # before the session: its threads must not be the ones told
        self.session = open_session(self.opts)
        return self

    def announce(self) -> None:
        """Declare the ``info`` queryable and the liveliness token.

        Call it after the node's subscribers exist: whoever finds the node by its token or
        its info can then count on its subscriptions being in place.
        """
        assert self.session is not None
        if self._info is not None and self._queryable is None:
            self._queryable = self.session.declare_queryable(self.key(self.name, keys.INFO),
                                                             self._answer_info)
        self._token = self.session.liveliness().declare_token(
            keys.liveliness_key(self.opts.root, self.opts.robot, self.kind, self.name))

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.goodbye()
        self.close()

    def goodbye(self) -> None:
        """Say that this node stops on purpose, before its token goes (see ``goodbye.py``)."""
        if self.session is None or self._token is None:
            return
        why = f"by {self.stop.signal_name}" if self.stop.signal_name else "done"
        try:
            self.event(GOODBYE, f"{self.node} stopping ({why})", echo=False)
        except zenoh.ZError:
            return
        time.sleep(GOODBYE_S)

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self.session is None:
            return
        session, self.session = self.session, None
        try:
            if self._token is not None:
                self._token.undeclare()
            for box in self._inboxes:  # before close: late samples would be logged as errors
                box.undeclare()
            for pub in self._publishers.values():
                pub.undeclare()
        finally:
            session.close()

    # -- helpers ----------------------------------------------------------------------------
    def key(self, segment: str, stream: str) -> str:
        return keys.key(self.opts.root, self.opts.robot, segment, stream)

    def publisher(self, key_expr: str, realtime: bool = False, drop: bool = False) -> zenoh.Publisher:
        """A (cached: the first call's options stay) msgpack publisher.

        ``realtime``: REAL_TIME priority, sent at once (express). Congestion: BLOCK, or with
        ``drop`` DROP — a put then never waits for a subscriber that stopped reading (a
        frozen process's full socket would otherwise stall the publisher's loop).
        """
        pub = self._publishers.get(key_expr)
        if pub is None:
            assert self.session is not None
            congestion = zenoh.CongestionControl.DROP if drop else zenoh.CongestionControl.BLOCK
            if realtime:
                pub = self.session.declare_publisher(
                    key_expr, encoding=MSGPACK, congestion_control=congestion,
                    priority=zenoh.Priority.REAL_TIME, express=True)
            else:
                pub = self.session.declare_publisher(
                    key_expr, encoding=MSGPACK, congestion_control=congestion)
            self._publishers[key_expr] = pub
        return pub

    def publish(self, key_expr: str, msg: Message, realtime: bool = False) -> None:
        self.publisher(key_expr, realtime).put(encode(msg))

    def inbox(self, *key_exprs: str, wakes: ChannelInbox | None = None) -> Inbox:
        """Subscribe to each key expression; all their samples queue in one Inbox, in order.

        ``wakes``: a ChannelInbox the main loop blocks on, woken by every sample queued here.
        """
        assert self.session is not None and key_exprs
        box = Inbox(",".join(key_exprs), wakes)
        box._subs = [self.session.declare_subscriber(k, box.on_sample) for k in key_exprs]
        self._inboxes.append(box)
        return box

    def channel_inbox(self, key_expr: str, wake_key: str | None = None) -> ChannelInbox:
        """Subscribe to ``key_expr`` for the main thread to block on (see ``ChannelInbox``)."""
        assert self.session is not None
        box = ChannelInbox(self.session, key_expr, wake_key)
        self.stop.on_set(box.wake)
        self._inboxes.append(box)
        return box

    def liveliness_inbox(self, key_expr: str, history: bool = False) -> Inbox:
        """Subscribe to liveliness tokens under ``key_expr`` (payload b"PUT" / b"DELETE")."""
        assert self.session is not None
        box = Inbox(key_expr)
        box._subs = [self.session.liveliness().declare_subscriber(key_expr, box.on_token, history=history)]
        self._inboxes.append(box)
        return box

    def _answer_info(self, query: zenoh.Query) -> None:
        assert self._info is not None
        query.reply(query.key_expr, encode(self._info()), encoding=MSGPACK)

    def node_info(self, answers: tuple[str, ...] = (), period_ticks: int = 0) -> NodeInfo:
        return NodeInfo(kind=self.kind, name=self.name, answers=answers, period_ticks=period_ticks,
                        version=version("musclenet"), pid=os.getpid())

    def event(self, kind: str, text: str, level: str = "info", *, seq: int = -1, t: float = 0.0,
              limb: str = "", data: dict[str, float] | None = None, echo: bool = True) -> None:
        """Publish a NodeEvent on ``{root}/{robot}/{name}/events`` (and print it)."""
        msg = NodeEvent(node=self.node, kind=kind, text=text, level=level, seq=seq, t=t,
                        stamp_ns=time.time_ns(), limb=limb, data=data or {})
        if echo:
            print(f"[{self.node}] {level}: {kind}: {text}", flush=True)
        if self.session is not None:
            self.publish(self.key(self.name, keys.EVENTS), msg)

    def bad_input(self, what: str, key_expr: str, error: Exception | str, *, seq: int = -1,
                  t: float = 0.0) -> None:
        """Count a dropped message and report it (at most once a second per kind)."""
        counter = f"dropped_{what}"
        self.counters[counter] += 1
        now = time.monotonic()
        if now - self._last_report.get(counter, -1e9) >= 1.0:
            self._last_report[counter] = now
            self.event("bad_input", f"dropped {what} on {key_expr}: {error} "
                       f"({self.counters[counter]} so far)", "warn", seq=seq, t=t,
                       data={"count": float(self.counters[counter])})

    def decode_or_count(self, rx: Received, expect: type[Message], what: str) -> Message | None:
        """Decode ``rx`` as ``expect``; on failure count, report, and return None."""
        try:
            return decode(rx.payload, expect)
        except ProtocolError as exc:
            self.bad_input(what, rx.key, exc)
            return None

    def maybe_status(self, t: float = 0.0, force: bool = False) -> None:
        """Publish NodeStatus with the counters if the status period has passed."""
        now = time.monotonic()
        if force or now - self._last_status >= self._status_period:
            self._last_status = now
            if self.session is not None:
                self.publish(self.key(self.name, keys.STATUS),
                             NodeStatus(node=self.node, stamp_ns=time.time_ns(), t=t,
                                        counters={k: float(v) for k, v in self.counters.items()}))

    def query(self, key_expr: str, timeout: float = 1.0, empty_pause: float = 0.1) -> list[bytes]:
        """Payloads of the ok replies to a get on ``key_expr``.

        With nobody to answer, Zenoh returns no replies at once (in ~20 µs, not after
        ``timeout``), so a caller that loops until an answer comes would spin a core; an empty
        answer therefore returns no sooner than ``empty_pause`` s after the call (or the stop).
        """
        assert self.session is not None
        t0 = time.monotonic()
        replies = [r.ok.payload.to_bytes() for r in self.session.get(key_expr, timeout=timeout)
                   if r.ok is not None]
        if not replies:
            self.stop.wait(max(0.0, empty_pause - (time.monotonic() - t0)))
        return replies
