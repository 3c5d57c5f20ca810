"""Inboxes: how a node's main loop receives samples.

``Inbox`` hands samples from Zenoh's callback thread to the node's main loop through a
``queue.Queue``, so the main loop can block with a timeout instead of spinning. (Not a
``queue.SimpleQueue``: on CPython 3.11 and 3.12 its ``get(timeout)`` can wait until the next
``put`` instead of until the timeout, which froze a realtime plant; see ``Inbox``.)
``ChannelInbox`` is the fast path for a loop's hot input: the main thread itself blocks in
the subscription's channel, with no Python callback thread in between.
"""
from __future__ import annotations

import contextlib
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import TypeVar

import zenoh
from zenoh.handlers import RingChannel

from musclenet.protocol.codec import decode, encode
from musclenet.protocol.messages import Message

M = TypeVar("M", bound=Message)


@dataclass(frozen=True)
class Received:
    """One sample as the main loop sees it."""

    key: str
    payload: bytes
    recv_ns: int  # wall clock when Zenoh's thread handed it over


@dataclass(frozen=True)
class SharedReceived(Received):
    """One sample handed to several receivers in one composition (``LocalBus``).

    ``decoded`` keeps the first receiver's decode of these very bytes (by message type) for
    the others; its arrays are read-only, so a receiver cannot change what the next one sees
    (on the network every receiver decodes its own copy). A payload that does not decode is
    never kept: each receiver gets, counts and reports the error itself.
    """

    decoded: dict = field(default_factory=dict, compare=False, repr=False)


class Delivered(Received):
    """One sample of a composition that carries the message its publisher built (``LocalBus``).

    Receivers take ``message`` itself (``NodeRuntime.decode_or_count``, ``decode_received``)
    instead of decoding bytes: for every message a node builds, ``decode(encode(m))`` equals
    ``m`` field by field, type for type and bit for bit (msgpack keeps float64 exactly;
    ``tests/test_delivered.py`` checks every message of composed runs), so what a receiver
    computes from it is what it would compute from the bytes. The message's arrays were made
    read-only when it was published, so no receiver can change what another sees.
    ``payload``, the wire bytes, is encoded on first use (a receiver that reads bytes, or one
    that expects another type and must get the codec's own error).
    """

    message: Message

    def __init__(self, key: str, message: Message, recv_ns: int) -> None:  # noqa: D107
        self.__dict__.update(key=key, recv_ns=recv_ns, message=message, _payload=None)

    @property  # type: ignore[override]
    def payload(self) -> bytes:  # noqa: D102
        raw = self.__dict__["_payload"]
        if raw is None:
            raw = encode(self.message)
            object.__setattr__(self, "_payload", raw)
        return raw


def decode_received(rx: Received, expect: type[M] | None = None) -> Message:
    """The message of ``rx``: its publisher's own if it carries it (``Delivered``; of type
    ``expect`` if given), else decoded from its bytes. Raises what ``decode`` raises."""
    if type(rx) is Delivered and (expect is None or type(rx.message) is expect):
        return rx.message
    return decode(rx.payload, expect)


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
