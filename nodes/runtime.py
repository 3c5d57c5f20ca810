"""What every musclenet process shares: a session, a liveliness token, counters, events.

``NodeRuntime`` is the thin shell around a node's own logic: it opens the Zenoh session,
declares the node's liveliness token and ``info`` queryable, publishes ``NodeEvent`` and
``NodeStatus`` messages, counts bad input, and turns SIGINT/SIGTERM into a stop flag. It is a
context manager and always closes the session (a Zenoh session left open hangs the exit).

``Inbox`` hands samples from Zenoh's callback thread to the node's main loop through a
``queue.Queue``, so the main loop can block with a timeout instead of spinning. (Not a
``queue.SimpleQueue``: on CPython 3.11 and 3.12 its ``get(timeout)`` can wait until the next
``put`` instead of until the timeout, which froze a realtime plant; see ``Inbox``.)
``ChannelInbox`` is the fast path for a loop's hot input: the main thread itself blocks in
the subscription's channel, with no Python callback thread in between.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import queue
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import version

import zenoh
from zenoh.handlers import RingChannel

from musclenet.nodes.goodbye import GOODBYE, GOODBYE_S
from musclenet.nodes.stop_signals import on_stop_signal
from musclenet.protocol import keys
from musclenet.protocol.codec import decode, encode
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import Message, NodeEvent, NodeInfo, NodeStatus
from musclenet.protocol.session import NetworkOptions, open_session

MSGPACK = zenoh.Encoding("application/msgpack")
#: The GIL hand-off interval for node processes: Zenoh delivers samples on its own threads,
#: and CPython's default 5 ms switch interval would add up to 5 ms to every hand-off.
SWITCH_INTERVAL_S = 0.0002


#: Niceness observers (recorder, scenario trace) give themselves by default: on 2 cores they
#: would otherwise compete with the plant and the limbs, which are on every tick's critical
#: path; observers only have to keep up on average (their queues absorb bursts).
OBSERVER_NICENESS = 10


def yield_cpu_to_control_loop(niceness: int) -> None:
    """Step aside for the control loop (call before any thread starts: threads inherit it).

    ``niceness`` > 0 raises this process's niceness by that much and, on Linux, moves it to
    the ``SCHED_IDLE`` class, which a waking plant or limb preempts at once; with nice 10
    alone the recorder doubled the realtime reflex latency's p99 (see docs/performance.md).
    Zenoh's I/O threads go idle too: keeping them at normal scheduling (tried) gave worse
    tails and no fewer drops. 0 changes nothing. A failure (no permission, no such class)
    is ignored.
    """
    if niceness > 0:
        with contextlib.suppress(OSError):
            os.nice(niceness)
        if hasattr(os, "SCHED_IDLE"):
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def add_observer_priority_argument(parser: argparse.ArgumentParser) -> None:
    """``--nice``: how an observer process steps aside (``yield_cpu_to_control_loop``)."""
    parser.add_argument("--nice", type=int, default=OBSERVER_NICENESS,
                        help="raise this observer's niceness by this much and use the idle "
                             "scheduling class, so the plant and limbs get the CPU first "
                             f"(default {OBSERVER_NICENESS}; 0 keeps normal priority)")


@dataclass(frozen=True)
class Received:
    """One sample as the main loop sees it."""

    key: str
    payload: bytes
    recv_ns: int  # wall clock when Zenoh's thread handed it over


class Inbox:
    """Samples of one subscription, queued for the main loop (FIFO, unbounded).

    For a liveliness subscription the payload is ``b"PUT"`` (token appeared) or
    ``b"DELETE"`` (token gone).

    The queue is a ``queue.Queue`` (a deque under a ``threading.Condition``), whose timed
    wait ends at its deadline on every supported Python. ``queue.SimpleQueue.get(timeout)``
    does not on CPython 3.11/3.12: when the wait is interrupted (a signal, EINTR) and the
    getter resumes past its deadline, it recomputes a negative timeout, which the C lock
    takes as "wait forever", so the get returns only at the next ``put``. A realtime plant
    parked that way for good (its next put was a limb's answer to a frame it never sent);
    ``tests/test_inbox_deadline.py`` reproduces it. A ``put`` + ``get`` costs ~1 µs more
    than with ``SimpleQueue``, nothing next to a tick (docs/performance.md).
    """

    def __init__(self, key_expr: str, wakes: ChannelInbox | None = None) -> None:
        self._queue: queue.Queue[Received] = queue.Queue()
        self.key_expr = key_expr
        self._subs: list[zenoh.Subscriber] = []
        self._wakes = wakes

    def put(self, rx: Received) -> None:
        """Queue one sample (what Zenoh's callbacks do; tests may call it directly)."""
        self._queue.put(rx)
        if self._wakes is not None:
            self._wakes.wake()

    def on_sample(self, sample: zenoh.Sample) -> None:
        self.put(Received(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def on_token(self, sample: zenoh.Sample) -> None:
        kind = b"DELETE" if sample.kind == zenoh.SampleKind.DELETE else b"PUT"
        self.put(Received(str(sample.key_expr), kind, time.time_ns()))

    def get(self, timeout: float | None = None) -> Received | None:
        """The next sample, waiting up to ``timeout`` seconds (None: forever)."""
        try:
            if timeout is not None and timeout <= 0:
                return self._queue.get_nowait()
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain(self) -> list[Received]:
        """Every sample queued now, oldest first."""
        out: list[Received] = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def undeclare(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self._subs = []


#: attachments of the session-local samples that wake a ChannelInbox's blocked ``recv()``
_TICK, _WAKE = b"musclenet-tick", b"musclenet-wake"


class ChannelInbox:
    """Samples of one key expression, received by the main thread itself.

    The main thread blocks in the subscription's channel (``recv()``), so Zenoh's receive
    thread hands a sample straight to it. The callback path (``Inbox``) costs one more
    thread wake-up and a GIL hand-over per sample (a Python thread runs the callback, which
    then wakes the main thread); see docs/performance.md for what that bought.

    ``recv()`` has no timeout, so the inbox wakes itself with session-local samples (never
    sent on the network) on ``wake_key``, which must match ``key_expr``: a ticker thread puts
    one every ``tick_s`` (the resolution of ``get``'s timeout), and ``wake()`` puts one at
    once (the node's stop flag calls it; so may another inbox's callback). Both put only
    while a ``get`` is waiting, so wake-ups never pile up in an inbox nobody reads.

    The channel is a ``RingChannel``: a put into it never blocks. (A put into a full
    ``FifoChannel`` parks the putting thread inside Zenoh's routing, and the session's other
    operations then wait for it: a node that stopped reading one inbox hung whole.) When
    ``capacity`` samples are queued the oldest is dropped; ``drain`` callers see the gap in
    sequence numbers, and lockstep never has more than a few samples outstanding.
    """

    def __init__(self, session: zenoh.Session, key_expr: str, wake_key: str | None = None,
                 capacity: int = 4096, tick_s: float = 0.02) -> None:
        self.key_expr = key_expr
        self._session = session
        self._wake_key = wake_key or key_expr
        self._sub: zenoh.Subscriber | None = session.declare_subscriber(key_expr, RingChannel(capacity))
        self._closed = threading.Event()
        self._waiting = False  # a get() is (about to be) blocked in recv()
        self._woken = False  # wake() was called; the current or next get() returns None
        self._tick_s = tick_s
        threading.Thread(target=self._ticker, name=f"wake {key_expr}", daemon=True).start()

    def _put_wake(self, tag: bytes) -> None:
        with contextlib.suppress(zenoh.ZError):  # the session is closing
            self._session.put(self._wake_key, b"", attachment=tag,
                              allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def wake(self) -> None:
        """Make the ``get`` that is blocked now, or else the next one, return None at once."""
        self._woken = True
        if self._waiting and not self._closed.is_set():
            self._put_wake(_WAKE)

    def _ticker(self) -> None:
        while not self._closed.wait(self._tick_s):
            if self._waiting:
                self._put_wake(_TICK)

    @staticmethod
    def _received(sample: zenoh.Sample) -> Received:
        return Received(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

    @staticmethod
    def _tag(sample: zenoh.Sample) -> bytes | None:
        """_TICK/_WAKE for our wake-up samples, None for data."""
        att = sample.attachment
        if att is None or len(sample.payload) != 0:
            return None
        tag = att.to_bytes()
        return tag if tag in (_TICK, _WAKE) else None

    def get(self, timeout: float | None = None) -> Received | None:
        """The next sample, waiting up to about ``timeout`` s (None: forever).

        Returns None when the time is up (up to ``tick_s`` late), when ``wake()`` was called
        (during the wait or since the last ``get``), or when the inbox is closed.
        """
        sub = self._sub
        if sub is None:
            return None
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if self._woken:
                self._woken = False
                return None
            if deadline is not None and deadline <= time.monotonic():
                sample = sub.try_recv()
                if sample is None:
                    return None
            else:
                self._waiting = True
                if self._woken:  # woken between the check above and now: it put no sample
                    self._waiting = False
                    continue
                try:
                    sample = sub.recv()
                except zenoh.ZError:  # undeclared or session closed
                    return None
                finally:
                    self._waiting = False
            tag = self._tag(sample)
            if tag is None:
                return self._received(sample)
            if tag == _WAKE:
                self._woken = False
                return None

    def drain(self) -> list[Received]:
        """Every data sample queued now, oldest first (wake-ups are dropped)."""
        out: list[Received] = []
        sub = self._sub
        while sub is not None:
            sample = sub.try_recv()
            if sample is None:
                break
            if self._tag(sample) is None:
                out.append(self._received(sample))
        return out

    def undeclare(self) -> None:
        self._closed.set()
        sub, self._sub = self._sub, None
        if sub is not None:
            sub.undeclare()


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
