"""NodeRuntime's inboxes and query: blocking, waking, and never hanging the session.

Two in-process sessions on 127.0.0.1 (a free port per test, multicast off): ``rt`` is the
node under test, ``peer`` publishes to it.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
import zenoh
from net_helpers import free_port, wait_until

from musclenet.protocol.runtime.node import NodeRuntime
from musclenet.protocol.session import NetworkOptions, open_session

KEY = "musclenet/musashi/left_arm/sensors"


@pytest.fixture()
def pair() -> Iterator[tuple[NodeRuntime, zenoh.Session]]:
    port = free_port()
    with NodeRuntime(NetworkOptions(listen=(f"tcp/127.0.0.1:{port}",)), "limb", "left_arm") as rt, \
            open_session(NetworkOptions(connect=(f"tcp/127.0.0.1:{port}",))) as peer:
        yield rt, peer


def _connected(peer: zenoh.Session, key: str) -> zenoh.Publisher:
    pub = peer.declare_publisher(key)
    wait_until(lambda: pub.matching_status.matching, 5.0, "the subscriber")
    return pub


def test_channel_inbox_delivers_in_order_and_times_out(pair) -> None:
    rt, peer = pair
    box = rt.channel_inbox(KEY)
    pub = _connected(peer, KEY)
    for i in range(5):
        pub.put(bytes([i]))
    got = [box.get(timeout=2.0) for _ in range(5)]
    assert [g.payload for g in got if g is not None] == [bytes([i]) for i in range(5)]
    assert all(g.key == KEY for g in got if g is not None)
    t0 = time.monotonic()
    assert box.get(timeout=0.1) is None
    waited = time.monotonic() - t0
    assert 0.1 <= waited < 0.5, waited  # up to one ticker period late


def test_channel_inbox_wake_and_stop_end_a_blocked_get(pair) -> None:
    rt, _ = pair
    box = rt.channel_inbox(KEY)
    for trigger in (box.wake, rt.stop.set):
        result: list[object] = []
        waiter = threading.Thread(target=lambda out=result: out.append(box.get(timeout=30.0)))
        t0 = time.monotonic()
        waiter.start()
        time.sleep(0.05)  # let it block in recv()
        trigger()
        waiter.join(timeout=5.0)
        assert not waiter.is_alive() and result == [None]
        assert time.monotonic() - t0 < 1.0


def test_a_stop_while_nobody_waits_ends_the_next_get(pair) -> None:
    rt, _ = pair
    box = rt.channel_inbox(KEY)
    rt.stop.set()  # the loop is busy elsewhere: no get is waiting
    t0 = time.monotonic()
    assert box.get(timeout=30.0) is None
    assert time.monotonic() - t0 < 0.5


def test_channel_inbox_drain_skips_wake_ups(pair) -> None:
    rt, peer = pair
    box = rt.channel_inbox(KEY)
    pub = _connected(peer, KEY)
    assert box.get(timeout=0.1) is None  # ticker wake-ups were put while this waited
    box.wake()
    pub.put(b"x")
    got: list[bytes] = []
    wait_until(lambda: got.extend(r.payload for r in box.drain()) or got, 5.0, "the sample")
    assert got == [b"x"]  # the sample, and none of the wake-ups


def test_an_inbox_nobody_reads_does_not_hang_the_session(pair) -> None:
    """Regression: a session-local put into a full FIFO parked the putting thread inside
    Zenoh's routing, and the node's next query spun forever waiting for it."""
    rt, peer = pair
    box = rt.channel_inbox(KEY)
    pub = _connected(peer, KEY)
    for _ in range(5000):  # more than the channel holds; nobody reads
        pub.put(b"z")
    putter = threading.Thread(target=lambda: [box._put_wake(b"local") for _ in range(5000)], daemon=True)
    putter.start()
    putter.join(timeout=10.0)
    assert not putter.is_alive(), "a local put blocked on the full channel"
    t0 = time.monotonic()
    assert rt.query("musclenet/musashi/nobody/info", timeout=1.0, empty_pause=0.0) == []
    assert time.monotonic() - t0 < 1.0
    assert len(box.drain()) > 0


def test_query_with_nobody_to_answer_does_not_spin(pair) -> None:
    rt, _ = pair
    t0 = time.monotonic()
    for _ in range(3):
        assert rt.query("musclenet/musashi/plant/info", timeout=1.0, empty_pause=0.1) == []
    assert time.monotonic() - t0 >= 0.3


def test_callback_inbox_wakes_a_channel_inbox(pair) -> None:
    rt, peer = pair
    box = rt.channel_inbox(KEY)
    side = rt.inbox("musclenet/musashi/left_arm/base", wakes=box)
    pub = _connected(peer, "musclenet/musashi/left_arm/base")
    result: list[object] = []
    waiter = threading.Thread(target=lambda: result.append(box.get(timeout=30.0)))
    waiter.start()
    time.sleep(0.05)
    pub.put(b"base")
    waiter.join(timeout=5.0)
    assert not waiter.is_alive() and result == [None]
    assert [r.payload for r in side.drain()] == [b"base"]
